import jax

jax.config.update("jax_enable_x64", True)

import json  # noqa: E402
import os  # noqa: E402
import warnings  # noqa: E402

import numpy as np  # noqa: E402
import pytest  # noqa: E402
import pyuff  # noqa: E402

from jaxupdate.base._errors import InputError  # noqa: E402
from jaxupdate import MeasuredModes  # noqa: E402
from jaxupdate.io import (  # noqa: E402
    read_modes,
    read_modes_json,
    read_modes_uff,
    write_modes,
    write_modes_json,
    write_modes_uff,
)
from jaxupdate.io import _atomic  # noqa: E402

EXAMPLE = """{
  "format": "jaxupdate.modes/1",
  "sensors": [[12, "ux"], [12, "uy"], [15, "uy"]],
  "modes": [
    {"frequency_hz": 24.17, "shape": [0.12, -0.98, 0.40]},
    {"frequency_hz": 73.31, "shape": [1.00, 0.05, -0.33]}
  ],
  "uncertainty": {"frequency_pct": 1.0, "shape_pct": 10.0}
}
"""


def _example_doc():
    return json.loads(EXAMPLE)


def _write(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text)
    return p


def _frame_data(seed=0, n_modes=4):
    rng = np.random.default_rng(seed)
    sensors = ((3, "ux"), (3, "uy"), (3, "rz"), (7, "uy"), (9, "ux"), (9, "rz"))
    return MeasuredModes(
        sensors=sensors,
        frequencies_hz=np.sort(rng.uniform(5.0, 500.0, size=n_modes)),
        shapes=rng.normal(size=(len(sensors), n_modes)),
        frequency_pct=0.7,
        shape_pct=12.5,
    )


def _files(directory):
    return sorted(os.listdir(directory))


# ---------------------------------------------------------------- MeasuredModes


def test_measured_modes_fields_and_helpers():
    d = _frame_data()
    assert d.n_modes == 4 and d.n_sensors == 6
    assert d.shapes.shape == (6, 4) and d.shapes.dtype == np.float64
    assert d.sensor_labels[:2] == ("3:ux", "3:uy")
    assert not d.shapes.flags.writeable
    s = d.select([2, 0])
    np.testing.assert_array_equal(s.frequencies_hz, d.frequencies_hz[[2, 0]])
    np.testing.assert_array_equal(s.shapes, d.shapes[:, [2, 0]])
    assert s.sensors == d.sensors and s.frequency_pct == 0.7
    t = d.select_sensors([(9, "rz"), (3, "ux")])
    np.testing.assert_array_equal(t.shapes, d.shapes[[5, 0], :])
    with pytest.raises(InputError, match=r"modes\[0\]"):
        d.select([4])
    with pytest.raises(InputError, match="twice"):
        d.select([1, 1])
    with pytest.raises(InputError, match=r"sensors\[0\]"):
        d.select_sensors([(4, "ux")])


def test_measured_modes_accepts_matrix_model_dof_names_and_check_dofs():
    d = MeasuredModes(sensors=[[3, "storey_k"], [4, "1"]], frequencies_hz=[2.0], shapes=[[1.0], [0.5]])
    assert d.sensors == ((3, "storey_k"), (4, "1"))
    with pytest.raises(InputError, match=r"sensors\[0\].*'storey_k' is not a DOF"):
        d.check_dofs()
    d.check_dofs(["storey_k", "1"])
    _frame_data().check_dofs()


