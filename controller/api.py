"""The controller API: what a user implements to put their own controller on the bench.

A controller is any object with the three methods of :class:`Controller` (a
:class:`typing.Protocol`: no base class to inherit). The bench node (``bench control``), the
offline runner (``bench simulate``) and ``bench run`` drive it the same way, tick by tick
(docs/CONTRACTS.md):

1. :meth:`Controller.new_sequence` when the plant starts a sequence at its tick 0: a
   ``"campaign"`` (identification excitation, if the rig asks for one) or a ``"road_test"``;
2. :meth:`Controller.on_sample` with each IMU sample ``y_k`` of tick ``k``; it returns the forces
   for tick ``k+1`` (one sample of delay), or a :class:`Command` that also drives the wheel posts
   (a controller that runs its own campaign);
3. :meth:`Controller.on_missing` for a tick whose sample was lost or failed its E2E check.

The node does the rest: the bus and its frames, the timing, the safety (zero force after
``hold_ticks`` without samples, the plant's own timeouts and limits), passive road tests (zero
force without asking the controller), logging. Optional attributes a controller may have, read
with ``getattr``: ``phase`` (one of :data:`bridge.protocol.Phase`'s names, default
``"closed_loop"``; ``"waiting"`` asks the rig for a campaign), ``progress`` (0..1), ``error``
(why it is in phase ``fault``), ``campaign_ticks``, ``save_model(path)``, ``close()`` (called
once when ``bench control`` stops: end the controller's own processes or files) and
``on_lookahead(k, sample)``: the look-ahead road sensor's sample that came with tick ``k``
(after that tick's IMU sample; :class:`controller.lookahead.LookaheadSample`), in active road
tests on a plant that has the sensor.

A controller is made by a factory ``factory(setup: ControllerSetup) -> Controller``; a class
whose ``__init__`` takes the setup is one. ``bench control --controller PKG.MODULE:CLASS`` and
``bench simulate --controller PKG.MODULE:CLASS`` load it; installed packages register names in
the entry-point group ``suspension_bench.controllers`` (:mod:`tools.controllers`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fullcar import FullCarParams

FloatArray = NDArray[np.float64]
#: The kinds of sequence the plant starts (``PLANT_Status.Mode`` at its tick 0).
SEQUENCES = ("campaign", "road_test")
_ZERO4 = np.zeros(4)


@dataclass(frozen=True)
class Command:
    """What to apply at tick k+1.

    Attributes
    ----------
    forces : (4,) float
        Actuator forces FL, FR, RL, RR, N.
    post_disp, post_vel : (4,) float
        Wheel-post displacement (m) and velocity (m/s) set points; sent only when ``posts``.
    mode : str
        What the controller is doing (logged: ``active``, ``hold``, ``calibrating``, ...).
    posts : bool
        Drive the wheel posts with this command (a campaign).
    """

    forces: FloatArray
    post_disp: FloatArray
    post_vel: FloatArray
    mode: str
    posts: bool = False


@dataclass(frozen=True)
class ControllerSetup:
    """What a controller factory is told about the bench (SI units).

    Attributes
    ----------
    rate_hz : float
        Sample rate of the loop, Hz.
    nominal : FullCarParams
        The user's nominal vehicle (its file; the truth may differ).
    force_limit : float
        Actuator saturation, N (the plant clips to its own limit too).
    seed : int
        Seed for anything random the controller does (the campaign's multisine phases).
    method : str
        Identification method for controllers that identify (``grey-box`` or ``black-box``).
    campaign_periods : int or None
        Multisine periods of a campaign (None: the controller's default).
    speed_mps : float or None
        Vehicle speed when it is known in advance (offline runs), m/s.
    model : Path or None
        A saved model to start from (skips a campaign).
    options : dict
        Free-form ``key=value`` settings for a user's controller (``--controller-option
        KEY=VALUE`` of ``bench simulate``, ``control``, ``run`` and ``test``).
    offline : bool
        An offline lockstep run (``bench simulate``): long work (a fit) may run inline, as no
        real-time loop waits for the answer.
    clock : {"realtime", "lockstep"}
        The bus loop's clock: under lockstep the plant waits for each answer, so background
        work need not yield the CPU to the loop.
    """

    rate_hz: float = 500.0
    nominal: FullCarParams = field(default_factory=FullCarParams)
    force_limit: float = 5000.0
    seed: int = 0
    method: str = "grey-box"
    campaign_periods: int | None = None
    speed_mps: float | None = None
    model: Path | None = None
    options: dict[str, str] = field(default_factory=dict)
    offline: bool = False
    clock: str = "realtime"

    @property
    def dt(self) -> float:
        """Sample period, s."""
        return 1.0 / self.rate_hz


@runtime_checkable
class Controller(Protocol):
    """The three calls the bench makes (see the module docstring)."""

    def new_sequence(self, kind: str) -> None:
        """The plant starts a sequence now (``kind``: ``"campaign"`` or ``"road_test"``):
        reset to rest; the next sample has ``k = 0``."""

    def on_sample(self, k: int, imu: FloatArray) -> FloatArray | Command:
        """Handle the IMU sample of tick ``k``; return what to apply at tick ``k+1``.

        Parameters
        ----------
        k : int
            Tick of the current sequence (0, 1, ...; a gap means samples were lost).
        imu : ndarray, shape (6,)
            ``[ax, ay, az]`` specific force in the body frame (m/s^2, ``az`` reads +9.81 at
            rest) and ``[p, q, r]`` roll, pitch and yaw rate (rad/s), at the IMU.

        Returns
        -------
        ndarray, shape (4,), or Command
            Forces FL, FR, RL, RR in N, or a :class:`Command`.
        """

    def on_missing(self, k: int) -> FloatArray | Command:
        """Tick ``k`` passed without a valid sample; return what to apply at tick ``k+1``."""


def as_command(out: ArrayLike | Command) -> Command:
    """A controller's answer as a :class:`Command` (forces only: posts not driven).

    Raises
    ------
    ValueError
        If the forces are not 4 finite numbers.
    """
    if isinstance(out, Command):
        return out
    f = out if type(out) is np.ndarray and out.dtype == np.float64 else np.asarray(out, float)
    if f.shape != (4,) or not np.isfinite(f).all():
        raise ValueError(f"controller answer {out!r}: expected 4 finite forces FL FR RL RR (N)")
    return Command(f, _ZERO4, _ZERO4, "active")


class Passive:
    """No force ever: the passive suspension, as a controller.

    Parameters
    ----------
    setup : ControllerSetup, optional
    """

    phase = "closed_loop"

    def __init__(self, setup: ControllerSetup | None = None) -> None:
        self.setup = setup or ControllerSetup()

    def new_sequence(self, kind: str) -> None:
        """Nothing to reset."""

    def on_sample(self, k: int, imu: FloatArray) -> FloatArray:
        """Zero force, (4,) N."""
        return _ZERO4.copy()

    def on_missing(self, k: int) -> FloatArray:
        """Zero force, (4,) N."""
        return _ZERO4.copy()
