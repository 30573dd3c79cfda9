"""Joint flexibility in a deck: an identified `joint.<element>.<end>.<dof>` written back, and read.

The frame is `tests/test_joint.py`'s hidden-joint frame written as a deck
(lumped mass, Nastran's default): the joint becomes a grid at the node
carrying the bar's end, an RBE2 tying its other five components and a CELAS2
on the joint's (`io/_nastran_joints.py`). Read back, that deck is the
updated model exactly.
"""

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np
import pytest
import tomli_w
from test_joint import BEAM, SAME_JOINT, SENSORS, E, frame
from test_nastran import card_lines

from jaxupdate.base._errors import InputError
from jaxupdate.data._measured import MeasuredModes
from jaxupdate.modal._analysis import modal_analysis
from jaxupdate.model._structure3d import frame3d_affine_model
from jaxupdate.model._updated3d import updated_spec3d
from jaxupdate.examples.garteur import add_noise
from jaxupdate.io._load import load_model
from jaxupdate.io._nastran import read_deck
from jaxupdate.io._nastran_write import updated_deck_text

A_END = 4 * E * BEAM["Iz"] / 2.0  # the beam's end rotational stiffness 4 EI / L (B1's elements are 2 m)


def hz(affine, p=None, count=8):
    return modal_analysis(affine, p, count=count).elastic_frequencies_hz


@pytest.fixture(scope="module")
def deck(tmp_path_factory):
    from jaxupdate.io._nastran_deck import write_spec_deck

    path = tmp_path_factory.mktemp("joints") / "frame.bdf"
    write_spec_deck(frame().replace(mass="lumped"), path)
    return path


def p_at(model, names, ks):
    """`p` with joint `names[j]` at stiffness `ks[j]` (k = k_0 (1 + p)), other parameters as given."""
    p = np.zeros(model.n_params)
    for name, k in zip(names, ks):
        j = model.param_names.index(name)
        p[j] = k / float(np.max(np.abs(np.asarray(model.k_vals[j])))) - 1.0 if name.startswith("joint") else k
    return p


def test_joints_written_into_the_deck_read_back_as_the_updated_model(deck, tmp_path):
    model = read_deck(deck)
    pid = next(sd for sd, els in model.spec.subdomains.items() if 5 in els)
    # two joints at one node (either side of corner 11) and a change of the same bar's subdomain: element
    # 5's first line gets a new PID and a new GA
    names, values = ["joint.5.i.rz", "joint.1.j.rz", f"{pid}.EI"], np.array([0.5 * A_END, 2.0 * A_END, -0.1])
    loaded = load_model(deck, params=names)
    expected = hz(loaded.affine, p_at(loaded.affine, names, values))
    out = tmp_path / "updated.bdf"
    out.write_text(updated_deck_text(model, names, values))
    got = hz(load_model(out, params=[]).affine)
    np.testing.assert_allclose(got, expected, rtol=1e-9)
    # and the updated model file (the releases springs) to round-off
    twin = updated_spec3d(model.spec, names, values)
    np.testing.assert_allclose(got, hz(frame3d_affine_model(twin, params=[])), rtol=1e-11)
    old, new = deck.read_text().split("\n"), out.read_text().split("\n")
    start = new.index("$ jaxupdate update: the cards below carry the identified changes") - 1
    changed = [k for k, (a, b) in enumerate(zip(old, new[:start])) if a != b]
    cbar = {int(line[8:24]): k for k, line in enumerate(old) if line.startswith("CBAR*")}
    assert changed == sorted({cbar[1]} | {cbar[e] for e in model.spec.subdomains[pid]}) and new[-2:] == old[-2:]
    assert new[cbar[5]][24:40] != old[cbar[5]][24:40] and new[cbar[5]][40:56] != old[cbar[5]][40:56]  # PID, GA
    assert new[cbar[1]][:56] == old[cbar[1]][:56] and new[cbar[1]][56:72] != old[cbar[1]][56:72]  # GB only
    block = "\n".join(new[start:])
    assert block.count("RBE2*") == 2 and block.count("CELAS2*") == 2 and block.count("GRID*") == 2
    assert "identified joint at end i (GA) of CBAR 5, grid 11:" in block and f"k = {2 * A_END:.6g} (was rigid)" in block
    ours = [line for line in new[start:] if "joint" in line or "RBE2 " in line or "CELAS2 " in line]
    assert len(ours) == 6 and max(map(len, ours)) <= 80  # Nastran's 80 columns


