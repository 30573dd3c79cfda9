"""FRFs simulated from a frame model by modal superposition, with noise (the tests' measurement)."""

import numpy as np

from jaxupdate import frame_affine_model, modal_analysis
from jaxupdate.correlation._frf import receptance
from jaxupdate.data._frf_data import MeasuredFRF


def simulated_frf(spec, names, values, sensors, excitations, f_max, *, n_lines=1601, damping=0.02, noise=1e-3,
                  seed=0, n_modes=20, kind="receptance"):
    """FRFs of the truth model (`spec` with `names` at `values`) at `sensors` x `excitations`.

    Noise: complex Gaussian, standard deviation `noise` times the largest |H| of each FRF,
    on every line. Returns `(MeasuredFRF, modes)` with `modes` the truth's `Modes`.
    """
    truth = frame_affine_model(spec, params=list(names))
    md = modal_analysis(truth, np.asarray(values, float), count=n_modes)
    f = np.linspace(0.0, f_max, n_lines)
    out = [truth.dof_index(f"{n}:{d}") for n, d in sensors]
    inp = [truth.dof_index(f"{n}:{d}") for n, d in excitations]
    phi = md.elastic_shapes
    zeta = np.broadcast_to(np.asarray(damping, float), md.elastic_frequencies_hz.shape)
    h = np.transpose(np.asarray(receptance(md.elastic_frequencies_hz, phi[out], phi[inp], f, zeta)), (1, 2, 0))
    rng = np.random.default_rng(seed)
    scale = noise * np.max(np.abs(h), axis=2, keepdims=True)
    h = h + scale * (rng.standard_normal(h.shape) + 1j * rng.standard_normal(h.shape)) / np.sqrt(2)
    w = 2 * np.pi * f
    if kind == "mobility":
        h = h * (1j * w)
    elif kind == "accelerance":
        h = h * (-(w**2))
    return MeasuredFRF(f, h, sensors, excitations, kind=kind), md
