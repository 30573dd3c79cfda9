"""The paper-study notebook runs as a script on its reduced setting and draws its figures."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "notebooks" / "paper_study.py"
EXPECTED = [
    "table1_mac_initial.png",
    "fig05_frf_initial.png",
    "fig06_subdomains_perturbed.png",
    "fig07_subspace_path.png",
    "fig08_fuzzy_path.png",
    "fig08b_fuzzy_corrections.png",
    "table3_mac_subspace.png",
    "table4_mac_fuzzy.png",
    "fig09_frf_subspace.png",
    "fig10_frf_fuzzy.png",
    "fig11_subspace_linear_per_mode.png",
    "fig12_fuzzy_nonlinear_per_mode.png",
    "fig_default_path.png",
    "fig_default_frf.png",
    "fig_default_selected.png",
]


@pytest.mark.slow
def test_paper_study_runs_in_quick_mode(tmp_path):
    env = dict(os.environ, JAXUPDATE_QUICK="1", MPLBACKEND="Agg", JAXUPDATE_FIGURES=str(tmp_path / "figs"))
    proc = subprocess.run([sys.executable, str(SCRIPT)], cwd=ROOT, env=env, capture_output=True, text=True, timeout=1800)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert "Table 2: correlation of the initial model" in proc.stdout
    assert "hits among the first 13 selections" in proc.stdout
    assert "the true structure (noise floor)" in proc.stdout and "oracle chi-square" in proc.stdout
    for name in EXPECTED:
        f = tmp_path / "figs" / name
        assert f.exists() and f.stat().st_size > 0, name
