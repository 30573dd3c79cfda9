"""The `jaxupdate` command end to end: outputs, refusals, exit codes, nothing written on failure."""

import json
import subprocess
import sys

import numpy as np
import pytest

from jaxupdate.cli._main import main
from jaxupdate import MeasuredModes
from jaxupdate.io import write_matrix_model, write_modes_json

from test_model_file import GOOD, shear_building


def run(*args, cwd=None):
    proc = subprocess.run([sys.executable, "-m", "jaxupdate", *map(str, args)], capture_output=True, text=True, cwd=cwd)
    assert "Traceback" not in proc.stdout + proc.stderr
    return proc


@pytest.fixture(scope="module")
def example(tmp_path_factory):
    d = tmp_path_factory.mktemp("example")
    proc = run("example", "garteur", d)
    assert proc.returncode == 0, proc.stderr
    return d


def test_example_and_correlate_end_to_end(example):
    out = example / "corr.json"
    proc = run("correlate", example / "garteur_model.toml", example / "garteur_measured.json", "--json", out)
    assert proc.returncode == 0, proc.stderr
    data = json.loads(out.read_text())
    assert len(data["pairs"]) >= 6
    first = data["pairs"][0]
    assert {"test", "model", "frequency_error_pct", "mac"} <= set(first)
    # the hidden perturbation lowers the first frequency by tens of percent
    assert first["test"] == 1 and first["model"] == 1 and first["frequency_error_pct"] > 30
    assert "MAC" in proc.stdout and "test-model" in proc.stdout
    # the Universal File gives the same pairs (UFF keeps 6 significant digits)
    out2 = example / "corr_uff.json"
    assert main(["correlate", str(example / "garteur_model.toml"), str(example / "garteur_measured.uff"), "--json", str(out2)]) == 0
    data2 = json.loads(out2.read_text())
    assert [(p["test"], p["model"]) for p in data2["pairs"]] == [(p["test"], p["model"]) for p in data["pairs"]]
    np.testing.assert_allclose([p["mac"] for p in data2["pairs"]], [p["mac"] for p in data["pairs"]], atol=1e-4)


def test_modes_json(example, capsys):
    out = example / "modes.json"
    assert main(["modes", str(example / "garteur_model.toml"), "--count", "3", "--json", str(out)]) == 0
    data = json.loads(out.read_text())
    np.testing.assert_allclose([m["frequency_hz"] for m in data["modes"]], [47.92, 76.98, 285.42], atol=0.006)
    assert data["rigid_body_modes"] == 3 and len(data["modes"][0]["shape"]) == 222
    assert "3 rigid-body mode" in capsys.readouterr().out


def refused(capsys, argv, code=2):
    assert main([str(a) for a in argv]) == code
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("jaxupdate: error: ")
    return err[0]


