r"""Measured against model FRFs: the frequency response assurance criterion (FRAC) per FRF.

$$\mathrm{FRAC}_{jk} = \frac{|\sum_\omega H^x_{jk}(\omega)\,\overline{H^a_{jk}(\omega)}|^2}
  {\sum_\omega |H^x_{jk}|^2 \sum_\omega |H^a_{jk}|^2}$$

(Heylen, Lammens & Sas, *Modal Analysis Theory and Testing*, KU Leuven, 1997,
sec. A.9; the MAC of two FRFs over the lines of a band): 1 when the model FRF
is the measured one up to scale, lower when peaks are shifted or missing.
Model FRFs come from the model's modes by modal superposition (`_frf.py`),
with each paired mode damped as identified and the others at the mean
identified damping.
"""

from __future__ import annotations

import numpy as np

from ._frf import receptance
from ..model._loaded import sensor_rows


def frac(h_x: np.ndarray, h_a: np.ndarray) -> np.ndarray:
    """FRAC of each FRF: `h_x`, `h_a` are `(..., line)`; returns `(...)`."""
    num = np.abs(np.sum(h_x * np.conj(h_a), axis=-1)) ** 2
    den = np.sum(np.abs(h_x) ** 2, axis=-1) * np.sum(np.abs(h_a) ** 2, axis=-1)
    return np.where(den > 0, num / np.where(den > 0, den, 1.0), 0.0)


def model_receptance(model, corr, frf, freq_hz, damping_of_pairs: dict[int, float], default_damping: float) -> np.ndarray:
    """`(out, in, line)` receptance of the model modes in `corr` (a `Correlation`) at the FRF's points."""
    rows_out = sensor_rows(model.affine, frf.sensors, frf.source, model.source)
    rows_in = sensor_rows(model.affine, frf.excitations, frf.source, model.source)
    shapes = corr.modes.elastic_shapes
    f = corr.modes.elastic_frequencies_hz
    zeta = np.full(f.size, default_damping)
    for r in corr.pairs:
        if r["test"] in damping_of_pairs:
            zeta[r["model"] - 1] = damping_of_pairs[r["test"]]
    h = np.asarray(receptance(f, shapes[rows_out], shapes[rows_in], freq_hz, zeta))
    return np.transpose(h, (1, 2, 0))