@pytest.mark.parametrize(
    "kwargs, field",
    [
        (dict(sensors=[(1, "ux"), (1, "ux")]), "sensors[1]"),
        (dict(sensors=[(0, "ux"), (1, "uy")]), "sensors[0]"),
        (dict(sensors=[(1, "u-x"), (1, "uy")]), "sensors[0]"),
        (dict(sensors=[(True, "ux"), (1, "uy")]), "sensors[0]"),
        (dict(frequencies_hz=[1.0, -2.0]), "modes[1].frequency_hz"),
        (dict(frequencies_hz=[np.inf, 2.0]), "modes[0].frequency_hz"),
        (dict(shapes=np.ones((3, 2))), "modes[0].shape"),
        (dict(shapes=np.ones((2, 3))), "modes"),
        (dict(shapes=[["a", "b"], ["c", "d"]]), "modes"),
        (dict(shapes=np.array([[1.0, 0.0], [1.0, 0.0]])), "modes[1].shape"),
        (dict(shapes=np.array([[1.0, np.nan], [1.0, 1.0]])), "modes[1].shape"),
        (dict(shape_pct=-1.0), "uncertainty.shape_pct"),
        (dict(frequencies_hz=[], shapes=np.zeros((2, 0))), "modes"),
        (dict(mpc_per_mode=[0.5, 1.5]), "identification.modes[1].mpc"),
        (dict(mpc_per_mode=[0.5]), "identification.modes"),
    ],
)
def test_measured_modes_validation(kwargs, field):
    args = dict(sensors=[(1, "ux"), (1, "uy")], frequencies_hz=[1.0, 2.0], shapes=np.eye(2), source="here.json")
    args.update(kwargs)
    with pytest.raises(InputError) as info:
        MeasuredModes(**args)
    assert info.value.field == field
    assert "here.json" in str(info.value)


# ---------------------------------------------------------------- JSON


def test_read_contract_example(tmp_path):
    p = _write(tmp_path, "measured.json", EXAMPLE)
    d = read_modes_json(p)
    assert d.sensors == ((12, "ux"), (12, "uy"), (15, "uy"))
    np.testing.assert_array_equal(d.frequencies_hz, [24.17, 73.31])
    np.testing.assert_array_equal(d.shapes, [[0.12, 1.00], [-0.98, 0.05], [0.40, -0.33]])
    assert d.frequency_pct == 1.0 and d.shape_pct == 10.0
    assert d.source == str(p)
    assert read_modes(p).sensors == d.sensors
    assert read_modes(p, sensors=[(15, "uy")]).shapes.tolist() == [[0.40, -0.33]]


def test_uncertainty_defaults_and_file_order_kept(tmp_path):
    doc = _example_doc()
    del doc["uncertainty"]
    doc["modes"].reverse()
    d = read_modes_json(_write(tmp_path, "m.json", json.dumps(doc)))
    assert d.frequency_pct == 0.5 and d.shape_pct == 10.0
    np.testing.assert_array_equal(d.frequencies_hz, [73.31, 24.17])


def test_json_round_trip(tmp_path):
    d = _frame_data()
    a = tmp_path / "a.json"
    write_modes_json(d, a)
    e = read_modes_json(a)
    assert e.sensors == d.sensors
    np.testing.assert_array_equal(e.frequencies_hz, d.frequencies_hz)
    np.testing.assert_array_equal(e.shapes, d.shapes)
    assert (e.frequency_pct, e.shape_pct) == (0.7, 12.5)
    b = tmp_path / "b.json"
    write_modes(e, b)
    assert b.read_text() == a.read_text()
    assert json.loads(a.read_text())["format"] == "jaxupdate.modes/1"
    assert _files(tmp_path) == ["a.json", "b.json"]


def test_unknown_keys_warn(tmp_path):
    doc = _example_doc()
    doc["comment"] = "hammer test"
    doc["modes"][0]["damping"] = 0.01
    p = _write(tmp_path, "m.json", json.dumps(doc))
    with pytest.warns(UserWarning) as record:
        read_modes_json(p)
    messages = [str(w.message) for w in record]
    assert any("m.json: top level: unknown key(s) 'comment'" in m for m in messages)
    assert any("modes[0]: unknown key(s) 'damping'" in m for m in messages)


def _broken(mutate):
    doc = _example_doc()
    mutate(doc)
    return json.dumps(doc)


