"""The runtime LQG (:class:`Lqg`): one matrix product a tick, the force limit, and the
road-adaptive gain (:class:`RoadAdaptive`).

Written by hand: the tick's arithmetic, the box projection (4 unknowns: an active set in plain
floats) and the roughness detector (two biquads and a moving mean square in plain floats,
cheaper per sample than any filter call); the band-pass coefficients are scipy's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import scipy  # scipy.signal loads at its first use (~0.7 s): a node's loop needs none of it
from numpy.typing import NDArray

from controller.kalman import SteadyStateKalman

FloatArray = NDArray[np.float64]

#: Roughness detector: pass band of the vertical acceleration (Hz; the wheel-hop band, where
#: a rough road shows and a smooth road's body motion does not) and the time constant of its
#: moving mean square (s).
ROUGH_BAND_HZ = (5.0, 20.0)
ROUGH_TAU_S = 0.25


@dataclass
class RoadAdaptive:
    """A second LQR gain for rough roads and the detector that blends it in.

    The detector band-passes the measured vertical acceleration (:data:`ROUGH_BAND_HZ`),
    keeps its moving mean square ``r`` (:data:`ROUGH_TAU_S`), and sets the blend
    ``alpha = clip(log(r / lo) / log(hi / lo), 0, 1)``; the force is
    ``(1 - alpha) F_smooth + alpha F_rough``, both from the same state estimate (one
    observer, so the switch is bumpless). Saturation uses the ``H`` of the gain that weighs
    more.

    Parameters
    ----------
    K : ndarray, shape (4, n)
        The rough-road gain.
    H : ndarray, shape (4, 4) or None
        Its saturation metric.
    levels : (float, float)
        ``(lo, hi)`` of ``r``, (m/s^2)^2: at or below ``lo`` the smooth gain alone, at or
        above ``hi`` the rough gain alone.
    rate_hz : float
        Sample rate, Hz.
    """

    K: FloatArray
    H: FloatArray | None
    levels: tuple[float, float]
    rate_hz: float
    alpha: float = field(init=False, default=0.0)
    _sos: list[list[float]] = field(init=False, repr=False)
    _zi: list[list[float]] = field(init=False, repr=False)
    _r: float = field(init=False, default=0.0)

    def __post_init__(self) -> None:
        lo, hi = (float(v) for v in self.levels)
        if not 0.0 < lo < hi:
            raise ValueError(f"road-adaptive levels {self.levels!r}: expected 0 < lo < hi")
        self.levels = (lo, hi)
        self._log_lo, self._log_span = math.log(lo), math.log(hi / lo)
        self._sos = scipy.signal.butter(2, ROUGH_BAND_HZ, btype="band", fs=self.rate_hz,
                                        output="sos").tolist()
        self._decay = math.exp(-1.0 / (self.rate_hz * ROUGH_TAU_S))
        self.reset()

    def reset(self) -> None:
        self._zi = [[0.0, 0.0] for _ in self._sos]
        self._r, self.alpha = 0.0, 0.0

    def update(self, az: float) -> float:
        """Feed one vertical acceleration sample (m/s^2); return the new blend in [0, 1]."""
        x = az
        for (b0, b1, b2, _, a1, a2), zi in zip(self._sos, self._zi, strict=True):
            y = b0 * x + zi[0]
            zi[0] = b1 * x - a1 * y + zi[1]
            zi[1] = b2 * x - a2 * y
            x = y
        self._r = r = self._decay * self._r + (1.0 - self._decay) * x * x
        a = (math.log(r) - self._log_lo) / self._log_span if r > 0.0 else 0.0
        self.alpha = 0.0 if a <= 0.0 else 1.0 if a >= 1.0 else a
        return self.alpha

    @property
    def roughness(self) -> float:
        """The detector's moving mean square now, (m/s^2)^2."""
        return self._r


