"""The reference paper's test frame, as reconstructed in `shared/reference/garteur-frame.md`.

The paper's "GARTEUR structure" figure did not survive: this is a
**reconstruction** that meets every count the paper gives (74 nodes, 78
elements, 222 DOF, free-free, 33 subdomains with an area and an inertia
parameter each: 66 unknowns; 15 of the 156 sub-beams perturbed in 8 of the 33
subdomains), not the paper's structure itself.

- Joints `J(c, l) = (c a, l h)`, `a = h = 1 m`; 13 members (6 column
  segments, 3 horizontals, 4 diagonals), each meshed into 6 elements.
- Steel `E = 2.1e11 Pa`, `rho = 7800 kg/m^3`; `I = 7.56e-6 m^4` for all
  sections (the paper's printed `0.756e-1` is read as a typo), areas
  `S1 = 6e-3` (columns), `S2 = 4e-3` (horizontals), `S3 = 3e-3` (diagonals).
- Subdomains: 2 per column segment (3 elements each), 3 per horizontal or
  diagonal (2 elements each).
- Each element is the paper's pair of parallel beams: beam (a) carries the
  area (axial stiffness and mass: parameter `A`), beam (b) the inertia
  (bending stiffness, no mass: parameter `EI`). A "sub-beam" is one of the two.
- Sensors (40 translational DOFs): the nodes at 1/3 and 2/3 of every member
  (columns in x, horizontals in y, diagonals in x and y) and the three top
  joints in x and y.
- Noise (the paper's eqs. 11-12): `lambda (1 + r p_lambda / 100)` and, per
  shape component, `z_i + r_i max|z| p_z / 100`, `r` uniform in [-1, 1].
"""

from __future__ import annotations

import dataclasses

import numpy as np

from jaxupdate import AffineModel, FrameSpec, frame_affine_model, modal_analysis, sensor_indices, validate_frame

A_JOINT = 1.0
H_JOINT = 1.0
N_PER_MEMBER = 6
E_STEEL = 2.1e11
RHO_STEEL = 7800.0
I_ALL = 7.56e-6
AREAS = {"S1": 0.6e-2, "S2": 0.4e-2, "S3": 0.3e-2}


def _joint(c: int, l: int) -> int:
    return 1 + c + 3 * l


def _members() -> list[tuple[str, int, int, str]]:
    """`(name, joint_i, joint_j, section)` of the 13 members."""
    out = []
    for c in range(3):
        for l in range(2):
            out.append((f"V{c}{l}", _joint(c, l), _joint(c, l + 1), "S1"))
    out.append(("H10", _joint(1, 0), _joint(2, 0), "S2"))
    out.append(("H01", _joint(0, 1), _joint(1, 1), "S2"))
    out.append(("H02", _joint(0, 2), _joint(1, 2), "S2"))
    out.append(("D00", _joint(0, 0), _joint(1, 1), "S3"))
    out.append(("D10", _joint(1, 0), _joint(2, 1), "S3"))
    out.append(("D01", _joint(0, 1), _joint(1, 2), "S3"))
    out.append(("D11", _joint(1, 1), _joint(2, 2), "S3"))
    return out


@dataclasses.dataclass(frozen=True)
class _Mesh:
    spec: FrameSpec
    member_nodes: dict[str, list[int]]  # node ids along each member, ends included
    member_elements: dict[str, list[int]]