def test_a_joint_at_a_slab_corner_follows_the_slabs_master(deck, tmp_path):
    # grid 12 follows the slab's master 11 in ux uy rz: the joint's grid does too (an RBE2 from 11), and
    # follows 12 in uz rx, the joint on ry (beam B1's local rz at its end j)
    model = read_deck(deck)
    names, values = ["joint.6.j.rz"], np.array([0.3 * A_END])
    loaded = load_model(deck, params=names)
    out = tmp_path / "corner.bdf"
    out.write_text(updated_deck_text(model, names, values))
    np.testing.assert_allclose(hz(load_model(out, params=[]).affine), hz(loaded.affine, p_at(loaded.affine, names,
                                                                                              values)), rtol=1e-9)
    text = out.read_text()
    assert "RBE2*" in text and "follow grid 11 (as grid 12's do)" in text and "its 34 follow grid 12" in text


def test_joints_the_deck_cannot_say_are_refused_in_one_line(deck, tmp_path):
    # about an axis that is no basic axis (a beam skew in plan bending sideways)
    skew = tmp_path / "skew.bdf"
    cards = [c if c[1][0] != 4 or c[0] != "GRID" else ("GRID", [4, None, 4.0, 1.0, 3.0]) for c in portal_cards(False)]
    skew.write_text("\n".join(["BEGIN BULK"] + [l for c in cards for l in card_lines(*c, "small")] + ["ENDDATA"]))
    with pytest.raises(InputError, match=r"joint.3.j: the element's local ry axis \[.*\] is not a basic axis"):
        updated_deck_text(read_deck(skew), ["joint.3.j.ry"], np.array([1e6]))


# a portal: columns 1 (grids 1-2) and 2 (3-4), beam 3 from grid 12 (at grid 2) to 4; the beam's end i is a
# joint: RBE2 2 -> 12 on 12346 (rz tied: the beam's PA releases its own rz), CELAS2 on 5 (local ry of the beam)
K_JOINT = 4.0e5


def portal_cards(coupmass):
    c = [("PARAM", ["COUPMASS", 1])] if coupmass else []
    c += [("GRID", [1, None, 0.0, 0.0, 0.0, None, "123456"]), ("GRID", [2, None, 0.0, 0.0, 3.0]),
          ("GRID", [12, None, 0.0, 0.0, 3.0]), ("GRID", [3, None, 4.0, 0.0, 0.0, None, "123456"]),
          ("GRID", [4, None, 4.0, 0.0, 3.0]), ("MAT1", [1, 2.1e11, None, 0.3, 7850.0]),
          ("PBAR", [1, 1, 2.0e-3, 3.0e-6, 2.0e-6, 4.0e-6]),
          ("CBAR", [1, 1, 1, 2, 1.0, 0.0, 0.0]), ("CBAR", [2, 1, 3, 4, 1.0, 0.0, 0.0]),
          ("CBAR", [3, 1, 12, 4, 0.0, 1.0, 0.0, None, "6"]),
          ("RBE2", [9, 2, "12346", 12]), ("CELAS2", [10, K_JOINT, 2, 5, 12, 5]),
          ("CONM2", [11, 4, 0, 200.0])]
    return c


