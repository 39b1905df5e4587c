"""Frequency-response estimates of the 24 IMU paths (3 outputs x 8 inputs), with variance.

Two estimators, both on *aligned* arrays: ``u[k]`` is the command acting on tick ``k`` and ``y[k]``
the IMU sample of tick ``k`` (docs/CONTRACTS.md), so no extra delay is identified.

* :class:`StreamingFrf` for periodic multisine plans (the default). Each steady-state period gives
  an exact per-line ratio ``H_m = Y_m / U_m`` (no leakage, no window); ``H`` is the mean over
  periods, its variance the sample variance over periods divided by their number (the nonparametric
  noise estimate of Pintelon & Schoukens, 2012, ch. 2). Samples are fed as they arrive, in chunks
  of any size; each completed period updates the estimate.
* :func:`welch_frf` for noise excitation: the MIMO H1 estimator ``S_yu S_uu^-1`` with Welch
  averaging (Hann, 50% overlap), variance ``S_vv,ii [S_uu^-1]_jj / n_avg``.

Both report a per-path coherence ``gamma^2 = |H|^2 / (|H|^2 + n_avg * var)``: for a single-input
Welch estimate this is exactly the ordinary coherence; for the periodic estimate it is the
coherence of one period. Numerics are numpy FFTs; only the bookkeeping is written here.

``outputs="accelerations"`` turns the measured pitch and roll rates into the paper's angular
accelerations by the backward difference ``(q[k] - q[k-1]) / dt``, exactly in the frequency domain
(``(1 - e^{-j w dt}) / dt``); the noise is differentiated too (an automotive gyro at 500 Hz gives
~0.98 rad/s^2), and the variance shows it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy  # scipy.signal loads at its first use (~0.7 s): a node's loop needs none of it
from numpy.typing import NDArray

from controller.calibration import NoiseCalibration, calibrate, check_samples
from controller.excitation import ExcitationPlan

FloatArray = NDArray[np.float64]
ComplexArray = NDArray[np.complex128]

OUTPUT_KINDS = ("rates", "accelerations")


@dataclass
class FrfEstimate:
    """FRFs of the 24 paths on one frequency grid.

    Attributes
    ----------
    freqs_hz : ndarray, shape (nf,)
        Frequencies, Hz (for multisines: the union of all inputs' lines).
    H : ndarray of complex, shape (nf, 3, 8)
        Outputs ``[az (m/s^2), q, p (rad/s or rad/s^2)]`` per input ``[q1..q4 (m/s), F1..F4 (N)]``.
        NaN where the input was not excited (interleaved multisine grids).
    coherence : ndarray, shape (nf, 3, 8)
        Per-path coherence in [0, 1], NaN where not excited.
    variance : ndarray, shape (nf, 3, 8)
        Variance of the complex estimate ``E|H_hat - H|^2``, NaN where not excited.
    n_averages : int
        Periods (or Welch segments) averaged; the smallest over the inputs.
    outputs : str
        ``"rates"`` or ``"accelerations"``.
    rate_hz : float
        Sample rate of the data, Hz (the discrete model's ``1/dt``).
    """

    freqs_hz: FloatArray
    H: ComplexArray
    coherence: FloatArray
    variance: FloatArray
    n_averages: int
    outputs: str
    rate_hz: float = 500.0

    def excited(self) -> NDArray[np.bool_]:
        """Where a path has an estimate, shape (nf, 8) (True if finite for all 3 outputs)."""
        return np.all(np.isfinite(self.H), axis=1) & np.all(np.isfinite(self.variance), axis=1)

    def relative_std(self) -> FloatArray:
        """``sqrt(variance) / |H|``, shape (nf, 3, 8)."""
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.sqrt(self.variance) / np.abs(self.H)


def _check_outputs(outputs: str) -> str:
    if outputs not in OUTPUT_KINDS:
        raise ValueError(f"outputs={outputs!r}: expected one of {OUTPUT_KINDS}")
    return outputs


def _derivative_factor(freqs_hz: FloatArray, rate_hz: float) -> ComplexArray:
    """Backward difference ``(1 - z^-1) / dt`` on the unit circle, shape (nf,)."""
    z = np.exp(2j * np.pi * freqs_hz / rate_hz)
    return (1.0 - 1.0 / z) * rate_hz


def _coherence(H: ComplexArray, var_one: FloatArray) -> FloatArray:
    mag2 = np.abs(H) ** 2
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(mag2 + var_one > 0, mag2 / (mag2 + var_one), 0.0)


class StreamingFrf:
    """Period-by-period FRF estimator for a periodic :class:`ExcitationPlan`.

    Feed it every tick of the campaign from tick 0 (calibration, lead-in and all: it skips what it
    must and keeps the calibration samples).

    Parameters
    ----------
    plan : ExcitationPlan
        A periodic plan (:func:`controller.excitation.multisine_plan`).
    outputs : str
        ``"rates"`` (as measured) or ``"accelerations"`` (rates differentiated).
    """

    def __init__(self, plan: ExcitationPlan, outputs: str = "rates") -> None:
        if not plan.periodic or plan.excited is None:
            raise ValueError("plan: expected a periodic (multisine) plan; use welch_frf for noise")
        self.plan = plan
        self.outputs = _check_outputs(outputs)
        self._excited = plan.excited  # (n_blocks, nbins, 8)
        n_blocks, nbins, _ = self._excited.shape
        self._line_mask = np.any(self._excited, axis=(0, 2))  # union grid over blocks and inputs
        self._freqs_all = plan.freqs_hz()
        self._deriv = _derivative_factor(self._freqs_all, plan.rate_hz)
        self._sum = np.zeros((n_blocks, nbins, 3), dtype=complex)
        self._sum2 = np.zeros((n_blocks, nbins, 3))
        self._count = np.zeros(n_blocks, dtype=int)
        self._tick = 0
        self._ubuf = np.zeros((plan.period_samples, 8))  # one period, filled row by row: the
        self._ybuf = np.zeros((plan.period_samples, 3))  # period's close is two FFTs, no concat
        self._buffered = 0
        self._cal: list[FloatArray] = []

    @property
    def ticks_seen(self) -> int:
        """Samples received so far."""
        return self._tick

    def add(self, u: FloatArray, y: FloatArray) -> None:
        """Append aligned samples.

        Parameters
        ----------
        u : ndarray, shape (n, 8)
            Model inputs acting on these ticks ``[q1..q4 (m/s), F1..F4 (N)]``.
        y : ndarray, shape (n, 3)
            IMU samples of the same ticks ``[az (m/s^2), q, p (rad/s)]`` (bias may remain: it only
            touches the DC line, which is not used).
        """
        u = np.asarray(u, dtype=float).reshape(-1, 8)
        y = np.asarray(y, dtype=float).reshape(-1, 3)
        if u.shape[0] != y.shape[0]:
            raise ValueError(
                f"u has {u.shape[0]} rows, y has {y.shape[0]}: expected aligned arrays")
        if not (np.all(np.isfinite(u)) and np.all(np.isfinite(y))):
            raise ValueError("u, y: expected finite values, found NaN or inf")
        p = self.plan
        start = 0
        n = u.shape[0]
        while start < n:
            t = self._tick
            if t < p.calibration_samples:
                take = min(n - start, p.calibration_samples - t)
                self._cal.append(y[start:start + take])
                self._advance(take)
                start += take
                continue
            j = t - p.calibration_samples
            b, r = divmod(j, p.block_samples)
            if b >= p.n_blocks:
                self._advance(n - start)
                return
            if r < p.lead_in_samples:
                take = min(n - start, p.lead_in_samples - r)
                self._advance(take)
                start += take
                continue
            need = p.period_samples - self._buffered
            take = min(n - start, need)
            self._ubuf[self._buffered:self._buffered + take] = u[start:start + take]
            self._ybuf[self._buffered:self._buffered + take] = y[start:start + take]
            self._buffered += take
            self._advance(take)
            start += take
            if self._buffered == p.period_samples:
                self._close_period(b)

    def _advance(self, n: int) -> None:
        self._tick += n

    def _close_period(self, block: int) -> None:
        U = np.fft.rfft(self._ubuf, axis=0)  # (nbins, 8)
        Y = np.fft.rfft(self._ybuf, axis=0)  # (nbins, 3)
        self._buffered = 0
        exc = self._excited[block]
        lines = np.any(exc, axis=1)
        # One excited input per line in a block (orthogonal grids): H_m = Y / U_j.
        j_of_line = np.argmax(exc, axis=1)
        Uj = U[np.arange(U.shape[0]), j_of_line]
        Hm = np.zeros((U.shape[0], 3), dtype=complex)
        Hm[lines] = Y[lines] / Uj[lines, None]
        if self.outputs == "accelerations":
            Hm[:, 1:] *= self._deriv[:, None]
        self._sum[block] += Hm
        self._sum2[block] += np.abs(Hm) ** 2
        self._count[block] += 1

    def calibration(self) -> NoiseCalibration | None:
        """Noise calibration from the plan's zero-input ticks, once they are all in."""
        if self._tick < self.plan.calibration_samples or self.plan.calibration_samples < 2:
            return None
        return calibrate(check_samples(np.concatenate(self._cal), "calibration samples"))

    def periods_done(self) -> NDArray[np.int_]:
        """Completed periods per block, shape (n_blocks,)."""
        return self._count.copy()

    def estimate(self) -> FrfEstimate:
        """The current estimate on the union grid of excited lines (needs >= 2 periods per input
        for a variance; inputs with fewer are NaN)."""
        mask = self._line_mask
        nf = int(mask.sum())
        H = np.full((nf, 3, 8), np.nan + 0j)
        var = np.full((nf, 3, 8), np.nan)
        coh = np.full((nf, 3, 8), np.nan)
        n_avg: list[int] = []
        for b in range(self._excited.shape[0]):
            m = int(self._count[b])
            exc = self._excited[b][mask]  # (nf, 8)
            for j in np.flatnonzero(exc.any(axis=0)):
                n_avg.append(m)
                if m < 2:
                    continue
                rows = exc[:, j]
                mean = self._sum[b][mask][rows] / m
                s2 = np.maximum(self._sum2[b][mask][rows] - m * np.abs(mean) ** 2, 0.0) / (m - 1)
                H[rows, :, j] = mean
                var[rows, :, j] = s2 / m
                coh[rows, :, j] = _coherence(mean, s2)
        return FrfEstimate(self._freqs_all[mask].copy(), H, coh, var,
                           min(n_avg) if n_avg else 0, self.outputs, self.plan.rate_hz)

    def converged(self, coherence_min: float = 0.9, rel_std_max: float = 0.05,
                  min_fraction: float = 0.8) -> NDArray[np.bool_]:
        """Per input channel, whether its estimate meets the thresholds, shape (8,).

        An input has converged when at least ``min_fraction`` of its (line, output) entries have
        coherence >= ``coherence_min`` and relative standard deviation ``sqrt(var)/|H|`` <=
        ``rel_std_max`` (weak paths near the band edge never reach any threshold, hence the
        fraction). Needs >= 2 periods.
        """
        return self.progress(coherence_min, rel_std_max) >= min_fraction

    def progress(self, coherence_min: float = 0.9, rel_std_max: float = 0.05) -> FloatArray:
        """Fraction of each input's (line, output) entries meeting both thresholds, shape (8,)."""
        est = self.estimate()
        ok = (est.coherence >= coherence_min) & (est.relative_std() <= rel_std_max)
        have = np.isfinite(est.coherence)
        out = np.zeros(8)
        for j in range(8):
            n = have[:, :, j].sum()
            out[j] = ok[:, :, j].sum() / n if n else 0.0
        return out

    def fraction_done(self) -> float:
        """Share of the campaign's ticks received, in [0, 1]."""
        return min(1.0, self._tick / self.plan.n_samples)


def welch_frf(u: FloatArray, y: FloatArray, rate_hz: float, nperseg: int,
              outputs: str = "rates", chunk_segments: int = 64) -> FrfEstimate:
    """MIMO H1 estimate ``S_yu S_uu^-1`` with Welch averaging, for noise excitation.

    Parameters
    ----------
    u : ndarray, shape (N, 8)
        Aligned model inputs ``[q1..q4 (m/s), F1..F4 (N)]``.
    y : ndarray, shape (N, 3)
        IMU outputs ``[az, q, p]`` of the same ticks.
    rate_hz : float
        Sample rate, Hz.
    nperseg : int
        Segment length (Hann window, 50% overlap; scipy.signal.get_window).
    outputs : str
        ``"rates"`` or ``"accelerations"``.
    chunk_segments : int
        Segments transformed at once (memory bound for long records).

    Returns
    -------
    FrfEstimate
        On the positive DFT lines of a segment (DC left out).
    """
    _check_outputs(outputs)
    u = check_samples(u, "u", 8)
    y = check_samples(y, "y", 3)
    if u.shape[0] != y.shape[0]:
        raise ValueError(f"u has {u.shape[0]} rows, y has {y.shape[0]}: expected aligned arrays")
    if not (16 <= nperseg <= u.shape[0]):
        raise ValueError(f"nperseg={nperseg!r}: expected 16 <= nperseg <= {u.shape[0]}")
    win = scipy.signal.get_window("hann", nperseg)
    step = nperseg // 2
    starts = np.arange(0, u.shape[0] - nperseg + 1, step)
    nb = nperseg // 2 + 1
    Suu = np.zeros((nb, 8, 8), dtype=complex)
    Syu = np.zeros((nb, 3, 8), dtype=complex)
    Syy = np.zeros((nb, 3), dtype=float)
    x = np.hstack([u, y])
    for c in range(0, starts.size, chunk_segments):
        idx = starts[c:c + chunk_segments, None] + np.arange(nperseg)[None, :]
        seg = x[idx]  # (s, nperseg, 11)
        seg = seg - seg.mean(axis=1, keepdims=True)
        F = np.fft.rfft(seg * win[None, :, None], axis=1)  # (s, nb, 11)
        Fu, Fy = F[:, :, :8], F[:, :, 8:]
        Suu += np.einsum("snj,snk->njk", Fu, Fu.conj())
        Syu += np.einsum("sni,snk->nik", Fy, Fu.conj())
        Syy += np.sum(np.abs(Fy) ** 2, axis=0)
    n_avg = int(starts.size)
    freqs: FloatArray = np.asarray(np.fft.rfftfreq(nperseg, 1.0 / rate_hz), dtype=float)
    keep = slice(1, nb)
    Suu, Syu, Syy, freqs = Suu[keep], Syu[keep], Syy[keep], freqs[keep]
    Suu_inv = np.linalg.pinv(Suu, hermitian=True)
    H: ComplexArray = np.asarray(Syu @ Suu_inv, dtype=complex)
    Svv = np.maximum(Syy - np.real(np.einsum("nik,nkl,nil->ni", H, Suu, H.conj())), 0.0)
    diag_inv = np.real(np.einsum("njj->nj", Suu_inv))
    var: FloatArray = np.asarray(Svv[:, :, None] * diag_inv[:, None, :] / max(n_avg - 8, 1),
                                 dtype=float)
    if outputs == "accelerations":
        d = _derivative_factor(freqs, rate_hz)
        H[:, 1:] *= d[:, None, None]
        var[:, 1:] *= np.abs(d[:, None, None]) ** 2
    coh = _coherence(H, var * n_avg)
    return FrfEstimate(freqs, H, coh, var, n_avg, outputs, float(rate_hz))
