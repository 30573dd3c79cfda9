"""Subdomains of a deck from its element sets or a groups file (`--groups`, `io/_nastran_groups.py`).

The deck is the 2-storey tower written by `convert` (one PID per subdomain
and section); its sets regroup the elements, and a hidden change in one set
(spanning several PIDs) is named as that set.
"""

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np
import pytest

from jaxupdate.base._errors import InputError
from jaxupdate.updating._localization import localize
from jaxupdate.modal._analysis import modal_analysis
from jaxupdate.io._load import load_model
from jaxupdate.io._nastran import read_deck

KINDS = ("EA", "EI")


@pytest.fixture(scope="module")
def tower(tmp_path_factory):
    from jaxupdate.examples.tower import tower_nominal, tower_sensors
    from jaxupdate.io._nastran_deck import write_spec_deck

    d = tmp_path_factory.mktemp("groups")
    spec = tower_nominal(n_storeys=2)
    path = d / "tower.bdf"
    pids = write_spec_deck(spec, path)
    return d, path, spec, pids, tower_sensors(n_storeys=2)


def storeys(spec):
    """Columns, beams and braces of each storey (each a group of several PIDs)."""
    sd = spec.subdomains
    return {f"COLS{s}": [e for k in range(1, 5) for e in sd[f"C{s}{k}"]] for s in (1, 2)} | \
        {f"BEAMS{s}": list(sd[f"B{s}"]) for s in (1, 2)} | \
        {f"BRACES{s}": [e for k in range(1, 5) for e in sd[f"X{s}{k}"]] for s in (1, 2)}


def with_sets(path, out, groups, how):
    """`path` with `groups` as bulk-data SET1 cards (`how="bulk"`) or case-control SETs, named by comments."""
    text = path.read_text()
    lines = text.splitlines()
    bulk = lines.index("BEGIN BULK")
    case, cards, names = [], [], []
    for n, (name, ids) in enumerate(groups.items(), 1):
        names.append(f"$ jaxupdate: set {n} = {name}")
        ids = sorted(ids)
        if how == "bulk":
            # a THRU where the ids run on, to read the range too
            run = ids == list(range(ids[0], ids[-1] + 1)) and len(ids) > 2
            fields = [str(n), str(ids[0]), "THRU", str(ids[-1])] if run else [str(n), *map(str, ids)]
            cards.append(",".join(["SET1", *fields]))
        else:
            head, rest = ids[:2], ids[2:]
            case.append(f"SET {n} = " + ", ".join(map(str, head)) + ("," if rest else ""))
            if rest:
                case.append("    " + ", ".join(map(str, rest)))
    lines = lines[:bulk] + case + lines[bulk : bulk + 1] + names + cards + lines[bulk + 1 :]
    out.write_text("\n".join(lines) + "\n")
    return out


def measured(model, name, value, sensors, seed):
    from jaxupdate.data._measured import MeasuredModes
    from jaxupdate.examples.garteur import add_noise

    p = np.array([value if n == name else 0.0 for n in model.affine.param_names])
    modes = modal_analysis(model.affine, p, count=8)
    rows = [model.affine.dof_index(f"{n}:{d}") for n, d in sensors]
    f, z = add_noise(modes.elastic_frequencies_hz, modes.elastic_shapes[rows], 0.2, 2.0, np.random.default_rng(seed))
    return MeasuredModes(sensors=tuple(sensors), frequencies_hz=f, shapes=z, frequency_pct=0.3, shape_pct=3.0,
                         source="deck (simulated)")


@pytest.mark.parametrize("how", ["bulk", "case"])
def test_deck_sets_become_named_subdomains(tower, how):
    d, path, spec, pids, _ = tower
    groups = storeys(spec)
    deck = with_sets(path, d / f"sets_{how}.bdf", groups, how)
    got = read_deck(deck, groups="deck").spec.subdomains
    assert {k: sorted(v) for k, v in got.items()} == {k: sorted(v) for k, v in groups.items()}
    plain = read_deck(deck).spec.subdomains  # without --groups the sets are read past
    assert set(plain) == {f"PID{p}" for p in pids.values()}


