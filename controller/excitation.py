"""Excitation plans for identification: periodic orthogonal multisines (default) and noise.

A plan is a deterministic schedule: for tick ``k`` it gives the post displacement and velocity
(``v[k] = (z[k+1] - z[k]) / dt``, so the plant's ZOH on the velocity integrates exactly to the
displacement) and the actuator forces, indexed by the tick they act on (docs/CONTRACTS.md).
Every plan starts with ``calibration_samples`` ticks at zero input for the noise calibration.

Multisine design (written here: no library designs multi-input orthogonal multisines).
Random-phase periodic multisines on the DFT grid of one period (``df = rate / N``), so periodic
steady state gives exact DFT lines: no leakage, no window. All 8 inputs run at once on an
**interleaved frequency grid**: line ``k`` of the band belongs to input ``(k - k_lo) mod 8``.
Chosen over a Hadamard phase pattern
because (i) every period repeats the same excitation, so the spread of the per-period FRFs gives the
noise variance per bin directly (a Hadamard pattern needs 8 periods per estimate and 16 for a
variance); (ii) each path is a plain SISO ratio on its own bins, so it can be monitored and stopped
per input; (iii) no 8x8 inversion that amplifies noise. The cost is that each input sees every 8th
line (0.98 Hz apart at the default 8.192 s period); the common-pole rational fit pools all 8 columns
(0.12 Hz apart together), so the modes stay resolved. Phases are random (seeded), then the crest
factor is lowered by a few clip-and-restore iterations (amplitudes on the lines kept exact).

Amplitude spectra: forces flat; post velocity flat above ``post_corner_hz`` and rising as ``f``
below it (flat displacement there), which keeps ``|z_r|`` small for a given velocity level.
A lead-in (the end of the period, so the signal is periodic from the first sample) lets the
transient decay (slowest body mode: time constant ~0.9 s) before the averaged periods.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy  # scipy.signal loads at its first use (~0.7 s): a node's loop needs none of it
from numpy.typing import NDArray

from controller.campaign_memory import check_campaign_memory

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

N_INPUTS = 8


@dataclass(frozen=True)
class ExcitationPlan:
    """A deterministic excitation schedule, tick by tick.

    Attributes
    ----------
    rate_hz : float
        Tick rate, Hz (``dt = 1 / rate_hz``).
    n_samples : int
        Total ticks of the campaign, calibration included.
    calibration_samples : int
        Leading ticks with all inputs at zero (noise calibration).
    lead_in_samples : int
        Ticks at the start of each block discarded as transient (periodic plans).
    period_samples : int
        Multisine period ``N`` (ticks); for noise plans the block length.
    n_periods : int
        Periods averaged per block (1 for noise plans).
    disp_table : ndarray, shape (n_blocks, period_samples, 4)
        Post displacement per block, m, before the continuity offsets.
    force_table : ndarray, shape (n_blocks, period_samples, 4)
        Actuator forces per block, N.
    excited : ndarray of bool, shape (n_blocks, period_samples // 2 + 1, 8) or None
        Periodic plans: DFT line ``k`` of block ``b`` excites input ``j``. None for noise.
    periodic : bool
        True for multisines.
    band_hz : tuple of float
        Excited band, Hz.
    """

    rate_hz: float
    n_samples: int
    calibration_samples: int
    lead_in_samples: int
    period_samples: int
    n_periods: int
    disp_table: FloatArray
    force_table: FloatArray
    excited: BoolArray | None
    periodic: bool
    band_hz: tuple[float, float]

    @property
    def dt(self) -> float:
        """Tick period, s."""
        return 1.0 / self.rate_hz

    @property
    def n_blocks(self) -> int:
        return int(self.disp_table.shape[0])

    @property
    def block_samples(self) -> int:
        """Ticks per block: lead-in plus the averaged periods."""
        return self.lead_in_samples + self.n_periods * self.period_samples

    @property
    def duration_s(self) -> float:
        """Campaign length in plant time, s (calibration included)."""
        return self.n_samples / self.rate_hz

    def freqs_hz(self) -> FloatArray:
        """DFT line frequencies of one period, shape (period_samples // 2 + 1,), Hz."""
        return np.asarray(np.fft.rfftfreq(self.period_samples, self.dt), dtype=float)

    def _offsets(self) -> tuple[FloatArray, FloatArray]:
        """Per-block displacement offsets (n_blocks, 4) and the final held displacement (4,)."""
        n, lead = self.period_samples, self.lead_in_samples
        start = (-lead) % n
        end = 0 if self.periodic else n - 1
        offsets = np.zeros((self.n_blocks, 4))
        z = np.zeros(4)
        for b in range(self.n_blocks):
            offsets[b] = z - self.disp_table[b, start]
            z = self.disp_table[b, end] + offsets[b]
        return offsets, z

    def _table_index(self, k: NDArray[np.int64]) -> tuple[NDArray[np.int64], NDArray[np.int64],
                                                          BoolArray, BoolArray]:
        j = k - self.calibration_samples
        b = np.floor_divide(j, self.block_samples)
        r = j - b * self.block_samples
        if self.periodic:
            idx = np.mod(r - self.lead_in_samples, self.period_samples)
        else:
            idx = np.minimum(r, self.period_samples - 1)
        before = j < 0
        after = b >= self.n_blocks
        return np.clip(b, 0, self.n_blocks - 1), idx, before, after

    def _disp(self, k: NDArray[np.int64]) -> FloatArray:
        offsets, final = self._offsets()
        b, idx, before, after = self._table_index(k)
        z = self.disp_table[b, idx] + offsets[b]
        z[before] = 0.0
        z[after] = final
        return z

    def _force(self, k: NDArray[np.int64]) -> FloatArray:
        b, idx, before, after = self._table_index(k)
        f = self.force_table[b, idx].copy()
        f[before | after] = 0.0
        return f

    def command(self, k: int) -> tuple[FloatArray, FloatArray, FloatArray]:
        """The command acting on tick ``k``.

        Returns
        -------
        post_disp : ndarray, shape (4,)
            Post displacement ``z_r[k]``, m (FL, FR, RL, RR).
        post_vel : ndarray, shape (4,)
            ``(z_r[k+1] - z_r[k]) / dt``, m/s: the model's road input.
        forces : ndarray, shape (4,)
            Actuator forces, N. All zero before and after the campaign (posts then hold).
        """
        if k < 0:
            raise ValueError(f"tick k={k!r}: expected k >= 0")
        ks = np.array([k, k + 1], dtype=np.int64)
        z = self._disp(ks)
        return z[0], (z[1] - z[0]) * self.rate_hz, self._force(ks[:1])[0]

    def post_displacement(self) -> FloatArray:
        """Post displacement for every tick, shape (n_samples + 1, 4), m."""
        return self._disp(np.arange(self.n_samples + 1, dtype=np.int64))

    def inputs(self) -> FloatArray:
        """Model inputs ``[q1..q4 (post velocity, m/s), F1..F4 (N)]`` per tick, (n_samples, 8)."""
        ks = np.arange(self.n_samples, dtype=np.int64)
        z = self.post_displacement()
        return np.hstack([np.diff(z, axis=0) * self.rate_hz, self._force(ks)])


def _check_positive(name: str, value: float) -> float:
    if not (np.isfinite(value) and value > 0):
        raise ValueError(f"{name}={value!r}: expected a finite value > 0")
    return float(value)


def _reduce_crest(spec: NDArray[np.complex128], lines: BoolArray, n: int,
                  iterations: int) -> FloatArray:
    """Clip-and-restore crest-factor reduction of one real periodic signal; returns the signal."""
    amp = np.abs(spec)
    x = np.fft.irfft(spec, n)
    for _ in range(iterations):
        peak = np.max(np.abs(x))
        c = np.fft.rfft(np.clip(x, -0.85 * peak, 0.85 * peak))
        phase = np.exp(1j * np.angle(c))
        x = np.fft.irfft(np.where(lines, amp * phase, 0.0), n)
    return x


def crest_factor(x: FloatArray) -> FloatArray:
    """Peak over RMS per column of ``x`` (T, m); 1.41 for a sine."""
    x = np.asarray(x, dtype=float)
    return np.asarray(np.max(np.abs(x), axis=0) / np.sqrt(np.mean(x**2, axis=0)), dtype=float)


def multisine_plan(
    rate_hz: float = 500.0,
    *,
    band_hz: tuple[float, float] = (0.1, 40.0),
    post_vel_rms: float | None = None,
    post_disp_max: float = 0.09,
    post_corner_hz: float = 1.0,
    force_rms: float = 500.0,
    period_s: float = 8.192,
    n_periods: int = 6,
    lead_in_s: float = 7.5,
    calibration_s: float = 2.0,
    simultaneous: bool = True,
    crest_iterations: int = 30,
    seed: int = 0,
) -> ExcitationPlan:
    """Periodic random-phase multisines on all 8 inputs (interleaved grids) or one at a time.

    Parameters
    ----------
    rate_hz : float
        Tick rate, Hz.
    band_hz : (float, float)
        Lowest and highest excited frequency, Hz.
    post_vel_rms : float or None
        RMS post velocity per post, m/s. None: the largest that keeps ``|z_r| <= post_disp_max``.
    post_disp_max : float
        Bound on the post displacement, m (posts are scaled down if ``post_vel_rms`` exceeds it).
        Default 0.09 m, inside the paper's 0.1 m.
    post_corner_hz : float
        Below this frequency the post displacement spectrum is flat (velocity rises as f).
    force_rms : float
        RMS actuator force per actuator, N (default 500 N, peak ~1.2 kN, inside the 5 kN limit).
    period_s : float
        Period, s (rounded to whole ticks; default 4096 ticks at 500 Hz).
    n_periods : int
        Periods averaged per block, >= 2 (variance from their spread).
    lead_in_s : float
        Transient lead-in per block, s (discarded).
    calibration_s : float
        Zero-input calibration at the start, s.
    simultaneous : bool
        True: one block, all 8 inputs on interleaved lines. False: 8 blocks, one input each on
        every line (8 times longer).
    crest_iterations : int
        Clip-and-restore iterations for the crest factor.
    seed : int
        Seed for the random phases.

    Returns
    -------
    ExcitationPlan
    """
    rate_hz = _check_positive("rate_hz", rate_hz)
    n = round(_check_positive("period_s", period_s) * rate_hz)
    if n_periods < 2:
        raise ValueError(f"n_periods={n_periods!r}: expected >= 2 (the variance needs a spread)")
    check_campaign_memory(rate_hz, n_periods, period_s=period_s, lead_in_s=lead_in_s,
                          calibration_s=calibration_s, n_blocks=1 if simultaneous else N_INPUTS)
    lo, hi = float(band_hz[0]), float(band_hz[1])
    if not (0 < lo < hi < rate_hz / 2):
        raise ValueError(f"band_hz={band_hz!r}: expected 0 < low < high < {rate_hz / 2} Hz")
    _check_positive("post_disp_max", post_disp_max)
    _check_positive("force_rms", force_rms)
    freqs = np.fft.rfftfreq(n, 1.0 / rate_hz)
    k_lo = max(1, int(np.ceil(lo * n / rate_hz - 1e-9)))
    k_hi = int(np.floor(hi * n / rate_hz + 1e-9))
    band = np.arange(k_lo, k_hi + 1)
    if band.size < N_INPUTS:
        raise ValueError(f"band_hz={band_hz!r} with period {period_s} s: fewer than 8 lines")
    n_blocks = 1 if simultaneous else N_INPUTS
    excited = np.zeros((n_blocks, freqs.size, N_INPUTS), dtype=bool)
    for j in range(N_INPUTS):
        if simultaneous:
            excited[0, band[(band - k_lo) % N_INPUTS == j], j] = True
        else:
            excited[j, band, j] = True
    rng = np.random.default_rng(seed)
    dt = 1.0 / rate_hz
    omega = 2 * np.pi * freqs
    # z -> v = (z[k+1]-z[k])/dt on the DFT grid: V = Z (e^{jw dt} - 1)/dt.
    vel_of_disp = (np.exp(1j * omega * dt) - 1.0) / dt
    disp = np.zeros((n_blocks, n, 4))
    force = np.zeros((n_blocks, n, 4))
    for b in range(n_blocks):
        for j in range(N_INPUTS):
            lines = excited[b, :, j]
            if not lines.any():
                continue
            phase = np.exp(2j * np.pi * rng.random(freqs.size))
            if j < 4:
                vel_amp = np.minimum(1.0, np.maximum(freqs, 1e-12) / post_corner_hz)
                amp = np.where(lines, vel_amp / np.abs(np.where(lines, vel_of_disp, 1.0)), 0.0)
                disp[b, :, j] = _reduce_crest(amp * phase, lines, n, crest_iterations)
            else:
                force[b, :, j - 4] = _reduce_crest(np.where(lines, phase, 0.0), lines, n,
                                                   crest_iterations)
    # Scale: forces to force_rms; posts to post_vel_rms, or to the displacement bound.
    active = np.any(excited, axis=1)  # (n_blocks, 8)
    for b in range(n_blocks):
        for j in range(4):
            if active[b, 4 + j]:
                force[b, :, j] *= force_rms / np.sqrt(np.mean(force[b, :, j] ** 2))
            if active[b, j]:
                z = disp[b, :, j]
                v = (np.roll(z, -1) - z) / dt
                # The start offset can double the excursion: bound the peak-to-peak / 2 + |start|.
                start = z[(-round(lead_in_s * rate_hz)) % n]
                excursion = np.max(np.abs(z - start))
                s_max = post_disp_max / excursion
                s = s_max if post_vel_rms is None else min(s_max, post_vel_rms / np.sqrt(np.mean(
                    v**2)))
                disp[b, :, j] = z * s
    lead = round(max(lead_in_s, 0.0) * rate_hz)
    n_cal = round(max(calibration_s, 0.0) * rate_hz)
    total = n_cal + n_blocks * (lead + n_periods * n)
    return ExcitationPlan(rate_hz, total, n_cal, lead, n, int(n_periods), disp, force, excited,
                          True, (lo, hi))


def noise_plan(
    rate_hz: float = 500.0,
    *,
    duration_per_channel_s: float = 600.0,
    band_hz: tuple[float, float] = (0.05, 100.0),
    post_vel_std: float = 0.1,
    post_disp_max: float = 0.1,
    force_max: float = 100.0,
    filter_order: int = 4,
    calibration_s: float = 2.0,
    seed: int = 0,
) -> ExcitationPlan:
    """The paper's channel-by-channel filtered white noise (8 blocks, one input each).

    White Gaussian noise band-limited by Butterworth filters (scipy.signal, second-order sections,
    low-pass of ``filter_order`` at ``band_hz[1]`` and a 2nd-order high-pass at ``band_hz[0]``),
    replacing the paper's L(z), which is unstable (see docs/identification.md).

    Parameters
    ----------
    rate_hz : float
        Tick rate, Hz.
    duration_per_channel_s : float
        Length of each input's block, s (the paper: ~600 s).
    band_hz : (float, float)
        Pass band, Hz.
    post_vel_std : float
        Post velocity standard deviation, m/s (scaled down if ``|z_r|`` would exceed the bound).
    post_disp_max : float
        Bound on ``|z_r|``, m (paper 0.1 m).
    force_max : float
        Peak force, N (paper 100 N): each force block is scaled so that ``max |F| = force_max``.
    filter_order : int
        Butterworth low-pass order.
    calibration_s : float
        Zero-input calibration at the start, s.
    seed : int
        Noise seed.

    Returns
    -------
    ExcitationPlan
        ``periodic`` False; ``welch_frf`` estimates its FRFs.
    """
    rate_hz = _check_positive("rate_hz", rate_hz)
    t = round(_check_positive("duration_per_channel_s", duration_per_channel_s) * rate_hz)
    lo, hi = float(band_hz[0]), float(band_hz[1])
    if not (0 < lo < hi < rate_hz / 2):
        raise ValueError(f"band_hz={band_hz!r}: expected 0 < low < high < {rate_hz / 2} Hz")
    sos = np.vstack([
        scipy.signal.butter(filter_order, hi, "low", fs=rate_hz, output="sos"),
        scipy.signal.butter(2, lo, "high", fs=rate_hz, output="sos"),
    ])
    rng = np.random.default_rng(seed)
    dt = 1.0 / rate_hz
    disp = np.zeros((N_INPUTS, t, 4))
    force = np.zeros((N_INPUTS, t, 4))
    for j in range(N_INPUTS):
        x = scipy.signal.sosfilt(sos, rng.standard_normal(t))
        if j < 4:
            v = x * (post_vel_std / np.std(x))
            z = np.concatenate([[0.0], np.cumsum(v[:-1]) * dt])
            peak = np.max(np.abs(z))
            disp[j, :, j] = z * min(1.0, post_disp_max / peak)
        else:
            force[j, :, j - 4] = x * (force_max / np.max(np.abs(x)))
    n_cal = round(max(calibration_s, 0.0) * rate_hz)
    return ExcitationPlan(rate_hz, n_cal + N_INPUTS * t, n_cal, 0, t, 1, disp, force, None, False,
                          (lo, hi))