def portal_twin(coupmass):
    rot0 = {"Ip": 0.0, "Iy_rot": 0.0, "Iz_rot": 0.0}
    return {
        "format": "jaxupdate.model/1", "kind": "frame3d", "mass": "consistent" if coupmass else "lumped",
        "materials": {"MAT1": {"E": 2.1e11, "nu": 0.3, "rho": 7850.0}},
        "sections": {"P1": {"A": 2.0e-3, "Iy": 2.0e-6, "Iz": 3.0e-6, "J": 4.0e-6, **rot0}},
        "nodes": [[1, 0.0, 0.0, 0.0], [2, 0.0, 0.0, 3.0], [3, 4.0, 0.0, 0.0], [4, 4.0, 0.0, 3.0]],
        "elements": [[1, 1, 2, "MAT1", "P1", [1.0, 0.0, 0.0]], [2, 3, 4, "MAT1", "P1", [1.0, 0.0, 0.0]],
                     [3, 2, 4, "MAT1", "P1", [0.0, 1.0, 0.0]]],
        "supports": [[1, "ux uy uz rx ry rz"], [3, "ux uy uz rx ry rz"]],
        "releases": [[3, "i", "rz"], [3, "i", "ry", K_JOINT]],  # local ry of the beam = basic y (component 5)
        "point_masses": [[4, 200.0]],
    }


def portal_hz(tmp_path, coupmass, style):
    deck = tmp_path / f"portal_{coupmass}.bdf"
    deck.write_text("\n".join(["BEGIN BULK"] + [l for c in portal_cards(coupmass) for l in card_lines(*c, style)]
                              + ["ENDDATA"]) + "\n")
    toml = tmp_path / f"portal_{coupmass}.toml"
    toml.write_text(tomli_w.dumps(portal_twin(coupmass)))
    return hz(load_model(deck, params=[]).affine), hz(load_model(toml, params=[]).affine)


@pytest.mark.parametrize("style", ["small", "free"])
def test_a_pin_flag_and_a_spring_between_coincident_grids_are_a_releases_spring(tmp_path, style):
    f_deck, f_toml = portal_hz(tmp_path, False, style)
    np.testing.assert_allclose(f_deck, f_toml, rtol=1e-10)


def test_with_coupled_mass_the_deck_is_the_releases_spring_and_the_written_joint_round_trips(tmp_path):
    # COUPMASS: the beam's coupled mass acts on grid 12's rotation (the end's), as in Nastran, and the
    # element's inertia turns with its end in jaxupdate's joint: the deck is its literal twin (two coincident
    # nodes, the link, the two-node spring) and the releases spring alike. Until the joint kept the inertia on
    # the node, the releases spring differed from the deck by up to ~10 % here (one element per member, the
    # joint as stiff as the beam's end).
    f_deck, f_releases = portal_hz(tmp_path, True, "small")
    literal = portal_twin(True)
    literal["nodes"].append([12, 0.0, 0.0, 3.0])
    literal["elements"][2][1] = 12
    literal["releases"] = [[3, "i", "rz"]]
    literal["rigid_links"] = [[2, [12], "ux uy uz rx rz"]]
    literal["springs"] = [[2, 12, "ry", K_JOINT]]
    toml = tmp_path / "literal.toml"
    toml.write_text(tomli_w.dumps(literal))
    np.testing.assert_allclose(f_deck, hz(load_model(toml, params=[]).affine), rtol=1e-10)
    np.testing.assert_allclose(f_deck, f_releases, rtol=1e-10)
    # a joint written into a COUPMASS deck reads back as the updated model
    from jaxupdate.io._nastran_write import write_updated_deck

    rigid = tmp_path / "rigid.bdf"
    cards = [c for c in portal_cards(True) if c[0] not in ("RBE2", "CELAS2") and c[1][0] != 12]
    cards = [("CBAR", [3, 1, 2, 4, 0.0, 1.0, 0.0]) if c[0] == "CBAR" and c[1][0] == 3 else c for c in cards]
    rigid.write_text("\n".join(["BEGIN BULK"] + [l for c in cards for l in card_lines(*c, "small")] + ["ENDDATA"]))
    write_updated_deck(rigid, ["joint.3.i.ry"], [K_JOINT], tmp_path / "out.bdf", [rigid])
    updated = frame3d_affine_model(updated_spec3d(read_deck(rigid).spec, ["joint.3.i.ry"], [K_JOINT]), params=[])
    np.testing.assert_allclose(hz(load_model(tmp_path / "out.bdf", params=[]).affine), hz(updated), rtol=1e-10)
    assert np.max(np.abs(hz(updated) / hz(load_model(rigid, params=[]).affine) - 1)) > 1e-3  # the joint acts


