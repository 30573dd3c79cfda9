"""Nastran bulk data: a deck and its jaxupdate.model/1 twin agree, PBARL sections, refusals, the updated deck.

The decks are written here in small, large and free field from one list of
cards; their twin model file is written by hand from what each card means
(MSC Nastran QRG), so that a wrong mapping (plane 1 vs plane 2, a coordinate
system, WTMASS, an offset CONM2) shows as a frequency difference.
"""

import jax

jax.config.update("jax_enable_x64", True)

import math
import os

import numpy as np
import pytest
import tomli_w

from jaxupdate.base._errors import InputError
from jaxupdate.modal._analysis import modal_analysis
from jaxupdate.io._bulk import nastran_real, parse_deck
from jaxupdate.io._load import load_model
from jaxupdate.io._nastran import read_deck
from jaxupdate.io._nastran_model import RIGID_SHEAR
from jaxupdate.io._nastran_sections import pbarl_constants

ALL6 = "ux uy uz rx ry rz"


def _num(x) -> str:
    """A number in at most 8 characters that reads back exactly (the decks' values are chosen so)."""
    if isinstance(x, str):
        return x
    if isinstance(x, int):
        return str(x)
    for text in (repr(float(x)), *(f"{x:#.{d}E}".replace("E+0", "E").replace("E-0", "E-") for d in range(6, -1, -1))):
        if len(text) <= 8 and float(text) == x:
            return text
    raise ValueError(f"{x!r} does not fit a small field exactly")


def card_lines(name, fields, style):
    """One card in `style` (`small`, `large`, `free`), with `+`, `*` and blank continuations."""
    f = ["" if v is None else _num(v) if style == "small" else (repr(v) if isinstance(v, float) else str(v))
         for v in fields]
    if style == "free":
        rows = [f[k : k + 8] for k in range(0, len(f), 8)] or [[]]
        return [",".join([name] + rows[0])] + [",".join([""] + r) for r in rows[1:]]
    if style == "small":
        rows = [f[k : k + 8] for k in range(0, len(f), 8)] or [[]]
        heads = [name] + ["+C" if k % 2 else "" for k in range(1, len(rows))]
        return [(f"{h:<8}" + "".join(f"{v:>8}" for v in r)).rstrip() for h, r in zip(heads, rows)]
    rows = [f[k : k + 4] for k in range(0, len(f), 4)] or [[]]
    heads = [name + "*"] + ["*"] * (len(rows) - 1)
    return [(f"{h:<8}" + "".join(f"{v:>16}" for v in r)).rstrip() for h, r in zip(heads, rows)]


# ---- the test frame: every supported card -------------------------------------------------------------

WT = 0.5  # PARAM,WTMASS: the deck's masses are weights x 2
PBARL = {  # pid: (shape, dims)
    3: ("I", [0.3, 0.15, 0.15, 0.01, 0.02, 0.02]),
    4: ("BOX", [0.2, 0.3, 0.01, 0.015]),
    5: ("TUBE", [0.05, 0.04]),
    6: ("CHAN", [0.1, 0.2, 0.008, 0.012]),
    7: ("T", [0.15, 0.2, 0.015, 0.01]),
    9: ("H", [0.1, 0.02, 0.2, 0.01]),
    10: ("BAR", [0.1, 0.2]),
    11: ("ROD", [0.03]),
}


def closed_form(shape, d):
    """`(A, I1, I2, J)` from textbook formulas (Roark Table 10.7; parallel axes), independent of the reader's."""
    if shape == "ROD":
        r = d[0]
        return math.pi * r**2, math.pi * r**4 / 4, math.pi * r**4 / 4, math.pi * r**4 / 2
    if shape == "TUBE":
        ro, ri = d
        return math.pi * (ro**2 - ri**2), math.pi * (ro**4 - ri**4) / 4, math.pi * (ro**4 - ri**4) / 4, \
            math.pi * (ro**4 - ri**4) / 2
    if shape == "BAR":
        b, h = d
        return b * h, b * h**3 / 12, h * b**3 / 12, h * b**3 * (1 / 3 - 0.21 * b / h * (1 - b**4 / (12 * h**4)))
    if shape == "BOX":
        b, h, t1, t2 = d
        A = b * h - (b - 2 * t2) * (h - 2 * t1)
        J = 2 * t1 * t2 * (b - t2) ** 2 * (h - t1) ** 2 / (b * t2 + h * t1 - t2**2 - t1**2)
        return A, (b * h**3 - (b - 2 * t2) * (h - 2 * t1) ** 3) / 12, (h * b**3 - (h - 2 * t1) * (b - 2 * t2) ** 3) / 12, J
    if shape == "I":  # symmetric I (a = b, ta = tb = t)
        h, b, _, tw, t, _ = d
        A = 2 * b * t + (h - 2 * t) * tw
        return A, (b * h**3 - (b - tw) * (h - 2 * t) ** 3) / 12, 2 * t * b**3 / 12 + (h - 2 * t) * tw**3 / 12, \
            (2 * b * t**3 + (h - t) * tw**3) / 3
    if shape == "CHAN":
        b, h, tw, tf = d
        A = 2 * b * tf + (h - 2 * tf) * tw
        zc = (2 * b * tf * b / 2 + (h - 2 * tf) * tw * tw / 2) / A
        I2 = 2 * (tf * b**3 / 12 + b * tf * (b / 2 - zc) ** 2) + (h - 2 * tf) * tw**3 / 12 + (h - 2 * tf) * tw * (tw / 2 - zc) ** 2
        return A, (b * h**3 - (b - tw) * (h - 2 * tf) ** 3) / 12, I2, (2 * (b - tw / 2) * tf**3 + (h - tf) * tw**3) / 3
    if shape == "T":
        b, h, tf, tw = d
        hw = h - tf
        A = b * tf + hw * tw
        yc = (b * tf * (h - tf / 2) + hw * tw * hw / 2) / A
        I1 = b * tf**3 / 12 + b * tf * (h - tf / 2 - yc) ** 2 + tw * hw**3 / 12 + hw * tw * (hw / 2 - yc) ** 2
        return A, I1, tf * b**3 / 12 + hw * tw**3 / 12, (b * tf**3 + (h - tf / 2) * tw**3) / 3
    if shape == "H":
        w, t2, hf, tw = d
        tf = t2 / 2
        A = 2 * hf * tf + w * tw
        return A, 2 * tf * hf**3 / 12 + w * tw**3 / 12, 2 * (hf * tf**3 / 12 + hf * tf * ((w + tf) / 2) ** 2) \
            + tw * w**3 / 12, (2 * hf * tf**3 + (w + tf) * tw**3) / 3
    raise KeyError(shape)


