"""Space frames: assembly and affine parameterization of a `Frame3DSpec`.

The element routine (`elements/frame3d.py`) gives each element's four
stiffness parts and its mass in global axes; they are scattered as coordinate
lists onto the free DOFs, which are the nodes' six DOFs less the supported
ones, plus one internal DOF per joint: each joint spring of `releases` and
each `joint.<element>.<end>.<dof>` parameter (module `_joints`). The internal
DOF is the joint's relative rotation `delta`: the element end turns by
`theta_end = theta_node + delta` and the spring `k delta^2 / 2` acts on
`delta` alone, so both the element and the spring stay affine; the element's
mass acts on the turned end too. A joint candidate stands at a nominal
stiffness of `RIGID_JOINT` times the element's own end stiffness; its
`delta` is a `stiff` DOF of the model, which the eigensolvers take by the
inverted pencil so that the stiff spring costs no digits (`_joints` notes).
Rigid links then reduce the free DOFs to the independent ones by `T^T A T` (`_links.py`)
and bring the dependent nodal DOFs back, last, as massless observers that
read the master's rigid-body motion exactly, so that a sensor may sit on
them (`_links.observer_entries`). Nothing forms a dense `n x n` matrix unless a dense `AffineModel` is asked
for.

Parameters (`<subdomain>.<kind>`): `EA` the axial part, `GJ` the torsion part,
`EIy`, `EIz` one bending part each, `EI` both, `rhoA` the whole element mass
(translational, rotary and torsional: a change of density), `A` the axial part
and the mass; extensions `mass.<node>` (the three translations),
`spring.<node>.<dof>` (any of the six DOFs) and `joint.<element>.<end>.<dof>`
(the stiffness of the joint's spring, from a nominal `RIGID_JOINT` times the
element's end stiffness: `K_j = k_0 e_delta e_delta^T`, `p = k / k_0 - 1`).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse

from ._affine import make_affine
from ..base._config import check_x64
from ._dofs import FRAME3D_DOFS, dof_label
from ..base._errors import InputError
from ._assembly import DEFAULT_KINDS, EXTENSION_KINDS, MASS_KINDS, block_coo, check_kinds, check_stiffness
from ._frame3d import FRAME3D_KINDS, Frame3DSpec
from ._joints import (
    frame_joint_candidates,
    joint_blocks,
    joint_key,
    joint_label,
    joint_of,
    joint_springs,
    spec_joints,
)
from ._rigid import rigid_fields
from ._links import link_transform, observer_entries, reduce_entries
from .elements.frame3d import frame3d_element_matrices

#: Default `--params` of a `frame3d` model (the contract's).
DEFAULT_KINDS_3D = ("EA", "EI", "GJ", "rhoA", "mass", "spring")
_PART_OF = {"EA": (0,), "GJ": (1,), "EIy": (2,), "EIz": (3,), "EI": (2, 3), "A": (0,), "rhoA": ()}
_LOCAL = {"ux": 0, "uy": 1, "uz": 2, "rx": 3, "ry": 4, "rz": 5}


class Frame3DIndex:
    """DOF bookkeeping of a `Frame3DSpec`: free DOFs (with joint DOFs), independent DOFs, `T`."""

    def __init__(self, spec: Frame3DSpec, candidate_joints=()):
        self.spec = spec
        self.node = spec.node_index
        self.element = spec.element_index
        nodal = spec.free_dofs()
        # (element, end, dof, stiffness); `None`: a candidate, nominally rigid
        self.joints = spec_joints(spec, candidate_joints)
        joint_dofs = [(joint_key(e, end), d) for e, end, d, _ in self.joints]
        self.free = nodal + joint_dofs
        self.dof = {nd: k for k, nd in enumerate(self.free)}
        dep = spec.dependent_dofs()
        self.independent = [nd for nd in self.free if nd not in dep]
        self.links = link_transform(spec, self.free, self.independent) if spec.rigid_links else None
        self.labels = tuple(
            dof_label(n, d) if isinstance(n, int) else joint_label(spec, n, d) for n, d in self.independent
        )

    def dof_of(self, node, dof: str) -> int:
        return self.dof.get((node, dof), len(self.free))

    def stiff(self) -> tuple[int, ...]:
        """The independent DOFs of the nominally rigid joint candidates (`AffineModel.stiff`)."""
        at = {nd: k for k, nd in enumerate(self.independent)}
        return tuple(at[(joint_key(e, end), d)] for e, end, d, k in self.joints if k is None)


def element_blocks(spec: Frame3DSpec, idx: Frame3DIndex):
    """Per element: stiffness parts `(elem, 4, D, D)`, mass `(elem, D, D)`, free-DOF indices `(elem, D)`.

    `D = 12` plus the largest number of joint DOFs of one element; absent
    DOFs have index `n_free` (dropped).
    """
    nid = idx.node
    xyz = np.array([n[1:] for n in spec.nodes], dtype=np.float64)
    els = spec.elements
    xi = xyz[[nid[e[1]] for e in els]]
    xj = xyz[[nid[e[2]] for e in els]]
    v = np.array([e[5] if e[5] is not None else (np.nan,) * 3 for e in els], dtype=np.float64)
    mat = lambda key: np.array([float(spec.materials[e[3]][key]) for e in els])
    sec = lambda key, default=None: np.array(
        [float(spec.sections[e[4]].get(key, default(spec.sections[e[4]]) if callable(default) else default)) for e in els]
    )
    E, rho = mat("E"), mat("rho")
    G = np.array([spec.shear_modulus(e[3]) for e in els])
    A, Iy, Iz, J = sec("A"), sec("Iy"), sec("Iz"), sec("J")
    Ip = sec("Ip", lambda s: float(s["Iy"]) + float(s["Iz"]))
    Iy_rot = sec("Iy_rot", lambda s: float(s["Iy"]))
    Iz_rot = sec("Iz_rot", lambda s: float(s["Iz"]))
    L = np.linalg.norm(xj - xi, axis=1)
    if spec.beam == "timoshenko":
        phi_y = 12.0 * E * Iz / (G * sec("Ay") * L**2)
        phi_z = 12.0 * E * Iy / (G * sec("Az") * L**2)
    else:
        phi_y = phi_z = np.zeros(len(els))
    released = np.zeros((len(els), 12), dtype=bool)
    for e, end, dofs, k in spec.releases:
        if k is None:
            for d in dofs:
                released[idx.element[e], (6 if end == "j" else 0) + _LOCAL[d]] = True
    k_parts, m, mech = frame3d_element_matrices(
        xi, xj, v, E * A, G * J, E * Iy, E * Iz, rho * A, rho * Ip, rho * Iy_rot, rho * Iz_rot, phi_y, phi_z,
        released, lumped=spec.mass == "lumped",
    )
    if np.any(mech):
        bad = els[int(np.nonzero(mech)[0][0])][0]
        raise InputError(f"the releases of element {bad} leave it a mechanism", source=None, field="releases")
    n = len(idx.free)
    dofs = np.array([[idx.dof_of(node, d) for node in (e[1], e[2]) for d in FRAME3D_DOFS] for e in els], dtype=np.int64)
    if not idx.joints:
        return k_parts, m, dofs
    from .elements.frame3d import frame3d_rotation

    R, _ = frame3d_rotation(xi, xj, v)
    columns: dict[int, list] = {}
    for e, end, d, _ in idx.joints:
        # delta turns the end about the element's local axis of d: R's row, in global rotations
        a, k_el = _LOCAL[d], idx.element[e]
        o = (6 if end == "j" else 0) + (3 if a >= 3 else 0)
        columns.setdefault(k_el, []).append((idx.dof[(joint_key(e, end), d)], np.arange(o, o + 3), R[k_el, a % 3]))
    return joint_blocks(k_parts, m, dofs, n, columns)


def candidate_names3d(spec: Frame3DSpec, kinds=DEFAULT_KINDS_3D, source: str | None = None) -> list[str]:
    """The correction parameters of a space frame for the chosen kinds, in a stable order."""
    kinds = tuple(kinds)
    if kinds == DEFAULT_KINDS:  # the plane frames' default: the contract's frame3d default adds GJ
        kinds = DEFAULT_KINDS_3D
    check_kinds(kinds, FRAME3D_KINDS + EXTENSION_KINDS, source, " for a frame3d model")
    free = set(spec.free_dofs())
    names = [f"{sd}.{k}" for sd in spec.subdomains for k in FRAME3D_KINDS if k in kinds and _acts(spec, sd, k)]
    if "mass" in kinds:
        names += [f"mass.{nid}" for nid, *_ in spec.nodes if any((nid, d) in free for d in ("ux", "uy", "uz"))]
    if "spring" in kinds:
        # a linked node is supported only where its link leaves it nothing to
        # do: no ground there to be flexible
        linked = {n for m, ss, _ in spec.rigid_links for n in (m, *ss)}
        fixed = {n: d for n, d in spec.fixed.items() if n not in linked}
        names += [f"spring.{nid}.{d}" for nid, *_ in spec.nodes if nid in fixed for d in FRAME3D_DOFS if (nid, d) in free]
    if "joint" in kinds:
        names += [f"joint.{e}.{end}.{d}" for e, end, d in frame_joint_candidates(spec)]
    for c in spec.candidates:
        if c.split(".", 1)[0] in kinds and c not in names:
            names.append(c)
    return names


def _acts(spec, sd, kind) -> bool:
    """Whether a subdomain has the stiffness a kind scales (braces have no `EI` nor `GJ` to update)."""
    keys = {"EIy": ("Iy",), "EIz": ("Iz",), "EI": ("Iy", "Iz"), "GJ": ("J",)}.get(kind)
    if keys is None:
        return True
    sections = [spec.sections[e[4]] for e in spec.elements if e[0] in set(spec.subdomains[sd])]
    return any(float(s[k]) > 0.0 for s in sections for k in keys)


def _entries3d(name, spec, idx, k_parts, m, dofs, source, joint_k0):
    n = len(idx.free)
    parts = name.split(".")
    if parts[0] == "joint":
        d = idx.dof[(joint_key(int(parts[1]), parts[2]), parts[3])]
        return np.array([d]), np.array([d]), np.array([joint_k0[d]]), np.zeros(1)
    if parts[0] == "mass" and len(parts) == 2:
        node = _node(parts[1], name, idx, source)
        d = [idx.dof[(node, x)] for x in ("ux", "uy", "uz") if (node, x) in idx.dof]
        if not d:
            raise InputError(f"node {node} has no free translation", source=source, field=name)
        return np.array(d), np.array(d), np.zeros(len(d)), np.ones(len(d))
    if parts[0] == "spring" and len(parts) == 3:
        node = _node(parts[1], name, idx, source)
        if (node, parts[2]) not in idx.dof:
            raise InputError(f"DOF {node}:{parts[2]} is not a free DOF", source=source, field=name)
        d = idx.dof[(node, parts[2])]
        return np.array([d]), np.array([d]), np.ones(1), np.zeros(1)
    if len(parts) == 2 and parts[0] in spec.subdomains and parts[1] in FRAME3D_KINDS:
        sd, kind = parts
        els = np.array([idx.element[e] for e in spec.subdomains[sd]])
        kb = k_parts[els][:, list(_PART_OF[kind])].sum(axis=1) if _PART_OF[kind] else np.zeros_like(m[els])
        mb = m[els] if kind in MASS_KINDS else np.zeros_like(m[els])
        D = dofs.shape[1]
        r = np.broadcast_to(dofs[els][:, :, None], (len(els), D, D)).ravel()
        c = np.broadcast_to(dofs[els][:, None, :], (len(els), D, D)).ravel()
        kv, mv = kb.ravel(), mb.ravel()
        keep = (r < n) & (c < n) & ((kv != 0.0) | (mv != 0.0))
        return r[keep], c[keep], kv[keep], mv[keep]
    raise InputError(
        f"unknown correction parameter {name!r} of a frame3d model (expected "
        f"<subdomain>.{'|'.join(FRAME3D_KINDS)}, mass.<node>, spring.<node>.<dof>, joint.<element>.<i|j>.<dof>)",
        source=source,
        field="candidates",
    )


def _node(text, name, idx, source):
    node = int(text) if text.isdigit() else None
    if node not in idx.node:
        raise InputError(f"unknown node {text!r}", source=source, field=name)
    return node


def nominal_coo(spec: Frame3DSpec, idx: Frame3DIndex, k_parts, m, dofs):
    """`K0`, `M0` on the free DOFs as `(rows, cols, vals)`: elements, springs (grounded and two-node), joint
    springs, point masses; and the nominal stiffness `k_0` of every candidate joint (`{delta DOF: k_0}`)."""
    n = len(idx.free)
    kr, kc, kv = block_coo(k_parts.sum(axis=1), dofs, n)
    mr, mc, mv = block_coo(m, dofs, n)
    js, k0 = joint_springs(kr, kc, kv, n, idx.joints, idx.dof)
    sk = [(idx.dof_of(nd, d), float(k)) for nd, d, k in spec.springs] + js
    sk = [(d, k) for d, k in sk if d < n]
    pm = []
    for node, mass, inertia in spec.point_masses:
        for d, val in zip(FRAME3D_DOFS, (mass, mass, mass, *inertia)):
            if val and idx.dof_of(node, d) < n:
                pm.append((idx.dof_of(node, d), float(val)))
    sd = np.array([d for d, _ in sk], dtype=np.int64)
    pd = np.array([d for d, _ in pm], dtype=np.int64)
    # a two-node spring k (u_a - u_b)^2 / 2: [[k, -k], [-k, k]] on the two DOFs (a fixed end drops out)
    pr, pc, pv = [], [], []
    for a, b, d, k in spec.spring_pairs:
        ends = [(idx.dof_of(a, d), 1.0), (idx.dof_of(b, d), -1.0)]
        for (i, si) in ends:
            for (j, sj) in ends:
                if i < n and j < n:
                    pr.append(i)
                    pc.append(j)
                    pv.append(si * sj * float(k))
    kr, kc, kv = (np.concatenate([x, np.array(y, dtype=x.dtype)]) for x, y in ((kr, pr), (kc, pc), (kv, pv)))
    K0 = (np.concatenate([kr, sd]), np.concatenate([kc, sd]), np.concatenate([kv, [k for _, k in sk]]))
    M0 = (np.concatenate([mr, pd]), np.concatenate([mc, pd]), np.concatenate([mv, [v for _, v in pm]]))
    return K0, M0, k0


def frame3d_affine_model(spec: Frame3DSpec, params=None, *, kinds=DEFAULT_KINDS_3D, source=None, sparse=False):
    """The `AffineModel` (or, with `sparse`, `SparseAffineModel`) of a space frame.

    **Arguments:** `params`: the parameter names (default: the candidates of
    `kinds`); `sparse`: build the sparse model (never a dense `n x n`).
    """
    check_x64("frame3d_affine_model")
    names = candidate_names3d(spec, kinds, source) if params is None else list(params)
    if len(set(names)) != len(names):
        raise InputError("duplicate parameter names", source=source or "argument", field="params")
    joints = [j for j in (joint_of(spec, nm, source) for nm in names) if j is not None]
    idx = Frame3DIndex(spec, joints)
    try:
        k_parts, m, dofs = element_blocks(spec, idx)
    except InputError as err:
        raise InputError(err.message, source=source, field=err.field) from None
    (kr, kc, kv), (mr, mc, mv), k0 = nominal_coo(spec, idx, k_parts, m, dofs)
    entries = [_entries3d(nm, spec, idx, k_parts, m, dofs, source, k0) for nm in names]
    r0 = np.concatenate([kr, mr])
    c0 = np.concatenate([kc, mc])
    k0 = np.concatenate([kv, np.zeros(len(mr))])
    m0 = np.concatenate([np.zeros(len(kr)), mv])
    labels = idx.labels
    n = len(idx.independent)
    if idx.links is not None:
        entries = [reduce_entries(idx.links, *e) for e in entries]
        r0, c0, k0, m0 = reduce_entries(idx.links, r0, c0, k0, m0)
        check_stiffness(r0, c0, k0, n, labels, source)
        # the dependent nodal DOFs come back as massless observers (`_links.observer_entries`): sensors there
        dep = spec.dependent_dofs()
        observed = [i for i, nd in enumerate(idx.free) if isinstance(nd[0], int) and nd in dep]
        ro, co, ko = observer_entries(idx.links, observed)
        r0, c0 = np.concatenate([r0, ro]), np.concatenate([c0, co])
        k0, m0 = np.concatenate([k0, ko]), np.concatenate([m0, np.zeros(len(ko))])
        labels = labels + tuple(dof_label(*idx.free[i]) for i in observed)
        n += len(observed)
    else:
        check_stiffness(r0, c0, k0, n, labels, source)
    keys = idx.independent + ([idx.free[i] for i in observed] if idx.links is not None else [])
    rigid = rigid_fields(spec, keys, (r0, c0, k0))
    if sparse:
        from ._sparse import make_sparse_affine

        K0 = scipy.sparse.coo_matrix((k0, (r0, c0)), shape=(n, n))
        M0 = scipy.sparse.coo_matrix((m0, (r0, c0)), shape=(n, n))
        return make_sparse_affine(K0, M0, entries, names, labels, stiff=idx.stiff(), **rigid)
    K0 = np.zeros((n, n))
    M0 = np.zeros((n, n))
    np.add.at(K0, (r0, c0), k0)
    np.add.at(M0, (r0, c0), m0)
    return make_affine(K0, M0, entries, names, labels, stiff=idx.stiff(), **rigid)
