"""The square tower of `test_symmetric3d.py` with a damaged column: pairs the test structure barely splits.

A column weakened about both axes alike splits the tower's repeated bending
pairs by 2e-5 to 8e-5, too little for a test to measure the split modes: it
gives one mode per pair (one pole takes the pair) or two in a basis of the
pair's span that is not the split one (several references). The residual
compares them with the best vectors of each pair's span (`_distance.cluster_slots`,
`cluster_turn`); compared mode by mode, the true parameters fitted worse
than the nominal model and the column was named first in none of these cases.
"""

import json

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np
import pytest
from test_symmetric3d import SENSORS, identified_from_frfs, square_tower

from jaxupdate import MeasuredModes, sensor_indices
from jaxupdate.cli._main import main
from jaxupdate.modal._pairing import model_clusters
from jaxupdate.correlation._distance import ModalProblem
from jaxupdate.updating._localization import localize
from jaxupdate.modal._analysis import modal_analysis
from jaxupdate.model._loaded import LoadedModel
from jaxupdate.model._frames import frame_affine_model
from jaxupdate.examples.garteur import add_noise
from jaxupdate.io import read_modes


@pytest.fixture(scope="module")
def tower():
    spec = square_tower()
    return spec, LoadedModel(frame_affine_model(spec), spec, "square tower")


#: a column's bending per seed (storeys 1 and 2: a column above moves the frequencies too little to be named
#: at this noise, C23.EI -30 % fits as well as C31.EI)
COLUMNS = {0: ("C12.EI", -0.4), 1: ("C14.EI", -0.5), 2: ("C21.EI", -0.5)}


def _measured_pairs(spec, name, value, seed, *, one_per_pair: bool):
    """The damaged tower's 8 lowest modes at the sensors, each near-repeated pair measured as a random
    basis of its span (two modes, as several references give a pair they cannot split) or as one
    random combination of its members at their mean frequency (one pole takes the pair); noise as in
    `test_symmetric3d.py`."""
    truth = frame_affine_model(spec, params=[name])
    modes = modal_analysis(truth, np.array([value]), count=8)
    f, phi = modes.elastic_frequencies_hz, modes.elastic_shapes[list(sensor_indices(truth, SENSORS))]
    pairs = model_clusters(f)
    assert pairs == [[0, 1], [3, 4], [5, 6]], f
    rng = np.random.default_rng(seed)
    freqs, shapes = [], []
    for i in (0, 2, 3, 5, 7):
        pair = next((c for c in pairs if c[0] == i), [i])
        angle = rng.uniform(0.0, np.pi)
        c, s = np.cos(angle), np.sin(angle)
        turned = phi[:, pair] @ (np.array([[c, -s], [s, c]]) if len(pair) == 2 else np.ones((1, 1)))
        if one_per_pair:
            freqs.append(f[pair].mean())
            shapes.append(turned[:, 0])
        else:
            freqs += list(f[pair])
            shapes += list(turned.T)
    fz, zz = add_noise(np.array(freqs), np.array(shapes).T, 0.2, 2.0, rng)
    return MeasuredModes(sensors=tuple(SENSORS), frequencies_hz=fz, shapes=zz, frequency_pct=0.1, shape_pct=2.0)


@pytest.mark.slow
@pytest.mark.parametrize("one_per_pair", [True, False], ids=["one mode per pair", "a turned basis"])
@pytest.mark.parametrize("seed", sorted(COLUMNS))
def test_a_column_measured_through_pairs_it_barely_splits_is_named_first(tower, seed, one_per_pair):
    # Compared mode by mode (with one member of each pair, or each test mode with its own member):
    # - one mode per pair: the truth fitted about as badly as the nominal model (seed 0: chi-square 3,973
    #   against 6,094; seed 2: 12,579 against 10,908), and no seed named the column first (seed 0:
    #   C24.EI, B3.EI, B2.rhoA);
    # - a turned basis: the truth fitted far worse (seed 0: 7,856 against 242), and a beam was named on
    #   every seed (B1.rhoA, B1.rhoA, B3.EI).
    # Turned in each pair's span, the truth fits at the noise (seed 0: 52 against 161; 95 against 242)
    # and every seed names the column first.
    spec, model = tower
    name, value = COLUMNS[seed]
    measured = _measured_pairs(spec, name, value, seed, one_per_pair=one_per_pair)
    problem = ModalProblem(model.affine, measured)
    assert len(problem.partial_cluster_warnings()) == (3 if one_per_pair else 0) and problem.n_turns == 3
    p = np.zeros(model.affine.n_params)
    nominal = problem.chi2(p, problem.pair(p)[0])
    p[model.affine.param_names.index(name)] = value
    truth = problem.chi2(p, problem.pair(p)[0])
    assert truth < 0.5 * nominal and truth < 2.0 * problem.dof(1), (truth, nominal, problem.dof(1))
    result = localize(model, measured)
    assert result.selected and result.selected[0] == name, (seed, result.selected, result.stop_reason)
    assert np.all(np.isfinite(result.std)), result.std
    assert abs(result.values[0] - value) <= 3 * result.std[0] + 0.03, (result.values, result.std)


@pytest.mark.slow
def test_from_frfs_a_column_that_barely_splits_the_pairs_is_named(tower, tmp_path, capsys):
    # a column's bending at -40 % splits each bending pair by 2e-5: identified from FRFs, one mode per pair
    spec, _ = tower
    files = identified_from_frfs(spec, "C12.EI", -0.4, tmp_path)
    assert read_modes(files["modes.json"]).n_modes == 5  # three pairs, two single modes
    # before the span residual: C34.EA, C13.EI, C12.EI and a mass were named, the fit did not converge
    assert main(["update", files["sq.toml"], files["modes.json"], "--out", files["u.toml"], "--json", files["u.json"]]) == 0
    out = capsys.readouterr()
    assert (out.out + out.err).count("best-fitting vector of their span") == 3, out.out
    data = json.loads((tmp_path / "u.json").read_text())
    (pick,) = data["selected"]
    assert pick["name"] == "C12.EI" and abs(pick["value"] + 0.4) <= 3 * pick["std"] + 0.01, pick
