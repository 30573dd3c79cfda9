r"""Joint flexibility as a model extension: `joint.<element>.<end>.<dof>`.

A joint is a rotational spring in series between an element's end and its
node: the end turns by `theta_end = theta_node + delta` and the spring stores
`k delta^2 / 2` (`_structure3d`, and `_structure` for plane frames, by the
same functions here: `spec_joints`, `joint_blocks`, `joint_springs`). As
nominal physics it is a `releases`
entry with a stiffness; as a candidate of the localization it is an internal
DOF `delta` whose spring is *nominally rigid*, and the parameter is its
stiffness.

**The parameterization, and why.** The nominal joint is rigid (`k =
infinity`), and a spring in series has a vanishing first-order effect there
(`d lambda / d k ~ m^2 / k^2`, `m` the end moment of the mode). Two ways
were weighed:

- (a) the condensed form: eliminating a massless `delta` gives the element
  stiffness `K_e - q (K_e e)(K_e e)^T / a` with `a = e^T K_e e` (the end
  rotational stiffness, `4 EI / L` for a slender beam) and `q = a / (a + k)`
  (one minus a fixity factor, Monforton & Wu 1963): exactly affine in `q`,
  rigid at `q = 0` with a finite sensitivity there. But `q` is not the
  stiffness the contract reports, and `k = a (1 - q) / q` needs `a`, which
  the affine model does not keep once a joint node is supported or linked;
  and its consistent mass would depend on `q` (not affine).
- (b) the internal DOF with a *finite, very stiff* nominal spring `k_0 =
  RIGID_JOINT * a`, `K_j = k_0 e_delta e_delta^T`, `p = k / k_0 - 1`, fitted
  as `theta = log(k / k_0)` (the transform code `JOINT` of `_distance`:
  a log scale on the stiffness, like the grounded springs).

(b) is what is built. The value is recovered from the model alone (`k_0` is
the entry of `K_j`; `_distance.parameter_references`), the updated model is
a `releases` entry with stiffness `k` and the same internal DOF, so it
reproduces the fitted model exactly.

**The element's inertia turns with its end**: its stiffness and its mass
matrix both act on `theta_end = theta_node + delta` (`joint_blocks`), so a
consistent-mass beam on a joint converges as `h^4` as the beam does (a
cantilever on a rotational spring, 40 elements: third frequency within 7e-7
of the closed form, 16x better per halving; `tests/test_joint.py`), and a
joint written into a Nastran deck (`io/_nastran_joints`) is the same model
there under `COUPMASS` too, where Nastran's coupled bar mass acts on the
joint grid's rotation. (Until this stop the inertia followed the node and
`delta` was massless: `h^3`, 4e-5 on that cantilever, and a consistent-mass
deck written back differed by up to 23 % on a coarse mesh.)

The price is numerical: the nominal spring `k_0 = 1e7 a` now sits on a DOF
with mass, a mode of its own at `k_0 / m_delta` far above the spectrum, and
the Cholesky reduction by `M` resolves every eigenvalue only to about `eps
k_0 / m_delta` (measured on the tests' frame: 7e-8 of the fundamental at
`1e7`, 1.2e-6 at `1e8`). The candidates' DOFs are therefore the model's
`stiff` DOFs (`AffineModel.stiff`), which every dense solver takes by the
inverted pencil `M x = mu (K + s M) x` (`_eigen.inverted_eigh`,
`_host.host_eigh`): 1e-13 there at every `k_0` from 1e5 to 1e8, and the
first-order effect of a rigid joint (`~ a / k_0`, small but exact) is
resolved. Shift-invert Lanczos (sparse models) needs nothing. A `releases`
spring is finite and takes the plain solve; a candidate at `k` *is* the
`releases` spring `k` (to 1e-10 in frequency).

`RIGID_JOINT = 1e7` balances two round-offs: the nominal model is rigid to
`a / k_0` of a pinned joint's effect (frequencies within 5e-8 of the rigid
model on the tests' frame; 5e-9 at 1e8), and a stiffness `k` is held in
`K_delta delta = a + k_0 (1 + p)` to an absolute `eps k_0`, which at 1e8
already moves the frequencies of a joint at `k = 0.3 a` by 2.4e-10 (3e-11 at
1e7).

The first-order sensitivity at the nominal is `~ a / k_0` of a pinned
joint's, small but exact (Nelson's against `jacfwd` through the inverted
pencil to 1e-7 at the nominal, `tests/test_joint.py`), and the stepwise scores are invariant to a column's
scale, so the linear screen ranks a joint by the direction of its column,
which is that of its compliance. What a linear step in `p` does not give is
a sensible *start* (it asks for `p ~ -1e7`, a pin): the fits of a joint
start at the linear estimate in the *compliance* `c = 1 / k` instead
(`compliance_start`), which is nearly exact (the condensed stiffness is
affine in `q ~ a c`). Measured on the tests' frame (a beam-column joint at
`0.5 a`, `2 a` or pinned, 3 noise seeds each, 70 candidates): the linear
score ranks the true joint, or its twin on the other side of the node, first
in all 9; a screening fit from the compliance start ends at `k / a` = 0.48 to
0.50 (true 0.5) and 1.84 to 2.01 (true 2), chi-square 13 to 18; from the
plain linear start it stays on the pinned plateau (chi-square 2300 to 3570).

**Candidates** (`frame_joint_candidates`): at each *frame joint*, a node where
at least two members with bending stiffness meet at an angle, every such
member's end, in each rotation it carries stiffness in (`rx` if `J > 0`,
`ry` if `Iy > 0`, `rz` if `Iz > 0`; local DOFs, as in `releases`), less
those already released (free or with a spring); in a plane frame the one
rotation `rz`, where `I > 0` (`joint_dofs`). A model file's `candidates`
may add any element end's rotation with stiffness.

References: Monforton & Wu, "Matrix analysis of semi-rigidly connected
frames", *J. Struct. Div. ASCE* 89 (1963) 13-42; Chen & Lui, *Stability
Design of Steel Frames* (1991), ch. 5 (semi-rigid connections).
"""