# elements: eid, card, pid, ga, gb, orientation (("X", v) in CD of GA / ("B", v) basic / ("G0", g)), pa, pb
ELEMENTS = [
    (11, "CBAR", 1, 1, 2, ("X", (1.0, 0.0, 0.0)), "", ""),
    (12, "CBEAM", 2, 4, 3, ("X", (0.0, 1.0, 0.0)), "", ""),
    (13, "CBAR", 3, 6, 5, ("X", (1.0, 0.0, 0.0)), "", ""),
    (14, "CBAR", 4, 8, 7, ("X", (1.0, 0.0, 0.0)), "", ""),  # X in the cylindrical CD of grid 8: basic +y there
    (15, "CBAR", 5, 2, 9, ("G0", 7), "", ""),
    (16, "CBAR", 5, 9, 3, ("G0", 7), "", ""),
    (17, "CBEAM", 2, 3, 5, ("X", (0.0, 0.0, 1.0)), "", "56"),
    (18, "CBAR", 6, 5, 7, ("B", (0.0, 0.0, 1.0)), "", ""),
    (19, "CBAR", 7, 7, 2, ("X", (0.0, 0.0, 1.0)), "4", ""),
    (22, "CBAR", 9, 1, 9, ("X", (0.0, 1.0, 0.0)), "", ""),
    (23, "CBAR", 10, 4, 9, ("X", (0.0, 1.0, 0.0)), "", ""),
    (24, "CBAR", 11, 6, 7, ("X", (0.0, 1.0, 0.0)), "", ""),
]
XYZ = {1: (0.0, 0.0, 0.0), 2: (0.0, 0.0, 3.0), 3: (4.0, 0.0, 3.0), 4: (4.0, 0.0, 0.0), 5: (4.0, 3.0, 3.0),
       6: (4.0, 3.0, 0.0), 7: (0.0, 3.0, 3.0), 8: (0.0, 3.0, 0.0), 9: (2.0, 0.0, 3.0), 20: (2.0, 1.5, 3.0),
       30: (9.0, 9.0, 9.0)}


def frame_cards(coupmass=True):
    """The test frame's bulk data as `(name, fields)`; grids in rotated, cylindrical and spherical systems."""
    c = [("PARAM", ["WTMASS", WT])]
    if coupmass:
        c.append(("PARAM", ["COUPMASS", 1]))
    c += [
        # CID 1: rotated 90 deg about z, origin (4, 0, 0): local x = basic y
        ("CORD2R", [1, 0, 4.0, 0.0, 0.0, 4.0, 0.0, 1.0, 4.0, 1.0, 0.0]),
        ("CORD2C", [2, 0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 1.0, 0.0, 0.0]),
        ("CORD2S", [3, 0, 2.0, -3.0, 3.0, 2.0, -3.0, 4.0, 3.0, -3.0, 3.0]),
        ("CORD1R", [4, 1, 2, 4]),  # the basic system, through grids
        ("GRID", [1, None, 0.0, 0.0, 0.0, None, "123456"]),  # PS
        ("GRID", [2, None, 0.0, 0.0, 3.0]),
        ("GRID", [3, 4, 4.0, 0.0, 3.0]),
        ("GRID", [4, None, 4.0, 0.0, 0.0]),
        ("GRID", [5, 1, 3.0, 0.0, 3.0]),
        ("GRID", [6, 1, 3.0, 0.0, 0.0]),
        ("GRID", [7, 2, 3.0, 90.0, 3.0]),
        ("GRID", [8, None, 0.0, 3.0, 0.0, 2]),  # displacements in the cylindrical system
        ("GRID", [9, 3, 3.0, 90.0, 90.0]),
        ("GRID", [20, None, 2.0, 1.5, 3.0]),
        ("GRID", [30, None, 9.0, 9.0, 9.0]),  # used by nothing: dropped
        ("MAT1", [1, "2.1+11", None, 0.3, 15700.0]),
        ("MAT1", [2, 7.0e10, 2.6e10, None, 5400.0]),
        ("PBAR", [1, 1, "2.-3", "3.-6", "2.-6", "4.-6", 2.0]),
        ("PBEAM", [2, 2, "3.-3", "5.-6", "4.-6", 0.0, "6.-6"]),
        ("PROD", [8, 1, "5.-4", 0.0]),
        ("PELAS", [60, 2.0e5]),
    ]
    for pid, (shape, dims) in PBARL.items():
        c.append(("PBARL", [pid, 1 if pid != 5 else 2, None, shape, None, None, None, None, *dims]))
    for eid, card, pid, ga, gb, (how, vec), pa, pb in ELEMENTS:
        orient = [vec, None, None, None] if how == "G0" else [*vec, "BGG" if how == "B" else None]
        tail = [pa or None, pb or None] if pa or pb else []
        c.append((card, [eid, pid, ga, gb, *orient, *tail]))
    c += [
        ("CROD", [20, 8, 1, 3]),
        ("CONROD", [21, 4, 5, 2, "4.-4", 0.0]),
        ("RBE2", [30, 20, "126", 2, 3, 5, 7]),
        ("CONM2", [40, 20, 0, 1000.0, None, None, None, None, 0.0, 0.0, 0.0, 0.0, 0.0, 160.0]),
        ("CONM2", [41, 9, 0, 40.0, 0.0, 0.0, 0.25, None, 2.0, 0.0, 4.0, 0.0, 0.0, 6.0]),
        ("CONM2", [42, 9, -1, 20.0, 2.0, 0.5, 3.0]),
        ("CONM2", [43, 9, 1, 10.0, None, None, None, None, 2.0, 0.0, 4.0, 0.0, 0.0, 6.0]),
        ("CELAS2", [50, 1.0e6, 9, 3]),
        ("CELAS1", [51, 60, 2, 5]),
        ("SPCADD", [100, 1, 2]),
        ("SPC", [1, 4, "123456", 0.0, 8, "123456", 0.0]),
        ("SPC1", [1, "123456", 6]),
        ("SPC1", [2, "345", 20]),
        ("EIGRL", [1, None, None, 10]),
    ]
    return c


