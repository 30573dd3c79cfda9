"""The bundled reconstruction of the paper's frame meets the counts and frequencies of the reference note."""

import numpy as np
import pytest

from jaxupdate import modal_analysis
from jaxupdate.examples import garteur_measured, garteur_nominal, garteur_perturbation, garteur_sensors
from jaxupdate.examples.garteur import DEFAULT_PERTURBATION, perturbed_subdomains

# shared/reference/garteur-frame.md, "independently computed"
REFERENCE_HZ = [47.92, 76.98, 285.42, 325.00, 360.33, 363.29, 400.18, 434.45, 451.31]


def test_counts_and_frequencies(garteur):
    spec = garteur_nominal()
    assert len(spec.nodes) == 74 and len(spec.elements) == 78 and garteur.n_dof == 222
    assert len(spec.subdomains) == 33 and garteur.n_params == 66
    modes = modal_analysis(garteur, count=9)
    assert modes.n_rigid == 3
    np.testing.assert_allclose(modes.elastic_frequencies_hz, REFERENCE_HZ, atol=0.006)


def test_perturbations_have_the_papers_counts():
    for seed in (None, 0, 1, 2, 3):
        pert = garteur_perturbation(seed)
        assert len({(e, part) for e, part, _ in pert}) == 15
        assert len(perturbed_subdomains(pert)) == 8
    assert garteur_perturbation(None) == DEFAULT_PERTURBATION


def test_measured_data_and_noise():
    clean = garteur_measured(seed=0, eig_pct=0.0, shape_pct=0.0)
    noisy = garteur_measured(seed=0)
    assert clean.n_modes == 9 and clean.n_sensors == len(garteur_sensors()) == 40
    # the first frequency drops by tens of percent, as in the paper
    assert clean.frequencies_hz[0] < 0.7 * REFERENCE_HZ[0]
    lam_ratio = (noisy.frequencies_hz / clean.frequencies_hz) ** 2
    assert np.all(np.abs(lam_ratio - 1) <= 0.01 + 1e-12) and np.any(np.abs(lam_ratio - 1) > 0.002)
    dz = np.abs(noisy.shapes - clean.shapes) / np.abs(clean.shapes).max(axis=0)
    assert np.all(dz <= 0.1 + 1e-12) and dz.max() > 0.05
    assert noisy.frequency_pct == 0.5 and noisy.shape_pct == 10.0


def test_perturbed_parameters_and_the_truth_model():
    # the default perturbation's comment lists the subdomains and parts it touches
    from jaxupdate.examples import garteur_truth_model, perturbed_parameters

    assert perturbed_parameters(DEFAULT_PERTURBATION) == [
        "D00_3.EI", "D01_2.A", "D01_2.EI", "D11_1.EI", "H01_3.A", "H01_3.EI", "H10_2.A",
        "V10_2.A", "V10_2.EI", "V11_1.EI", "V20_1.A", "V20_1.EI",
    ]
    truth = garteur_truth_model(DEFAULT_PERTURBATION)
    assert truth.affine.n_params == 0
    clean = garteur_measured(seed=0, eig_pct=0.0, shape_pct=0.0)
    np.testing.assert_allclose(modal_analysis(truth.affine, count=9).elastic_frequencies_hz, clean.frequencies_hz,
                               rtol=1e-12)


@pytest.mark.slow
def test_oracle_detects_the_strong_perturbations_and_fits_to_the_noise():
    # The oracle's fit leaves only the model-form error (sub-beams vs
    # subdomains). The drop test refits without a perturbed subdomain: the fit
    # is nested, so dropping can only raise the chi-square; the big inertia
    # loss of the lowest modes (D11_1) carries far more evidence than chi2(1)'s
    # 99 % quantile (6.6), the weakest perturbation (D00_3, 3 % of one
    # sub-beam's EI) much less. Two subdomains rather than all eight: each
    # refit of ten parameters on the 222-DOF frame costs seconds.
    import scipy.stats

    from jaxupdate.updating._correction import fit_parameters, modes_of
    from jaxupdate.correlation._distance import ModalProblem
    from jaxupdate.examples import garteur_oracle, perturbed_parameters
    from jaxupdate.examples.garteur import garteur_model

    pert = DEFAULT_PERTURBATION
    measured = garteur_measured(seed=0, perturbation=pert)
    model = garteur_model()
    out = garteur_oracle(model, measured, pert, drop_test=False)
    fit = out["fit"]
    assert fit.names == tuple(perturbed_parameters(pert))
    assert fit.chi2 < 0.2 * fit.chi2_start
    assert fit.rank == len(fit.names) and np.all(np.isfinite(fit.std))  # the true set is identifiable
    # garteur_model() is the AffineModel; the rows of the oracle's fit (with the modes that joined it)
    problem = ModalProblem(model, measured, join=modes_of(fit))
    q = scipy.stats.chi2.ppf(0.99, 1)
    drop = {}
    for sd in ("D11_1", "D00_3"):
        rest = [n for n in fit.names if n.split(".")[0] != sd]
        start = np.array([v for n, v in zip(fit.names, fit.values) if n in rest])
        drop[sd] = fit_parameters(problem, rest, start=start).chi2 - fit.chi2
    assert all(d > -1e-6 * fit.chi2 for d in drop.values()), drop
    assert drop["D11_1"] > 10 * q and drop["D00_3"] < drop["D11_1"], drop
