"""Studies (`jaxupdate study`, `jaxupdate.study`): synthetic data, study files, the output folder, and
the same study serial and on a 2-worker Dask `LocalCluster` (with a worker killed mid-study, and an
interruption resumed)."""

from __future__ import annotations

import dataclasses
import json
import os
import signal
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg
from _frames import portal

from jaxupdate import InputError
from jaxupdate.study._study import localization_score, realization_data
from jaxupdate.study._report import summarize
from jaxupdate.io import write_model_file
from jaxupdate.study._file import read_study

N_SEEDS = 12  # each realization is a whole update; seeds 1-12 draw each of the three candidates (C1.EI at 11)

STUDY = """format = "jaxupdate.study/1"
name = "portal, one stiffness loss drawn per seed"
model = "portal.toml"
seeds = "1-{n}"
[update]
params = "EI"
method = "subspace"
max_params = 1
hold_out = "none"
[synthetic]
n_modes = 5
sensors = [[2, "ux"], [3, "ux"], [3, "uy"], [4, "uy"], [5, "uy"], [6, "ux"]]
draw = {{among = ["C1.EI", "B1.EI", "C2.EI"], count = 1, range = [-0.4, -0.2]}}
[noise]
eigenvalue_pct = {eig}
shape_pct = 3.0
"""