def deck_text(cards, style, case_control=True, extra=()):
    lines = ["SOL 103", "CEND", "SPC = 100", "METHOD = 1", "BEGIN BULK"] if case_control else []
    lines.append("$ the test frame")
    for name, fields in cards:
        lines += card_lines(name, fields, style)
    lines += list(extra)
    lines.append("ENDDATA")
    return "\n".join(lines) + "\n"


def twin_model(coupmass=True):
    """The model file the test frame means, written from the cards by hand."""
    E1, nu1, rho1 = 2.1e11, 0.3, 15700.0 * WT
    E2, G2, rho2 = 7.0e10, 2.6e10, 5400.0 * WT
    rot0 = {"Ip": 0.0, "Iy_rot": 0.0, "Iz_rot": 0.0}

    def sec(A, I1, I2, J, K=None):
        Ay = A * (K if K else RIGID_SHEAR)
        return {"A": A, "Iy": I2, "Iz": I1, "J": J, **rot0, "Ay": Ay, "Az": Ay}

    sections = {"P1": sec(2e-3, 3e-6, 2e-6, 4e-6), "P2": sec(3e-3, 5e-6, 4e-6, 6e-6, K=1.0),
                "P8": {"A": 5e-4, "Iy": 0.0, "Iz": 0.0, "J": 0.0, **rot0, "Ay": 5e-4, "Az": 5e-4},
                "CONROD21": {"A": 4e-4, "Iy": 0.0, "Iz": 0.0, "J": 0.0, **rot0, "Ay": 4e-4, "Az": 4e-4}}
    for pid, (shape, dims) in PBARL.items():
        sections[f"P{pid}"] = sec(*closed_form(shape, dims))
    materials = {"MAT1": {"E": E1, "G": E1 / (2 * (1 + nu1)), "rho": rho1},
                 "MAT1_P1": {"E": E1, "G": E1 / (2 * (1 + nu1)), "rho": rho1 + 2.0 * WT / 2e-3},
                 "MAT2": {"E": E2, "G": G2, "rho": rho2}}
    mat_of = {1: "MAT1_P1", 2: "MAT2", 5: "MAT2"}
    cyl_y = [0.0, 1.0, 0.0]  # X = (1, 0, 0) in the cylindrical CD of grid 8 at (0, 3, 0)
    v = {11: [1.0, 0, 0], 12: [0, 1.0, 0], 13: [1.0, 0, 0], 14: cyl_y, 15: [0, 3.0, 0], 16: [-2.0, 3.0, 0],
         17: [0, 0, 1.0], 18: [0, 0, 1.0], 19: [0, 0, 1.0], 22: [0, 1.0, 0], 23: [0, 1.0, 0], 24: [0, 1.0, 0]}
    elements = [[e, a, b, mat_of.get(pid, "MAT1"), f"P{pid}", v[e]] for e, _, pid, a, b, _, _, _ in ELEMENTS]
    elements += [[20, 1, 3, "MAT1", "P8"], [21, 4, 5, "MAT2", "CONROD21"]]
    nodes = [[n, *map(float, x)] for n, x in XYZ.items() if n != 30]
    nodes += [[31, 2.0, 0.0, 3.25], [32, 2.0, 0.5, 3.0]]  # the offset CONM2s' points (ids above the deck's)
    subdomains = {}
    for e, _, pid, *_ in ELEMENTS:
        subdomains.setdefault(f"PID{pid}", []).append(e)
    subdomains["PID8"] = [20]
    return {
        "format": "jaxupdate.model/1", "name": "twin", "kind": "frame3d",
        "mass": "consistent" if coupmass else "lumped", "beam": "timoshenko",
        "materials": materials, "sections": sections, "nodes": nodes, "elements": elements,
        "supports": [[1, ALL6], [4, ALL6], [8, ALL6], [6, ALL6], [20, "uz rx ry"]],
        "springs": [[9, "uz", 1.0e6], [2, "ry", 2.0e5]],
        "point_masses": [[20, 1000.0 * WT, [0.0, 0.0, 160.0 * WT]], [31, 40.0 * WT, [2.0 * WT, 4.0 * WT, 6.0 * WT]],
                         [32, 20.0 * WT], [9, 10.0 * WT, [4.0 * WT, 2.0 * WT, 6.0 * WT]]],
        "releases": [[17, "j", "ry rz"], [19, "i", "rx"]],
        "rigid_links": [[20, [2, 3, 5, 7], "ux uy rz"], [9, [31], ALL6], [9, [32], ALL6]],
        "subdomains": subdomains,
    }


def frequencies(path, n=12):
    return modal_analysis(load_model(path, params=[]).affine, count=n).elastic_frequencies_hz


@pytest.fixture(scope="module")
def twins(tmp_path_factory):
    d = tmp_path_factory.mktemp("twins")
    out = {}
    for coupled in (True, False):
        toml = d / f"twin_{coupled}.toml"
        toml.write_text(tomli_w.dumps(twin_model(coupled)))
        out[coupled] = frequencies(toml)
    return out


@pytest.mark.parametrize("style", ["small", "large", "free"])
def test_deck_and_model_file_give_the_same_frequencies(tmp_path, twins, style):
    deck = tmp_path / "frame.bdf"
    deck.write_text(deck_text(frame_cards(), style))
    with pytest.warns(UserWarning, match="GRID"):  # the unused grid 30 is said to be dropped
        f = frequencies(deck)
    np.testing.assert_allclose(f, twins[True], rtol=1e-10)