@dataclass
class Lqg:
    """The runtime LQG: Kalman filter + LQR gain + clipping, in the one-sample-delay timeline.

    Call :meth:`on_measurement` with each sample ``y_k`` (bias removed, (3,)) and the force
    ``F_k`` that acted at tick k; it returns the clipped ``F_k+1``. :meth:`on_missing` advances
    the estimator by a tick without a measurement.

    Saturation: with ``H`` (the LQR's Hessian in the force, ``R + Bf' S Bf``, (4, 4)) a force
    vector outside the box is replaced by the box point nearest to it in the ``H`` metric (the
    minimiser of the LQR's one-step cost-to-go over the admissible forces), not clipped per
    actuator: clipping one corner changes the direction of the force vector and mostly spends
    the roll and pitch moments. Without ``H``: per-actuator clipping.
    """

    kf: SteadyStateKalman
    K: FloatArray
    force_limit: float
    H: FloatArray | None = None
    rough: RoadAdaptive | None = None
    rate_step: float | None = None
    x_prior: FloatArray = field(init=False)
    x_post: FloatArray = field(init=False)
    _step: FloatArray = field(init=False, repr=False)
    _z: FloatArray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        # One tick as one product: [x_k|k; x_k+1|k; -K x_k+1|k] = W [x_k|k-1; y_k; F_k]
        kf = self.kf
        n, m = kf.n_states, kf.Bf.shape[1]
        post = np.hstack([np.eye(n) - kf.M @ kf.C, kf.M, -kf.M @ kf.Df])
        prior = kf.A @ post
        prior[:, n + kf.C.shape[0]:] += kf.Bf
        rows = [post, prior, -self.K @ prior]
        if self.rough is not None:
            rows.append(-self.rough.K @ prior)
        self._step = np.ascontiguousarray(np.vstack(rows))
        self._z = np.zeros(n + kf.C.shape[0] + m)
        self.reset()

    @property
    def step_matrix(self) -> FloatArray:
        """The tick's product ``[x_k|k; x_k+1|k; F_k+1] = W [x_k|k-1; y_k; F_k]`` (before the
        force limit; the smooth gain's force), shape (2 n + 4, n + p + 4)."""
        return self._step[:2 * self.kf.n_states + self.K.shape[0]]

    def reset(self, x0: FloatArray | None = None) -> None:
        n = self.kf.n_states
        self.x_prior = np.zeros(n) if x0 is None else np.asarray(x0, dtype=float).copy()
        self.x_post = self.x_prior.copy()
        if self.rough is not None:
            self.rough.reset()
        # the projection's inverses before a run, not on its first saturated tick (here, not
        # only at construction: an LQG designed in a child process arrives pickled)
        for H in (self.H, None if self.rough is None else self.rough.H):
            if H is not None:
                _subset_inverses(np.ascontiguousarray(H, dtype=float))

    def on_measurement(self, y: FloatArray, F: FloatArray) -> FloatArray:
        """Update with ``y_k``, predict with ``F_k``; return ``F_k+1 = clip(-K x_k+1|k)``.

        The same as :meth:`SteadyStateKalman.update`, then ``predict``, then :meth:`command`,
        in one matrix product (a tick's arithmetic in ~2 us instead of ~15)."""
        n, z = self.x_prior.shape[0], self._z
        z[:n] = self.x_prior
        p = z.shape[0] - n - F.shape[0]
        z[n:n + p] = y
        z[n + p:] = F
        out = self._step @ z
        self.x_post, self.x_prior = out[:n], out[n:2 * n]
        if self.rough is None:
            return self.limit(out[2 * n:], prev=F)
        a = self.rough.update(float(y[0]))
        m = F.shape[0]
        return self._blend(out[2 * n:2 * n + m], out[2 * n + m:], a, F)

    def on_missing(self, F: FloatArray) -> None:
        """No sample at tick k: time update only, ``x_k+1|k = A x_k|k-1 + Bf F_k``."""
        self.x_post = self.x_prior
        self.x_prior = self.kf.predict(self.x_prior, F)

    def command(self) -> FloatArray:
        """The admissible force for the predicted state, N (4,)."""
        smooth = -self.K @ self.x_prior
        if self.rough is None:
            return self.limit(smooth)
        return self._blend(smooth, -self.rough.K @ self.x_prior, self.rough.alpha)

    def _blend(self, smooth: FloatArray, rough: FloatArray, a: float,
               prev: FloatArray | None = None) -> FloatArray:
        assert self.rough is not None
        if a == 0.0:
            return self.limit(smooth, prev=prev)
        F = rough if a == 1.0 else smooth + a * (rough - smooth)
        return self.limit(F, self.rough.H if a > 0.5 else self.H, prev)

    def limit(self, F: FloatArray, H: FloatArray | None = None,
              prev: FloatArray | None = None) -> FloatArray:
        """The admissible force nearest to ``F`` (the saturation rule above; in the metric
        ``H``, default the LQG's; within :attr:`rate_step` of ``prev`` when both are set), N
        (4,)."""
        lim = self.force_limit
        values = F.tolist()  # four values: plain floats beat numpy's reductions
        step = self.rate_step
        if step is None or prev is None:
            if max(values) <= lim and min(values) >= -lim:
                return F
            lower = upper = None
        else:
            p = prev.tolist()
            if all(-lim <= v <= lim and -step <= v - q <= step for v, q in zip(values, p,
                                                                              strict=True)):
                return F
            lower, upper = prev - step, prev + step
        H = self.H if H is None else H
        if H is None:
            lo = -lim if lower is None else np.maximum(lower, -lim)
            hi = lim if upper is None else np.minimum(upper, lim)
            return np.clip(F, lo, hi)
        return box_project(F, H, lim, lower, upper)

    def output_estimate(self, F: FloatArray) -> FloatArray:
        """Filtered IMU output estimate ``C x_k|k + Df F_k`` (3,)."""
        return self.kf.output(self.x_post, F)


