"""An identified joint `joint.<element>.<end>.<dof>` written into the updated deck.

jaxupdate's joint (`_joints`) is a spring in series between an element's end
and its node: the end turns by `theta_node + delta` about the element's local
axis, and `k delta^2 / 2` is stored. In bulk data that is

- a new `GRID` at the node's point (its `CP` and coordinates copied as
  text, so the two grids coincide exactly; `CD` basic),
- the element's end (`GA` or `GB` of its `CBAR`/`CBEAM`) moved to it,
- an `RBE2` with the original grid independent that ties the new grid's
  other five components (translations and the two other rotations); where
  a rigid link makes some of the node's components dependent (a floor
  slab's corner), those follow the link's master through an `RBE2` of
  their own, as the node's do, and the rest follow the node (Nastran
  allows that; jaxupdate's reader too, as no link reads a dependent DOF),
- a `CELAS2` between the two grids on the joint's component, stiffness `k`.

An `RBE2` rather than a stiff `CBUSH` for the five tied components: it is
exact, in Nastran as in jaxupdate's reader (which reads the `RBE2` as a
rigid link and the `CELAS2` as a two-node spring between coincident nodes),
where a penalty stiffness would leave a round-off of its own. The deck read
back is then the updated model exactly, with lumped mass (Nastran's default)
and with `COUPMASS`: the new grid's free rotation is `theta_node + delta`,
and the bar's coupled mass acts on it in Nastran as the element's inertia
does on the turned end in jaxupdate (`_joints` notes).

Written where it means the same in basic components: the joint's local axis
must be a basic axis and the node's grid must not have a rotated `CD` (a
`CELAS2` component is in `CD`); otherwise the update is refused in one line
(write the updated model as `.toml`).
"""

from __future__ import annotations

import numpy as np

from ..base._errors import InputError
from ..model.elements.frame3d import frame3d_rotation
from ._bulk import large_card


def _refuse(eid, end, why):
    return InputError(f"joint.{eid}.{end}: {why} (write the updated model as .toml)", source="argument",
                      field="--out")


def _basic_component(spec, eid, end, dof) -> int:
    """The basic rotation component (4, 5, 6) along the element's local axis of `dof`."""
    e = spec.elements[spec.element_index[eid]]
    xyz = {n[0]: np.array(n[1:]) for n in spec.nodes}
    v = np.array([e[5] if e[5] is not None else (np.nan,) * 3], dtype=np.float64)
    R, _ = frame3d_rotation(xyz[e[1]][None], xyz[e[2]][None], v)
    axis = R[0, "xyz".index(dof[1])]
    c = int(np.argmax(np.abs(axis)))
    if abs(abs(axis[c]) - 1.0) > 1e-9:
        raise _refuse(eid, end, f"the element's local {dof} axis {np.round(axis, 6).tolist()} is not a basic axis, "
                                "so no CELAS2 component is along it")
    return 4 + c


def ties(spec, node, joint_components) -> list[tuple[int, str]]:
    """The RBE2s `(independent grid, components)` that make a new grid at `node` follow it in every component
    but `joint_components`: from `node` itself, and, where a rigid link makes `node`'s components dependent
    (a floor corner), from that link's master, as `node`'s own do (the new grid is at `node`'s point, so the
    rigid-body rows are the same), which no link chains on."""
    digit = {d: str(k) for k, d in enumerate(("ux", "uy", "uz", "rx", "ry", "rz"), 1)}
    rest = {str(c) for c in range(1, 7)} - {str(c) for c in joint_components}
    out = []
    for master, slaves, dofs in spec.rigid_links:
        if node in slaves:
            mine = sorted(rest & {digit[d] for d in dofs})
            if mine:
                out.append((master, "".join(mine)))
            rest -= {digit[d] for d in dofs}
    if rest:
        out.insert(0, (node, "".join(sorted(rest))))
    return out


def joint_cards(model, eid, end, springs, next_id, edits) -> list[str]:
    """The cards of the joints at end `end` of element `eid` (`springs`: `[(dof, k)]`); `edits` gets the moved end."""
    spec = model.spec
    card = model.element_cards.get(eid)
    if card is None or card.name not in ("CBAR", "CBEAM"):
        raise _refuse(eid, end, f"element {eid} is a {card.name if card else 'no bar'}, not a CBAR or CBEAM")
    e = spec.elements[spec.element_index[eid]]
    node = e[1] if end == "i" else e[2]
    grid = next((c for c in model.deck.cards if c.name == "GRID" and c.field(0).strip() == str(node)), None)
    if grid is None:
        raise _refuse(eid, end, f"node {node} is not a GRID of the deck")
    if node in model.rotated_grids:
        raise _refuse(eid, end, f"grid {node} has a rotated CD system, so a CELAS2 on it is not along a basic axis")
    comps = [(_basic_component(spec, eid, end, dof), dof, k) for dof, k in springs]
    gid = next_id("node")
    field = "GA" if end == "i" else "GB"
    lines = [f"$ identified joint at end {end} ({field}) of {card.name} {eid}, grid {node}:",
             f"$   the end now on GRID {gid} (same point), tied as follows"]
    lines += large_card("GRID", [gid, *(grid.field(k).strip() or None for k in (1, 2, 3, 4))])
    for master, tied in ties(spec, node, {c for c, _, _ in comps}):
        link = next_id("element")
        lines.append(f"$   RBE2 {link}: its {tied} follow grid {master}"
                     + (f" (as grid {node}'s do)" if master != node else ""))
        lines += large_card("RBE2", [link, master, tied, gid])
    for c, dof, k in comps:
        sid = next_id("element")
        lines.append(f"$   CELAS2 {sid}: its spring on local {dof} (component {c}), k = {k:.6g} (was rigid)")
        lines += large_card("CELAS2", [sid, float(k), node, c, gid, c])
    edits.setdefault(eid, {})[2 if end == "i" else 3] = gid
    return lines