def test_lumped_by_default_bulk_only_include_and_shorthand(tmp_path, twins):
    # no case control (the deck's only SPC set applies), no COUPMASS (Nastran's default: lumped),
    # the grids in an INCLUDEd file
    cards = frame_cards(coupmass=False)
    grids = [c for c in cards if c[0] == "GRID"]
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "grids.dat").write_text("\n".join(l for c in grids for l in card_lines(*c, "large")) + "\n")
    text = deck_text([c for c in cards if c[0] != "GRID"], "free", case_control=False,
                     extra=["INCLUDE 'sub/grids.dat'"])
    deck = tmp_path / "frame.dat"
    deck.write_text(text)
    with pytest.warns(UserWarning):
        np.testing.assert_allclose(frequencies(deck), twins[False], rtol=1e-10)


def test_nastran_reals():
    for text, value in [("1.-3", 1e-3), ("7.85-9", 7.85e-9), ("2.+5", 2e5), ("-1.5D-3", -1.5e-3), (".5", 0.5),
                        ("5.", 5.0), ("1.5E+3", 1500.0), ("-.25+1", -2.5), ("3", 3.0)]:
        assert nastran_real(text) == value, text
    assert nastran_real("abc") is None


@pytest.mark.parametrize("pid", list(PBARL))
def test_pbarl_sections_against_closed_forms(pid):
    shape, dims = PBARL[pid]
    got = pbarl_constants(None, shape, dims, pid)
    np.testing.assert_allclose(got, closed_form(shape, dims), rtol=1e-13)


def test_pbarl_closed_forms_are_the_textbook_ones():
    # independent spot values: a 0.1 x 0.2 bar (J by Roark's series, 0.2 x 0.1^3 x 0.2296...), a thin box
    A, I1, I2, J = closed_form("BAR", [0.1, 0.2])
    assert (A, I1, I2) == pytest.approx((0.02, 0.1 * 0.2**3 / 12, 0.2 * 0.1**3 / 12), rel=1e-15)
    assert J == pytest.approx(0.229 * 0.2 * 0.1**3, rel=2e-3)  # Roark: beta = 0.229 for a/b = 2
    A, I1, I2, J = closed_form("TUBE", [0.05, 0.04])
    assert J == pytest.approx(I1 + I2, rel=1e-15)  # a circle's J is its polar moment


# ---- refusals ----------------------------------------------------------------------------------------

BASE = [
    ("GRID", [1, None, 0.0, 0.0, 0.0]), ("GRID", [2, None, 1.0, 0.0, 0.0]), ("GRID", [3, None, 2.0, 0.0, 0.0]),
    ("MAT1", [1, 2.1e11, None, 0.3, 7850.0]), ("PBAR", [1, 1, 1e-3, 2e-7, 1e-7, 3e-7]),
    ("CBAR", [11, 1, 1, 2, 0.0, 1.0, 0.0]), ("SPC1", [1, "123456", 1]),
]


def with_card(card, drop=None):
    return [c for c in BASE if c[0] != drop] + ([card] if card else [])