def test_broken_model_is_refused_and_nothing_written(tmp_path, example, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text(GOOD.replace("A = 6.0e-3", "A = -1.0"))
    out = tmp_path / "out.json"
    line = refused(capsys, ["correlate", bad, example / "garteur_measured.json", "--json", out])
    assert str(bad) in line and "sections.column.A" in line
    assert not out.exists()


def test_broken_measured_files_are_refused(tmp_path, example, capsys):
    good = json.loads((example / "garteur_measured.json").read_text())
    cases = {
        "nan": lambda d: d["modes"][1].__setitem__("frequency_hz", float("nan")),
        "negative": lambda d: d["modes"][0].__setitem__("frequency_hz", -3.0),
        "short shape": lambda d: d["modes"][2]["shape"].pop(),
        "unknown sensor node": lambda d: d["sensors"].__setitem__(3, [999, "ux"]),
    }
    for name, corrupt in cases.items():
        data = json.loads(json.dumps(good))
        corrupt(data)
        path = tmp_path / f"{name.replace(' ', '_')}.json"
        path.write_text(json.dumps(data).replace("NaN", "NaN"))
        out = tmp_path / "never.json"
        line = refused(capsys, ["correlate", example / "garteur_model.toml", path, "--json", out])
        assert str(path) in line, (name, line)
        assert "modes[" in line or "sensors[" in line, (name, line)
        assert not out.exists()
    garbage = tmp_path / "garbage.uff"
    garbage.write_text("this is not a universal file\n")
    assert str(garbage) in refused(capsys, ["correlate", example / "garteur_model.toml", garbage])


def test_output_never_over_an_input(example, capsys):
    model = example / "garteur_model.toml"
    before = model.read_bytes()
    line = refused(capsys, ["correlate", model, example / "garteur_measured.json", "--json", model])
    assert "overwrite" in line and model.read_bytes() == before


def test_mechanism_exits_3(tmp_path, capsys):
    path = tmp_path / "mech.toml"
    # pinned bases and a beam pinned at both ends: the portal sways with no energy (a single pin would
    # leave a rigid-body rotation, which is no mechanism)
    path.write_text(GOOD.replace('supports = [[1, "ux uy rz"], [4, "ux uy"]]', 'supports = [[1, "ux uy"], [4, "ux uy"]]')
                    .replace('springs = [[4, "rz", 1.0e6]]', 'releases = [[2, "i", "rz"], [2, "j", "rz"]]'))
    line = refused(capsys, ["modes", path], code=3)
    assert "mechanism: 1 zero-energy modes where its supports and springs allow 0" in line
    assert str(path) in line  # the refusal names the file


def test_matrix_model_and_bad_arguments(tmp_path, capsys):
    K0, M0, Kj, names, labels = shear_building()
    path = tmp_path / "sb.npz"
    write_matrix_model(path, K0, M0, Kj, np.zeros_like(Kj), names, labels)
    w2, v = np.linalg.eigh(np.linalg.solve(np.sqrt(M0), np.linalg.solve(np.sqrt(M0), K0).T))
    phi = np.linalg.solve(np.sqrt(M0), v)
    meas = MeasuredModes(sensors=((1, "ux"), (2, "ux"), (3, "ux"), (4, "ux")), frequencies_hz=np.sqrt(w2) / (2 * np.pi), shapes=-3.0 * phi)
    mpath = tmp_path / "sb_modes.json"
    write_modes_json(meas, mpath)
    out = tmp_path / "c.json"
    assert main(["correlate", str(path), str(mpath), "--json", str(out)]) == 0
    pairs = json.loads(out.read_text())["pairs"]
    assert [p["model"] for p in pairs] == [1, 2, 3, 4]
    np.testing.assert_allclose([p["mac"] for p in pairs], 1.0, atol=1e-12)
    np.testing.assert_allclose([p["frequency_error_pct"] for p in pairs], 0.0, atol=1e-9)
    capsys.readouterr()
    with pytest.raises(SystemExit) as info:
        main(["modes", str(path), "--count", "0"])
    assert info.value.code == 2


def test_subprocess_refusal_has_no_traceback(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text('{"format": "jaxupdate.model/1", "nodes": [[1, 0, 0]], ')
    proc = run("modes", bad)
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0 and str(bad) in proc.stderr and "JSON syntax error" in proc.stderr


def grid_frame(n_col=9, n_lev=21, n_per=3):
    """A multi-storey, multi-bay frame with clamped bases, members meshed in `n_per` elements."""
    from jaxupdate.model._frame import FrameSpec, validate

    joint = lambda c, l: 1 + c + n_col * l
    nodes = [(joint(c, l), 1.0 * c, 1.0 * l) for l in range(n_lev) for c in range(n_col)]
    members = [(joint(c, l), joint(c, l + 1)) for c in range(n_col) for l in range(n_lev - 1)]
    members += [(joint(c, l), joint(c + 1, l)) for c in range(n_col - 1) for l in range(1, n_lev)]
    xy = {n: (x, y) for n, x, y in nodes}
    elements, nid, eid = [], len(nodes) + 1, 1
    for a, b in members:
        chain = [a]
        for k in range(1, n_per):
            t = k / n_per
            nodes.append((nid, xy[a][0] + t * (xy[b][0] - xy[a][0]), xy[a][1] + t * (xy[b][1] - xy[a][1])))
            chain.append(nid)
            nid += 1
        chain.append(b)
        for i, j in zip(chain[:-1], chain[1:]):
            elements.append((eid, i, j, "steel", "s"))
            eid += 1
    return validate(FrameSpec(
        name="grid", mass="consistent", materials={"steel": {"E": 2.1e11, "rho": 7850.0}},
        sections={"s": {"A": 6e-3, "I": 7.56e-6}}, nodes=tuple(nodes), elements=tuple(elements),
        supports=tuple((joint(c, 0), ("ux", "uy", "rz")) for c in range(n_col)),
    ))


def test_large_frame_takes_the_sparse_path(tmp_path, capsys):
    # About 2600 free DOFs: above the threshold, `load_model` builds a
    # SparseAffineModel and modal analysis runs shift-invert eigsh; a dense
    # LAPACK subset solve of the same matrices checks it.
    import scipy.linalg

    from jaxupdate import frame_affine_model
    from jaxupdate.io import load_model, write_model_file

    spec = grid_frame()
    path = tmp_path / "grid.toml"
    write_model_file(spec, path)
    assert not load_model(path, params=[]).affine.dense
    out = tmp_path / "modes.json"
    assert main(["modes", str(path), "--count", "4", "--json", str(out)]) == 0
    f = [m["frequency_hz"] for m in json.loads(out.read_text())["modes"]]
    K, M = (np.asarray(a) for a in frame_affine_model(spec, params=[]).matrices())
    lam = scipy.linalg.eigh(K, M, subset_by_index=[0, 3], eigvals_only=True)
    np.testing.assert_allclose(f, np.sqrt(lam) / (2 * np.pi), rtol=1e-8)


def test_arguments_are_checked_before_any_work(tmp_path, example, capsys):
    model, meas = example / "garteur_model.toml", example / "garteur_measured.json"
    out = tmp_path / "u.toml"
    # an empty --params is no request for the defaults
    line = refused(capsys, ["localize", model, meas, "--params", ""])
    assert "--params" in line and "comma list" in line
    # a tolerance of 1 (NaN quantile) or 0 (infinite one), a negative seed: argparse's refusal, exit 2
    for argv in (["localize", model, meas, "--tol", "1"], ["localize", model, meas, "--tol", "0"],
                 ["localize", model, meas, "--tol", "nan"], ["example", "garteur", str(tmp_path / "x"), "--seed", "-1"]):
        with pytest.raises(SystemExit) as info:
            main([str(a) for a in argv])
        assert info.value.code == 2
        assert "strictly between 0 and 1" in capsys.readouterr().err or argv[0] == "example"
    # a missing --out folder is reported under --out, not --json
    line = refused(capsys, ["update", model, meas, "--out", tmp_path / "nowhere" / "u.toml"])
    assert ": --out: folder" in line and "does not exist" in line
    # a user's folder with its own index.html is refused before any work
    site = tmp_path / "site"
    site.mkdir()
    (site / "index.html").write_text("mine")
    line = refused(capsys, ["update", model, meas, "--out", out, "--report", site])
    assert "--report" in line and (site / "index.html").read_text() == "mine" and not out.exists()


def test_library_arguments_are_checked():
    from jaxupdate.base._errors import InputError
    from jaxupdate.updating._localization import localize
    from jaxupdate.updating._update import update

    for kw, field in (({"tol": 1.0}, "tol"), ({"tol": 0.0}, "tol"), ({"mac_threshold": 1.5}, "mac_threshold"),
                      ({"max_params": 0}, "max_params")):
        with pytest.raises(InputError, match=rf"argument: {field}: expected"):
            localize(None, None, "subspace", **kw)
        with pytest.raises(InputError, match=rf"argument: {field}: expected"):
            update(None, None, **kw)


def test_refusal_quotes_a_short_excerpt(tmp_path, capsys):
    bad = tmp_path / "long.json"
    doc = {"format": "x" * 600}
    bad.write_text(json.dumps(doc))
    line = refused(capsys, ["modes", bad])
    # the excerpt is short whatever the temporary folder's path (longer under pytest-xdist)
    assert str(bad) in line and len(line) - len(str(bad)) < 150 and "..." in line
