"""The plant's actuators, tick by tick: the four forces (limits, fallback ramp, re-engagement
ramp) and the four wheel posts of a campaign (velocity and travel limits).

Each tick :meth:`Actuation.step` turns the commanded forces into the applied ones:

- an actuator that is *out* (fallen back, or not yet re-admitted:
  :class:`sim.integrity.AnswerWatch`) ramps linearly from the force it had when it went out
  to zero in ``ramp_ticks`` ticks (``ceil(ramp_s * rate_hz)``), whatever it is commanded; at
  zero it stays there;
- an actuator that comes back re-engages under an envelope that opens from the force it had
  (zero after a full ramp) to ``force_limit`` in ``ramp_ticks`` ticks;
- every applied force is clipped to ``force_limit`` and moves at most ``force_rate_limit * dt``
  a tick. The fallback ramp is the one exception: it reaches zero in time even when the rate
  limit is set slower than the ramp (the safe state comes first).

A new sequence (:meth:`reset`) starts from zero force with the envelope open; the plant node
starts each sequence with its actuators not yet engaged (:class:`sim.integrity.AnswerWatch`),
so its first commands also come in under the re-engagement ramp.

Written by hand: four numbers and three rules a tick; plain floats for the forces, since
numpy's clip costs more than the whole rule for four values (the posts run in campaigns only).
"""

from __future__ import annotations

import math

import numpy as np


class Actuation:
    """The applied forces of the four actuators (module docstring).

    Parameters
    ----------
    rate_hz : float
        Tick rate, Hz.
    force_limit : float
        Largest force magnitude, N (> 0).
    force_rate_limit : float
        Largest force change per second, N/s (> 0).
    ramp_s : float
        Time of the fallback ramp to zero and of the re-engagement ramp, s (>= 0; 0: one tick).
    """

    def __init__(self, rate_hz: float, force_limit: float, force_rate_limit: float,
                 ramp_s: float) -> None:
        for name, v in (("rate_hz", rate_hz), ("force_limit", force_limit),
                        ("force_rate_limit", force_rate_limit)):
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"actuation {name}={v!r}: expected a finite number > 0")
        if not (math.isfinite(ramp_s) and ramp_s >= 0):
            raise ValueError(f"actuation ramp_s={ramp_s!r}: expected a finite number >= 0 s")
        self.limit = float(force_limit)
        self.step_max = float(force_rate_limit) / float(rate_hz)  # N per tick
        self.ramp_ticks = max(1, math.ceil(ramp_s * rate_hz - 1e-9))
        self.applied = [0.0] * 4
        self._out = [False] * 4
        self._fall = [0.0] * 4  # N per tick of the running fallback ramp
        self._env = [self.limit] * 4  # re-engagement envelope: |force| <= env

    def reset(self) -> None:
        """A new sequence: zero force, nothing out, the envelope open."""
        self.applied = [0.0] * 4
        self._out = [False] * 4
        self._fall = [0.0] * 4
        self._env = [self.limit] * 4

    def step(self, target: list[float], out: list[bool]) -> tuple[list[float], bool]:
        """The forces of this tick (N) for commanded ``target`` (N) and the ``out`` state of each
        actuator; also whether a limit (force, rate or envelope) cut a command that was in use."""
        lim, step, n = self.limit, self.step_max, self.ramp_ticks
        res = [0.0] * 4
        limited = False
        for i in range(4):
            a = self.applied[i]
            if out[i]:
                if not self._out[i]:  # onset: zero in n ticks from here
                    self._out[i] = True
                    self._fall[i] = abs(a) / n
                d = self._fall[i]
                v = 0.0 if abs(a) <= d * (1 + 1e-12) else a - d if a > 0 else a + d
                res[i] = v
                self._env[i] = abs(v)  # re-engagement opens from where the force is
                continue
            self._out[i] = False
            env = self._env[i]
            if env < lim:
                env = self._env[i] = min(lim, env + lim / n)
            t = target[i]
            v = min(max(t, -env), env)
            v = min(max(v, a - step), a + step)
            res[i] = v
            limited = limited or abs(v - t) > 1e-9
        self.applied = res
        return res, limited


class Posts:
    """The four wheel posts of a campaign: velocity and travel clipped (SI units).

    Parameters
    ----------
    rate_hz : float
        Tick rate, Hz.
    vel_limit : float
        Largest post velocity, m/s.
    disp_limit : float
        Largest post travel from the start, m.
    """

    def __init__(self, rate_hz: float, vel_limit: float, disp_limit: float) -> None:
        self.dt = 1.0 / float(rate_hz)
        self.vel_limit, self.disp_limit = float(vel_limit), float(disp_limit)
        self.z = np.zeros(4)

    def reset(self) -> None:
        """A new sequence: the posts at their start position."""
        self.z[:] = 0.0

    def step(self, vel: np.ndarray, live: list[bool]) -> tuple[np.ndarray, bool]:
        """Post velocities of this tick (m/s) for commanded ``vel``; a post not ``live`` holds
        still. Also whether a limit cut a command."""
        want = np.where(live, vel, 0.0)
        v = np.clip(want, -self.vel_limit, self.vel_limit)
        z_next = np.clip(self.z + v * self.dt, -self.disp_limit, self.disp_limit)
        v_ok = (z_next - self.z) / self.dt
        self.z = z_next
        return v_ok, bool(np.any(np.abs(v_ok - want) > 1e-9))
