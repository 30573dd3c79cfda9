"""A CONROD in a changed group: the updated deck replaces its card (`io/_nastran_write.py`).

A CONROD carries its own MID, A, J and NSM, so there is no property card to
point it at; the writer puts a new CONROD with a new MAT1 in place of the
old card (kept as comments). The deck is a small space frame, bars and
braces; the braces' group mixes CONRODs (small and large field, with NSM
and J) with a CROD, and one CONROD outside it stays as it was.
"""

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np
import pytest

from jaxupdate.modal._analysis import modal_analysis
from jaxupdate.io._bulk import parse_deck
from jaxupdate.io._load import load_model
from jaxupdate.io._nastran import read_deck
from jaxupdate.io._nastran_write import updated_deck_text

DECK = """SOL 103
CEND
SPC = 1
BEGIN BULK
$ a portal with a side bay, braced by rods
GRID           1              0.      0.      0.
GRID           2              0.      0.      3.
GRID           3              4.      0.      3.
GRID           4              4.      0.      0.
GRID           5              4.      3.      3.
GRID           6              4.      3.      0.
MAT1           1  2.1+11              .3   7850.
MAT1           2   7.+10  2.6+10           2700.
PBAR           1       1   4.-3    8.-6    5.-6    1.-5
PROD           8       2   3.-4    1.-8
CBAR           1       1       1       2      1.      0.      0.
CBAR           2       1       4       3      1.      0.      0.
CBAR           3       1       6       5      1.      0.      0.
CBAR           4       1       2       3      0.      0.      1.
CBAR           5       1       3       5      0.      0.      1.
CONROD        11       1       3       2   2.-4    2.-8             1.5
CONROD*               12               4               5               2
*                  2.5-4            3.-8
CONROD        13       6       3       2   2.-4    2.-8
CROD          14       8       2       5
SPC1           1  123456       1       4       6
ENDDATA
"""
GROUPS = "[subdomains]\nBRACES = [11, 12, 14]\n"
CHANGES = {"BRACES.EA": -0.2, "BRACES.rhoA": 0.15, "BRACES.GJ": 0.3, "PID1.EIz": 0.1}


@pytest.fixture(scope="module")
def conrod_case(tmp_path_factory):
    d = tmp_path_factory.mktemp("conrod")
    deck, groups = d / "braced.bdf", d / "groups.toml"
    deck.write_text(DECK)
    groups.write_text(GROUPS)
    names, values = list(CHANGES), np.array(list(CHANGES.values()))
    model = load_model(deck, params=names, groups=groups)
    nominal = modal_analysis(model.affine, count=10).elastic_frequencies_hz
    expected = modal_analysis(model.affine, values, count=10).elastic_frequencies_hz
    out = d / "braced_updated.bdf"
    out.write_text(updated_deck_text(read_deck(deck, groups=groups), names, values))
    return deck, out, nominal, expected


def test_updated_deck_with_conrods_reproduces_the_updated_model(conrod_case):
    _, out, nominal, expected = conrod_case
    got = modal_analysis(load_model(out, params=[]).affine, count=10).elastic_frequencies_hz
    np.testing.assert_allclose(got, expected, rtol=1e-9)
    assert np.max(np.abs(expected / nominal - 1.0)) > 1e-3  # the change shows in the frequencies


def test_conrod_cards_replaced_in_place_the_rest_byte_for_byte(conrod_case):
    deck, out, *_ = conrod_case
    old = deck.read_text().splitlines()
    new = out.read_text().splitlines()
    c11 = next(k for k, t in enumerate(old) if t.startswith("CONROD        11"))
    c12, c13 = c11 + 1, c11 + 3  # CONROD 12 is two large-field lines
    # the replaced cards' lines are comments now, in their place; CONROD 13 (in no group) is untouched
    for k in (c11, c12, c12 + 1):
        assert "$ " + old[k] in new
    assert new.index("$ " + old[c12 + 1]) < new.index(old[c13]) and old[c13].startswith("CONROD        13")
    kept = [t for t in old if not t.startswith(("CONROD        11", "CONROD*", "*  ", "CROD", "CBAR", "ENDDATA"))]
    assert [t for t in new if t in set(kept)] == kept  # every other line, in order
    cards = {(c.name, int(c.field(0))): c for c in parse_deck(out).cards if c.name in ("CONROD", "MAT1")}
    mid = int(cards["CONROD", 11].field(3))
    assert mid == int(cards["CONROD", 12].field(3)) and mid not in (1, 2)
    assert cards["CONROD", 13].field(3) == "2"
    mat = cards["MAT1", mid]
    np.testing.assert_allclose([mat.real(1, "E"), mat.real(2, "G"), mat.real(4, "RHO")],
                               [7e10 * 0.8, 2.6e10 * 1.3, 2700.0 * 1.15], rtol=1e-12)
    for eid, area, j, nsm in ((11, 2e-4, 2e-8, 1.5 * 1.15), (12, 2.5e-4, 3e-8, 0.0)):
        c = cards["CONROD", eid]
        assert [c.integer(1, "G1"), c.integer(2, "G2")] == ([1, 3] if eid == 11 else [4, 5])
        np.testing.assert_allclose([c.real(4, "A"), c.real(5, "J"), c.real(7, "NSM", 0.0)], [area, j, nsm],
                                   rtol=1e-12)
    text = out.read_text()
    assert "CONROD 11 (subdomain BRACES) replaced" in text and "E -20 %, G +30 %, RHO and NSM +15 %" in text