#: The inverses of ``H``'s principal submatrices, per ``H`` (a design has one or two).
_SUBSET_INVERSES: dict[bytes, tuple[list[list[float]], dict[int, list[list[float]]]]] = {}


def _subset_inverses(H: FloatArray) -> tuple[list[list[float]], dict[int, list[list[float]]]]:
    """``H`` as nested lists and, for every non-empty set of free indices (a bit mask), the
    inverse of ``H[free][:, free]`` as nested lists (in the order of the free indices)."""
    key = H.tobytes()
    hit = _SUBSET_INVERSES.get(key)
    if hit is not None:
        return hit
    n = H.shape[0]
    inv: dict[int, list[list[float]]] = {}
    for mask in range(1, 1 << n):
        idx = [i for i in range(n) if mask >> i & 1]
        inv[mask] = np.linalg.inv(H[np.ix_(idx, idx)]).tolist()
    if len(_SUBSET_INVERSES) >= 16:  # designs come and go; a few are live at a time
        _SUBSET_INVERSES.clear()
    _SUBSET_INVERSES[key] = hit = (H.tolist(), inv)
    return hit


def box_project(F: FloatArray, H: FloatArray, limit: float,
                lower: FloatArray | None = None, upper: FloatArray | None = None) -> FloatArray:
    """The point of the box ``|F_i| <= limit`` (and ``lower <= F <= upper`` if given) nearest
    to ``F`` in the metric ``H`` (SPD).

    ``argmin (G - F)' H (G - F)`` over the box, by a primal active-set method in plain floats
    (4 unknowns: the inverses of ``H``'s principal submatrices are computed once per ``H``).
    """
    f = np.asarray(F, dtype=float).tolist()
    n = len(f)
    lo = [-limit] * n if lower is None else [max(v, -limit) for v in lower.tolist()]
    hi = [limit] * n if upper is None else [min(v, limit) for v in upper.tolist()]
    Hl, inv = _subset_inverses(np.ascontiguousarray(H, dtype=float))
    tol = 1e-12 * limit
    g_tol = tol * max(abs(Hl[i][i]) for i in range(n))
    G = [min(max(v, a), b) for v, a, b in zip(f, lo, hi, strict=True)]
    fixed = [a > v or b < v for v, a, b in zip(f, lo, hi, strict=True)]
    for _ in range(2 * n + 2):  # active set: a few small solves
        free = [i for i in range(n) if not fixed[i]]
        if free:
            d = [G[j] - f[j] if fixed[j] else 0.0 for j in range(n)]
            rhs = [sum(Hl[i][j] * d[j] for j in range(n) if fixed[j]) for i in free]
            M = inv[sum(1 << i for i in free)]
            for r, i in enumerate(free):
                G[i] = f[i] - sum(M[r][c] * rhs[c] for c in range(len(free)))
        excess = [max(G[i] - hi[i], lo[i] - G[i]) if not fixed[i] else 0.0 for i in range(n)]
        worst = max(range(n), key=excess.__getitem__)
        if excess[worst] > tol:
            G[worst] = min(max(G[worst], lo[worst]), hi[worst])
            fixed[worst] = True
            continue
        diff = [G[j] - f[j] for j in range(n)]  # KKT at a bound: moving inwards must not
        grad = [sum(Hl[i][j] * diff[j] for j in range(n)) for i in range(n)]  # lower the cost
        wrong = [0.0] * n
        for i in range(n):
            if fixed[i]:
                at_hi = hi[i] - tol <= G[i]
                if (at_hi and grad[i] > g_tol) or (not at_hi and grad[i] < -g_tol):
                    wrong[i] = abs(grad[i])
        release = max(range(n), key=wrong.__getitem__)
        if wrong[release] == 0.0:
            break
        fixed[release] = False
    return np.array([min(max(v, a), b) for v, a, b in zip(G, lo, hi, strict=True)])