from __future__ import annotations

import numpy as np

from ..base._errors import InputError

#: The nominal stiffness of a candidate joint, in units of the element's own
#: end rotational stiffness (`4 EI / L` for a slender beam): rigid to 1e-7 (notes).
RIGID_JOINT = 1.0e7
#: The rotations a joint may act on, with the section constant that carries them (space frames).
JOINT_DOFS = {"rx": "J", "ry": "Iy", "rz": "Iz"}
#: The same for a plane frame: its one rotation, carried by `I`.
JOINT_DOFS_2D = {"rz": "I"}
#: Members closer to parallel than this (sine of the angle) meet "in line", not at a joint.
PARALLEL_SINE = 1e-6


def joint_dofs(spec) -> dict[str, str]:
    """The rotations a joint of `spec` may act on (`JOINT_DOFS` or `JOINT_DOFS_2D`), with their section constant."""
    return JOINT_DOFS if getattr(spec, "kind", "frame2d") == "frame3d" else JOINT_DOFS_2D


def _released(spec) -> set[tuple[int, str, str]]:
    return {(e, end, d) for e, end, dofs, _ in spec.releases for d in dofs}


def _carries(spec, eid: int, dof: str) -> bool:
    sec = spec.sections[spec.elements[spec.element_index[eid]][4]]
    return float(sec[joint_dofs(spec)[dof]]) > 0.0


def frame_joint_candidates(spec) -> list[tuple[int, str, str]]:
    """`(element, end, dof)` of every joint candidate of a plane or space frame (module notes), in element order."""
    dofs = joint_dofs(spec)
    xyz = {nid: np.array([*c, 0.0, 0.0][:3], dtype=np.float64) for nid, *c in spec.nodes}
    bending = [e for e in spec.elements if any(_carries(spec, e[0], d) for d in dofs if d != "rx")]
    at: dict[int, list] = {}
    for e in bending:
        d = xyz[e[2]] - xyz[e[1]]
        d = d / np.linalg.norm(d)
        at.setdefault(e[1], []).append(d)
        at.setdefault(e[2], []).append(d)
    joints = {
        n for n, ds in at.items()
        if any(np.linalg.norm(np.cross(a, b)) > PARALLEL_SINE for k, a in enumerate(ds) for b in ds[k + 1:])
    }
    released = _released(spec)
    out = []
    for eid, ni, nj, *_ in bending:
        for end, node in (("i", ni), ("j", nj)):
            if node in joints:
                out += [(eid, end, d) for d in dofs if _carries(spec, eid, d) and (eid, end, d) not in released]
    return out


def spec_joints(spec, candidate_joints=()) -> list[tuple[int, str, str, float | None]]:
    """`(element, end, dof, k)` of every joint DOF of a frame: its `releases` springs, then the candidates
    (`k = None`: nominally rigid). Plane and space frames share this order."""
    out = [(e, end, d, float(k)) for e, end, dofs, k in spec.releases if k is not None for d in dofs]
    return out + [(e, end, d, None) for e, end, d in candidate_joints]


def joint_key(element: int, end: str) -> str:
    """The "node" of a joint DOF in a frame's DOF list: `(joint_key(e, end), dof)`, e.g. `("18j", "rz")`."""
    return f"{element}{end}"


def joint_label(spec, key: str, dof: str) -> str:
    """The DOF label of a joint DOF: `<node>:<dof>@<element><end>` (the node its element end sits on)."""
    e = spec.elements[spec.element_index[int(key[:-1])]]
    return f"{e[2] if key[-1] == 'j' else e[1]}:{dof}@{key}"


