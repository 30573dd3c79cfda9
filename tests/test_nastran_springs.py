"""Two-node springs: `CELAS1`/`CELAS2` between grids, `CBUSH`/`PBUSH` between coincident grids.

A deck with every kind of spring, its `jaxupdate.model/1` twin with the
two-node springs as `springs = [[node_a, node_b, dof, k]]`, and a reference
assembled here from the element routine alone (scattered by hand, springs
added as `k (e_a - e_b)(e_a - e_b)^T`, supports struck out, `scipy.linalg.eigh`).
"""

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np
import pytest
import scipy.linalg
import tomli_w
from test_nastran import card_lines

from jaxupdate.base._errors import InputError
from jaxupdate.modal._analysis import modal_analysis
from jaxupdate.model.elements.frame3d import frame3d_element_matrices
from jaxupdate.io._load import load_model
from jaxupdate.io._nastran import read_deck

E, NU, RHO = 2.1e11, 0.3, 7850.0
A, I1, I2, J = 2.0e-3, 3.0e-6, 2.0e-6, 4.0e-6
XYZ = {1: (0.0, 0.0, 0.0), 2: (0.0, 0.0, 1.5), 3: (0.0, 0.0, 1.5), 4: (0.0, 0.0, 3.0), 5: (1.2, 0.0, 0.0),
       6: (1.2, 0.0, 3.0)}
BARS = [(11, 1, 2), (12, 3, 4), (13, 5, 6)]
BUSH = (5.0e7, 6.0e7, 7.0e8, 2.0e5, 3.0e5, 4.0e5)  # K1..K6 between the coincident grids 2 and 3
PAIRS = [(2, 3, d, k) for d, k in zip(("ux", "uy", "uz", "rx", "ry", "rz"), BUSH)] + \
    [(4, 6, "ux", 2.0e5), (4, 6, "rz", 1.0e4), (6, 4, "uy", 3.0e5)]
GROUNDED = [(6, "uz", 1.0e6), (4, "ry", 5.0e4)]


def deck_cards(coupmass):
    c = [("PARAM", ["COUPMASS", 1])] if coupmass else []
    c += [("GRID", [n, None, *x] + ([None, "123456"] if n in (1, 5) else [])) for n, x in XYZ.items()]
    c += [("GRID", [7, None, 5.0, 5.0, 5.0]),  # the ground of a spring: SPC'd, used by no element
          ("MAT1", [1, E, None, NU, RHO]), ("PBAR", [1, 1, A, I1, I2, J])]
    c += [("CBAR", [e, 1, a, b, 1.0, 0.0, 0.0]) for e, a, b in BARS]
    c += [("CBUSH", [20, 30, 2, 3, None, None, None, 0]), ("PBUSH", [30, "K", *BUSH]),
          ("CELAS2", [21, 2.0e5, 4, 1, 6, 1]), ("CELAS1", [22, 31, 4, 6, 6, 6]), ("PELAS", [31, 1.0e4]),
          ("CELAS2", [23, 3.0e5, 6, 2, 4, 2]),
          ("CELAS2", [24, 1.0e6, 6, 3, 7, 3]),  # to the SPC'd grid: grounded
          ("CBUSH", [25, 32, 4, None, None, None, None, 0]), ("PBUSH", [32, "K", None, None, None, None, 5.0e4]),
          ("SPC1", [1, "123456", 7])]
    return c


def deck_text(coupmass, style="small"):
    lines = ["SOL 103", "CEND", "SPC = 1", "BEGIN BULK"]
    for name, fields in deck_cards(coupmass):
        lines += card_lines(name, fields, style)
    return "\n".join(lines + ["ENDDATA"]) + "\n"


def twin(coupmass):
    rot0 = {"Ip": 0.0, "Iy_rot": 0.0, "Iz_rot": 0.0}  # a CBAR's mass has no section rotary inertia
    return {
        "format": "jaxupdate.model/1", "kind": "frame3d", "mass": "consistent" if coupmass else "lumped",
        "materials": {"MAT1": {"E": E, "nu": NU, "rho": RHO}},
        "sections": {"P1": {"A": A, "Iy": I2, "Iz": I1, "J": J, **rot0}},
        "nodes": [[n, *x] for n, x in XYZ.items()],
        "elements": [[e, a, b, "MAT1", "P1", [1.0, 0.0, 0.0]] for e, a, b in BARS],
        "supports": [[1, "ux uy uz rx ry rz"], [5, "ux uy uz rx ry rz"]],
        "springs": [[n, d, k] for n, d, k in GROUNDED] + [[a, b, d, k] for a, b, d, k in PAIRS],
    }


