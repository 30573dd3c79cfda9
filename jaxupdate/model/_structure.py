"""Plane frames as JAX pytrees, their assembly, and their affine parameterization.

`Frame2D` holds the element properties as arrays (differentiable leaves) and
the topology as integer arrays; `assemble` builds `K`, `M` on the free DOFs by
a vmapped element routine and a scatter-add. `frame2d_affine_model` turns a
`FrameSpec` into the `AffineModel` of the contract's parameters
(`<subdomain>.EA|EI|rhoA|A`, `mass.<node>`, `spring.<node>.<dof>`,
`joint.<element>.<end>.rz`).

A frame with `releases` or joint parameters is assembled on the host
(`_jointed_affine_model`), as a space frame is: a pinned end (`releases`
without a stiffness) is condensed out of its element statically
(`elements.release.release_transform`, which the space element shares: the
end rotation is the same DOF in local and global axes and couples to the
bending part alone, so the condensed element stays exactly affine in `EA`,
`EI`, `rhoA`); a joint spring of `releases`, and each joint candidate, is an
internal massless DOF `delta` at the element end with the spring on it, by
the code the space frames use (`_joints`: `spec_joints`, `joint_blocks`,
`joint_springs`). The JAX `Frame2D` has no releases, and refuses them.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import numpy as np
import scipy.sparse
from jaxtyping import Array, Float, Int

from ._affine import AffineModel, make_affine
from ..base._config import check_x64
from ._dofs import FRAME2D_DOFS, dof_label
from ..base._errors import InputError
from ._assembly import DEFAULT_KINDS, EXTENSION_KINDS, FRAME2D_KINDS, MASS_KINDS, block_coo, check_kinds, check_stiffness
from ._frame import FrameSpec
from ._sparse import SparseAffineModel, make_sparse_affine
from ._rigid import rigid_fields
from ._joints import (
    frame_joint_candidates,
    joint_blocks,
    joint_key,
    joint_label,
    joint_of,
    joint_springs,
    spec_joints,
)
from .elements.frame2d import frame2d_element_matrices
from .elements.release import release_transform


class Frame2D(eqx.Module):
    """A plane Euler-Bernoulli frame ready for assembly.

    Element properties (`E`, `A`, `I`, `rho`), spring stiffnesses and point
    masses are float leaves, so `jax.jacfwd(assemble)` differentiates with
    respect to them. `element_dofs[e]` are the free-DOF indices of element
    `e`'s six DOFs, `n_dof` for a fixed DOF (dropped by the scatter).
    """

    xy: Float[Array, "node 2"]
    conn: Int[Array, "elem 2"]
    E: Float[Array, " elem"]
    A: Float[Array, " elem"]
    I: Float[Array, " elem"]
    rho: Float[Array, " elem"]
    element_dofs: Int[Array, "elem 6"]
    spring_dofs: Int[Array, " spring"]
    spring_k: Float[Array, " spring"]
    mass_dofs: Int[Array, "pmass 2"]
    point_mass: Float[Array, " pmass"]
    n_dof: int = eqx.field(static=True)
    lumped: bool = eqx.field(static=True)

    def element_matrices(self):
        """Global `(k_axial, k_bending, m)` of every element, `(elem, 6, 6)`."""
        xy_i = self.xy[self.conn[:, 0]]
        xy_j = self.xy[self.conn[:, 1]]
        return frame2d_element_matrices(
            xy_i, xy_j, self.E * self.A, self.E * self.I, self.rho * self.A, self.lumped
        )


def _scatter(n, dofs, blocks):
    r = jnp.broadcast_to(dofs[:, :, None], blocks.shape)
    c = jnp.broadcast_to(dofs[:, None, :], blocks.shape)
    return jnp.zeros((n, n), blocks.dtype).at[r, c].add(blocks, mode="drop")


@eqx.filter_jit
def assemble(frame: Frame2D) -> tuple[Float[Array, "dof dof"], Float[Array, "dof dof"]]:
    """Stiffness and mass on the free DOFs, springs and point masses included."""
    ka, kb, m = frame.element_matrices()
    n = frame.n_dof
    K = _scatter(n, frame.element_dofs, ka + kb)
    M = _scatter(n, frame.element_dofs, m)
    K = K.at[frame.spring_dofs, frame.spring_dofs].add(frame.spring_k, mode="drop")
    for k in range(2):
        d = frame.mass_dofs[:, k]
        M = M.at[d, d].add(frame.point_mass, mode="drop")
    return K, M


class FrameIndex:
    """Maps between the ids of a `FrameSpec` and the indices of its arrays."""

    def __init__(self, spec: FrameSpec, candidate_joints=()):
        self.spec = spec
        self.node = spec.node_index
        self.element = spec.element_index
        # joint DOFs (`releases` springs, then candidates) follow the nodal ones
        self.joints = spec_joints(spec, candidate_joints)
        self.free = spec.free_dofs() + [(joint_key(e, end), d) for e, end, d, _ in self.joints]
        self.dof = {(nid, d): k for k, (nid, d) in enumerate(self.free)}
        self.labels = tuple(dof_label(n, d) if isinstance(n, int) else joint_label(spec, n, d) for n, d in self.free)

    def dof_of(self, node: int, dof: str) -> int:
        """Free-DOF index of `(node, dof)`, or `n_dof` if it is fixed."""
        return self.dof.get((node, dof), len(self.free))


def frame_from_spec(spec: FrameSpec) -> tuple[Frame2D, FrameIndex]:
    """The JAX structure of a validated `FrameSpec` without `releases` (`frame_affine_model` takes those)."""
    check_x64("frame_from_spec")
    if spec.releases:
        raise InputError("the JAX Frame2D has no end releases nor joint springs: use frame_affine_model",
                         source="argument", field="releases")
    idx = FrameIndex(spec)
    n = len(idx.free)
    conn = np.array([[idx.node[ni], idx.node[nj]] for _, ni, nj, _, _ in spec.elements], dtype=np.int32)
    element_dofs = idx_dofs(spec, idx).astype(np.int32)
    mat = lambda key: np.array([float(spec.materials[m][key]) for _, _, _, m, _ in spec.elements])
    sec = lambda key: np.array([float(spec.sections[s][key]) for _, _, _, _, s in spec.elements])
    frame = Frame2D(
        xy=jnp.asarray(np.array([[x, y] for _, x, y in spec.nodes], dtype=np.float64)),
        conn=jnp.asarray(conn),
        E=jnp.asarray(mat("E")),
        A=jnp.asarray(sec("A")),
        I=jnp.asarray(sec("I")),
        rho=jnp.asarray(mat("rho")),
        element_dofs=jnp.asarray(element_dofs),
        spring_dofs=jnp.asarray(np.array([idx.dof_of(nd, d) for nd, d, _ in spec.springs], dtype=np.int32)),
        spring_k=jnp.asarray(np.array([float(k) for _, _, k in spec.springs], dtype=np.float64)),
        mass_dofs=jnp.asarray(
            np.array([[idx.dof_of(nd, "ux"), idx.dof_of(nd, "uy")] for nd, _ in spec.point_masses], dtype=np.int32).reshape(-1, 2)
        ),
        point_mass=jnp.asarray(np.array([float(m) for _, m in spec.point_masses], dtype=np.float64)),
        n_dof=n,
        lumped=spec.mass == "lumped",
    )
    return frame, idx


def candidate_names2d(spec: FrameSpec, kinds=DEFAULT_KINDS, source: str | None = None) -> list[str]:
    """The correction parameters of a plane frame for the chosen kinds, in a stable order.

    Subdomain kinds come subdomain by subdomain; `mass.<node>` stands at every
    node with a free translation, `spring.<node>.<dof>` at every free DOF of a
    supported node, and the model file's `candidates` add others.
    """
    kinds = tuple(kinds)
    check_kinds(kinds, FRAME2D_KINDS + EXTENSION_KINDS, source)
    idx = FrameIndex(spec)
    names = [f"{sd}.{k}" for sd in spec.subdomains for k in FRAME2D_KINDS if k in kinds]
    extra = list(spec.candidates)
    if "mass" in kinds:
        names += [f"mass.{nid}" for nid, _, _ in spec.nodes if (nid, "ux") in idx.dof or (nid, "uy") in idx.dof]
    if "spring" in kinds:
        fixed = spec.fixed
        names += [f"spring.{nid}.{d}" for nid, _, _ in spec.nodes if nid in fixed for d in FRAME2D_DOFS if (nid, d) in idx.dof]
    if "joint" in kinds:
        names += [f"joint.{e}.{end}.{d}" for e, end, d in frame_joint_candidates(spec)]
    for c in extra:
        kind = c.split(".", 1)[0]
        if kind in kinds and c not in names:
            names.append(c)
    return names


def _entries_for(name, spec, idx, dofs_all, ka, kb, m, source, joint_k0=None):
    """COO entries `(rows, cols, k, m)` of one parameter (`joint_k0`: `{delta DOF: k_0}` of the candidates)."""
    parts = name.split(".")
    if parts[0] == "joint" and joint_k0 is not None and joint_of(spec, name, source) is not None:
        d = idx.dof[(joint_key(int(parts[1]), parts[2]), parts[3])]
        return np.array([d]), np.array([d]), np.array([joint_k0[d]]), np.zeros(1)
    if parts[0] == "mass" and len(parts) == 2:
        node = _node_id(parts[1], name, idx, source)
        d = [idx.dof[(node, x)] for x in ("ux", "uy") if (node, x) in idx.dof]
        if not d:
            raise InputError(f"node {node} has no free translation", source=source, field=name)
        return np.array(d), np.array(d), np.zeros(len(d)), np.ones(len(d))
    if parts[0] == "spring" and len(parts) == 3:
        node = _node_id(parts[1], name, idx, source)
        if (node, parts[2]) not in idx.dof:
            raise InputError(f"DOF {node}:{parts[2]} is not a free DOF", source=source, field=name)
        d = idx.dof[(node, parts[2])]
        return np.array([d]), np.array([d]), np.ones(1), np.zeros(1)
    if len(parts) == 2 and parts[0] in spec.subdomains and parts[1] in FRAME2D_KINDS:
        sd, kind = parts
        els = [idx.element[e] for e in spec.subdomains[sd]]
        K = {"EA": ka, "EI": kb, "rhoA": None, "A": ka}[kind]
        M = m if kind in MASS_KINDS else None
        dofs = dofs_all[els]  # (e, D): 6, and an element's joint DOFs
        D = dofs.shape[1]
        r = np.broadcast_to(dofs[:, :, None], (len(els), D, D)).ravel()
        c = np.broadcast_to(dofs[:, None, :], (len(els), D, D)).ravel()
        kv = (K[els] if K is not None else np.zeros((len(els), D, D))).ravel()
        mv = (M[els] if M is not None else np.zeros((len(els), D, D))).ravel()
        n = len(idx.free)
        keep = (r < n) & (c < n) & ((kv != 0.0) | (mv != 0.0))
        return r[keep], c[keep], kv[keep], mv[keep]
    raise InputError(
        f"unknown correction parameter {name!r} (expected <subdomain>.EA|EI|rhoA|A, mass.<node>, spring.<node>.<dof>, "
        "joint.<element>.<i|j>.rz)",
        source=source,
        field="candidates",
    )


def _node_id(text, name, idx, source):
    try:
        node = int(text)
    except ValueError:
        node = None
    if node not in idx.node:
        raise InputError(f"unknown node {text!r}", source=source, field=name)
    return node


def idx_dofs(spec: FrameSpec, idx: FrameIndex) -> np.ndarray:
    return np.array(
        [[idx.dof_of(nd, d) for nd in (ni, nj) for d in FRAME2D_DOFS] for _, ni, nj, _, _ in spec.elements],
        dtype=np.int64,
    )


def frame2d_affine_model(
    spec: FrameSpec, params: list[str] | None = None, *, kinds=DEFAULT_KINDS, source: str | None = None
) -> AffineModel:
    """The `AffineModel` of a plane frame with the named parameters (default: candidates of `kinds`)."""
    names = candidate_names2d(spec, kinds, source) if params is None else list(params)
    if len(set(names)) != len(names):
        raise InputError("duplicate parameter names", source=source or "argument", field="params")
    joints = [j for j in (joint_of(spec, nm, source) for nm in names) if j is not None]
    if spec.releases or joints:
        return _jointed_affine_model(spec, names, joints, source)
    frame, idx = frame_from_spec(spec)
    K0, M0 = (np.asarray(a) for a in assemble(frame))
    ka, kb, m = (np.asarray(a) for a in frame.element_matrices())
    dofs_all = idx_dofs(spec, idx)
    entries = [_entries_for(nm, spec, idx, dofs_all, ka, kb, m, source) for nm in names]
    return make_affine(K0, M0, entries, names, idx.labels, **rigid_fields(spec, idx.free, K0))


def released_blocks(spec: FrameSpec, idx: FrameIndex):
    """Per element, on the host: `(ka, kb, m, dofs)`, the pinned ends condensed and the joint DOFs appended.

    `ka`, `kb`, `m` are `(elem, D, D)` in global axes, `dofs` `(elem, D)`
    free-DOF indices (`D = 6` plus the most joints of one element).
    """
    nid = idx.node
    xy = np.array([[x, y] for _, x, y in spec.nodes], dtype=np.float64)
    xi = xy[[nid[e[1]] for e in spec.elements]]
    xj = xy[[nid[e[2]] for e in spec.elements]]
    mat = lambda key: np.array([float(spec.materials[e[3]][key]) for e in spec.elements])
    sec = lambda key: np.array([float(spec.sections[e[4]][key]) for e in spec.elements])
    ka, kb, m = (np.asarray(a) for a in frame2d_element_matrices(
        jnp.asarray(xi), jnp.asarray(xj), jnp.asarray(mat("E") * sec("A")), jnp.asarray(mat("E") * sec("I")),
        jnp.asarray(mat("rho") * sec("A")), spec.mass == "lumped"))
    released = np.zeros((len(spec.elements), 6), dtype=bool)
    for e, end, _, k in spec.releases:
        if k is None:
            released[idx.element[e], 5 if end == "j" else 2] = True
    if released.any():
        # the end rotation is one DOF in local and global axes, so condensing
        # the global matrices is condensing the local ones
        T, _ = release_transform(ka + kb, released)
        ka, kb, m = (np.einsum("eji,ejk,ekl->eil", T, a, T) for a in (ka, kb, m))
    dofs = idx_dofs(spec, idx)
    columns: dict[int, list] = {}
    for e, end, d, _ in idx.joints:
        columns.setdefault(idx.element[e], []).append(
            (idx.dof[(joint_key(e, end), d)], np.array([5 if end == "j" else 2]), np.ones(1)))
    parts, m, dofs = joint_blocks(np.stack([ka, kb], axis=1), m, dofs, len(idx.free), columns)
    return parts[:, 0], parts[:, 1], m, dofs


def jointed_coo(spec: FrameSpec, names, joints, source):
    """The coordinate lists of a plane frame with releases or joint parameters (module notes), for the
    dense and the sparse model alike.

    **Returns:** `(idx, (kr, kc, kv), (mr, mc, mv), entries, stiff)`: the `FrameIndex`, the entries of
    `K0` and `M0` on the free DOFs (elements, springs, point masses, joint springs), the parameters'
    entries and the candidates' stiff DOFs.
    """
    idx = FrameIndex(spec, joints)
    n = len(idx.free)
    ka, kb, m, dofs = released_blocks(spec, idx)
    kr, kc, kv = block_coo(ka + kb, dofs, n)
    mr, mc, mv = block_coo(m, dofs, n)
    js, k0 = joint_springs(kr, kc, kv, n, idx.joints, idx.dof)
    sk = np.array([(idx.dof_of(nd, d), float(k)) for nd, d, k in spec.springs] + js, dtype=np.float64).reshape(-1, 2)
    pm = np.array([(idx.dof_of(nd, d), float(mass)) for nd, mass in spec.point_masses for d in ("ux", "uy")],
                  dtype=np.float64).reshape(-1, 2)
    sk, pm = sk[sk[:, 0] < n], pm[pm[:, 0] < n]  # index n: a fixed DOF
    sd, pd = sk[:, 0].astype(np.int64), pm[:, 0].astype(np.int64)
    kr, kc, kv = np.concatenate([kr, sd]), np.concatenate([kc, sd]), np.concatenate([kv, sk[:, 1]])
    mr, mc, mv = np.concatenate([mr, pd]), np.concatenate([mc, pd]), np.concatenate([mv, pm[:, 1]])
    check_stiffness(kr, kc, kv, n, idx.labels, source)
    entries = [_entries_for(nm, spec, idx, dofs, ka, kb, m, source, k0) for nm in names]
    return idx, (kr, kc, kv), (mr, mc, mv), entries, tuple(k0)


def _jointed_affine_model(spec: FrameSpec, names, joints, source) -> AffineModel:
    """`frame_affine_model` of a frame with releases or joint parameters (module notes)."""
    check_x64("frame_affine_model")
    idx, (kr, kc, kv), (mr, mc, mv), entries, stiff = jointed_coo(spec, names, joints, source)
    n = len(idx.free)
    K0 = np.zeros((n, n))
    M0 = np.zeros((n, n))
    np.add.at(K0, (kr, kc), kv)
    np.add.at(M0, (mr, mc), mv)
    return make_affine(K0, M0, entries, names, idx.labels, stiff=stiff, **rigid_fields(spec, idx.free, K0))


def frame2d_sparse_model(spec, params=None, *, kinds=DEFAULT_KINDS, source=None):
    """The `SparseAffineModel` of a plane frame: as `frame2d_affine_model`, never forming a dense `n x n`.

    Element matrices come from the same element routine; `K0`, `M0` are
    coordinate lists of the element blocks, springs and point masses. A
    plane frame with `releases` or joint parameters takes the dense path's
    element blocks (`released_blocks`: pinned ends condensed, joint DOFs
    appended, on the host) and its joint springs, as coordinate lists
    (`_sparse_jointed_plane`); any other plane frame the JAX `Frame2D`'s.
    """
    names = candidate_names2d(spec, kinds, source) if params is None else list(params)
    if len(set(names)) != len(names):
        raise InputError("duplicate parameter names", source=source or "argument", field="params")
    if spec.releases or any(str(p).startswith("joint.") for p in names):
        return _sparse_jointed_plane(spec, names, source)

    frame, idx = frame_from_spec(spec)
    n = frame.n_dof
    ka, kb, m = (np.asarray(a) for a in frame.element_matrices())
    dofs = idx_dofs(spec, idx)
    r = np.broadcast_to(dofs[:, :, None], ka.shape).ravel()
    c = np.broadcast_to(dofs[:, None, :], ka.shape).ravel()
    keep = (r < n) & (c < n)
    sd = np.asarray(frame.spring_dofs, dtype=np.int64)
    sk = np.asarray(frame.spring_k)
    md = np.asarray(frame.mass_dofs, dtype=np.int64).reshape(-1, 2)
    pm = np.asarray(frame.point_mass)
    sk_keep = sd < n
    K0 = (
        np.concatenate([r[keep], sd[sk_keep]]),
        np.concatenate([c[keep], sd[sk_keep]]),
        np.concatenate([(ka + kb).ravel()[keep], sk[sk_keep]]),
    )
    mr = np.concatenate([md[:, 0], md[:, 1]])
    mvals = np.concatenate([pm, pm])
    m_keep = mr < n
    M0 = (np.concatenate([r[keep], mr[m_keep]]), np.concatenate([c[keep], mr[m_keep]]),
          np.concatenate([m.ravel()[keep], mvals[m_keep]]))
    entries = [_entries_for(nm, spec, idx, dofs, ka, kb, m, source) for nm in names]
    shape = (n, n)
    return make_sparse_affine(
        scipy.sparse.coo_matrix((K0[2], (K0[0], K0[1])), shape=shape),
        scipy.sparse.coo_matrix((M0[2], (M0[0], M0[1])), shape=shape),
        entries,
        names,
        idx.labels,
        **rigid_fields(spec, idx.free, K0),
    )


def _sparse_jointed_plane(spec, names, source) -> SparseAffineModel:
    """`frame2d_sparse_model` of a plane frame with releases or joint parameters: the coordinate lists
    of `jointed_coo`, which the dense model sums into arrays."""
    check_x64("sparse_frame_affine_model")
    joints = [j for j in (joint_of(spec, nm, source) for nm in names) if j is not None]
    idx, (kr, kc, kv), (mr, mc, mv), entries, stiff = jointed_coo(spec, names, joints, source)
    n = len(idx.free)
    return make_sparse_affine(scipy.sparse.coo_matrix((kv, (kr, kc)), shape=(n, n)),
                              scipy.sparse.coo_matrix((mv, (mr, mc)), shape=(n, n)), entries, names, idx.labels,
                              stiff=stiff, **rigid_fields(spec, idx.free, (kr, kc, kv)))
