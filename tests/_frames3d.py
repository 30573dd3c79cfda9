"""Small space frames shared by the 3-D tests."""

from __future__ import annotations

import numpy as np

from jaxupdate.model._frame3d import Frame3DSpec, validate3d

ALL6 = ("ux", "uy", "uz", "rx", "ry", "rz")
E, RHO, NU = 2.0e11, 7800.0, 0.3
G = E / (2 * (1 + NU))
STEEL = {"s": {"E": E, "rho": RHO, "nu": NU}}


def line_beam(n, L, section, *, direction=(1.0, 0.0, 0.0), v=None, supports=(), beam="euler-bernoulli",
              releases=(), mass="consistent", subdomains=None):
    """A straight beam of `n` elements from the origin along `direction`; nodes 1..n+1."""
    d = np.asarray(direction, dtype=np.float64)
    d = d / np.linalg.norm(d)
    nodes = tuple((k + 1, *(float(c) for c in d * L * k / n)) for k in range(n + 1))
    els = tuple((k + 1, k + 1, k + 2, "s", "b", None if v is None else tuple(float(c) for c in v)) for k in range(n))
    return validate3d(
        Frame3DSpec(
            name="beam", mass=mass, beam=beam, materials=STEEL, sections={"b": dict(section)}, nodes=nodes,
            elements=els, supports=tuple(supports), releases=tuple(releases),
            subdomains=subdomains if subdomains is not None else {"all": tuple(range(1, n + 1))},
        )
    )


def rotation(seed):
    """A random proper rotation matrix."""
    q, r = np.linalg.qr(np.random.default_rng(seed).standard_normal((3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


def storey_frame(*, n_storeys=2, bay=(4.0, 3.0), h=3.0, braces=True, diaphragm=True, floor_mass=2000.0,
                 n_col=1, extra=None, corners=None):
    """A braced space frame of `n_storeys`, one bay; corner columns, edge beams, X... single diagonal braces.

    Nodes: corner `100 s + c` (c = 1..4, storey s, s = 0 the ground), a
    floor master `100 s + 9` at the floor's centre when `diaphragm`. Columns
    are meshed by `n_col` elements (intermediate nodes `100001, ...`).
    Subdomains: `C<s><c>` each column, `B<s>` the beams of a floor,
    `X<s><face>` each brace. `corners` (4 plan points) replace the
    rectangle `bay` (an irregular plan has no two columns on one line).
    """
    ax, ay = bay
    corners = [(0.0, 0.0), (ax, 0.0), (ax, ay), (0.0, ay)] if corners is None else [tuple(c) for c in corners]
    ax, ay = 2 * np.mean([c[0] for c in corners]), 2 * np.mean([c[1] for c in corners])
    nodes, els, subs, supports, links, masses = [], [], {}, [], [], []
    eid = 0
    extra_id = 100000
    for s in range(n_storeys + 1):
        for c, (x, y) in enumerate(corners, 1):
            nodes.append((100 * s + c, x, y, h * s))
        if s == 0:
            supports += [(c, ALL6) for c in range(1, 5)]
        elif diaphragm:
            nodes.append((100 * s + 9, ax / 2, ay / 2, h * s))
            links.append((100 * s + 9, tuple(100 * s + c for c in range(1, 5)), ("ux", "uy", "rz")))
            supports.append((100 * s + 9, ("uz", "rx", "ry")))  # outside the diaphragm: nothing acts there
            masses.append((100 * s + 9, floor_mass, (0.0, 0.0, floor_mass * (ax**2 + ay**2) / 12.0)))
        else:
            for c in range(1, 5):
                masses.append((100 * s + c, floor_mass / 4, (0.0, 0.0, 0.0)))
    for s in range(1, n_storeys + 1):
        for c, (x, y) in enumerate(corners, 1):
            prev = 100 * (s - 1) + c
            ids = []
            for k in range(1, n_col + 1):
                if k < n_col:
                    extra_id += 1
                    nodes.append((extra_id, x, y, h * (s - 1) + h * k / n_col))
                    nxt = extra_id
                else:
                    nxt = 100 * s + c
                eid += 1
                els.append((eid, prev, nxt, "s", "col", (1.0, 0.0, 0.0)))
                ids.append(eid)
                prev = nxt
            subs[f"C{s}{c}"] = tuple(ids)
        ids = []
        for c in range(1, 5):
            eid += 1
            els.append((eid, 100 * s + c, 100 * s + c % 4 + 1, "s", "beam", None))
            ids.append(eid)
        subs[f"B{s}"] = tuple(ids)
        if braces:
            for face, (a, b) in enumerate(((1, 2), (2, 3), (3, 4), (4, 1)), 1):
                eid += 1
                els.append((eid, 100 * (s - 1) + a, 100 * s + b, "s", "brace", None))
                subs[f"X{s}{face}"] = (eid,)
    spec = Frame3DSpec(
        name="storey frame", mass="consistent", materials=STEEL,
        sections={
            "col": {"A": 5.4e-3, "Iy": 3.7e-5, "Iz": 1.3e-5, "J": 2.0e-7},
            "beam": {"A": 4.0e-3, "Iy": 2.3e-5, "Iz": 1.6e-6, "J": 1.2e-7},
            "brace": {"A": 8.0e-4, "Iy": 0.0, "Iz": 0.0, "J": 0.0},
        },
        nodes=tuple(nodes), elements=tuple(els), supports=tuple(supports), rigid_links=tuple(links),
        point_masses=tuple(masses), subdomains=subs,
    )
    if extra:
        spec = spec.replace(**extra)
    return validate3d(spec)