def reference_hz(coupmass, count):
    """The frame assembled by hand: element routine, scatter, springs, supports out, eigh."""
    order = list(XYZ)
    xi = np.array([XYZ[a] for _, a, _ in BARS])
    xj = np.array([XYZ[b] for _, _, b in BARS])
    one = np.ones(len(BARS))
    G = E / (2 * (1 + NU))
    kp, m, _ = frame3d_element_matrices(xi, xj, np.tile([1.0, 0.0, 0.0], (len(BARS), 1)), E * A * one, G * J * one,
                                        E * I2 * one, E * I1 * one, RHO * A * one, 0 * one, 0 * one, 0 * one,
                                        0 * one, 0 * one, lumped=not coupmass)
    n = 6 * len(order)
    K, M = np.zeros((n, n)), np.zeros((n, n))
    dof = lambda node, d: 6 * order.index(node) + ("ux", "uy", "uz", "rx", "ry", "rz").index(d)
    for k_el, (_, a, b) in enumerate(BARS):
        idx = [6 * order.index(a) + i for i in range(6)] + [6 * order.index(b) + i for i in range(6)]
        K[np.ix_(idx, idx)] += kp[k_el].sum(axis=0)
        M[np.ix_(idx, idx)] += m[k_el]
    for node, d, k in GROUNDED:
        K[dof(node, d), dof(node, d)] += k
    for a, b, d, k in PAIRS:
        e = np.zeros(n)
        e[dof(a, d)], e[dof(b, d)] = 1.0, -1.0
        K += k * np.outer(e, e)
    keep = [i for i in range(n) if i // 6 not in (order.index(1), order.index(5))]
    K, M = K[np.ix_(keep, keep)], M[np.ix_(keep, keep)]
    mass = np.abs(M).sum(axis=1) > 0  # massless DOFs (lumped rotations; torsion, no Ip): condensed statically
    if not mass.all():
        Kmm, Kms, Kss = K[np.ix_(mass, mass)], K[np.ix_(mass, ~mass)], K[np.ix_(~mass, ~mass)]
        K, M = Kmm - Kms @ np.linalg.solve(Kss, Kms.T), M[np.ix_(mass, mass)]
    lam = scipy.linalg.eigh(K, M, eigvals_only=True)
    return np.sqrt(lam[:count]) / (2 * np.pi)


@pytest.mark.parametrize("coupmass", [True, False])
def test_springs_deck_equals_twin_and_the_hand_assembly(tmp_path, coupmass):
    deck = tmp_path / "springs.bdf"
    deck.write_text(deck_text(coupmass, "large" if coupmass else "free"))
    toml = tmp_path / "springs.toml"
    toml.write_text(tomli_w.dumps(twin(coupmass)))
    with pytest.warns(UserWarning, match="dropped"):  # grid 7, the ground stand-in
        f_deck = modal_analysis(load_model(deck, params=[]).affine, count=8).elastic_frequencies_hz
    f_toml = modal_analysis(load_model(toml, params=[]).affine, count=8).elastic_frequencies_hz
    np.testing.assert_allclose(f_deck, f_toml, rtol=1e-10)
    np.testing.assert_allclose(f_toml, reference_hz(coupmass, 8), rtol=1e-10)
    spec = read_deck(deck).spec
    assert sorted(spec.spring_pairs) == sorted((a, b, d, float(k)) for a, b, d, k in PAIRS)
    assert sorted(spec.springs) == sorted(GROUNDED)


def test_two_node_springs_convert_both_ways(tmp_path):
    from jaxupdate.io._model_file import read_model_file, write_model_file
    from jaxupdate.io._nastran_deck import write_spec_deck

    toml = tmp_path / "springs.toml"
    toml.write_text(tomli_w.dumps(twin(True)))
    spec = read_model_file(toml)
    write_model_file(spec, tmp_path / "again.toml")
    assert read_model_file(tmp_path / "again.toml").spring_pairs == spec.spring_pairs
    write_spec_deck(spec, tmp_path / "springs.bdf")
    assert sorted(read_deck(tmp_path / "springs.bdf").spec.spring_pairs) == sorted(spec.spring_pairs)


def test_bad_two_node_springs_in_a_model_file(tmp_path):
    data = twin(True)
    bush = [[a, b, d, k] for a, b, d, k in PAIRS if a == 2]
    data["springs"] = bush + [[6, "uz", 1.0e6], [4, 4, "ux", 1.0], [4, 9, "ux", 1.0]]
    toml = tmp_path / "bad.toml"
    toml.write_text(tomli_w.dumps(data))
    # the file's own row, though grounded springs and pairs are kept apart in the model
    with pytest.raises(InputError, match=r"springs\[7\]: a two-node spring joins node 4 to itself"):
        load_model(toml, params=[])
    data["springs"] = bush + [[4, 9, "ux", 1.0]]
    toml.write_text(tomli_w.dumps(data))
    with pytest.raises(InputError, match=r"springs\[6\]: unknown node 9"):
        load_model(toml, params=[])
    data["springs"] = [[4, 6, "ux", 1.0]]  # grids 2 and 3 coincide and nothing joins them
    toml.write_text(tomli_w.dumps(data))
    with pytest.raises(InputError, match="lies on node"):
        load_model(toml, params=[])


PYNASTRAN_SPRINGS = r'''
import json, sys
from pyNastran.bdf.bdf import BDF
m = BDF(debug=None)
m.read_bdf(sys.argv[1], xref=False)
out = {"springs": [], "xyz": {}, "rbe2": [], "bars": {}}
for eid, e in m.elements.items():
    if e.type in ("CELAS1", "CELAS2"):
        k = e.k if e.type == "CELAS2" else m.properties[e.pid].k
        out["springs"].append([e.nodes[0] or 0, e.c1 or 0, e.nodes[1] or 0, e.c2 or 0, float(k)])
    elif e.type == "CBUSH":
        ks = m.properties[e.pid].Ki
        for c, k in enumerate(ks, 1):
            if k:
                ga, gb = e.nodes[0], e.nodes[1]
                out["springs"].append([ga, c, gb or 0, c if gb else 0, float(k)])
    elif e.type in ("CBAR", "CBEAM"):
        out["bars"][eid] = list(e.nodes)
for eid, e in m.rigid_elements.items():
    out["rbe2"].append([e.gn, str(e.cm), list(e.Gmi)])
for nid, n in m.nodes.items():
    out["xyz"][nid] = [float(x) for x in n.xyz]
json.dump(out, sys.stdout)
'''


def pynastran_read(path):
    """pyNastran's reading of the springs, RBE2s and bar ends of `path` (`test_nastran.PYNASTRAN_PYTHON`)."""
    import json
    import subprocess

    from test_nastran import PYNASTRAN_PYTHON

    run = subprocess.run([PYNASTRAN_PYTHON, "-c", PYNASTRAN_SPRINGS, str(path)], capture_output=True, text=True,
                         timeout=120, check=False)
    assert run.returncode == 0, run.stderr[-2000:]
    return json.loads(run.stdout)


def _no_pynastran():
    import os

    from test_nastran import PYNASTRAN_PYTHON

    return not os.path.exists(PYNASTRAN_PYTHON)


@pytest.mark.skipif(_no_pynastran(), reason="no pyNastran environment (see tests/test_nastran.py)")
@pytest.mark.parametrize("style", ["small", "large", "free"])
def test_springs_against_pynastran(tmp_path, style):
    # pyNastran reads the same scalar springs and bushes: grids, components and stiffnesses
    deck = tmp_path / "springs.bdf"
    deck.write_text(deck_text(True, style))
    ref = pynastran_read(deck)
    dof = ("ux", "uy", "uz", "rx", "ry", "rz")
    theirs = set()
    for g1, c1, g2, c2, k in ref["springs"]:
        if g2 == 7:  # to the SPC'd stand-in for the ground
            theirs.add((g1, dof[c1 - 1], k))
        elif g2:
            theirs.add((g1, g2, dof[c1 - 1], k))
        else:
            theirs.add((g1, dof[c1 - 1], k))
    spec = read_deck(deck).spec
    assert theirs == set(spec.spring_pairs) | set(spec.springs)