@pytest.mark.slow
def test_update_of_a_deck_with_a_hidden_joint_writes_it_back(deck, tmp_path, capsys):
    import json

    from jaxupdate.cli._main import main
    from jaxupdate.io import write_modes_json

    spec = read_deck(deck).spec
    truth = frame3d_affine_model(spec.replace(releases=((5, "i", ("rz",), 0.5 * A_END),)), params=[])
    modes = modal_analysis(truth, count=6)
    rows = [truth.dof_index(f"{n}:{d}") for n, d in SENSORS]
    f, z = add_noise(modes.elastic_frequencies_hz, modes.elastic_shapes[rows], 0.2, 2.0, np.random.default_rng(1))
    write_modes_json(MeasuredModes(sensors=SENSORS, frequencies_hz=f, shapes=z, frequency_pct=0.3, shape_pct=3.0,
                                   source="hidden joint (simulated)"), tmp_path / "test.json")
    out = tmp_path / "updated.bdf"
    argv = ["--quiet", "update", deck, tmp_path / "test.json", "--params", "EI,joint", "--out", out, "--json",
            tmp_path / "u.json"]
    assert main([str(a) for a in argv]) == 0, capsys.readouterr().err
    res = json.loads((tmp_path / "u.json").read_text())
    names, values = [s["name"] for s in res["selected"]], [s["value"] for s in res["selected"]]
    assert names[0] in SAME_JOINT and abs(values[0] / (0.5 * A_END) - 1) < 0.1, (names, values)
    expected = hz(frame3d_affine_model(updated_spec3d(spec, names, values), params=[]))
    np.testing.assert_allclose(hz(load_model(out, params=[]).affine), expected, rtol=1e-9)
    old, new = deck.read_bytes().split(b"\n"), out.read_bytes().split(b"\n")
    assert sum(a != b for a, b in zip(old[:-2], new)) == len({int(n.split(".")[1]) for n in names
                                                             if n.startswith("joint")})


def test_convert_writes_a_models_joint_springs(tmp_path):
    from jaxupdate.cli._main import main
    from jaxupdate.io._model_file import write_model_file

    spec = frame(releases=[(5, "i", ("rz",), 0.5 * A_END), (1, "j", ("rz",), 2.0 * A_END),
                           (6, "j", ("rz",), 0.3 * A_END)]).replace(mass="lumped")  # 6.j: at a slab corner
    write_model_file(spec, tmp_path / "joint.toml")
    assert main(["--quiet", "convert", str(tmp_path / "joint.toml"), str(tmp_path / "joint.bdf")]) == 0
    np.testing.assert_allclose(hz(load_model(tmp_path / "joint.bdf", params=[]).affine),
                               hz(frame3d_affine_model(spec, params=[])), rtol=1e-10)
    # with consistent mass too (sections without the rotary inertia a CBAR cannot carry)
    rot0 = {"Ip": 0.0, "Iy_rot": 0.0, "Iz_rot": 0.0}
    coupled = spec.replace(mass="consistent", sections={k: {**v, **rot0} for k, v in spec.sections.items()})
    write_model_file(coupled, tmp_path / "coupled.toml")
    assert main(["--quiet", "convert", str(tmp_path / "coupled.toml"), str(tmp_path / "coupled.bdf")]) == 0
    np.testing.assert_allclose(hz(load_model(tmp_path / "coupled.bdf", params=[]).affine),
                               hz(frame3d_affine_model(coupled, params=[])), rtol=1e-10)