BROKEN_JSON = {
    "syntax": (EXAMPLE.replace('"ux"],', '"ux"]'), "line 3"),
    "nan_frequency": (EXAMPLE.replace("73.31", "NaN"), "modes[1].frequency_hz"),
    "inf_frequency": (EXAMPLE.replace("73.31", "Infinity"), "modes[1].frequency_hz"),
    "negative_frequency": (EXAMPLE.replace("24.17", "-24.17"), "modes[0].frequency_hz"),
    "zero_frequency": (EXAMPLE.replace("24.17", "0"), "modes[0].frequency_hz"),
    "string_frequency": (EXAMPLE.replace("24.17", '"24.17"'), "modes[0].frequency_hz"),
    "shape_length": (EXAMPLE.replace("-0.98, 0.40", "-0.98"), "modes[0].shape"),
    "shape_non_numeric": (EXAMPLE.replace("0.05", '"x"'), "modes[1].shape"),
    "shape_nan": (EXAMPLE.replace("0.05", "NaN"), "modes[1].shape"),
    "duplicate_sensors": (EXAMPLE.replace('[15, "uy"]', '[12, "ux"]'), "sensors[2]"),
    "bad_sensor_entry": (EXAMPLE.replace('[15, "uy"]', '[15]'), "sensors[2]"),
    "bad_sensor_node": (EXAMPLE.replace('[15, "uy"]', '["15", "uy"]'), "sensors[2]"),
    "bad_sensor_dof": (EXAMPLE.replace('[15, "uy"]', '[15, "u y"]'), "sensors[2]"),
    "wrong_format": (EXAMPLE.replace("modes/1", "modes/2"), "format"),
    "missing_format": (_broken(lambda d: d.pop("format")), "format"),
    "missing_sensors": (_broken(lambda d: d.pop("sensors")), "sensors"),
    "missing_modes": (_broken(lambda d: d.pop("modes")), "modes"),
    "missing_shape": (_broken(lambda d: d["modes"][1].pop("shape")), "modes[1].shape"),
    "empty_modes": (_broken(lambda d: d.update(modes=[])), "modes"),
    "negative_uncertainty": (EXAMPLE.replace('"frequency_pct": 1.0', '"frequency_pct": -1.0'),
                             "uncertainty.frequency_pct"),
    "uncertainty_not_object": (_broken(lambda d: d.update(uncertainty=[1, 10])), "uncertainty"),
    "mpc_not_a_number": (_broken(lambda d: d.update(identification={"modes": [{"mpc": "x"}, {"mpc": 1.0}]})),
                         "identification.modes[0].mpc"),
    "mpc_above_one": (_broken(lambda d: d.update(identification={"modes": [{"mpc": 1.0}, {"mpc": 1.5}]})),
                      "identification.modes[1].mpc"),
    "mpc_per_mode_count": (_broken(lambda d: d.update(identification={"modes": [{"mpc": 1.0}]})),
                           "identification.modes"),
}


def test_identified_mpc_is_read_back_and_selected(tmp_path):
    doc = _example_doc()
    doc["identification"] = {"method": "LSCF", "modes": [{"mpc": 0.999, "damping_ratio": 0.02}, {"mpc": 0.59}]}
    data = read_modes(_write(tmp_path, "ident.json", json.dumps(doc)))
    assert data.mpc_per_mode.tolist() == [0.999, 0.59]
    assert data.select([1]).mpc_per_mode.tolist() == [0.59]
    assert read_modes(_write(tmp_path, "plain.json", EXAMPLE)).mpc_per_mode is None


@pytest.mark.parametrize("case", sorted(BROKEN_JSON))
def test_broken_json_refused_naming_file_and_field(tmp_path, case):
    text, field = BROKEN_JSON[case]
    p = _write(tmp_path, f"broken_{case}.json", text)
    with pytest.raises(InputError) as info:
        read_modes(p)
    message = str(info.value)
    assert p.name in message
    assert info.value.field == field
    assert field in message
    assert info.value.source == str(p)


def test_json_top_level_not_object_and_not_utf8(tmp_path):
    with pytest.raises(InputError, match="top level"):
        read_modes_json(_write(tmp_path, "list.json", "[1, 2]"))
    p = tmp_path / "binary.json"
    p.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(InputError, match="binary.json"):
        read_modes_json(p)


def test_missing_file_and_unknown_extension(tmp_path):
    with pytest.raises(InputError, match="nowhere.json: file not found"):
        read_modes(tmp_path / "nowhere.json")
    with pytest.raises(InputError, match="nowhere.uff: file not found"):
        read_modes(tmp_path / "nowhere.uff")
    p = _write(tmp_path, "modes.csv", "1,2,3\n")
    with pytest.raises(InputError, match=r"modes.csv: unknown extension '\.csv'"):
        read_modes(p)
    with pytest.raises(InputError, match="is a directory|not a regular file"):
        read_modes(tmp_path)