BAD = {
    "unsupported card": (with_card(("CQUAD4", [99, 1, 1, 2, 3, 1])), "CQUAD4 99", "not supported"),
    "RBE3": (with_card(("RBE3", [98, None, 2, "123", 1.0, "123", 1, 3])), "RBE3 98", "not supported"),
    "dangling grid": (with_card(("CBAR", [12, 1, 2, 7, 0.0, 1.0, 0.0])), "CBAR 12", "GB 7 is not a defined GRID"),
    "missing property": (with_card(("CBAR", [12, 5, 2, 3, 0.0, 1.0, 0.0])), "CBAR 12", "property 5 is not defined"),
    "missing material": (with_card(("PBAR", [1, 4, 1e-3, 2e-7, 1e-7, 3e-7]), drop="PBAR") +
                         [("CBAR", [12, 1, 2, 3, 0.0, 1.0, 0.0])], "CBAR 11", "material 4"),
    "zero length": (with_card(("CBAR", [12, 1, 2, 2, 0.0, 1.0, 0.0])), "CBAR 12", "zero length"),
    "duplicate id": (with_card(("CBAR", [11, 1, 2, 3, 0.0, 1.0, 0.0])), "CBAR 11", "duplicate element id 11"),
    "tapered PBEAM": (with_card(("CBEAM", [12, 2, 2, 3, 0.0, 1.0, 0.0])) +
                      [("PBEAM", [2, 1, 1e-3, 2e-7, 1e-7, 0.0, 3e-7, 0.0, "YESA", 1.0, 2e-3])],
                      "PBEAM 2", "tapered"),
    "spring across components": (with_card(("CELAS2", [60, 1e5, 2, 1, 3, 2])), "CELAS2 60", "same component"),
    "CBUSH apart": (with_card(("CBUSH", [61, 7, 1, 2, None, None, None, 0])) + [("PBUSH", [7, "K", 1e5])],
                    "CBUSH 61", "not coincident"),
    "CBUSH element axes": (with_card(("CBUSH", [61, 7, 2, None, 0.0, 1.0, 0.0])) + [("PBUSH", [7, "K", 1e5])],
                           "CBUSH 61", "CID = 0"),
    "PBUSH damping": (with_card(("CBUSH", [61, 7, 2, None, None, None, None, 0])) +
                      [("PBUSH", [7, "K", 1e5, None, None, None, None, None, None, "B", 3.0])], "PBUSH 7", "damping"),
    "bar offset": (with_card(("CBAR", [12, 1, 2, 3, 0.0, 1.0, 0.0, None, None, None, 0.1])), "CBAR 12", "offsets"),
    "no orientation": (with_card(("CBAR", [12, 1, 2, 3])), "CBAR 12", "no orientation"),
    "angle section": (with_card(("PBARL", [1, 1, None, "L", None, None, None, None, 0.1, 0.1, 0.01, 0.01]),
                                drop="PBAR"), "PBARL 1", "principal axes"),
    "products of inertia": (with_card(("CONM2", [70, 3, 0, 5.0, None, None, None, None, 1.0, 0.2, 1.0])) +
                            [("CBAR", [12, 1, 2, 3, 0.0, 1.0, 0.0])], "CONM2 70", "products of inertia"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_decks_are_refused_with_card_id_and_line(tmp_path, case):
    cards, label, words = BAD[case]
    deck = tmp_path / "bad.bdf"
    deck.write_text(deck_text(cards, "small", case_control=False))
    lines = deck.read_text().splitlines()
    with pytest.raises(InputError) as info:
        load_model(deck, params=[])
    err = info.value
    assert "\n" not in str(err) and words in err.message and err.field == label, str(err)
    file, line = err.source.rsplit(":", 1)
    assert file == str(deck) and lines[int(line) - 1].startswith(label.split()[0]), (str(err), lines)


def test_a_mechanism_exits_3_naming_a_dof(tmp_path, capsys):
    # a hinge (PA = 56) at the root of the second half of a cantilever
    from jaxupdate.cli._main import main

    cards = with_card(("CBAR", [12, 1, 2, 3, 0.0, 1.0, 0.0, None, "56"]))
    deck = tmp_path / "hinge.bdf"
    deck.write_text(deck_text(cards, "small", case_control=False))
    assert main(["modes", str(deck)]) == 3
    err = capsys.readouterr().err
    assert "hinge.bdf" in err and "mechanism" in err and "DOF 3:" in err and err.count("\n") == 1


def test_mechanism_is_named_by_its_grid(tmp_path):
    # a free end of two collinear rods: the node has no stiffness across them
    cards = with_card(("CROD", [12, 8, 2, 3])) + [("PROD", [8, 1, 1e-4, 0.0])]
    cards = [c for c in cards if c[0] != "CBAR"] + [("CROD", [11, 8, 1, 2])]
    deck = tmp_path / "mech.bdf"
    deck.write_text(deck_text(cards, "small", case_control=False))
    with pytest.raises(InputError, match="no stiffness") as info, pytest.warns(UserWarning, match="AUTOSPC"):
        load_model(deck, params=[])
    assert info.value.field.startswith("GRID ") and info.value.source.startswith(str(deck) + ":")


def test_ignore_cards_drops_knowingly_and_says_so(tmp_path):
    deck = tmp_path / "shells.bdf"
    deck.write_text(deck_text(with_card(("CQUAD4", [99, 1, 1, 2, 3, 1])), "small", case_control=False))
    with pytest.warns(UserWarning, match="dropped by --ignore-cards: 1 CQUAD4"):
        model = load_model(deck, params=[], ignore_cards=("CQUAD4",))
    assert model.affine.n_dof == 6


def test_parse_keeps_lines_and_styles(tmp_path):
    deck = tmp_path / "d.nas"
    deck.write_text(deck_text(frame_cards(), "large"))
    parsed = parse_deck(deck)
    assert {c.style for c in parsed.cards} == {"large"}
    assert all(len(c.fields) % 8 == 0 for c in parsed.cards)
    spec = read_deck(deck).spec
    assert spec.kind == "frame3d" and "PID3" in spec.subdomains


# ---- the updated deck ---------------------------------------------------------------------------------

CHANGES = {"PID3.EIy": -0.2, "PID2.EIz": 0.15, "PID2.EA": -0.1, "PID1.rhoA": 0.12, "PID1.GJ": -0.3,
           "PID8.A": -0.25, "PID5.rhoA": 0.05, "mass.9": 7.5, "mass.31": 3.0, "spring.20.ux": 4.0e6}


@pytest.fixture(scope="module")
def updated(tmp_path_factory):
    from jaxupdate.io._nastran_write import updated_deck_text

    d = tmp_path_factory.mktemp("updated")
    deck = d / "frame.bdf"
    deck.write_text(deck_text(frame_cards(), "small"))
    names, values = list(CHANGES), np.array(list(CHANGES.values()))
    with pytest.warns(UserWarning):
        model = load_model(deck, params=names)
    expected = modal_analysis(model.affine, values, count=12).elastic_frequencies_hz
    text = updated_deck_text(read_deck(deck), names, values)
    out = d / "frame_updated.bdf"
    out.write_text(text)
    return deck, out, expected


def test_updated_deck_reproduces_the_updated_model(updated):
    _, out, expected = updated
    with pytest.warns(UserWarning):
        f = frequencies(out)
    np.testing.assert_allclose(f, expected, rtol=1e-9)


def test_updated_deck_keeps_every_other_line_byte_for_byte(updated):
    deck, out, _ = updated
    old = deck.read_bytes().split(b"\n")
    new = out.read_bytes().split(b"\n")
    start = new.index(b"$ jaxupdate update: the cards below carry the identified changes") - 1
    block, tail = new[start:-2], new[-2:]
    assert new[:start] != old[:-2] and len(new[:start]) == len(old) - 2 and tail == old[-2:]  # ENDDATA, ""
    changed = [k for k, (a, b) in enumerate(zip(old, new[:start])) if a != b]
    parsed = parse_deck(deck)
    firsts = {c.line - 1: c for c in parsed.cards}
    moved = {e for name in CHANGES if name.startswith("PID") for e in read_deck(deck).spec.subdomains[name.split(".")[0]]}
    assert {int(firsts[k].field(0)) for k in changed} == moved
    for k in changed:  # only the PID field (columns 17-24) differs
        assert old[k][:16] == new[k][:16] and old[k][24:] == new[k][24:]
    text = b"\n".join(block).decode()
    assert "E*I2 -20 %" in text and "CELAS2" in text and "CONM2" in text and "$ identified mass at node 31" in text


def test_updated_deck_of_a_deck_with_includes_stands_alone(tmp_path):
    from jaxupdate.io._nastran_write import updated_deck_text

    cards = frame_cards()
    bars = [c for c in cards if c[0] in ("CBAR", "CBEAM")]
    (tmp_path / "bars.bdf").write_text("$ the bars\n" + "\n".join(l for c in bars for l in card_lines(*c, "small")) + "\n")
    deck = tmp_path / "main.bdf"
    deck.write_text(deck_text([c for c in cards if c not in bars], "large", extra=["INCLUDE 'bars.bdf'"]))
    names, values = ["PID5.EIz", "PID2.rhoA"], np.array([0.2, -0.1])
    with pytest.warns(UserWarning):
        expected = modal_analysis(load_model(deck, params=names).affine, values, count=8).elastic_frequencies_hz
    out = tmp_path / "sub" / "updated.bdf"
    out.parent.mkdir()  # elsewhere: the INCLUDE could not be found from there, the inlined lines are
    out.write_text(updated_deck_text(read_deck(deck), names, values))
    text = out.read_text()
    assert "INCLUDE 'bars.bdf'" not in text.replace("(was: INCLUDE 'bars.bdf')", "") and "$ the bars" in text
    with pytest.warns(UserWarning):
        np.testing.assert_allclose(frequencies(out, 8), expected, rtol=1e-9)


def test_nastran_large_field_reals():
    from jaxupdate.io._bulk import real16

    rng = np.random.default_rng(0)
    for x in np.concatenate([rng.standard_normal(200) * 10.0 ** rng.integers(-12, 12, 200), [1.0, -2.5e11, 7.85e-9]]):
        text = real16(x)
        assert len(text) <= 15 and ("." in text) and nastran_real(text) == pytest.approx(x, rel=5e-10), (x, text)


# ---- the command line ---------------------------------------------------------------------------------


def test_convert_both_ways(tmp_path, twins, capsys):
    from jaxupdate.cli._main import main

    deck = tmp_path / "frame.bdf"
    deck.write_text(deck_text(frame_cards(), "free"))
    assert main(["--quiet", "convert", str(deck), str(tmp_path / "frame.toml")]) == 0
    np.testing.assert_allclose(frequencies(tmp_path / "frame.toml"), twins[True], rtol=1e-10)
    assert main(["--quiet", "convert", str(tmp_path / "frame.toml"), str(tmp_path / "again.nas")]) == 0
    np.testing.assert_allclose(frequencies(tmp_path / "again.nas"), twins[True], rtol=1e-9)
    assert main(["convert", str(deck), str(deck)]) == 2  # never over an input
    bad = tmp_path / "bad.bdf"
    bad.write_text(deck_text(with_card(("CQUAD4", [99, 1, 1, 2, 3, 1])), "small", case_control=False))
    assert main(["convert", str(bad), str(tmp_path / "bad.toml")]) == 2
    err = capsys.readouterr().err
    assert "bad.bdf:" in err and "CQUAD4 99" in err and not (tmp_path / "bad.toml").exists()
    assert main(["convert", str(bad), str(tmp_path / "bad.toml"), "--ignore-cards", "cquad4"]) == 0
    assert "dropped by --ignore-cards: 1 CQUAD4" in capsys.readouterr().err


def _deck_measured(model, name, value, sensors, seed, n_modes=8):
    from jaxupdate.data._measured import MeasuredModes
    from jaxupdate.examples.garteur import add_noise

    modes = modal_analysis(model.affine, np.array([value if n == name else 0.0 for n in model.affine.param_names]),
                           count=n_modes)
    rows = [model.affine.dof_index(f"{n}:{d}") for n, d in sensors]
    f, z = add_noise(modes.elastic_frequencies_hz, modes.elastic_shapes[rows], 0.2, 2.0, np.random.default_rng(seed))
    return MeasuredModes(sensors=tuple(sensors), frequencies_hz=f, shapes=z, frequency_pct=0.1, shape_pct=2.0,
                         source="deck (simulated)")


@pytest.fixture(scope="module")
def tower_deck(tmp_path_factory):
    from jaxupdate.examples.tower import tower_nominal, tower_sensors
    from jaxupdate.io._nastran_deck import write_spec_deck

    path = tmp_path_factory.mktemp("tower") / "tower.bdf"
    groups = write_spec_deck(tower_nominal(n_storeys=2), path)
    return path, groups, tower_sensors(n_storeys=2)


HIDDEN = {  # the 3-D issue's hidden-effect cases (tests/test_hidden3d.py), on the tower written as a deck
    "brace weakened": ("X12/brace", "EA", -0.5, ("EA", "EI", "GJ", "rhoA", "mass", "spring"), 0),
    "one column axis": ("C13/column", "EIy", -0.4, ("EA", "EIy", "EIz", "GJ", "rhoA", "mass", "spring"), 1),
    "unmodelled floor mass": (None, "mass.209", 1500.0, ("EA", "EI", "GJ", "rhoA", "mass", "spring"), 2),
}


@pytest.mark.slow
@pytest.mark.parametrize("case", list(HIDDEN))
def test_hidden_effect_in_a_deck_is_named_first(tower_deck, case):
    # The deck is the user's model: the truth is it with the hidden change, 8 translational channels,
    # +-0.2 % eigenvalue and +-2 % shape noise. (With the tower model file as the truth, whose sections
    # carry rotary inertia that a deck does not, the column-axis case names the neighbouring column C12
    # for C13: a model-form error of that size is not covered here.)
    from jaxupdate.updating._localization import localize

    path, groups, sensors = tower_deck
    group, kind, value, kinds, seed = HIDDEN[case]
    name = kind if group is None else f"PID{groups[group]}.{kind}"
    model = load_model(path, kinds=kinds)
    measured = _deck_measured(model, name, value, sensors, seed)
    result = localize(model, measured)
    assert result.selected and result.selected[0] == name, (case, result.selected)
    if case == "brace weakened":  # the deck's model file (convert) localizes alike
        from jaxupdate.io._model_file import write_model_file

        toml = path.with_name("tower_from_deck.toml")
        write_model_file(read_deck(path).spec, toml)
        again = localize(load_model(toml, kinds=kinds), measured)
        assert again.selected == result.selected
        np.testing.assert_allclose(again.values, result.values, rtol=1e-8)


@pytest.mark.slow
def test_update_on_a_deck_writes_the_updated_deck(tower_deck, tmp_path, capsys):
    from jaxupdate.cli._main import main
    from jaxupdate.io import write_modes_json

    path, groups, sensors = tower_deck
    name = f"PID{groups['C13/column']}.EA"
    model = load_model(path, params=[name])
    write_modes_json(_deck_measured(model, name, -0.3, sensors, 3), tmp_path / "m.json")
    out = tmp_path / "tower_updated.bdf"
    args = ["--quiet", "update", str(path), str(tmp_path / "m.json"), "--out", str(out), "--params", "EA",
            "--select", "all", "--json", str(tmp_path / "u.json")]
    assert main(args) == 0, capsys.readouterr().err
    import json

    got = json.loads((tmp_path / "u.json").read_text())
    assert got["model_notes"] == []  # nothing dropped, nothing done on its own
    p = np.array([s["value"] for s in got["selected"]])
    names = [s["name"] for s in got["selected"]]
    expected = modal_analysis(load_model(path, params=names).affine, p, count=8).elastic_frequencies_hz
    np.testing.assert_allclose(frequencies(out, 8), expected, rtol=1e-9)


def test_units_of_a_deck(tmp_path):
    # the same cantilever in N, mm, tonne: refused as SI (E looks like MPa), read with the comment
    cards = [("GRID", [1, None, 0.0, 0.0, 0.0]), ("GRID", [2, None, 1000.0, 0.0, 0.0]),
             ("MAT1", [1, 2.1e5, None, 0.3, 7.85e-9]), ("PBAR", [1, 1, 1e3, 2e5, 1e5, 3e5]),
             ("CBAR", [11, 1, 1, 2, 0.0, 1.0, 0.0]), ("SPC1", [1, "123456", 1])]
    si = [(n, f) for n, f in BASE if n != "CBAR"] + [("CBAR", [11, 1, 1, 2, 0.0, 1.0, 0.0])]
    deck = tmp_path / "mm.bdf"
    deck.write_text(deck_text(cards, "small", case_control=False))
    with pytest.raises(InputError, match="units = N-mm-t") as info:
        load_model(deck, params=[])
    assert info.value.field == "MAT1 1"
    deck.write_text("$ jaxupdate: units = N-mm-t\n" + deck_text(cards, "small", case_control=False))
    ref = tmp_path / "si.bdf"
    ref.write_text(deck_text(si, "small", case_control=False))
    with pytest.warns(UserWarning):  # grid 3 of the SI deck is dropped
        np.testing.assert_allclose(frequencies(deck, 6), frequencies(ref, 6), rtol=1e-12)
    assert read_deck(deck).spec.units == "N-mm-t"
    from jaxupdate.io._model_file import write_model_file

    toml = tmp_path / "mm.toml"  # a frame3d model file in N-mm-t (the contract's units, kept by convert)
    write_model_file(read_deck(deck).spec, toml)
    assert 'units = "N-mm-t"' in toml.read_text()
    np.testing.assert_allclose(frequencies(toml, 6), frequencies(deck, 6), rtol=1e-12)


# ---- pyNastran as an independent reference (optional) -------------------------------------------------

PYNASTRAN_PYTHON = os.environ.get("JAXUPDATE_PYNASTRAN_PYTHON", "/tmp/pynas/bin/python")
PYNASTRAN_SCRIPT = r'''
import json, sys
from pyNastran.bdf.bdf import BDF
from pyNastran.bdf.mesh_utils.mass_properties import mass_properties
m = BDF(debug=None)
m.read_bdf(sys.argv[1], xref=True)
out = {"xyz": {n: node.get_position().tolist() for n, node in m.nodes.items()}, "props": {}}
for pid, p in m.properties.items():
    d = {}
    for key, fn in (("A", "Area"), ("I1", "I11"), ("I2", "I22"), ("J", "J")):
        try:
            v = getattr(p, fn)()
        except Exception:
            v = None
        d[key] = None if v is None else float(v)
    out["props"][pid] = d
mass, cg, _ = mass_properties(m)
out["mass"], out["cg"] = float(mass), [float(c) for c in cg]
json.dump(out, sys.stdout)
'''


@pytest.mark.skipif(not os.path.exists(PYNASTRAN_PYTHON),
                    reason=f"no pyNastran environment at {PYNASTRAN_PYTHON} (make one with `python3.11 -m venv "
                    "/tmp/pynas && /tmp/pynas/bin/pip install 'numpy<2' pyNastran==1.4.1`, or set "
                    "JAXUPDATE_PYNASTRAN_PYTHON); pyNastran 1.4.1 needs numpy < 2 and cannot live beside JAX")
@pytest.mark.parametrize("style", ["small", "large", "free", "updated"])
def test_against_pynastran(tmp_path, updated, style):
    # pyNastran reads the same deck: grid positions through the coordinate systems, PBARL areas and the
    # inertias it computes (BAR, BOX, TUBE, ROD), the total mass and centre of gravity (WTMASS, NSM,
    # offset CONM2s included); and the updated deck, whose new large-field cards it must parse alike
    import json
    import subprocess

    deck = tmp_path / "frame.bdf"
    if style == "updated":
        deck = updated[1]
    else:
        deck.write_text(deck_text(frame_cards(), style))
    run = subprocess.run([PYNASTRAN_PYTHON, "-c", PYNASTRAN_SCRIPT, str(deck)], capture_output=True, text=True,
                         timeout=120, check=False)
    assert run.returncode == 0, run.stderr[-2000:]
    ref = json.loads(run.stdout)
    spec = read_deck(deck).spec
    for nid, *xyz in spec.nodes:
        if str(nid) in ref["xyz"]:
            np.testing.assert_allclose(xyz, ref["xyz"][str(nid)], rtol=0, atol=1e-12)
    for _, _, _, _, name, _ in spec.elements:
        if name.startswith("P") and name[1:] in ref["props"] and ref["props"][name[1:]]["I1"] is not None:
            sec, got = spec.sections[name], ref["props"][name[1:]]
            assert (sec["A"], sec["Iz"], sec["Iy"]) == pytest.approx((got["A"], got["I1"], got["I2"]), rel=1e-12)
    for pid, (shape, _) in PBARL.items():
        if f"P{pid}" not in spec.sections:
            continue
        sec, got = spec.sections[f"P{pid}"], ref["props"][str(pid)]
        assert sec["A"] == pytest.approx(got["A"], rel=1e-12)
        if shape in ("BAR", "BOX", "TUBE", "ROD"):
            assert (sec["Iz"], sec["Iy"]) == pytest.approx((got["I1"], got["I2"]), rel=1e-12), shape
        if shape in ("TUBE", "ROD"):
            assert sec["J"] == pytest.approx(got["J"], rel=1e-12)
    x = {n[0]: np.array(n[1:]) for n in spec.nodes}
    parts = [(spec.materials[m]["rho"] * spec.sections[s]["A"] * np.linalg.norm(x[b] - x[a]), (x[a] + x[b]) / 2)
             for _, a, b, m, s, _ in spec.elements] + [(m, x[n]) for n, m, _ in spec.point_masses]
    mass = sum(m for m, _ in parts)
    assert mass == pytest.approx(ref["mass"], rel=1e-12)
    np.testing.assert_allclose(sum(m * c for m, c in parts) / mass, ref["cg"], rtol=1e-12)


# ---- a planar deck ------------------------------------------------------------------------------------

PORTAL = [
    ("GRID", [1, None, 0.0, 0.0, 0.0, None, "123456"]), ("GRID", [2, None, 0.0, 3.0, 0.0, None, "345"]),
    ("GRID", [3, None, 4.0, 3.0, 0.0, None, "345"]), ("GRID", [4, None, 4.0, 0.0, 0.0, None, "123456"]),
    ("GRID", [5, None, 2.0, 3.0, 0.0, None, "345"]),
    ("MAT1", [1, 2.1e11, None, 0.3, 7850.0]),
    ("PBAR", [1, 1, 4e-3, 9e-6, 3e-6, 1e-6]), ("PBAR", [2, 1, 5e-3, 2e-5, 4e-6, 2e-6]),
    ("CBAR", [11, 1, 1, 2, 0.0, 0.0, 1.0]),  # local y along z: in-plane bending by I2
    ("CBAR", [12, 2, 2, 5, 0.0, 1.0, 0.0]), ("CBAR", [13, 2, 5, 3, 0.0, 1.0, 0.0]),  # by I1
    ("CBAR", [14, 1, 4, 3, 1.0, 0.0, 0.0]),  # local z along -z: by I1
    ("CONM2", [20, 5, 0, 150.0]), ("CELAS2", [21, 3.0e6, 2, 6]),
]


def test_planar_deck_is_a_plane_frame(tmp_path):
    from jaxupdate.model._frames import frame_affine_model
    from jaxupdate.io._nastran_write import write_updated_deck

    deck = tmp_path / "portal.bdf"
    deck.write_text(deck_text(PORTAL, "small", case_control=False))
    with pytest.warns(UserWarning, match="read as frame2d"):
        plane = load_model(deck, params=[])
    assert getattr(plane.spec, "kind", "frame2d") == "frame2d" and plane.affine.n_dof == 3 * 3
    space = frame_affine_model(read_deck(deck).spec, params=[])  # the same deck as a space frame
    f2 = modal_analysis(plane.affine, count=6).elastic_frequencies_hz
    np.testing.assert_allclose(f2, modal_analysis(space, count=6).elastic_frequencies_hz, rtol=1e-10)
    names, values = ["PID1.EI", "PID2.EA", "PID2.rhoA", "mass.5"], np.array([-0.3, 0.2, 0.1, 20.0])
    with pytest.warns(UserWarning):
        expected = modal_analysis(load_model(deck, params=names).affine, values, count=6).elastic_frequencies_hz
    out = tmp_path / "portal_updated.bdf"
    write_updated_deck(deck, names, values, out)
    with pytest.warns(UserWarning):
        np.testing.assert_allclose(frequencies(out, 6), expected, rtol=1e-9)
    assert "E*I2 -30 %" in out.read_text() and "E*I1 -30 %" in out.read_text()  # PID1 bends by I2 and by I1


def test_mat1_without_rho_is_a_massless_member_held_by_conm2s(tmp_path):
    # Nastran's default RHO = 0: the bars carry no mass, two CONM2s do; the rotations are massless
    cards = [c for c in BASE if c[0] != "MAT1"] + [
        ("MAT1", [1, 2.1e11, None, 0.3]), ("CBAR", [12, 1, 2, 3, 0.0, 1.0, 0.0]),
        ("CONM2", [70, 2, 0, 5.0]), ("CONM2", [71, 3, 0, 2.0])]
    deck = tmp_path / "massless.bdf"
    deck.write_text(deck_text(cards, "small", case_control=False))
    model = load_model(deck, params=[])
    assert {m["rho"] for m in model.spec.materials.values()} == {0.0}
    K, M = (np.asarray(a) for a in model.affine.matrices())
    m = np.asarray(model.affine.massless)
    assert sorted(model.affine.dof_labels[i] for i in m) == [f"{n}:{d}" for n in (2, 3) for d in ("rx", "ry", "rz")]
    t = np.setdiff1d(np.arange(K.shape[0]), m)
    Kc = K[np.ix_(t, t)] - K[np.ix_(t, m)] @ np.linalg.solve(K[np.ix_(m, m)], K[np.ix_(m, t)])
    import scipy.linalg
    f_ref = np.sqrt(scipy.linalg.eigh(Kc, M[np.ix_(t, t)], eigvals_only=True)) / (2 * np.pi)
    np.testing.assert_allclose(modal_analysis(model.affine).elastic_frequencies_hz, f_ref, rtol=1e-9)