def _write_study(folder: Path, n=N_SEEDS, eig=0.5, name="study.toml") -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    if not (folder / "portal.toml").exists():
        write_model_file(portal(2), folder / "portal.toml")
    path = folder / name
    path.write_text(STUDY.format(n=n, eig=eig), encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def spec(tmp_path_factory) -> Path:
    return _write_study(tmp_path_factory.mktemp("study"))


# ---- synthetic data against independent references ------------------------------------------


def test_noise_free_synthetic_data_are_the_eigenpairs_of_the_hidden_model(tmp_path):
    st = read_study(_write_study(tmp_path, eig=0.0))
    st = dataclasses.replace(st, synthetic=dataclasses.replace(st.synthetic, shape_pct=0.0))
    meas, truth = realization_data(st, 7)
    ((name, value),) = truth
    assert name in ("C1.EI", "B1.EI", "C2.EI") and -0.4 <= value <= -0.2
    # K(p), M(p) of the hidden effect from the influence matrices, then scipy's dense eigensolve.
    a = st.model.affine
    Kj, Mj = a.influence_dense(a.param_index(name))
    K = np.asarray(a.K0) + value * Kj
    M = np.asarray(a.M0) + value * Mj
    lam, phi = scipy.linalg.eigh(K, M)
    np.testing.assert_allclose(meas.frequencies_hz, np.sqrt(lam[:5]) / (2 * np.pi), rtol=1e-10)
    rows = [a.dof_index(f"{n}:{d}") for n, d in meas.sensors]
    for k in range(5):
        z, ref = meas.shapes[:, k], phi[rows, k]
        assert abs(z @ ref) ** 2 / ((z @ z) * (ref @ ref)) > 1 - 1e-10  # MAC 1: same shape up to scale


def test_noise_stays_within_the_paper_bounds_and_depends_on_the_seed_alone(spec):
    st = read_study(spec)
    clean = read_study(_write_study(spec.parent / "clean", eig=0.0))
    m1, t1 = realization_data(st, 3)
    m2, t2 = realization_data(st, 3)
    assert t1 == t2 and np.array_equal(m1.frequencies_hz, m2.frequencies_hz) and np.array_equal(m1.shapes, m2.shapes)
    m0, t0 = realization_data(clean, 3)
    assert t0 == t1  # the hidden effect is drawn before the noise, from the same seed
    ratio = (m1.frequencies_hz / m0.frequencies_hz) ** 2 - 1.0  # eigenvalue noise: |r| p / 100, |r| <= 1
    assert np.all(np.abs(ratio) <= 0.005 + 1e-12) and np.any(np.abs(ratio) > 1e-4)
    assert not np.array_equal(realization_data(st, 4)[0].frequencies_hz, m1.frequencies_hz)


# ---- the study file -------------------------------------------------------------------------


@pytest.mark.parametrize(
    "edit, field",
    [
        (("method = \"subspace\"", "method = \"best\""), "update.method"),
        (("max_params = 1", "max_params = 0"), "update.max_params"),
        (("[noise]", "[noise]\nlevel = 3"), "noise.level"),
        ((f"seeds = \"1-{N_SEEDS}\"", "seeds = \"5-1\""), "seeds"),
        (("count = 1", "count = 4"), "synthetic.draw.count"),
        (("model = \"portal.toml\"", "model = \"missing.toml\""), "model"),
        (("params = \"EI\"", "params = \"EI,stiff\""), "update.params"),
        (("[update]", "colour = 1\n[update]"), "colour"),
        (("\"C2.EI\"]", "\"C9.EI\"]"), "synthetic.draw.among[2]"),
        (("[6, \"ux\"]", "[6, \"rz\"], [99, \"ux\"]"), "synthetic.sensors[6]"),
    ],
)
def test_bad_study_file_is_refused_naming_the_field(tmp_path, edit, field):
    path = _write_study(tmp_path)
    path.write_text(path.read_text().replace(*edit), encoding="utf-8")
    with pytest.raises(InputError) as exc:
        read_study(path)
    assert exc.value.source == str(path) and exc.value.field == field


def test_digest_follows_the_spec_and_the_model_file_but_not_the_seed_list(tmp_path):
    base = read_study(_write_study(tmp_path)).digest
    assert read_study(_write_study(tmp_path, n=30)).digest == base
    assert read_study(_write_study(tmp_path, eig=0.7)).digest != base
    (tmp_path / "portal.toml").write_text((tmp_path / "portal.toml").read_text().replace("25.0", "26.0"))
    assert read_study(_write_study(tmp_path)).digest != base


def test_the_readme_example_study_file_reads(tmp_path):
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text(encoding="utf-8")
    section = readme[readme.index("A study file, `jaxupdate.study/1`"):]
    text = section[section.index("```toml") + 7 : section.index("```", section.index("```toml") + 7)]
    write_model_file(portal(2), tmp_path / "portal.toml")
    (tmp_path / "s.toml").write_text(text, encoding="utf-8")
    st = read_study(tmp_path / "s.toml")
    assert [r.id for r in st.realizations][-1] == "method-fuzzy" and len(st.realizations) == 201
    meas, truth = realization_data(st, 5)
    assert truth[0] == ("mass.4", 5.0) and meas.n_sensors == 2 and meas.frequency_pct == 0.5


def test_garteur_study_draws_the_localization_benchmarks_data():
    from jaxupdate.examples.garteur import (
        garteur_measured,
        garteur_perturbation,
        perturbed_parameters,
    )

    st = read_study(Path(__file__).resolve().parents[1] / "benchmarks" / "garteur_study.toml")
    assert len(st.realizations) == 8 and st.model.affine.n_params == 66
    meas, truth = realization_data(st, 3)
    ref = garteur_measured(3, perturbation=garteur_perturbation(3))
    assert np.array_equal(meas.frequencies_hz, ref.frequencies_hz) and np.array_equal(meas.shapes, ref.shapes)
    assert [n for n, _ in truth] == perturbed_parameters(garteur_perturbation(3))


# ---- summary ------------------------------------------------------------------------------


def _record(i, names, values, truth):
    sel = [{"name": n, "value": v, "std": 0.01, "unit": "relative change"} for n, v in zip(names, values)]
    return {"id": f"r{i}", "seed": i, "status": "done", "selected": sel, "time_s": 1.0, "worker": "w",
            "truth": [{"name": n, "value": v} for n, v in truth],
            "score": localization_score(list(names), [n for n, _ in truth]), "gain": {}}


def test_summary_counts_names_spreads_and_localization_rates():
    recs = [
        _record(0, ["C1.EI"], [-0.30], [("C1.EI", -0.3)]),
        _record(1, ["C1.EI", "B1.EI"], [-0.20, 0.01], [("C1.EI", -0.25)]),
        _record(2, ["B1.EI"], [-0.40], [("C2.EI", -0.4)]),
        {"id": "r3", "seed": 3, "status": "failed", "error": "NumericalError: x", "selected": [], "time_s": 0.1},
    ]
    s = summarize(recs)
    assert (s["n_done"], s["n_failed"]) == (3, 1)
    c1 = s["named"]["C1.EI"]
    assert (c1["count"], c1["first"], c1["true_in"]) == (2, 2, 2)
    assert c1["value"]["mean"] == pytest.approx(-0.25) and c1["value"]["std"] == pytest.approx(np.std([-0.3, -0.2], ddof=1))
    assert c1["error_vs_truth"]["mean"] == pytest.approx((0.0 + 0.05) / 2)
    loc = s["localization"]
    assert loc["rate_exact"] == pytest.approx(1 / 3) and loc["rate_all_true_named"] == pytest.approx(2 / 3)
    assert loc["mean_false_named"] == pytest.approx(2 / 3)
    assert s["truth_never_named"] == ["C2.EI"]


# ---- serial against a 2-worker LocalCluster -----------------------------------------------


@pytest.fixture(scope="module")
def serial(spec, tmp_path_factory):
    from jaxupdate import study

    return study(spec, tmp_path_factory.mktemp("serial") / "out", serial=True)


@pytest.fixture(scope="module")
def client():
    from distributed import Client

    from jaxupdate.study._run import local_cluster

    cluster = local_cluster(2)
    c = Client(cluster)
    yield c
    c.close()
    cluster.close()


def _same(a: list[dict], b: list[dict]) -> None:
    assert [r["id"] for r in a] == [r["id"] for r in b]
    for x, y in zip(a, b):
        assert x["status"] == y["status"] == "done", (x.get("error"), y.get("error"))
        assert [s["name"] for s in x["selected"]] == [s["name"] for s in y["selected"]], x["id"]
        for s, t in zip(x["selected"], y["selected"]):
            assert abs(s["value"] - t["value"]) <= 1e-10 and abs(s["std"] - t["std"]) <= 1e-10 * max(1.0, abs(s["std"]))
        assert x["truth"] == y["truth"]
        for g in ("before_used", "after_used"):
            assert x["gain"][g]["max_abs_frequency_error_pct"] == pytest.approx(y["gain"][g]["max_abs_frequency_error_pct"], abs=1e-8)


@pytest.mark.slow
def test_serial_study_names_the_hidden_effect_and_writes_its_folder(serial):
    assert len(serial.records) == N_SEEDS and not serial.lost
    loc = serial.summary["localization"]
    # One effect of 20-40 % among three, 0.5 % eigenvalue noise: the subspace method's first pick is right.
    assert loc["rate_exact"] >= 0.9, loc
    assert len({r["truth"][0]["name"] for r in serial.records}) == 3  # the draws cover the three candidates
    out = serial.paths["json"].parent
    assert len(list((out / "realizations").glob("*.json"))) == N_SEEDS
    doc = json.loads(serial.paths["json"].read_text())
    assert len(doc["realizations"]) == N_SEEDS and doc["summary"]["n_done"] == N_SEEDS
    assert serial.paths["csv"].read_text().count("\n") == N_SEEDS + 1
    assert (out / "report" / "named.png").stat().st_size > 1000
    assert "<table>" in serial.paths["report"].read_text()


@pytest.mark.slow
def test_local_cluster_with_a_worker_killed_gives_the_serial_results(spec, serial, client, tmp_path):
    from jaxupdate import study

    pids = client.run(os.getpid)  # worker address -> its process id
    killed, seen = [], []

    def kill_one(rec):
        # After the 4th record, one worker process is killed (SIGKILL, as the OOM killer does), its task lost with it.
        seen.append(rec["id"])
        if len(seen) == 4:
            victim = min(pids)
            killed.append(victim)
            os.kill(pids[victim], signal.SIGKILL)

    res = study(spec, tmp_path / "out", client=client, on_result=kill_one)
    assert killed and killed[0] not in set(client.scheduler_info()["workers"])  # the nanny started a new one
    assert not res.lost and len(res.ran) == N_SEEDS
    _same(serial.records, res.records)
    assert len({r["worker"] for r in res.records}) >= 2
    assert len(list((tmp_path / "out" / "realizations").glob("*.json"))) == N_SEEDS


@pytest.mark.slow
def test_interrupted_study_keeps_its_records_and_resumes(spec, serial, client, tmp_path):
    from jaxupdate import study

    out = tmp_path / "out"
    seen = []

    def interrupt(rec):
        seen.append(rec["id"])
        if len(seen) == 3:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        study(spec, out, client=client, on_result=interrupt)
    kept = {p.stem for p in (out / "realizations").glob("*.json")}
    assert set(seen) <= kept and len(kept) >= 3
    assert not (out / "results.json").exists()
    res = study(spec, out, client=client)
    assert set(res.resumed) == kept and len(res.ran) == N_SEEDS - len(kept)
    _same(serial.records, res.records)
    # A changed spec (another noise level) is refused on the same folder, before any work.
    with pytest.raises(InputError) as exc:
        study(_write_study(spec.parent, eig=0.6, name="changed.toml"), out, client=client)
    assert exc.value.field == "study.json"


@pytest.mark.slow
def test_command_runs_a_study_and_refuses_a_bad_one(spec, serial, tmp_path, capsys):
    from jaxupdate.cli._main import main

    small = _write_study(spec.parent, n=2, name="small.toml")
    assert main(["study", str(small), "--out", str(tmp_path / "o"), "--serial", "--json", str(tmp_path / "s.json")]) == 0
    assert json.loads((tmp_path / "s.json").read_text())["n_done"] == 2
    assert "2 run now, 0 resumed" in capsys.readouterr().out
    assert main(["study", str(small), "--out", str(tmp_path / "o"), "--serial"]) == 0
    assert "0 run now, 2 resumed" in capsys.readouterr().out
    bad = spec.parent / "bad.toml"
    bad.write_text(small.read_text().replace("jaxupdate.study/1", "jaxupdate.study/9"))
    assert main(["study", str(bad), "--out", str(tmp_path / "o2"), "--serial"]) == 2
    err = capsys.readouterr().err
    assert "bad.toml: format:" in err and not (tmp_path / "o2").exists()


def test_a_realization_the_engine_refuses_is_a_failed_record(tmp_path):
    from jaxupdate.study._study import run_realization

    path = _write_study(tmp_path)
    # A column without bending stiffness: a mechanism, refused by the modal analysis.
    path.write_text(path.read_text().replace(
        'draw = {among = ["C1.EI", "B1.EI", "C2.EI"], count = 1, range = [-0.4, -0.2]}',
        'hidden = [{name = "C1.EI", value = -1.0}]'), encoding="utf-8")
    st = read_study(path)
    rec = run_realization(st, st.realizations[0])
    assert rec["status"] == "failed" and rec["error"].startswith("NumericalError") and rec["selected"] == []
    s = summarize([rec])
    assert (s["n_done"], s["n_failed"]) == (0, 1) and s["failed"][0]["id"] == "seed-1"


def test_json_study_file_reads_as_its_toml_twin(spec, tmp_path):
    import tomllib

    data = tomllib.loads(spec.read_text())
    (tmp_path / "portal.toml").write_bytes((spec.parent / "portal.toml").read_bytes())
    (tmp_path / "study.json").write_text(json.dumps(data), encoding="utf-8")
    a, b = read_study(spec), read_study(tmp_path / "study.json")
    assert a.digest == b.digest and a.realizations == b.realizations and a.options == b.options


def test_measured_data_with_noise_per_realization(spec, tmp_path):
    from jaxupdate.io import write_modes_json

    meas, _ = realization_data(read_study(spec), 11)
    (tmp_path / "portal.toml").write_bytes((spec.parent / "portal.toml").read_bytes())
    write_modes_json(meas, tmp_path / "test.json")
    head, rest = spec.read_text().split("[update]")
    body = "[update]" + rest[: rest.index("[synthetic]")]
    plain = head + 'measured = "test.json"\n' + body
    (tmp_path / "plain.toml").write_text(plain, encoding="utf-8")
    (tmp_path / "noisy.toml").write_text(plain + "[noise]\neigenvalue_pct = 2.0\nshape_pct = 0.0\n", encoding="utf-8")
    m0, t0 = realization_data(read_study(tmp_path / "plain.toml"), 4)
    assert t0 is None and np.array_equal(m0.frequencies_hz, meas.frequencies_hz) and np.array_equal(m0.shapes, meas.shapes)
    m1, _ = realization_data(read_study(tmp_path / "noisy.toml"), 4)
    ratio = (m1.frequencies_hz / meas.frequencies_hz) ** 2 - 1.0
    assert np.all(np.abs(ratio) <= 0.02 + 1e-12) and np.any(np.abs(ratio) > 1e-4)
    assert np.array_equal(m1.shapes, meas.shapes) and m1.frequency_pct == meas.frequency_pct
