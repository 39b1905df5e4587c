"""The plant-model API: what ``bench sim`` steps, tick by tick, behind the bus.

A plant model is any object with the members of :class:`PlantModel` (a
:class:`typing.Protocol`); :class:`sim.plant.Plant`, the linear full car, is one. The plant node
(:mod:`sim.node`) does the rest: the bus, the clock, bench commands, safety limits, logging, the
road-test metrics (:func:`sim.metrics.trace_metrics` of :meth:`PlantModel.trace`, which is why a
model carries full-car ``params``). ``bench sim --plant PKG.MODULE:CLASS`` builds one as
``CLASS(vehicle, rate_hz=..., imu_noise=..., seed=..., cg_shift=...)``, the signature of
:class:`sim.plant.Plant`.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

from numpy.typing import ArrayLike

from fullcar import FullCarParams
from sim.plant import FloatArray, PlantTrace


@runtime_checkable
class PlantModel(Protocol):
    """The members the plant node uses.

    Attributes
    ----------
    rate_hz : float
        Tick rate, Hz.
    params : FullCarParams
        The true vehicle (metrics: static wheel loads, tyre stiffness).
    record : bool
        Whether :meth:`tick` adds its row to the trace (off while idle).
    """

    rate_hz: float
    params: FullCarParams
    record: bool

    @property
    def state(self) -> FloatArray:
        """The 15 model states now (fullcar order), (15,): logged as the truth."""

    def reset(self) -> None:
        """Back to rest at tick 0, record emptied."""

    def reserve(self, n_rows: int) -> None:
        """Make room for ``n_rows`` recorded ticks (a road test's length)."""

    def tick(self, q: ArrayLike, forces: ArrayLike) -> FloatArray:
        """One tick: sample the IMU ``[ax, ay, az, p, q, r]`` (6,) from the state and the inputs
        held over the tick (``q`` (4,) road velocities m/s, ``forces`` (4,) N), then integrate."""

    def trace(self) -> PlantTrace:
        """What the recorded ticks did (for the road-test metrics)."""
