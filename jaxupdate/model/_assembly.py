"""What the plane and the space frames' assemblies share: the parameter kinds, the coordinate lists of
element blocks, and the check that every free DOF has stiffness.
"""

from __future__ import annotations

import numpy as np

from ..base._errors import InputError

#: Parameter kinds of a plane frame's subdomains, in the contract's order.
FRAME2D_KINDS = ("EA", "EI", "rhoA", "A")
#: Parameter kinds of subdomains of any frame (`frame3d` adds `EIy`, `EIz`, `GJ`).
SUBDOMAIN_KINDS = FRAME2D_KINDS + ("EIy", "EIz", "GJ")
EXTENSION_KINDS = ("mass", "spring", "joint")  # joint: opt-in (`_joints`)
#: The subdomain kinds that scale the mass (`A` scales stiffness and mass together).
MASS_KINDS = ("rhoA", "A")
DEFAULT_KINDS = ("EA", "EI", "rhoA", "mass", "spring")


def check_kinds(kinds, allowed, source: str | None = None, family: str = "") -> None:
    """The one check of `--params` kinds: each of `kinds` among `allowed`, else a one-line `InputError`."""
    for k in kinds:
        if k not in allowed:
            raise InputError(f"unknown parameter kind {k!r}{family} (expected {', '.join(allowed)})",
                             source=source or "argument", field="--params")


def block_coo(blocks, dofs, n):
    """The coordinate list `(r, c, v)` of element `blocks` `(elem, D, D)` on the free DOFs `dofs` `(elem, D)`
    (index `n` and above: a fixed DOF), zeros left out."""
    D = dofs.shape[1]
    r = np.broadcast_to(dofs[:, :, None], (len(dofs), D, D)).ravel()
    c = np.broadcast_to(dofs[:, None, :], (len(dofs), D, D)).ravel()
    v = blocks.ravel()
    keep = (r < n) & (c < n) & (v != 0.0)
    return r[keep], c[keep], v[keep]


def check_stiffness(r, c, k, n, labels, source):
    """Refuse a free DOF of the coordinate list `(r, c, k)` that nothing stiffens, by its label."""
    # A DOF that no element, spring or link reaches (a master node's DOF
    # outside its link, a rotation at a node of axial-only members) is a
    # mechanism whatever its mass: refuse it by name.
    diag = np.zeros(n)
    np.add.at(diag, r[r == c], np.abs(k[r == c]))
    dead = np.nonzero(diag == 0.0)[0]
    if dead.size:
        names = ", ".join(labels[i] for i in dead[:6])
        raise InputError(f"DOF {names} {'has' if dead.size == 1 else 'have'} no stiffness (no element, spring or "
                         "link acts there): support it", source=source, field="supports")