def _mesh() -> _Mesh:
    nodes = [(_joint(c, l), c * A_JOINT, l * H_JOINT) for l in range(3) for c in range(3)]
    coords = {nid: (x, y) for nid, x, y in nodes}
    elements = []
    subdomains: dict[str, tuple[int, ...]] = {}
    member_nodes, member_elements = {}, {}
    next_node, next_el = 10, 1
    for name, ji, jj, sec in _members():
        (xi, yi), (xj, yj) = coords[ji], coords[jj]
        chain = [ji]
        for k in range(1, N_PER_MEMBER):
            t = k / N_PER_MEMBER
            nodes.append((next_node, xi + t * (xj - xi), yi + t * (yj - yi)))
            chain.append(next_node)
            next_node += 1
        chain.append(jj)
        els = []
        for a, b in zip(chain[:-1], chain[1:]):
            elements.append((next_el, a, b, "steel", sec))
            els.append(next_el)
            next_el += 1
        per = 3 if name.startswith("V") else 2
        for s in range(N_PER_MEMBER // per):
            subdomains[f"{name}_{s + 1}"] = tuple(els[s * per : (s + 1) * per])
        member_nodes[name], member_elements[name] = chain, els
    spec = FrameSpec(
        name="GARTEUR-like frame (reconstruction of the reference paper's test case)",
        mass="consistent",
        materials={"steel": {"E": E_STEEL, "rho": RHO_STEEL}},
        sections={k: {"A": a, "I": I_ALL} for k, a in AREAS.items()},
        nodes=tuple(nodes),
        elements=tuple(elements),
        subdomains=subdomains,
    )
    return _Mesh(validate_frame(spec), member_nodes, member_elements)


_MESH = _mesh()
_OWNER = {e: sd for sd, els in _MESH.spec.subdomains.items() for e in els}  # element id -> its subdomain


def garteur_nominal() -> FrameSpec:
    """The nominal (initial) finite element model."""
    return _MESH.spec


def garteur_model(kinds=("A", "EI")) -> AffineModel:
    """The nominal model with the paper's 66 parameters (`<subdomain>.A`, `<subdomain>.EI`)."""
    return frame_affine_model(_MESH.spec, kinds=kinds)


def garteur_sensors() -> list[tuple[int, str]]:
    """The 40 sensor DOFs `(node id, dof)`."""
    out = []
    for name, _, _, _ in _members():
        chain = _MESH.member_nodes[name]
        at = [chain[2], chain[4]]
        dirs = {"V": ("ux",), "H": ("uy",), "D": ("ux", "uy")}[name[0]]
        out += [(n, d) for n in at for d in dirs]
    out += [(_joint(c, 2), d) for c in range(3) for d in ("ux", "uy")]
    return out


#: The documented default perturbation: `(element id, part, factor)`, part `A`
#: (sub-beam (a): area, axial stiffness and mass) or `I` (sub-beam (b): inertia).
#: 15 sub-beams in 8 subdomains (checked by the tests); the first frequency drops
#: from 47.9 to 30.6 Hz (-36 %), in the spirit of the paper (45 -> 24 Hz).
DEFAULT_PERTURBATION: tuple[tuple[int, str, float], ...] = (
    # Element ids: members in the order V00 V01 V10 V11 V20 V21 (6 elements
    # each, 1-36), H10 H01 H02 (37-54), D00 D10 D01 D11 (55-78).
    # D11_1 and V10_2, V11_1 carry most of the first mode's strain energy:
    # inertia losses there drop the first frequency by tens of percent.
    (73, "I", 0.15), (74, "I", 0.20),                   # D11_1
    (16, "I", 0.20), (17, "I", 0.30), (18, "A", 0.60),  # V10_2
    (19, "I", 0.30), (20, "I", 0.40),                   # V11_1
    (47, "I", 0.40), (48, "A", 1.50),                   # H01_3
    (59, "I", 0.40),                                    # D00_3
    (25, "A", 0.60), (26, "I", 0.50),                   # V20_1
    (39, "A", 1.50),                                    # H10_2
    (69, "I", 0.50), (70, "A", 0.70),                   # D01_2
)


def garteur_perturbation(seed: int | None = None) -> tuple[tuple[int, str, float], ...]:
    """The perturbed sub-beams: the documented default, or a random draw.

    A random draw (for studies over seeds) takes 8 of the 33 subdomains, puts
    15 perturbed sub-beams in them (at least one each), and gives an inertia
    part a factor in [0.2, 0.6] and an area part a factor in [0.5, 0.8] or
    [1.3, 1.6].
    """
    if seed is None:
        return DEFAULT_PERTURBATION
    rng = np.random.default_rng(seed)
    names = list(_MESH.spec.subdomains)
    chosen = rng.choice(len(names), size=8, replace=False)
    pools = [[(e, part) for e in _MESH.spec.subdomains[names[k]] for part in ("A", "I")] for k in chosen]
    picks = [pool[rng.integers(len(pool))] for pool in pools]
    rest = [sb for pool, first in zip(pools, picks) for sb in pool if sb != first]
    extra = rng.choice(len(rest), size=15 - len(picks), replace=False)
    picks += [rest[k] for k in extra]
    out = []
    for e, part in picks:
        if part == "I":
            f = rng.uniform(0.2, 0.6)
        else:
            f = rng.uniform(0.5, 0.8) if rng.random() < 0.5 else rng.uniform(1.3, 1.6)
        out.append((int(e), part, float(f)))
    return tuple(sorted(out))


def perturbed_subdomains(perturbation) -> list[str]:
    """Names of the subdomains that hold a perturbed sub-beam."""
    return sorted({_OWNER[e] for e, _, _ in perturbation})


def perturbed_parameters(perturbation) -> list[str]:
    """The subdomain parameters a perturbation changes (the paper's count): `<sd>.A` for an area
    sub-beam, `<sd>.EI` for an inertia one."""
    return sorted({f"{_OWNER[e]}.{'A' if part == 'A' else 'EI'}" for e, part, _ in perturbation})


def garteur_oracle(model, measured, perturbation, *, significance: float = 0.01, drop_test: bool = True,
                   **fit_options) -> dict:
    """What the data can tell: the fit of exactly the truly perturbed parameters, and which
    perturbed subdomains the data detect.

    The perturbation acts on sub-beams, the parameters on whole subdomains, so
    even this fit keeps a model-form error. With `drop_test`, each perturbed
    subdomain is dropped from the set in turn (the rest refitted): it is
    *detectable* when that raises the chi-square by more than the
    `1 - significance` quantile of `chi2(1)`, the evidence a fit-based
    localization needs to name it. The fits are maximum likelihood (no prior,
    not even the engine's defaults): the oracle measures what the data alone
    say, the reference a selection is judged against whatever its priors.

    **Arguments:** `model` a `LoadedModel` of the nominal frame (or its
    `AffineModel`), `measured` the test modes used, `perturbation` as
    `garteur_perturbation`; `fit_options` go to `fit_parameters`.

    **Returns:** `{"fit": CorrectionResult, "chi2_q99": ..., "drop": {sd: Delta
    chi2}, "detectable": [sd, ...]}` (`drop` and `detectable` empty without
    `drop_test`).
    """
    import scipy.stats

    from jaxupdate import fit_parameters, Limits, ModalProblem

    affine = getattr(model, "affine", model)
    problem = ModalProblem(affine, measured, limits=Limits(default_priors=False))
    params = perturbed_parameters(perturbation)
    fit = fit_parameters(problem, params, **fit_options)
    drop = {}
    if drop_test:
        for sd in perturbed_subdomains(perturbation):
            rest = [n for n in params if n.split(".")[0] != sd]
            drop[sd] = float(fit_parameters(problem, rest, **fit_options).chi2 - fit.chi2) if rest else float("nan")
    keep = float(scipy.stats.chi2.ppf(1.0 - significance, 1))
    return {
        "fit": fit,
        "chi2_q99": float(scipy.stats.chi2.ppf(0.99, fit.dof)),
        "drop": drop,
        "detectable": [sd for sd, d in drop.items() if d > keep],
    }


def garteur_truth_model(perturbation=None):
    """The perturbed structure itself as a `LoadedModel` without parameters (its correlation with
    the test data is the noise floor)."""
    from jaxupdate import LoadedModel

    spec = garteur_truth(perturbation)
    return LoadedModel(frame_affine_model(spec, params=[]), spec, "garteur truth")


def garteur_truth(perturbation=None) -> FrameSpec:
    """The "measured" structure: the nominal frame with its sub-beams perturbed element by element."""
    perturbation = DEFAULT_PERTURBATION if perturbation is None else perturbation
    spec = _MESH.spec
    factors: dict[int, dict[str, float]] = {}
    for e, part, f in perturbation:
        factors.setdefault(e, {"A": 1.0, "I": 1.0})[part] *= f
    sections = dict(spec.sections)
    elements = []
    for eid, a, b, mat, sec in spec.elements:
        if eid in factors:
            name = f"{sec}_e{eid}"
            sections[name] = {"A": sections[sec]["A"] * factors[eid]["A"], "I": sections[sec]["I"] * factors[eid]["I"]}
            elements.append((eid, a, b, mat, name))
        else:
            elements.append((eid, a, b, mat, sec))
    return validate_frame(spec.replace(name="GARTEUR-like frame, perturbed (simulated test structure)", sections=sections, elements=tuple(elements)))


def add_noise(frequencies_hz, shapes, eig_pct: float, shape_pct: float, rng) -> tuple[np.ndarray, np.ndarray]:
    """The paper's noise model, eqs. 11-12 (see the module docstring)."""
    lam = (2 * np.pi * np.asarray(frequencies_hz)) ** 2
    lam = lam * (1.0 + rng.uniform(-1.0, 1.0, lam.shape) * eig_pct / 100.0)
    shapes = np.asarray(shapes)
    scale = np.max(np.abs(shapes), axis=0, keepdims=True)
    noisy = shapes + rng.uniform(-1.0, 1.0, shapes.shape) * scale * shape_pct / 100.0
    return np.sqrt(lam) / (2 * np.pi), noisy


def garteur_measured(seed: int = 0, n_modes: int = 9, *, perturbation=None, eig_pct: float = 1.0, shape_pct: float = 10.0):
    """Simulated test data: 9 modes of the perturbed frame at the sensors, with the paper's noise.

    **Returns:** a `jaxupdate.MeasuredModes` with the uncertainty block set
    to the noise levels (frequency imprecision = half the eigenvalue one).
    """
    from jaxupdate import MeasuredModes

    truth = frame_affine_model(garteur_truth(perturbation), params=[])
    modes = modal_analysis(truth, count=n_modes)
    sensors = garteur_sensors()
    rows = list(sensor_indices(truth, sensors))
    rng = np.random.default_rng(seed)
    f, z = add_noise(modes.elastic_frequencies_hz, modes.elastic_shapes[rows], eig_pct, shape_pct, rng)
    return MeasuredModes(
        sensors=tuple(sensors),
        frequencies_hz=f,
        shapes=z,
        frequency_pct=eig_pct / 2.0,
        shape_pct=shape_pct,
        source=None,
    )
