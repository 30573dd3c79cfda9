"""`jaxupdate example tower` end to end: `update` names the hidden brace damage and corrects it."""

import json

import jax

jax.config.update("jax_enable_x64", True)

import pytest

from jaxupdate.cli._main import main
from jaxupdate.modal._analysis import modal_analysis
from jaxupdate.model._frames import frame_affine_model
from jaxupdate.examples.tower import HIDDEN
from jaxupdate.io import read_model_file


@pytest.mark.slow
def test_tower_update_names_the_weakened_brace(tmp_path, capsys):
    # 56 candidates (EA and EI of every column, beam group and brace; the
    # default kinds give 144 and take four times as long on a loaded 2-core box)
    assert main(["example", "tower", str(tmp_path)]) == 0
    model, measured = tmp_path / "tower_model.toml", tmp_path / "tower_measured.uff"
    out, js = tmp_path / "updated.toml", tmp_path / "u.json"
    report = tmp_path / "report"
    assert main(["update", str(model), str(measured), "--params", "EA,EI", "--out", str(out), "--json", str(js),
                 "--report", str(report)]) == 0
    # the report of a space frame: its change figure is drawn in 3-D (the plane one failed on x, y, z nodes)
    assert (report / "changes.png").stat().st_size > 10_000 and "changes.png" in (report / "index.html").read_text()
    data = json.loads(js.read_text())
    first = data["selected"][0]
    assert first["name"] == HIDDEN[0]
    assert abs(first["value"] - HIDDEN[1]) <= 3 * first["std"] + 0.01
    used = [r for r in data["after"]["pairs"] if r["test"] in data["used_test_modes"]]
    assert max(abs(r["frequency_error_pct"]) for r in used) < 0.2  # the noise: +-0.1 % on frequencies
    updated = read_model_file(out)
    assert "brace@X12" in updated.sections
    f = modal_analysis(frame_affine_model(updated, params=[]), count=8).elastic_frequencies_hz
    for r in data["after"]["pairs"]:
        assert f[r["model"] - 1] == pytest.approx(r["f_model_hz"], rel=1e-9)