def joint_blocks(k_parts, m, dofs, n: int, columns: dict):
    """Element blocks with each element's joint DOFs appended: `theta_end = theta_node + delta`.

    **Arguments:** `k_parts` `(elem, parts, D, D)`, `m` `(elem, D, D)`,
    `dofs` `(elem, D)` free-DOF indices (`n`: absent); `columns`: element
    index -> `[(delta's free DOF, element DOF positions, coefficients)]`, the
    element end's rotation DOFs that `delta` turns (one, `1.0`, in a plane
    frame; the three global rotations with the local axis' direction cosines
    in a space frame).

    **Returns:** `(k_parts, m, dofs)` of width `D + w`, `w` the most joints of
    one element; stiffness and mass both act on the turned end (notes).
    """
    width = max((len(c) for c in columns.values()), default=0)
    if width == 0:
        return k_parts, m, dofs
    E, D = dofs.shape
    G = np.zeros((E, D, D + width))
    G[:, :, :D] = np.eye(D)
    dofs = np.concatenate([dofs, np.full((E, width), n, dtype=np.int64)], axis=1)
    for k_el, cols in columns.items():
        for w, (jdof, positions, coefficients) in enumerate(cols):
            G[k_el, positions, D + w] = coefficients
            dofs[k_el, D + w] = jdof
    k_parts = np.einsum("eji,epjk,ekl->epil", G, k_parts, G)
    return k_parts, np.einsum("eji,ejk,ekl->eil", G, m, G), dofs


def joint_springs(kr, kc, kv, n: int, joints, dof_index) -> tuple[list[tuple[int, float]], dict[int, float]]:
    """The joint springs of a frame's `K0`: `[(delta DOF, k)]`, and `k_0` of every candidate (`{delta DOF: k_0}`).

    `kr, kc, kv`: the element blocks' coordinate list; a candidate is
    nominally rigid: `RIGID_JOINT` times the element's own stiffness at
    `delta` (its end rotational stiffness, `4 EI / L` for a slender beam),
    which only that element reaches.
    """
    end_k = np.zeros(n)
    np.add.at(end_k, kr[kr == kc], kv[kr == kc])
    at = [(dof_index[(joint_key(e, end), d)], k) for e, end, d, k in joints]
    k0 = {jd: RIGID_JOINT * end_k[jd] for jd, k in at if k is None}
    return [(jd, k if k is not None else k0[jd]) for jd, k in at], k0


def joint_of(spec, name: str, source=None, field: str | None = None) -> tuple[int, str, str] | None:
    """`(element, end, dof)` of a parameter named `joint.<element>.<end>.<dof>`; `None` for any other name.

    Raises `InputError` naming the parameter when the joint cannot be one: an
    unknown element or end, a translation, a rotation the element carries no
    stiffness in, or an end already released there.
    """
    parts = str(name).split(".")
    if parts[0] != "joint":
        return None
    field = field or name
    if len(parts) != 4 or not parts[1].isdigit() or int(parts[1]) not in spec.element_index:
        raise InputError(f"{name!r}: expected joint.<element>.<i|j>.<dof> with a known element", source=source,
                         field=field)
    eid, end, dof = int(parts[1]), parts[2], parts[3]
    if end not in ("i", "j"):
        raise InputError(f"{name!r}: the end must be 'i' or 'j'", source=source, field=field)
    dofs = joint_dofs(spec)
    if dof not in dofs:
        raise InputError(f"{name!r}: a joint acts on a rotation ({', '.join(dofs)})", source=source, field=field)
    if not _carries(spec, eid, dof):
        raise InputError(f"{name!r}: element {eid} carries no moment in {dof} ({dofs[dof]} = 0)",
                         source=source, field=field)
    if (eid, end, dof) in _released(spec):
        raise InputError(f"{name!r}: end {end} of element {eid} is already released in {dof} (releases)",
                         source=source, field=field)
    return eid, end, dof


def compliance_start(p, dp):
    """Where a joint's fit starts: the linear step `dp` (in `p = k / k_0 - 1`) taken in the compliance.

    With `c = 1 / k`, `dc/dp = -1 / (k_0 (1 + p)^2)`: the step `c + dc/dp dp`,
    never stiffer than the nominal `k_0` (a joint cannot be more than rigid).
    At the rigid nominal a linear step in `p` itself is worthless (`d lambda /
    d p ~ a / k_0`); in the compliance it is nearly exact (module notes).
    """
    p = np.asarray(p, dtype=np.float64)
    dp = np.asarray(dp, dtype=np.float64)
    one = np.maximum(1.0 + p, np.finfo(float).tiny)
    c = np.maximum(1.0 / one - dp / one**2, 1.0)  # c / c_0
    return 1.0 / c - 1.0
