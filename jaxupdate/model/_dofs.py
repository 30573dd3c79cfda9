"""Degree-of-freedom names shared by models, sensors and files."""

from __future__ import annotations

from ..base._errors import InputError

#: DOFs per node of a `frame2d` model, in their order in the global vector.
FRAME2D_DOFS: tuple[str, ...] = ("ux", "uy", "rz")
#: DOFs per node of a `frame3d` model.
FRAME3D_DOFS: tuple[str, ...] = ("ux", "uy", "uz", "rx", "ry", "rz")


def dof_label(node: int, dof: str) -> str:
    """The matrix-model label of a DOF, `"<node>:<dof>"`."""
    return f"{node}:{dof}"


def parse_dof_label(label: str, *, source: str | None = None, field: str | None = None) -> tuple[int, str]:
    """Split `"12:ux"` into `(12, "ux")`."""
    node, sep, dof = str(label).partition(":")
    try:
        node_id = int(node)
    except ValueError:
        node_id = -1
    if not sep or node_id <= 0 or not dof:
        raise InputError(f"DOF label {label!r} is not of the form '<node>:<dof>'", source=source, field=field)
    return node_id, dof
