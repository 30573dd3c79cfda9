"""A braced four-storey steel tower with rigid floors: a 3-D example with a hidden brace damage.

The structure: a 4 m x 3 m plan, storeys of 3 m, four HEB-like corner columns
per storey (strong axis along global `y`), edge beams, one diagonal brace per
face and storey whose direction alternates from storey to storey, a concrete
floor of 6 t per storey (rotary inertia of a uniform plate, `m (a^2 + b^2) /
12`). Each floor is a diaphragm rigid in its plane (`rigid_links`, DOFs `ux uy
rz`) whose master is the floor's corner 1; the floor mass sits at the
floor's centre, a dependent node of the link, so the master-slave
transformation carries its eccentric inertia exactly.

The test: one biaxial accelerometer (`ux`, `uy`) at corner 1 of each floor
and a vertical one (`uz`) at corners 2 and 3 (16 channels, translations
only); the 8 lowest modes, with the noise the measured file states (eigenvalues
+-0.2 %, i.e. frequencies +-0.1 %, shapes +-2 % of each mode's largest
component; uniform, the reference paper's model, `garteur.add_noise`).

The hidden damage: the brace of face 2 (`x = 4 m`) of storey 1 has lost 60 %
of its axial stiffness (a loosened or cracked connection), `X12.EA = -0.6`.
"""

from __future__ import annotations

import numpy as np

from jaxupdate import Frame3DSpec, frame_affine_model, modal_analysis, sensor_indices, validate_frame3d

N_STOREYS, H, AX, AY = 4, 3.0, 4.0, 3.0
FLOOR_MASS = 6000.0
HIDDEN = ("X12.EA", -0.6)
EIG_PCT, SHAPE_PCT = 0.2, 2.0
ALL6 = ("ux", "uy", "uz", "rx", "ry", "rz")
FACES = ((1, 2), (2, 3), (3, 4), (4, 1))


SECTIONS = {
    "column": {"A": 5.43e-3, "Iy": 3.69e-5, "Iz": 1.32e-5, "J": 4.0e-7},  # HEB 200-like
    "beam": {"A": 2.85e-3, "Iy": 1.94e-5, "Iz": 1.42e-6, "J": 7.0e-8},  # IPE 220-like
    "brace": {"A": 9.0e-4, "Iy": 0.0, "Iz": 0.0, "J": 0.0},  # a rod: axial only
}


def tower_nominal(n_storeys: int = N_STOREYS, plan: tuple[float, float] = (AX, AY), sections: dict | None = None,
                  name: str = "braced four-storey tower") -> Frame3DSpec:
    """The nominal model of the tower (no damage); `n_storeys`, `plan` (x and y sides, m) and `sections`
    (default `SECTIONS`) for variants in tests."""
    ax, ay = plan
    corners = ((0.0, 0.0), (ax, 0.0), (ax, ay), (0.0, ay))
    nodes, els, subs, supports, links, masses = [], [], {}, [], [], []
    eid = 0
    for s in range(n_storeys + 1):
        nodes += [(100 * s + c, x, y, H * s) for c, (x, y) in enumerate(corners, 1)]
        if s == 0:
            supports += [(c, ALL6) for c in range(1, 5)]
            continue
        centre = 100 * s + 9
        nodes.append((centre, ax / 2, ay / 2, H * s))
        links.append((100 * s + 1, (100 * s + 2, 100 * s + 3, 100 * s + 4, centre), ("ux", "uy", "rz")))
        supports.append((centre, ("uz", "rx", "ry")))  # the floor's centre carries only its in-plane motion
        masses.append((centre, FLOOR_MASS, (0.0, 0.0, FLOOR_MASS * (ax**2 + ay**2) / 12.0)))
    for s in range(1, n_storeys + 1):
        for c in range(1, 5):
            eid += 1
            els.append((eid, 100 * (s - 1) + c, 100 * s + c, "steel", "column", (1.0, 0.0, 0.0)))
            subs[f"C{s}{c}"] = (eid,)
        ids = []
        for a, b in FACES:
            eid += 1
            els.append((eid, 100 * s + a, 100 * s + b, "steel", "beam", None))
            ids.append(eid)
        subs[f"B{s}"] = tuple(ids)
        for face, (a, b) in enumerate(FACES, 1):
            lo, hi = (a, b) if s % 2 else (b, a)
            eid += 1
            els.append((eid, 100 * (s - 1) + lo, 100 * s + hi, "steel", "brace", None))
            subs[f"X{s}{face}"] = (eid,)
    spec = Frame3DSpec(
        name=name, mass="consistent",
        materials={"steel": {"E": 2.1e11, "nu": 0.3, "rho": 7850.0}},
        sections={k: dict(v) for k, v in (SECTIONS if sections is None else sections).items()},
        nodes=tuple(nodes), elements=tuple(els), supports=tuple(supports), rigid_links=tuple(links),
        point_masses=tuple(masses), subdomains=subs,
    )
    return validate_frame3d(spec, "tower example")


def tower_sensors(n_storeys: int = N_STOREYS) -> list[tuple[int, str]]:
    """One biaxial accelerometer at corner 1 and vertical ones at corners 2 and 3 of each floor."""
    return [(100 * s + c, d) for s in range(1, n_storeys + 1) for c, d in ((1, "ux"), (1, "uy"), (2, "uz"), (3, "uz"))]


def tower_measured(seed: int = 0, n_modes: int = 8, hidden=HIDDEN, n_storeys: int = N_STOREYS):
    """Simulated test data of the damaged tower (`hidden`: parameter name and value)."""
    from jaxupdate import MeasuredModes
    from .garteur import add_noise

    spec = tower_nominal(n_storeys)
    truth = frame_affine_model(spec, params=[hidden[0]])
    modes = modal_analysis(truth, np.array([hidden[1]], dtype=np.float64), count=n_modes)
    sensors = tower_sensors(n_storeys)
    rows = list(sensor_indices(truth, sensors))
    f, z = add_noise(modes.elastic_frequencies_hz, modes.elastic_shapes[rows], EIG_PCT, SHAPE_PCT,
                     np.random.default_rng(seed))
    return MeasuredModes(sensors=tuple(sensors), frequencies_hz=f, shapes=z, frequency_pct=EIG_PCT / 2,
                         shape_pct=SHAPE_PCT, source="tower example (simulated)")



def tower_note(measured) -> str:
    """The line `jaxupdate example tower` prints about what it wrote."""
    return (f"braced four-storey tower: rigid floors, {len(measured.sensors)} accelerometer channels, "
            f"{measured.n_modes} modes (hidden: {HIDDEN[0]} = {HIDDEN[1]:+.2f}; see jaxupdate/examples/tower.py)")
