"""A bridge-like matrix model on the sparse path: the update writes what it computed, whatever fails after.

The model is what a commercial FE code exports: a two-span deck of ten
"slabs" whose stiffness influence matrices are the slabs' whole element
stiffness (so `K0 = sum_j K_j`), a lumped mass (the rotations are massless),
510 free DOFs (above `SPARSE_THRESHOLD`, so the engine runs sparse). A
footbridge of this kind once crashed at the very end of `update`
(`'SparseAffineModel' object has no attribute 'matrices'`) and wrote nothing.
"""

import json

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from jaxupdate import MeasuredModes
from jaxupdate.cli._main import OUTPUT_FAILED, main
from jaxupdate.io import load_model, read_matrix_model, write_matrix_model, write_model_file, write_modes_json
from jaxupdate.modal._analysis import modal_analysis
from jaxupdate.model._frame import FrameSpec, validate
from jaxupdate.model._sparse import SPARSE_THRESHOLD, SparseAffineModel
from jaxupdate.model._updated import updated_matrices

N_EL, LENGTH, SLABS = 170, 51.0, 10
HIDDEN = {"slab3.k": -0.3}


def deck_spec() -> FrameSpec:
    nodes = tuple((k + 1, LENGTH * k / N_EL, 0.0) for k in range(N_EL + 1))
    elements = tuple((k + 1, k + 1, k + 2, "c", "deck") for k in range(N_EL))
    per = N_EL // SLABS
    subdomains = {f"slab{s + 1}": tuple(range(s * per + 1, (s + 1) * per + 1)) for s in range(SLABS)}
    supports = ((1, ("ux", "uy")), (N_EL // 2 + 1, ("uy",)), (N_EL + 1, ("uy",)))
    return validate(FrameSpec(
        name="deck", mass="lumped", materials={"c": {"E": 3.5e10, "rho": 2500.0}},
        sections={"deck": {"A": 0.8, "I": 0.05}}, nodes=nodes, elements=elements, supports=supports,
        subdomains=subdomains,
    ))


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """The deck exported as a matrix model (`.mat`, sparse), its matrices, and measured modes of a hidden
    slab stiffness loss (0.2 % frequency noise, 1 % shape noise, 16 vertical sensors)."""
    folder = tmp_path_factory.mktemp("deck")
    write_model_file(deck_spec(), folder / "deck.toml")
    frame = load_model(folder / "deck.toml", kinds=("EA", "EI")).affine
    K0, M0 = frame.matrices_sparse()
    Kj = [frame.influence_sparse(frame.param_index(f"slab{s + 1}.EA"))[0]
          + frame.influence_sparse(frame.param_index(f"slab{s + 1}.EI"))[0] for s in range(SLABS)]
    names = [f"slab{s + 1}.k" for s in range(SLABS)]
    assert abs(K0 - sum(Kj)).max() <= 1e-12 * abs(K0).max()  # the slabs are the whole stiffness
    Mj = [sp.csr_matrix(K0.shape) for _ in names]
    write_matrix_model(folder / "deck.mat", K0, M0, Kj, Mj, names, frame.dof_labels)
    model = read_matrix_model(folder / "deck.mat")
    p = np.array([HIDDEN.get(n, 0.0) for n in names])
    modes = modal_analysis(model, p, count=5)
    sensors = [(n, "uy") for n in range(6, N_EL, 11) if n != N_EL // 2 + 1]
    rows = [model.dof_index(f"{n}:{d}") for n, d in sensors]
    rng = np.random.default_rng(0)
    f = modes.elastic_frequencies_hz * (1.0 + 0.002 * rng.standard_normal(5))
    z = modes.elastic_shapes[rows]
    z = z + 0.01 * np.abs(z).max(axis=0) * rng.standard_normal(z.shape)
    measured = MeasuredModes(sensors=tuple(sensors), frequencies_hz=f, shapes=z, frequency_pct=0.2, shape_pct=1.0)
    write_modes_json(measured, folder / "measured.json")
    return folder, (K0, M0, Kj, names), model


def test_the_export_is_sparse_with_massless_dofs(exported):
    _, (K0, _, _, _), model = exported
    assert isinstance(model, SparseAffineModel) and model.n_dof >= SPARSE_THRESHOLD
    assert len(model.massless) == N_EL + 1  # every rotation (lumped mass)


@pytest.mark.parametrize("suffix", [".mat", ".npz"])
def test_the_updated_matrices_are_written_on_the_sparse_path(exported, tmp_path, suffix):
    _, (K0, M0, Kj, names), model = exported
    p = np.linspace(-0.4, 0.5, len(names))
    K, M, Kj_new, Mj_new = updated_matrices(model, p, parts=set(names))
    path = tmp_path / f"updated{suffix}"
    write_matrix_model(path, K, M, Kj_new, Mj_new, names, model.dof_labels)
    back = read_matrix_model(path)
    assert isinstance(back, SparseAffineModel)
    K_back, M_back = back.matrices_sparse()
    reference = K0 + sum(pj * k for pj, k in zip(p, Kj))  # K0 + sum p_j K_j, from the builder's matrices
    assert abs(K_back - reference).max() <= 1e-12 * abs(reference).max()
    assert abs(M_back - M0).max() == 0.0
    # each slab's influence is now the updated slab: p_j = -1 of the written model still removes it
    for j, k in enumerate(Kj):
        assert abs(back.influence_sparse(j)[0] - (1.0 + p[j]) * k).max() <= 1e-12 * abs(k).max()
    assert len(back.massless) == len(model.massless)


@pytest.mark.slow
def test_update_keeps_its_result_when_the_report_fails(exported, tmp_path, monkeypatch, capsys):
    folder, (K0, M0, Kj, names), _ = exported

    def broken(*args, **kwargs):
        raise RuntimeError("disk full")

    monkeypatch.setattr("jaxupdate.report._report.write_report", broken)
    out, js = tmp_path / "updated.mat", tmp_path / "u.json"
    code = main(["--quiet", "update", str(folder / "deck.mat"), str(folder / "measured.json"), "--out", str(out),
                 "--json", str(js), "--report", str(tmp_path / "report")])
    err = capsys.readouterr().err
    assert code == OUTPUT_FAILED, err
    assert "the report was not written (RuntimeError: disk full)" in err
    doc = json.loads(js.read_text())
    assert doc["selected"][0]["name"] == "slab3.k"
    assert doc["selected"][0]["value"] == pytest.approx(HIDDEN["slab3.k"], abs=0.02)
    # the updated model was written too, and its modes are the JSON's "after" (shift-invert eigsh on its matrices)
    back = read_matrix_model(out)
    K, M = back.matrices_sparse()
    lam = np.sort(spla.eigsh(sp.csc_matrix(K), k=6, M=sp.csc_matrix(M), sigma=0.0, which="LM")[0])
    f = np.sqrt(lam) / (2.0 * np.pi)
    for r in doc["after"]["pairs"]:
        assert f[r["model"] - 1] == pytest.approx(r["f_model_hz"], rel=1e-8)
    assert not (tmp_path / "report").exists()
