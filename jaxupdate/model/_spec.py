"""What the plane and the space frame specs share: their topology lookups and the checks of both validations.

`SpecTopology` is the base of `FrameSpec` (`_frame.py`) and `Frame3DSpec`
(`_frame3d.py`); the bounds and checks here are the ones both `validate`s
apply, so the twins never import each other.
"""

from __future__ import annotations

import math

from ..base._errors import InputError, excerpt
from ..base._units import MAX_COORDINATE_M


class SpecTopology:
    """Lookups every frame spec (2-D or 3-D) derives from its `nodes`, `elements`, `supports` and
    its class's `dofs` (the DOF names per node)."""

    @property
    def node_index(self) -> dict[int, int]:
        return {nid: k for k, (nid, *_rest) in enumerate(self.nodes)}

    @property
    def element_index(self) -> dict[int, int]:
        return {eid: k for k, (eid, *_rest) in enumerate(self.elements)}

    @property
    def fixed(self) -> dict[int, set[str]]:
        out: dict[int, set[str]] = {}
        for node, dofs in self.supports:
            out.setdefault(node, set()).update(dofs)
        return out

    def free_dofs(self) -> list[tuple[int, str]]:
        """`(node id, dof)` of every unconstrained DOF, in global order."""
        fixed = self.fixed
        return [(nid, d) for nid, *_ in self.nodes for d in self.dofs if d not in fixed.get(nid, ())]


#: Largest accepted |coordinate|, m (in SI; scaled to the model's units, see `_units`).
MAX_COORDINATE = MAX_COORDINATE_M
#: Shortest accepted element, relative to the frame's size.
MIN_RELATIVE_LENGTH = 1.0e-8


def positive(value, source, field, *, zero: bool = False) -> float:
    """`value` as a finite float > 0 (`>= 0` with `zero`), else a one-line `InputError` naming `field` of
    `source`."""
    try:
        x = float(value)
    except (TypeError, ValueError, OverflowError):
        raise InputError(f"expected a number, got {excerpt(value)}", source=source, field=field) from None
    if isinstance(value, bool) or not math.isfinite(x):
        raise InputError(f"expected a finite number, got {excerpt(value)}", source=source, field=field)
    if zero and x < 0.0:
        raise InputError(f"must be zero or positive, got {x:g}", source=source, field=field)
    if not zero and x <= 0.0:
        raise InputError(f"must be positive, got {x:g}", source=source, field=field)
    return x


def density(mat, name, source) -> float:
    """The `rho` of material `name`: finite and `>= 0`. Zero is a massless member, a connector whose mass
    the model holds elsewhere (point masses, Nastran's default `RHO = 0`): its DOFs without other mass are
    massless and condensed out of the eigenproblem (`linalg/_host`)."""
    return positive(mat["rho"], source, f"materials.{name}.rho", zero=True)


def check_release_rows(releases, elem_ids, source: str | None, check_dofs) -> None:
    """`releases` rows `(element, end, dofs, stiffness)` of either frame kind: known elements, ends `i`/`j`,
    `check_dofs(dofs, field)` (the kind's DOF names), each DOF of an end once, a positive stiffness if any."""
    seen = set()
    for k, (eid, end, dofs, stiff) in enumerate(releases):
        field = f"releases[{k}]"
        if eid not in elem_ids:
            raise InputError(f"unknown element {eid}", source=source, field=field)
        if end not in ("i", "j"):
            raise InputError(f"end must be 'i' or 'j', got {excerpt(end)}", source=source, field=field)
        check_dofs(dofs, field)
        for d in dofs:
            if (eid, end, d) in seen:
                raise InputError(f"DOF {d} of end {end} of element {eid} is released twice", source=source,
                                 field=field)
            seen.add((eid, end, d))
        if stiff is not None:
            positive(stiff, source, field)
