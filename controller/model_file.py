"""Reading and checking a saved controller model (the ``.npz`` of ``bench control/identify``).

:func:`load_model_file` reads every array at once (a file cut short fails here, not in the
middle of a test) and checks what the closed loop needs: each array's shape against the
number of states ``n``, finite values, a positive force limit, and that the loop the file
implies is stable on its own design model: the state feedback ``A - Bf K`` and the Kalman
predictor ``A - L C`` (the separation principle: the LQG loop's poles are the two sets) both
with spectral radius below 1. A gain scaled by 1e6 or a NaN entry is refused at load.
"""

from __future__ import annotations

import math
import zipfile
import zlib
from pathlib import Path
from typing import Any

import numpy as np

#: Shape of each array; ``"n"`` is the number of states of the design model.
SHAPES: dict[str, tuple[int | str, ...]] = {
    "kf_A": ("n", "n"), "kf_Bf": ("n", 4), "kf_C": (3, "n"), "kf_Df": (3, 4),
    "kf_M": ("n", 3), "kf_L": ("n", 3), "kf_P": ("n", "n"), "K": (4, "n"),
    "bias": (3,), "noise_variance": (3,),
}  # fmt: skip
OPTIONAL_SHAPES: dict[str, tuple[int | str, ...]] = {
    "lqr_H": (4, 4), "rough_K": (4, "n"), "rough_H": (4, 4), "rough_levels": (2,)}
SCALARS = ("rate_hz", "force_limit", "calibration_samples", "method")


def _fail(src: Path, what: str) -> ValueError:
    return ValueError(f"controller model {str(src)!r}: {what}")


def load_model_file(path: str | Path) -> dict[str, Any]:
    """Every array of a saved model, checked (see the module docstring).

    Returns
    -------
    dict
        ``kf_A (n, n)``, ``kf_Bf (n, 4)``, ``kf_C (3, n)``, ``kf_Df (3, 4)``, ``kf_M, kf_L
        (n, 3)``, ``kf_P (n, n)``, ``K (4, n)`` N per state unit, ``bias, noise_variance (3,)``,
        ``lqr_H (4, 4)`` or absent, ``rough_K (4, n)``, ``rough_H (4, 4)`` and
        ``rough_levels (2,)`` (m/s^2)^2 or absent (a road-adaptive LQG), ``rate_hz`` Hz,
        ``force_limit`` N, ``calibration_samples`` int, ``method`` str; plus any other arrays
        stored.

    Raises
    ------
    FileNotFoundError
        No such file.
    ValueError
        Not a readable ``.npz``, a missing or malformed entry, or an unstable loop.
    """
    src = Path(path)
    if not src.is_file():
        raise FileNotFoundError(f"controller model {str(src)!r} not found")
    try:
        with np.load(src, allow_pickle=False) as z:
            if not hasattr(z, "files"):
                raise _fail(src, "a bare array: expected the .npz saved by bench "
                            "control/identify")
            data = {k: np.array(z[k]) for k in z.files}
    except (OSError, EOFError, zipfile.BadZipFile, zlib.error, KeyError) as exc:
        raise _fail(src, f"not a model file saved by bench control/identify (.npz): "
                    f"{str(exc)[:80]}") from None
    except ValueError as exc:
        if str(exc).startswith("controller model"):
            raise
        raise _fail(src, f"not a model file saved by bench control/identify (.npz): "
                    f"{str(exc)[:80]}") from None
    for name in (*SHAPES, *SCALARS):
        if name not in data:
            raise _fail(src, f"missing {name!r}: expected a model saved by bench "
                        "control/identify")
    check_model_arrays(data, src)
    return data


def check_model_arrays(data: dict[str, Any], src: Path) -> None:
    """Shapes, finite values, scalars and closed-loop stability (``ValueError`` naming one)."""
    n = int(np.shape(data["kf_A"])[0]) if np.ndim(data["kf_A"]) == 2 else -1
    if n < 1:
        raise _fail(src, f"kf_A of shape {np.shape(data['kf_A'])}: expected (n, n)")
    for name, shape in (*SHAPES.items(), *((k, s) for k, s in OPTIONAL_SHAPES.items()
                                             if k in data)):
        want = tuple(n if d == "n" else d for d in shape)
        arr = data[name]
        if arr.shape != want or not np.issubdtype(arr.dtype, np.number):
            raise _fail(src, f"{name} of shape {arr.shape} ({arr.dtype}): expected {want} "
                        "numbers")
        if not np.all(np.isfinite(arr)):
            raise _fail(src, f"{name} holds NaN or infinite values: expected finite numbers")
    for name, lo, hi, unit in (("rate_hz", 10.0, 2000.0, "Hz"), ("force_limit", 0.0, 1e6, "N")):
        try:
            v = float(data[name])
        except (TypeError, ValueError):
            v = math.nan
        if not (math.isfinite(v) and lo < v <= hi):
            raise _fail(src, f"{name}={data[name]!r}: expected a number in ({lo:g}, {hi:g}] "
                        f"{unit}")
    if np.any(data["noise_variance"] < 0):
        raise _fail(src, "noise_variance < 0: expected variances >= 0")
    if ("rough_K" in data) != ("rough_levels" in data):
        raise _fail(src, "rough_K without rough_levels (or the reverse): expected both or "
                    "neither")
    if "rough_levels" in data and not 0 < data["rough_levels"][0] < data["rough_levels"][1]:
        raise _fail(src, f"rough_levels {data['rough_levels'].tolist()}: expected 0 < lo < hi")
    A, Bf, C, K, L = (np.asarray(data[k], dtype=float)
                      for k in ("kf_A", "kf_Bf", "kf_C", "K", "kf_L"))
    checks = [("state feedback A - Bf K", A - Bf @ K), ("Kalman predictor A - L C", A - L @ C)]
    if "rough_K" in data:
        checks.append(("rough-road feedback A - Bf rough_K",
                       A - Bf @ np.asarray(data["rough_K"], dtype=float)))
    for what, M in checks:
        try:
            rho = float(np.max(np.abs(np.linalg.eigvals(M))))
        except np.linalg.LinAlgError:
            rho = math.inf
        if not rho < 1.0:
            raise _fail(src, f"the {what} is unstable on the model's own design model "
                        f"(spectral radius {rho:.4g}): expected < 1")
