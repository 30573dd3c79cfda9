"""`jaxupdate update --posterior`: the posterior of the final fit's parameters from the command line (issue 32).

The pinned portal with a hidden 10 % loss of C1.EI (noise 0.1 % / 1 %): the
selection names it, NUTS samples it, and the JSON, the printed table and the
ArviZ-style arrays carry the draws; mode 6 is held out, and the posterior
predictive of every test mode's frequency is checked against `scipy.linalg.eigh`
at the draws' median. The sampler itself is checked against the closed form and
the Laplace intervals in `test_posterior.py`.
"""

import json

import numpy as np
import pytest
import scipy.linalg

from jaxupdate import MeasuredModes, frame_affine_model, modal_analysis
from jaxupdate.cli._main import main
from jaxupdate.examples.garteur import add_noise
from jaxupdate.io import write_model_file, write_modes_json

from _frames import portal


@pytest.mark.slow
def test_update_posterior_writes_json_table_and_draws(tmp_path, capsys):
    spec = portal(4, pinned=True)
    truth = frame_affine_model(spec, params=["C1.EI"])
    md = modal_analysis(truth, np.array([-0.1]), count=6)
    sensors = tuple((n, d) for n, _, _ in spec.nodes[1:-1] for d in ("ux", "uy"))
    rows = [truth.dof_index(f"{n}:{d}") for n, d in sensors]
    f, z = add_noise(md.elastic_frequencies_hz, md.elastic_shapes[rows], 0.2, 1.0, np.random.default_rng(3))
    write_model_file(spec, tmp_path / "portal.toml")
    write_modes_json(MeasuredModes(sensors=sensors, frequencies_hz=f, shapes=z, frequency_pct=0.1, shape_pct=1.0),
                     tmp_path / "test.json")
    js, npz = tmp_path / "u.json", tmp_path / "draws.npz"
    argv = ["update", str(tmp_path / "portal.toml"), str(tmp_path / "test.json"), "--out", str(tmp_path / "u.toml"),
            "--json", str(js), "--params", "EI", "--hold-out", "6", "--posterior-draws", "200",
            "--posterior-chains", "2", "--posterior-warmup", "150", "--posterior-npz", str(npz),
            "--report", str(tmp_path / "report")]
    assert main(argv) == 0
    captured = capsys.readouterr()
    out = captured.out
    # the progress of each chain: the warmup's end, each tenth of the draws
    assert "posterior: chain 1/2: warmup done" in captured.err and "posterior: chain 2/2: 200/200 draws" in captured.err
    assert "posterior: chain 1/2: 20/200 draws" in captured.err
    doc = json.loads(js.read_text())
    post, sel = doc["posterior"], doc["selected"]
    assert [p["name"] for p in post["parameters"]] == [r["name"] for r in sel] and sel[0]["name"] == "C1.EI"
    for p, r in zip(post["parameters"], sel):
        assert {"median", "q05", "q95", "r_hat", "ess_bulk", "ess_tail"} <= set(p)
        assert p["q05"] < p["median"] < p["q95"] and p["map"] == pytest.approx(r["value"], rel=1e-12)
        # the 90 % interval of a well-identified parameter spans about 2 x 1.645 linearized std
        assert 2.0 < (p["q95"] - p["q05"]) / r["std"] < 4.6
    assert post["chains"] == 2 and post["draws"] == 200 and isinstance(post["divergences"], int)
    assert "posterior (NUTS, 2 chains x 200 draws" in out and f"posterior draws: {npz}" in out
    arrays = np.load(npz)
    assert arrays["posterior/C1.EI"].shape == (2, 200)
    np.testing.assert_allclose(np.median(arrays["posterior/C1.EI"]), post["parameters"][0]["median"], rtol=1e-12)

    # the posterior predictive: every paired test mode, the held-out one marked
    pred = post["predicted"]
    assert [r["test"] for r in pred] == [1, 2, 3, 4, 5, 6] and pred[-1]["role"] == "held out"
    assert all(r["role"] == "used" for r in pred[:-1]) and "posterior predictive of the frequencies" in out
    if [r["name"] for r in sel] == ["C1.EI"]:  # (what the selection names on this seed)
        # one parameter, and each frequency a monotone function of it: the median frequency over the 200
        # thinned draws is the frequency at their median parameter, to second order in the spacing of the two
        # middle draws (about 1e-5 relative apart: 1e-10)
        flat = arrays["posterior/C1.EI"].reshape(-1)
        pick = np.unique(np.linspace(0, flat.size - 1, 200).round().astype(int))
        K, M = (np.asarray(a) for a in truth.matrices(np.array([np.median(flat[pick])])))
        f_ref = np.sqrt(scipy.linalg.eigh(K, M, eigvals_only=True)[:6]) / (2 * np.pi)
        np.testing.assert_allclose([r["median_hz"] for r in pred], f_ref[[r["model"] - 1 for r in pred]], rtol=1e-8)
    for r in pred:
        # the data are drawn from the model class the posterior is over: each measured frequency within 4 of its
        # predictive standard deviations (1 - 6e-5 per mode for a Gaussian)
        assert r["predictive_q05_hz"] < r["median_hz"] < r["predictive_q95_hz"] and abs(r["z"]) < 4
        assert r["mac_min"] > 0.99  # the draws' modes are the final model's (well separated: 1 to round-off)
    # the report: the posterior's tables and its three figures
    page = (tmp_path / "report" / "index.html").read_text()
    assert "Posterior (NUTS, 2 chains x 200 draws" in page and "Posterior predictive of the frequencies" in page
    for png in ("posterior_marginals.png", "posterior_predictive.png"):
        assert (tmp_path / "report" / png).stat().st_size > 10_000 and png in page
