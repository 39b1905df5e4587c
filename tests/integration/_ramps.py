"""Reading a fallback out of the plant's logged forces: the commanded force held for some ticks,
then a linear ramp to zero (sim/actuation.py)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim.node_config import PlantNodeConfig


@dataclass(frozen=True)
class Fallback:
    """One actuator's fallback in a force column: ``held`` ticks of the same force (the last
    command, the first of them its own tick), then ``ramp`` ticks down to zero at row ``zero``."""

    held: int
    ramp: int
    zero: int
    onset_force: float


def ramp_ticks(rate_hz: float = 500.0) -> int:
    """Ticks of the default fallback ramp."""
    return max(1, math.ceil(PlantNodeConfig().force_ramp_s * rate_hz - 1e-9))


def fallback_at(column: np.ndarray, zero: int) -> Fallback:
    """The fallback that reached zero at row ``zero`` of one actuator's ``column`` (N)."""
    step = abs(column[zero - 1])  # a ramp from a0 in n ticks: a0 (1 - m/n), its last is a0/n
    j = zero - 1
    while j > 0 and math.isclose(abs(column[j - 1]) - abs(column[j]), step, rel_tol=1e-6,
                                 abs_tol=1e-6):
        j -= 1
    onset = float(column[j])  # the force held when the fallback began
    held = 1
    while j - held >= 0 and column[j - held] == column[j]:
        held += 1
    return Fallback(held, zero - j, zero, onset)


def left_late(log_ns: list[int], ticks: list[int], row: int, dt: float) -> float:
    """How late (s) the sample of truth row ``row`` left, against the least late 1 % of the
    rows' sends (a truth row is logged right after its tick's sample is sent, at ``t0 + tick
    * dt`` plus the tick's work)."""
    sent = np.asarray(log_ns, dtype=float) * 1e-9 - dt * np.asarray(ticks, dtype=float)
    return float(sent[row] - np.percentile(sent, 1))


def held_by_the_rule(fb: Fallback, late_s: float, dt: float) -> bool:
    """The fallback rule (sim/integrity.py): a silent controller's last force is held at most 3
    ticks, a 4th only when the oldest unanswered sample left over half a period late (the
    plant's lateness; 0.3 of a period here, as the baseline includes the tick's work)."""
    return fb.held <= 3 or (fb.held == 4 and late_s >= 0.3 * dt)
