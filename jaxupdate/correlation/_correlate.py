"""Library-level steps the commands are made of: modal analysis and correlation of a model with test data."""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np

from ..base._arguments import count, fraction
from ..base._checks import unit_slip_message
from ..base._constants import EXTRA_MODES, MAC_THRESHOLD
from ..modal._pairing import FREQ_WINDOW, pair_modes
from ._table import correlation_table
from ..modal._mac import comac, mac
from ..modal._analysis import Modes, modal_analysis, pairing_modes
from ..model._loaded import LoadedModel, sensor_rows
from ..data._measured import MeasuredModes

DEFAULT_MAC_THRESHOLD = MAC_THRESHOLD


@dataclasses.dataclass(frozen=True)
class Correlation:
    """Test modes against model modes at the sensors.

    `pairs` are the JSON-ready rows of `correlation_table` (1-based mode
    numbers, model modes counted among the elastic ones), `mac_matrix` is
    `(test, model)`, `unpaired_test` are 1-based test mode numbers left without
    a partner, `comac` is per sensor over the pairs. Where the model has
    clusters of repeated frequencies, its shapes there are the basis the
    pairing turned to the test shapes (`Pairing.clusters`), in `mac_matrix`
    and `comac` too; `out_of_window` are the 1-based test modes refused a
    MAC partner for its frequency; `model_shapes` are the model's elastic
    shapes at the sensors as paired (clusters rotated), `(sensor, model mode)`.
    """

    pairs: list[dict]
    mac_matrix: np.ndarray
    unpaired_test: list[int]
    comac: np.ndarray
    model_frequencies_hz: np.ndarray
    modes: Modes
    rows: np.ndarray
    out_of_window: list[int] = dataclasses.field(default_factory=list)
    model_shapes: np.ndarray | None = None

    def to_json(self, sensors) -> dict:
        return {
            "pairs": self.pairs,
            "unpaired_test": self.unpaired_test,
            "out_of_window_test": self.out_of_window,
            "mac_matrix": np.round(self.mac_matrix, 6).tolist(),
            "model_frequencies_hz": self.model_frequencies_hz.tolist(),
            "comac": [{"sensor": [int(n), d], "comac": float(c)} for (n, d), c in zip(sensors, self.comac)],
        }


def correlate(
    model: LoadedModel,
    measured: MeasuredModes,
    p=None,
    *,
    n_model_modes: int | None = None,
    mac_threshold: float = DEFAULT_MAC_THRESHOLD,
    freq_window: float | None = FREQ_WINDOW,
) -> Correlation:
    """Pair the model's elastic modes with the measured ones and compute the correlation.

    By default the model gives `n_test + EXTRA_MODES` (6) elastic modes to pair from (all when
    it has fewer), so that swapped and missing modes find their partner. The
    pairing rule (MAC within a relative frequency window `freq_window`, unless
    the MAC is overwhelming; clusters rotated) is `pair_modes`'.
    """
    mac_threshold = fraction(mac_threshold, "mac_threshold")
    n_model_modes = None if n_model_modes is None else count(n_model_modes, "n_model_modes")
    rows = sensor_rows(model.affine, measured.sensors, measured.source, model.source)
    n_modes = measured.n_modes + EXTRA_MODES if n_model_modes is None else int(n_model_modes)
    modes = pairing_modes(modal_analysis(model.affine, p, count=n_modes), measured.frequencies_hz)
    phi_model = modes.elastic_shapes[rows]
    f_model = modes.elastic_frequencies_hz
    slip = unit_slip_message(measured.frequencies_hz, f_model, measured.source)
    if slip:
        warnings.warn(slip, UserWarning, stacklevel=2)
    pairing = pair_modes(
        measured.shapes, phi_model, measured.frequencies_hz, f_model, mac_threshold=mac_threshold, freq_window=freq_window
    )
    # the table rotates the pairing's clusters itself: it takes the model's own shapes
    pairs = correlation_table(measured.shapes, phi_model, measured.frequencies_hz, f_model, pairing)
    phi_model = pairing.rotate(phi_model)
    if pairing.n_pairs:
        c = np.asarray(comac(phi_model[:, pairing.model], measured.shapes[:, pairing.test]))
    else:
        c = np.zeros(len(rows))
    return Correlation(
        pairs=pairs,
        mac_matrix=np.asarray(mac(measured.shapes, phi_model)),
        unpaired_test=[int(t) + 1 for t in pairing.unpaired_test],
        comac=c,
        model_frequencies_hz=f_model,
        modes=modes,
        rows=rows,
        out_of_window=[int(t) + 1 for t in pairing.out_of_window],
        model_shapes=np.asarray(phi_model),
    )