@pytest.mark.skipif(not __import__("os").path.exists(__import__("test_nastran").PYNASTRAN_PYTHON),
                    reason="no pyNastran environment (see tests/test_nastran.py)")
def test_updated_deck_with_joints_against_pynastran(deck, tmp_path):
    # pyNastran parses the written joint cards alike: the new grids at their nodes, the bars' moved ends,
    # the RBE2s and the CELAS2s between the two grids
    from test_nastran_springs import pynastran_read

    model = read_deck(deck)
    names, values = ["joint.5.i.rz", "joint.6.j.rz"], np.array([0.5 * A_END, 0.3 * A_END])
    out = tmp_path / "updated.bdf"
    out.write_text(updated_deck_text(model, names, values))
    ref = pynastran_read(out)
    again = read_deck(out).spec
    ends = {e[0]: [e[1], e[2]] for e in again.elements}
    assert {int(e): v for e, v in ref["bars"].items()} == ends
    for nid, *xyz in again.nodes:
        np.testing.assert_allclose(xyz, ref["xyz"][str(nid)], rtol=0, atol=1e-12)
    dof = ("ux", "uy", "uz", "rx", "ry", "rz")
    assert {(g1, g2, dof[c1 - 1], k) for g1, c1, g2, c2, k in ref["springs"] if c1 == c2} == set(again.spring_pairs)
    assert sorted((gn, cm, tuple(gm)) for gn, cm, gm in ref["rbe2"]) == sorted(
        (m, "".join(str(dof.index(d) + 1) for d in ds), tuple(ss)) for m, ss, ds in again.rigid_links)


def test_a_planar_decks_joint_is_written_on_its_in_plane_rotation(tmp_path):
    # A planar deck is read as frame2d, where a joint turns about global z; with the bars' orientation
    # vector along global z that is their local y (Nastran component 5 of the joint's grid), not local z:
    # written on rz, the joint sat on a component the deck's SPC holds, and the deck was rigid there.
    from jaxupdate.io._nastran_write import write_updated_deck

    cards = [("GRID", [1, None, 0.0, 0.0, 0.0, None, "123456"]), ("GRID", [2, None, 0.0, 3.0, 0.0, None, "345"]),
             ("GRID", [3, None, 4.0, 0.0, 0.0, None, "123456"]), ("GRID", [4, None, 4.0, 3.0, 0.0, None, "345"]),
             ("MAT1", [1, 2.1e11, None, 0.3, 7850.0]), ("PBAR", [1, 1, 2.0e-3, 3.0e-6, 2.0e-6, 4.0e-6]),
             ("CBAR", [1, 1, 1, 2, 0.0, 0.0, 1.0]), ("CBAR", [2, 1, 3, 4, 0.0, 0.0, 1.0]),
             ("CBAR", [3, 1, 2, 4, 0.0, 0.0, 1.0]), ("CONM2", [11, 4, 0, 200.0])]
    deck = tmp_path / "planar.bdf"
    deck.write_text("\n".join(["BEGIN BULK"] + [l for c in cards for l in card_lines(*c, "small")] + ["ENDDATA"]) + "\n")
    names = ["joint.3.i.rz"]
    loaded = load_model(deck, params=names)
    assert loaded.spec.__class__.__name__ == "FrameSpec"  # read as a plane frame
    k = 0.5 * 4 * 2.1e11 * 2.0e-6 / 4.0  # half the beam's end stiffness 4 EI / L (EI about local y: I2)
    expected = hz(loaded.affine, p_at(loaded.affine, names, [k]), count=4)
    assert abs(expected[0] / hz(loaded.affine, count=4)[0] - 1.0) > 1e-3  # the joint matters
    out = tmp_path / "updated.bdf"
    write_updated_deck(deck, names, np.array([k]), out)
    text = out.read_text()
    assert "CELAS2" in text and "RBE2" in text
    np.testing.assert_allclose(hz(load_model(out, params=[]).affine, count=4), expected, rtol=1e-9)