def test_groups_file_and_the_rest_keep_their_pid(tower):
    d, path, spec, pids, _ = tower
    toml = d / "groups.toml"
    toml.write_text("# two groups\n[subdomains]\nCOLS1 = [1, 2, 3, 4]\n\"BEAMS2\" = [17, 18, 19, 20]\n")
    got = read_deck(path, groups=toml).spec.subdomains
    assert got["COLS1"] == (1, 2, 3, 4) and got["BEAMS2"] == (17, 18, 19, 20)
    rest = {k: v for k, v in got.items() if k not in ("COLS1", "BEAMS2")}
    assert set(rest) == {f"PID{pids[f'{sd}/{sec}']}" for sd, sec in
                         (k.split("/") for k in pids) if not sd.startswith(("C1", "B2"))}
    assert sorted(e for v in got.values() for e in v) == sorted(e[0] for e in spec.elements)
    # the frequencies do not depend on the grouping
    a = modal_analysis(load_model(path, params=[]).affine, count=6).elastic_frequencies_hz
    b = modal_analysis(load_model(path, params=[], groups=toml).affine, count=6).elastic_frequencies_hz
    np.testing.assert_allclose(a, b, rtol=1e-12)


BAD = {
    "two groups": ("[subdomains]\nA = [1, 2]\nB = [3, 2]\n", "groups.toml:3", "element 2 is in two groups: A"),
    "unknown id": ("[subdomains]\nA = [1, 2]\n\nB = [3, 999]\n", "groups.toml:4", "element 999 is not an element"),
    "not a list": ("[subdomains]\nA = 3\n", "groups.toml:2", "expected a non-empty list"),
    "other key": ("name = 'x'\n[subdomains]\nA = [1]\n", "groups.toml", "unknown keys: name"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_groups_files_are_refused_in_one_line(tower, case):
    d, path, *_ = tower
    text, where, what = BAD[case]
    toml = d / "groups.toml"
    toml.write_text(text)
    with pytest.raises(InputError) as err:
        read_deck(path, groups=toml)
    line = err.value.one_line()
    assert where in line and what in line and "\n" not in line, line


def test_an_element_in_two_deck_sets_is_refused_naming_both(tower):
    d, path, *_ = tower
    deck = with_sets(path, d / "twice.bdf", {"LOW": [1, 2, 3], "HIGH": [3, 13]}, "bulk")
    with pytest.raises(InputError, match=r"element 3 is in two groups: LOW \(.*twice.bdf:\d+\) and HIGH"):
        read_deck(deck, groups="deck")


def test_a_set_id_in_two_subcases_reads_and_is_refused_only_as_a_group(tower):
    # Each subcase may define its own SET 1: the deck reads as before; an output set (DISP = 1) is no group,
    # and only a set that `--groups deck` would make a subdomain of must say which one is meant
    d, path, *_ = tower
    lines = path.read_text().splitlines()
    bulk = lines.index("BEGIN BULK")
    case = ["SUBCASE 1", "  SET 1 = 1, 2", "  DISP = 1", "SUBCASE 2", "  SET 1 = 3, 13", "  DISP = 1"]
    deck = d / "subcases.bdf"
    deck.write_text("\n".join(lines[:bulk] + case + lines[bulk:]) + "\n")
    assert read_deck(deck).spec.elements == read_deck(path).spec.elements
    assert "SET1" not in read_deck(deck, groups="deck").spec.subdomains
    deck.write_text("\n".join(lines[:bulk] + [c for c in case if "DISP" not in c] + lines[bulk:]) + "\n")
    with pytest.raises(InputError, match=r"SET 1 is defined more than once .*subcases.bdf:\d+ and .*subcases.bdf:\d+"):
        read_deck(deck, groups="deck")


def test_output_sets_are_no_groups_even_where_their_ids_are_elements(tower):
    # Grids 1-4 of the tower are elements 1-4 as well: the DISP set of grids, read by its ids alone, would
    # be a group of the four storey-1 columns; a STRESS set of elements asks for output, no group either,
    # and so are the plot sets; a set a comment names is a group, selected by an output request or not
    d, path, spec, pids, _ = tower
    lines = path.read_text().splitlines()
    bulk = lines.index("BEGIN BULK")
    case = ["SET 5 = 1 THRU 4", "SUBCASE 1", "  DISPLACEMENT(PRINT,SORT1) = 5", "  SET 6 = 5 THRU 8",
            "  STRESS(PLOT) = 6", "  SET 7 = 13, 14,", "    15, 16", "  SET 8 = 17 THRU 20", "  ese = 8",
            "OUTPUT(PLOT)", "  SET 1 = 9 THRU 12", "  PLOT MODAL DEFORMATION 0 SET 1"]
    names = ["$ jaxupdate: set 7 = COLS2", "$ jaxupdate: set 8 = BEAMS2"]
    deck = d / "output_sets.bdf"
    deck.write_text("\n".join(lines[:bulk] + case + lines[bulk : bulk + 1] + names + lines[bulk + 1 :]) + "\n")
    model = read_deck(deck, groups="deck")
    got = model.spec.subdomains
    assert sorted(got["COLS2"]) == [13, 14, 15, 16] and sorted(got["BEAMS2"]) == [17, 18, 19, 20]
    assert not {"SET5", "SET6", "SET1"} & set(got)
    # the other elements keep their property's subdomain: elements 1-4 are each still their own PID
    owner = {e: sd for sd, els in got.items() for e in els}
    assert all(owner[e].startswith("PID") for e in (1, 2, 3, 4, 5, 9)) and len({owner[e] for e in (1, 2, 3, 4)}) == 4
    notes = " | ".join(model.notes)
    assert "SET5 at" in notes and "DISPLACEMENT at" in notes and "SET6 at" in notes and "STRESS at" in notes


def test_a_set_of_grids_is_not_a_subdomain(tower):
    d, path, *_ = tower
    deck = with_sets(path, d / "grids.bdf", {"TOP": [201, 202, 203, 204]}, "case")  # grid ids, no element has them
    model = read_deck(deck, groups="deck")
    assert "TOP" not in model.spec.subdomains and any("set TOP" in n and "201" in n for n in model.notes)


def test_groups_for_a_model_file_is_refused(tower):
    d, *_ = tower
    with pytest.raises(InputError, match="--groups"):
        load_model(d / "whatever.toml", groups="deck")


@pytest.mark.slow
def test_hidden_change_in_a_set_is_named_as_that_set(tower):
    # PID subdomains one to one renamed as sets are the same candidates under the sets' names; a change
    # of the storey-1 columns' EI (four PIDs) is named as that set
    d, path, spec, pids, sensors = tower
    one_to_one = {f"S_{k.replace('/', '_')}": list(spec.subdomains[k.split('/')[0]]) for k in pids}
    rename = {f"PID{pid}": f"S_{k.replace('/', '_')}" for k, pid in pids.items()}
    deck = with_sets(path, d / "renamed.bdf", one_to_one, "bulk")
    by_pid = load_model(path, kinds=KINDS)
    by_set = load_model(deck, kinds=KINDS, groups="deck")
    # the same candidates under the sets' names, with the same influence matrices: the same localization
    names = [rename[n.split(".")[0]] + "." + n.split(".")[1] for n in by_pid.affine.param_names]
    assert sorted(names) == sorted(by_set.affine.param_names)
    for j, n in enumerate(by_pid.affine.param_names):
        a = np.asarray(by_pid.affine.influence_dense(j)[0])
        b = np.asarray(by_set.affine.influence_dense(by_set.affine.param_names.index(names[j]))[0])
        np.testing.assert_array_equal(a, b)
    grouped = with_sets(path, d / "storeys.bdf", storeys(spec), "case")
    model = load_model(grouped, kinds=KINDS, groups="deck")
    result = localize(model, measured(model, "COLS1.EI", -0.3, sensors, 1))
    assert result.selected and result.selected[0] == "COLS1.EI", result.selected


def test_updated_deck_of_a_set_spanning_several_pids(tower):
    # each PID of the set gets its own new property (the set's change in it), the rest is untouched
    from jaxupdate.io._nastran_write import updated_deck_text

    d, path, spec, _, _ = tower
    deck = with_sets(path, d / "storeys_w.bdf", storeys(spec), "bulk")
    names, values = ["COLS1.EI", "BRACES2.EA"], np.array([-0.3, 0.2])
    expected = modal_analysis(load_model(deck, params=names, groups="deck").affine, values,
                              count=8).elastic_frequencies_hz
    out = d / "storeys_updated.bdf"
    out.write_text(updated_deck_text(read_deck(deck, groups="deck"), names, values))
    got = modal_analysis(load_model(out, params=[]).affine, count=8).elastic_frequencies_hz
    np.testing.assert_allclose(got, expected, rtol=1e-9)
    text = out.read_text()
    assert text.count("$ subdomain COLS1 (its elements of PID") == 4 and text.count("$ subdomain BRACES2") == 4


def test_groups_on_the_command_line(tower, capsys):
    from jaxupdate.cli._main import main
    from jaxupdate.io._model_file import write_model_file

    d, path, spec, *_ = tower
    toml = d / "cli_groups.toml"
    toml.write_text("[subdomains]\nCOLS1 = [1, 2, 3, 4]\n")
    assert main(["--quiet", "modes", str(path), "--groups", str(toml), "--count", "3"]) == 0
    assert "subdomains from" in capsys.readouterr().err  # what reading did, as a warning
    write_model_file(spec, d / "tower.toml")
    assert main(["--quiet", "modes", str(d / "tower.toml"), "--groups", "deck"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--groups" in err[0] and "tower.toml" in err[0], err
    toml.write_text("[subdomains]\nCOLS1 = [1, 2, 777]\n")
    assert main(["--quiet", "modes", str(path), "--groups", str(toml)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "cli_groups.toml:2" in err[0] and "element 777" in err[0], err


@pytest.mark.slow
def test_update_with_groups_writes_the_groups_changes_into_the_deck(tower, capsys):
    # the command line end to end: --groups reaches the localization and the deck writer alike
    import json

    import tomli_w

    from jaxupdate.cli._main import main
    from jaxupdate.io import write_modes_json

    d, path, spec, _, sensors = tower
    groups = d / "storeys.toml"
    groups.write_text(tomli_w.dumps({"subdomains": storeys(spec)}))
    model = load_model(path, params=["COLS1.EA", "BEAMS1.EA"], groups=groups)
    write_modes_json(measured(model, "COLS1.EA", -0.3, sensors, 2), d / "m_groups.json")
    out = d / "groups_updated.bdf"
    argv = ["--quiet", "update", str(path), str(d / "m_groups.json"), "--groups", str(groups), "--params", "EA",
            "--select", "all", "--out", str(out), "--json", str(d / "u_groups.json")]
    assert main(argv) == 0, capsys.readouterr().err
    got = json.loads((d / "u_groups.json").read_text())
    names, p = [s["name"] for s in got["selected"]], np.array([s["value"] for s in got["selected"]])
    assert "COLS1.EA" in names and all(n.split(".")[0] in storeys(spec) for n in names)
    expected = modal_analysis(load_model(path, params=names, groups=groups).affine, p, count=8).elastic_frequencies_hz
    f = modal_analysis(load_model(out, params=[]).affine, count=8).elastic_frequencies_hz
    np.testing.assert_allclose(f, expected, rtol=1e-9)
