"""Road inputs: the paper's bumpy road (eq. (29), corrected) and ISO 8608 random roads.

A :class:`Road` holds per-wheel heights ``z`` at the tick instants and the velocities the plant
takes, both at the plant rate, wheels ordered FL FR RL RR. The velocity over tick ``k`` is the
difference ``v[k] = (z[k+1] - z[k]) / dt``, so the plant's zero-order hold integrates it back to
exactly ``z`` at every tick (docs/CONTRACTS.md).

Bumpy road (eq. (29) with the errata): ``z = h/2 (1 - cos(2 pi V t / lambda))`` for
``0 <= t <= 2 lambda / V`` (two successive waves), h = 0.1 m, lambda = 20 m. The front-left wheel
meets it at ``t = 0``; the right track 1.0 m later (eq. (29) as printed gives no roll, which
Table 2 contradicts); each rear wheel ``tau = (a + b) / V`` after the front wheel on its side.

ISO 8608 road: displacement PSD ``Gd(n) = Gd(n0) (n / n0)^-2``, ``n0 = 0.1`` cycle/m, with the
class's geometric-mean ``Gd(n0)`` (A 16e-6, B 64e-6, C 256e-6, D 1024e-6 m^3, x4 per class to
H). Each track is a seeded sum of sinusoids ``sum_i sqrt(2 Gd(n_i) dn) cos(2 pi n_i x + phi_i)``
with uniform random phases over the spatial band (default 0.011-2.83 cycle/m), ``dn`` = 1 / the
track length (its natural resolution), evaluated by inverse FFT; the variance of each term is
``Gd dn`` (the errata: without the 2 the road has half the PSD). Left and right are
independent; each rear wheel sees its front wheel's track ``tau`` later. Written here: the few
lines are the definition itself.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from fullcar.iso8608 import ISO_BAND, ISO_CLASSES, N0, iso_gd_n0  # noqa: F401  (re-exported)

FloatArray = NDArray[np.float64]

BUMP_HEIGHT = 0.1  # m
BUMP_WAVELENGTH = 20.0  # m
BUMP_RIGHT_OFFSET = 1.0  # m, the right track meets the bump this much after the left
BUMPY_DEFAULTS = (20.0, 4.3)  # speed m/s, duration s (the paper's metric window)
ISO_DEFAULTS = (10.0, 10.0)


@dataclass(frozen=True)
class Road:
    """Per-wheel road input at the plant rate.

    Attributes
    ----------
    name : str
    speed_mps, rate_hz : float
    z : ndarray, shape (N, 4)
        Road heights under FL FR RL RR at ``t_k = k / rate_hz``, m.
    v : ndarray, shape (N, 4)
        Road vertical velocities held over each tick, m/s.
    """

    name: str
    speed_mps: float
    rate_hz: float
    z: FloatArray
    v: FloatArray

    @property
    def t(self) -> FloatArray:
        """Tick instants, (N,) s."""
        return np.arange(self.z.shape[0]) / self.rate_hz

    @property
    def duration_s(self) -> float:
        return self.z.shape[0] / self.rate_hz


def iso_psd(n: FloatArray, gd_n0: float, waviness: float = 2.0) -> FloatArray:
    """``Gd(n) = Gd(n0) (n/n0)^-waviness``, m^3 (one-sided, per cycle/m)."""
    return gd_n0 * (np.asarray(n, dtype=float) / N0) ** (-waviness)


#: Longest road, in ticks (5e6: 2.8 h at 500 Hz; each tick holds a few hundred bytes).
MAX_TICKS = 5_000_000


def _check(speed: float, duration: float, rate: float) -> int:
    for name, v in (("speed", speed), ("duration", duration), ("rate", rate)):
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise ValueError(f"road {name}={v!r}: expected a finite value > 0")
    n = round(duration * rate)
    if n < 2:
        raise ValueError(f"road duration={duration!r} s at {rate!r} Hz: expected >= 2 ticks")
    if n > MAX_TICKS:
        raise ValueError(f"road duration={duration!r} s at {rate!r} Hz is {n:.3g} ticks: "
                         f"expected at most {MAX_TICKS:.0e} (lower the duration or the rate)")
    return int(n)


def _from_heights(name: str, speed: float, rate: float, z_ext: FloatArray) -> Road:
    """``z_ext`` has N+1 rows (one past the end) so that every tick has its velocity."""
    return Road(name, speed, rate, z_ext[:-1].copy(), np.diff(z_ext, axis=0) * rate)


def _wheel_delays(wheelbase: float, speed: float, right_offset: float) -> FloatArray:
    tau = wheelbase / speed
    dr = right_offset / speed
    return np.array([0.0, dr, tau, tau + dr])


def bump_height(t: FloatArray, speed: float, h: float = BUMP_HEIGHT,
                wavelength: float = BUMP_WAVELENGTH) -> FloatArray:
    """Eq. (29): ``h/2 (1 - cos(2 pi V t / lambda))`` on ``[0, 2 lambda / V]``, else 0 (m)."""
    t = np.asarray(t, dtype=float)
    inside = (t >= 0.0) & (t <= 2.0 * wavelength / speed)
    return np.where(inside, 0.5 * h * (1.0 - np.cos(2.0 * np.pi * speed * t / wavelength)), 0.0)


def bumpy_road(
    speed: float = BUMPY_DEFAULTS[0],
    duration: float = BUMPY_DEFAULTS[1],
    wheelbase: float = 2.68,
    rate_hz: float = 500.0,
    h: float = BUMP_HEIGHT,
    wavelength: float = BUMP_WAVELENGTH,
    right_offset: float = BUMP_RIGHT_OFFSET,
) -> Road:
    """The paper's bumpy road (eq. (29) with the 1.0 m right-track offset).

    Parameters
    ----------
    speed : float, m/s
    duration : float, s (default 4.3: the window matching the paper's passive RMS values)
    wheelbase : float
        ``a + b``, m: the rear wheels meet the bump ``(a + b) / speed`` after the front.
    rate_hz : float
    h, wavelength : float
        Bump height and wavelength, m.
    right_offset : float
        Distance after the left track at which the right track meets the bump, m.
    """
    n = _check(speed, duration, rate_hz)
    t = np.arange(n + 1) / rate_hz
    delays = _wheel_delays(wheelbase, speed, right_offset)
    z = np.stack([bump_height(t - d, speed, h, wavelength) for d in delays], axis=1)
    return _from_heights("bumpy", speed, rate_hz, z)


def iso_track(n_points: int, dx: float, offsets: FloatArray, gd_n0: float,
              rng: np.random.Generator, band: tuple[float, float] = ISO_BAND,
              waviness: float = 2.0) -> FloatArray:
    """One random track, sampled every ``dx`` m, seen from several offsets along it.

    The track is ``z(x) = sum_i sqrt(2 Gd(n_i) dn) cos(2 pi n_i x + phi_i)`` with ``n_i = i dn``
    over ``band`` and ``dn = 1 / (N dx)``, ``N >= n_points`` a power of two. Column ``c`` of the
    result is ``z(j dx - offsets[c])``, ``j = 0 .. n_points-1``, evaluated exactly by one inverse
    FFT per offset (a delay is a phase factor ``exp(-2 pi i n offset)``).

    Returns
    -------
    ndarray, shape (n_points, len(offsets)), m
    """
    lo, hi = band
    if not 0 < lo < hi:
        raise ValueError(f"ISO road band {band!r} cycle/m: expected 0 < low < high")
    n_fft = 1 << max(4, int(n_points - 1).bit_length())
    dn = 1.0 / (n_fft * dx)
    k = np.arange(max(1, math.ceil(lo / dn)), math.floor(hi / dn) + 1)
    if k.size == 0:
        raise ValueError(f"ISO road band {band!r} cycle/m: narrower than the resolution {dn:g}")
    n = (k * dn).astype(float)
    amp = np.sqrt(2.0 * iso_psd(n, gd_n0, waviness) * dn)
    coef = amp * np.exp(1j * rng.uniform(0.0, 2.0 * np.pi, k.size))
    out = np.empty((n_points, len(offsets)))
    for c, off in enumerate(np.asarray(offsets, dtype=float)):
        spec = np.zeros(n_fft, dtype=complex)
        np.add.at(spec, k % n_fft, coef * np.exp(-2j * np.pi * n * off))
        out[:, c] = (np.fft.ifft(spec) * n_fft).real[:n_points]
    return out


def iso_road(
    road_class: str = "C",
    speed: float = ISO_DEFAULTS[0],
    duration: float = ISO_DEFAULTS[1],
    wheelbase: float = 2.68,
    rate_hz: float = 500.0,
    seed: int = 0,
    gd_n0: float | None = None,
    band: tuple[float, float] = ISO_BAND,
    waviness: float = 2.0,
) -> Road:
    """An ISO 8608 random road of a class A-H (or an explicit ``gd_n0``, m^3).

    Left and right tracks are independent draws from ``numpy.random.default_rng(seed)``; the
    rear wheels see their track ``(a + b) / speed`` after the front (exactly, by a phase
    shift; the track is periodic over its FFT length, so the rear's start is the track's end).
    """
    n_ticks = _check(speed, duration, rate_hz)
    gd = iso_gd_n0(road_class) if gd_n0 is None else float(gd_n0)
    if not (math.isfinite(gd) and gd > 0):
        raise ValueError(f"ISO road Gd(n0)={gd_n0!r} m^3: expected > 0")
    rng = np.random.default_rng(seed)
    dx = speed / rate_hz
    offsets = np.array([0.0, wheelbase])  # front; rear (the same track, wheelbase behind)
    left = iso_track(n_ticks + 1, dx, offsets, gd, rng, band, waviness)
    right = iso_track(n_ticks + 1, dx, offsets, gd, rng, band, waviness)
    z = np.stack([left[:, 0], right[:, 0], left[:, 1], right[:, 1]], axis=1)
    return _from_heights(f"iso-{road_class.upper()}" if gd_n0 is None else "iso", speed,
                         rate_hz, z)


def road_defaults(name: str) -> tuple[float, float]:
    """Default ``(speed m/s, duration s)`` for a road name: bumpy 20/4.3, iso-* 10/10."""
    return BUMPY_DEFAULTS if name == "bumpy" else ISO_DEFAULTS


def make_road(name: str, speed: float | None = None, duration: float | None = None,
              wheelbase: float = 2.68, rate_hz: float = 500.0, seed: int = 0) -> Road:
    """A road by name: ``bumpy`` or ``iso-A`` .. ``iso-H`` (case of the class letter free)."""
    ds, dd = road_defaults(name)
    speed = ds if speed is None else speed
    duration = dd if duration is None else duration
    if name == "bumpy":
        return bumpy_road(speed, duration, wheelbase, rate_hz)
    if name.lower().startswith("iso-") and len(name) == 5:
        return iso_road(name[4], speed, duration, wheelbase, rate_hz, seed)
    raise ValueError(f"road {name!r}: expected bumpy or iso-A .. iso-H")
