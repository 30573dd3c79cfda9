"""The correlation table: one row per paired test and model mode (frequencies, errors, MAC, scale factor).

The pairing is `modal._pairing.pair_modes`; the measures are `modal._mac`.
"""

from __future__ import annotations

import numpy as np

from ..base._custom_types import Shapes
from ..modal._mac import frequency_error_pct, mac, modal_scale_factor, shape_error_pct, shape_norm_error_pct
from ..modal._pairing import Pairing, pair_modes, two_d


def correlation_table(
    phi_test: Shapes,
    phi_model: Shapes,
    f_test,
    f_model,
    pairing: Pairing | None = None,
    *,
    mac_threshold: float = 0.5,
) -> list[dict]:
    """One JSON-ready row per test-model pair: indices, frequencies, errors, MAC.

    Each row is a dict of Python ints and floats with keys

    - `test`, `model`: 1-based mode numbers (as in the `--json` output),
    - `f_test_hz`, `f_model_hz`,
    - `frequency_error_pct`: signed, `frequency_error_pct(f_test, f_model)`,
    - `mac`,
    - `shape_error_pct`, `shape_norm_error_pct`: the paper's Err_ev and Errn_ev,
      with the test shape scaled to the model shape,
    - `msf`: that scale factor (test shape times `msf` ~ model shape).

    **Arguments:**

    - `phi_test`, `phi_model`: `(sensor, mode)` shapes at the same sensors.
    - `f_test`, `f_model`: their frequencies in Hz.
    - `pairing`: the pairs to report; by default `pair_modes(phi_test, phi_model,
      f_test, f_model, mac_threshold=mac_threshold)`.
    - `mac_threshold`: used only when `pairing` is not given.

    **Returns:**

    A list of dicts, in the order of `pairing` (by test mode).
    """
    phi_test, phi_model = two_d(phi_test), two_d(phi_model)
    f_test = np.asarray(f_test, dtype=np.float64).reshape(-1)
    f_model = np.asarray(f_model, dtype=np.float64).reshape(-1)
    if f_test.size != phi_test.shape[1] or f_model.size != phi_model.shape[1]:
        raise ValueError(
            f"f_test, f_model: expected {phi_test.shape[1]} and {phi_model.shape[1]} frequencies, "
            f"got {f_test.size} and {f_model.size}"
        )
    if pairing is None:
        pairing = pair_modes(phi_test, phi_model, f_test, f_model, mac_threshold=mac_threshold)
    if pairing.n_pairs == 0:
        return []
    phi_model = pairing.rotate(phi_model)
    t, mm = pairing.test, pairing.model
    z_s, z_m = phi_test[:, t], phi_model[:, mm]
    df = np.asarray(frequency_error_pct(f_test[t], f_model[mm]))
    macs = np.asarray(mac(z_s, z_m)).diagonal()
    err = np.asarray(shape_error_pct(z_s, z_m))
    errn = np.asarray(shape_norm_error_pct(z_s, z_m))
    msf = np.asarray(modal_scale_factor(z_m, z_s))
    return [
        {
            "test": int(t[k]) + 1,
            "model": int(mm[k]) + 1,
            "f_test_hz": float(f_test[t[k]]),
            "f_model_hz": float(f_model[mm[k]]),
            "frequency_error_pct": float(df[k]),
            "mac": float(macs[k]),
            "shape_error_pct": float(err[k]),
            "shape_norm_error_pct": float(errn[k]),
            "msf": float(msf[k]),
        }
        for k in range(pairing.n_pairs)
    ]
