"""The paper's Table 2 (Attia et al., VSD 2018): reference data, not results of ours.

:data:`PAPER_PASSIVE` and :data:`PAPER_ACTIVE` hold the measures of its passive and active
columns; :func:`rms_rows` and :func:`paper_row_ratios` give the 7 RMS rows (heave at the IMU,
pitch, roll, tyre loads 1-4) as active / passive, the ratios a design is scored against.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

#: Table 2 of the paper, passive columns (bumpy road at 20 m/s, ISO class C at 10 m/s).
PAPER_PASSIVE: dict[str, dict[str, float | list[float]]] = {
    "bumpy": {
        "peak_zddot_m": 3.855, "rms_zddot_m": 1.638, "peak_thetaddot": 2.163,
        "rms_thetaddot": 0.971, "peak_phiddot": 0.969, "rms_phiddot": 0.420,
        "rms_eta": [0.202, 0.146, 0.217, 0.249], "peak_mu": [0.322, 0.230, 0.690, 0.772],
    },
    "iso-C": {
        "peak_zddot_m": 1.397, "rms_zddot_m": 0.454, "peak_thetaddot": 1.242,
        "rms_thetaddot": 0.443, "peak_phiddot": 1.797, "rms_phiddot": 0.595,
        "rms_eta": [0.122, 0.121, 0.071, 0.072], "peak_mu": [0.198, 0.192, 0.202, 0.226],
    },
}
#: The paper's Table 2, active column (its LQG), for the same two roads.
PAPER_ACTIVE: dict[str, dict[str, float | list[float]]] = {
    "bumpy": {
        "peak_zddot_m": 0.662, "rms_zddot_m": 0.302, "peak_thetaddot": 0.215,
        "rms_thetaddot": 0.107, "peak_phiddot": 0.089, "rms_phiddot": 0.043,
        "rms_eta": [0.067, 0.021, 0.029, 0.042], "peak_mu": [0.802, 0.747, 0.854, 0.865],
    },
    "iso-C": {
        "peak_zddot_m": 0.624, "rms_zddot_m": 0.193, "peak_thetaddot": 0.563,
        "rms_thetaddot": 0.164, "peak_phiddot": 0.740, "rms_phiddot": 0.225,
        "rms_eta": [0.115, 0.128, 0.092, 0.095], "peak_mu": [0.252, 0.379, 0.310, 0.372],
    },
}


def rms_rows(m: dict[str, float | list[float]]) -> NDArray[np.float64]:
    """The 7 RMS rows of a Table 2 column (heave, pitch, roll, eta1-4), (7,)."""
    eta = m["rms_eta"]
    assert isinstance(eta, list)
    return np.array([m["rms_zddot_m"], m["rms_thetaddot"], m["rms_phiddot"], *eta], dtype=float)


def paper_row_ratios(road: str) -> NDArray[np.float64]:
    """The paper's active / passive ratio of each of the 7 RMS rows on ``road`` (bumpy's for
    roads the paper has not), (7,)."""
    key = road if road in PAPER_ACTIVE else "bumpy"
    return rms_rows(PAPER_ACTIVE[key]) / rms_rows(PAPER_PASSIVE[key])