def test_write_refuses_to_overwrite_the_source(tmp_path):
    p = _write(tmp_path, "m.json", EXAMPLE)
    d = read_modes(p)
    for target in (p, tmp_path / "sub" / ".." / "m.json", d.select([1]).source):
        (tmp_path / "sub").mkdir(exist_ok=True)
        with pytest.raises(InputError, match="m.json: output: refusing to overwrite"):
            write_modes_json(d, target)
    with pytest.raises(InputError, match="refusing to overwrite"):
        write_modes_json(d.select([0]), p)
    assert p.read_text() == EXAMPLE
    assert _files(tmp_path) == ["m.json", "sub"]
    # Another destination is fine.
    write_modes_json(d, tmp_path / "copy.json")
    np.testing.assert_array_equal(read_modes(tmp_path / "copy.json").shapes, d.shapes)


@pytest.mark.parametrize("name", ["out.json", "out.uff"])
def test_failed_write_leaves_no_temp_file_and_keeps_target(tmp_path, monkeypatch, name):
    target = _write(tmp_path, name, "old contents\n")

    def broken_replace(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(_atomic.os, "replace", broken_replace)
    with pytest.raises(InputError, match=f"{name}: output: could not write the file: disk full"):
        write_modes(_frame_data(), target)
    assert _files(tmp_path) == [name]
    assert target.read_text() == "old contents\n"


def test_failed_uff_write_inside_pyuff_leaves_no_temp_file(tmp_path, monkeypatch):
    def broken_write_sets(self, *args, **kwargs):
        raise Exception("pyuff failure")

    monkeypatch.setattr(pyuff.UFF, "write_sets", broken_write_sets)
    with pytest.raises(InputError, match="out.uff: output: could not write"):
        write_modes_uff(_frame_data(), tmp_path / "out.uff")
    assert _files(tmp_path) == []


def test_write_to_missing_directory(tmp_path):
    with pytest.raises(InputError, match="does not exist"):
        write_modes_json(_frame_data(), tmp_path / "no" / "m.json")


# ---------------------------------------------------------------- UFF 55


def test_uff_round_trip(tmp_path):
    d = _frame_data(seed=1)
    a = tmp_path / "a.uff"
    write_modes_uff(d, a)
    e = read_modes_uff(a)
    assert e.sensors == d.sensors
    # Dataset 55 keeps six significant digits (E13.5): relative error <= 5e-6 per value.
    np.testing.assert_allclose(e.frequencies_hz, d.frequencies_hz, rtol=5.1e-6, atol=0)
    np.testing.assert_allclose(e.shapes, d.shapes, rtol=5.1e-6, atol=1e-300)
    assert (e.frequency_pct, e.shape_pct) == (0.7, 12.5)
    assert e.source == str(a)
    # What was read back is representable: a second write and read is exact.
    b = tmp_path / "b.unv"
    write_modes(e, b)
    f = read_modes(b)
    np.testing.assert_allclose(f.frequencies_hz, e.frequencies_hz, rtol=1e-10, atol=0)
    np.testing.assert_allclose(f.shapes, e.shapes, rtol=1e-10, atol=0)
    assert b.read_bytes() == a.read_bytes()
    assert _files(tmp_path) == ["a.uff", "b.unv"]


def test_uff_translations_only_and_sensor_selection(tmp_path):
    d = MeasuredModes(
        sensors=[(5, "uy"), (2, "ux"), (2, "uy")],
        frequencies_hz=[3.0, 9.0],
        shapes=[[1.0, 0.5], [0.25, -1.0], [-0.125, 2.0]],
    )
    p = tmp_path / "t.uff"
    write_modes_uff(d, p)
    (dset,) = [s for s in pyuff.UFF(str(p)).read_sets() if s["mode_n"] == 1]
    assert dset["n_data_per_node"] == 3 and dset["analysis_type"] == 2
    e = read_modes_uff(p)
    # A Universal File has no sensor order: by node (file order), then component.
    assert e.sensors == ((5, "uy"), (2, "ux"), (2, "uy"))
    np.testing.assert_array_equal(e.shapes, d.shapes)
    f = read_modes(p, sensors=[(2, "uy"), (5, "uy"), (5, "ux")])
    assert f.sensors == ((2, "uy"), (5, "uy"), (5, "ux"))
    np.testing.assert_array_equal(f.shapes, [[-0.125, 2.0], [1.0, 0.5], [0.0, 0.0]])
    with pytest.raises(InputError, match=r"t.uff: sensors\[0\]: .*node 8 is not in the file"):
        read_modes(p, sensors=[(8, "uy")])


def _pyuff_normal_modes(path, node_lists, freqs, shapes, data_ch=2, analysis_type=2, spec_data_type=8):
    """Write dataset 55 records with pyuff directly, as other tools would."""
    uff = pyuff.UFF(str(path))
    for j, (nodes, f, s) in enumerate(zip(node_lists, freqs, shapes)):
        kw = {f"r{c + 1}": np.asarray(s[c], dtype=float) for c in range(len(s))}
        dset = pyuff.prepare_55(
            model_type=1, analysis_type=analysis_type, data_ch=data_ch, spec_data_type=spec_data_type, data_type=2,
            n_data_per_node=len(s), node_nums=np.asarray(nodes), load_case=1, mode_n=j + 1,
            modal_m=0, freq=float(f), modal_damp_vis=0.0, modal_damp_his=0.0, **kw,
        )
        uff.write_sets(dset, mode="add")


def test_read_uff_written_by_pyuff(tmp_path):
    p = tmp_path / "ext.uff"
    # r3 (uz) is zero everywhere, node 4 has no ux: those components are no sensors.
    r = [
        ([1.0, 0.5, 0.0], [0.0, 0.2, -0.4], [0.0, 0.0, 0.0]),
        ([0.3, -0.5, 0.0], [1.0, 0.0, 0.6], [0.0, 0.0, 0.0]),
    ]
    _pyuff_normal_modes(p, [[2, 3, 4], [2, 3, 4]], [12.5, 40.0], r)
    d = read_modes_uff(p)
    assert d.sensors == ((2, "ux"), (2, "uy"), (3, "ux"), (3, "uy"), (4, "uy"))
    np.testing.assert_allclose(d.frequencies_hz, [12.5, 40.0])
    np.testing.assert_allclose(d.shapes[:, 0], [1.0, 0.0, 0.5, 0.2, -0.4])
    np.testing.assert_allclose(d.shapes[:, 1], [0.3, 1.0, -0.5, 0.0, 0.6])
    assert (d.frequency_pct, d.shape_pct) == (0.5, 10.0)


def test_read_uff_node_order_may_differ_between_modes(tmp_path):
    p = tmp_path / "order.uff"
    r1 = ([1.0, 2.0], [0.0, 0.0], [0.0, 0.0])
    r2 = ([4.0, 3.0], [0.0, 0.0], [0.0, 0.0])
    _pyuff_normal_modes(p, [[1, 2], [2, 1]], [1.0, 2.0], [r1, r2])
    d = read_modes_uff(p)
    np.testing.assert_allclose(d.shapes, [[1.0, 3.0], [2.0, 4.0]])


GARBAGE_UFF = {
    "text": ("hello, this is not a universal file\n", "not a Universal File"),
    "binary": (bytes(range(256)) * 4, "not a Universal File"),
    "empty": ("", "not a Universal File"),
    "not_closed": ("    -1\n    55\nrest of a dataset that never ends\n", "not a Universal File"),
    "unsupported_set": ("    -1\n  9999\nwhatever\n    -1\n", r"no dataset 55.*\[9999\]"),
}


@pytest.mark.parametrize("case", sorted(GARBAGE_UFF))
def test_garbage_uff_refused(tmp_path, case):
    content, message = GARBAGE_UFF[case]
    p = tmp_path / f"garbage_{case}.uff"
    (p.write_bytes if isinstance(content, bytes) else p.write_text)(content)
    with pytest.raises(InputError, match=message) as info:
        read_modes(p)
    assert p.name in str(info.value)


def test_truncated_and_corrupt_dataset_55_refused(tmp_path):
    good = tmp_path / "good.uff"
    write_modes_uff(_frame_data(), good)
    lines = good.read_text().splitlines(keepends=True)
    # Cut a dataset after a node number, or inside a record of values, then close it.
    cut = tmp_path / "cut.uff"
    cut.write_text("".join(lines[:13]) + "    -1\n")
    half = tmp_path / "half.uff"
    half.write_text("".join(lines[:11]) + lines[11][:30] + "\n    -1\n")
    # Corrupt a header number.
    bad = tmp_path / "bad.uff"
    bad.write_text("".join(lines).replace("         1         2         3", "         1         X         3", 1))
    for p in (cut, half, bad):
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # no pyuff warning leaks either
            with pytest.raises(InputError) as info:
                read_modes_uff(p)
        assert p.name in str(info.value)


def test_uff_inconsistent_nodes_other_analysis_and_only_other_datasets(tmp_path):
    r = ([1.0, 0.5], [0.0, 0.2], [0.0, 0.0])
    p = tmp_path / "nodes.uff"
    _pyuff_normal_modes(p, [[1, 2], [1, 3]], [1.0, 2.0], [r, r])
    with pytest.raises(InputError, match=r"nodes.uff: dataset\[1\].node_nums: node list differs"):
        read_modes_uff(p)

    p = tmp_path / "frf.uff"
    uff = pyuff.UFF(str(p))
    uff.write_sets(pyuff.prepare_55(
        model_type=1, analysis_type=5, data_ch=2, spec_data_type=8, data_type=2, n_data_per_node=3,
        node_nums=np.array([1, 2]), load_case=1, freq_step_n=1, freq=10.0,
        r1=np.ones(2), r2=np.ones(2), r3=np.ones(2),
    ), mode="add")
    with pytest.raises(InputError, match=r"frf.uff: dataset\[0\]: .*analysis type 5"):
        read_modes_uff(p)

    p = tmp_path / "nodes_only.uff"
    pyuff.UFF(str(p)).write_sets(pyuff.prepare_15(
        node_nums=[1, 2], def_cs=[0, 0], disp_cs=[0, 0], color=[1, 1],
        x=[0.0, 1.0], y=[0.0, 0.0], z=[0.0, 0.0],
    ), mode="add")
    with pytest.raises(InputError, match=r"nodes_only.uff: no dataset 55.*\[15\]"):
        read_modes_uff(p)


def test_uff_write_refuses_dofs_it_cannot_hold(tmp_path):
    d = MeasuredModes(sensors=[(3, "storey")], frequencies_hz=[2.0], shapes=[[1.0]])
    with pytest.raises(InputError, match=r"m.uff: sensors\[0\]: .*only ux, uy, uz, rx, ry, rz"):
        write_modes_uff(d, tmp_path / "m.uff")
    assert _files(tmp_path) == []


@pytest.mark.parametrize("spec_type, outcome", [(2, "stress"), (3, "strain"), (5, "temperature"), (8, None),
                                                (12, None), (0, "warn")])
def test_uff_of_a_non_displacement_data_type_is_refused(tmp_path, spec_type, outcome):
    # Dataset 55 record 6: a stress or strain field at the nodes is no mode shape;
    # velocity and acceleration of a normal mode are (up to scale and sign).
    p = tmp_path / f"type{spec_type}.uff"
    r = ([1.0, 0.5], [0.0, 0.2], [0.0, 0.0])
    _pyuff_normal_modes(p, [[1, 2], [1, 2]], [1.0, 2.0], [r, r], spec_data_type=spec_type)
    if outcome in (None, "warn"):
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            d = read_modes_uff(p)
        np.testing.assert_allclose(d.shapes[:, 0], [1.0, 0.5, 0.2])
        said = [str(w.message) for w in caught if "read as displacement" in str(w.message)]
        assert len(said) == (1 if outcome == "warn" else 0)
        assert not said or p.name in said[0]
    else:
        with pytest.raises(InputError, match=rf"{p.name}: dataset\[0\].spec_data_type: .*{outcome}.* is not a mode shape"):
            read_modes_uff(p)
