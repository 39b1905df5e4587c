"""The plant's ``/plant/truth`` record: one message a tick with every true quantity by name.

Fields (each a JSON number; corners ``fl fr rl rr``, fullcar's order):

- ``tick`` (of the sequence), ``t`` [s] (its plant time), ``mode``
  (:class:`bridge.protocol.PlantMode`: 0 idle, 2 road test, 3 campaign);
- the 15 states of :data:`fullcar.STATE_NAMES` at the start of the tick: ``defl_<c>``
  suspension and ``tyre_<c>`` tyre deflections [m], ``zs_dot`` heave rate [m/s],
  ``theta_dot`` pitch and ``phi_dot`` roll rate [rad/s], ``zw_<c>_dot`` wheel vertical
  velocities [m/s];
- the inputs held over the tick (:data:`fullcar.INPUT_NAMES`): ``q_<c>`` road vertical
  velocity [m/s], ``F_<c>`` actuator force applied [N];
- the IMU sample sent: ``imu_ax imu_ay imu_az`` [m/s^2], ``imu_p imu_q imu_r`` [rad/s].

In Foxglove: ``/plant/truth.defl_fl``, ``/plant/truth.F_rr``.

The node hands the logger a flat list in :data:`TRUTH_FIELDS` order
(:meth:`bridge.mcap_proc.ProcessLog.log_row`); the names are put on in the writer process.
"""

from __future__ import annotations

from typing import Any

from fullcar import INPUT_NAMES, STATE_NAMES

TOPIC = "/plant/truth"
IMU_NAMES = ("imu_ax", "imu_ay", "imu_az", "imu_p", "imu_q", "imu_r")
TRUTH_FIELDS: tuple[str, ...] = ("tick", "t", "mode", *STATE_NAMES, *INPUT_NAMES, *IMU_NAMES)
FORCE_FIELDS = tuple(n for n in INPUT_NAMES if n.startswith("F_"))
ROAD_FIELDS = tuple(n for n in INPUT_NAMES if n.startswith("q_"))

_CORNER = {"fl": "front left", "fr": "front right", "rl": "rear left", "rr": "rear right"}


def _describe(name: str) -> str:
    corner = _CORNER.get(name.rsplit("_", 2)[1] if name.startswith("zw_") else
                         name.rsplit("_", 1)[-1], "")
    fixed = {"tick": "tick of the sequence", "t": "plant time of the tick [s]",
             "mode": "0 idle, 2 road test, 3 campaign",
             "zs_dot": "body heave rate [m/s]", "theta_dot": "body pitch rate [rad/s]",
             "phi_dot": "body roll rate [rad/s]",
             "imu_ax": "IMU specific force x [m/s^2]", "imu_ay": "IMU specific force y [m/s^2]",
             "imu_az": "IMU specific force z, +9.81 at rest [m/s^2]",
             "imu_p": "IMU roll rate [rad/s]", "imu_q": "IMU pitch rate [rad/s]",
             "imu_r": "IMU yaw rate [rad/s]"}
    if name in fixed:
        return fixed[name]
    kind = {"defl": "suspension deflection [m]", "tyre": "tyre deflection [m]",
            "zw": "wheel vertical velocity [m/s]", "q": "road vertical velocity [m/s]",
            "F": "actuator force applied [N]"}[name.split("_", 1)[0]]
    return f"{corner} {kind}"


def truth_schema() -> dict[str, Any]:
    """The JSON schema of ``/plant/truth`` (every field a number, described with its unit)."""
    props = {n: {"type": "integer" if n in ("tick", "mode") else "number",
                 "description": _describe(n)} for n in TRUTH_FIELDS}
    return {"title": "suspension_bench.PlantTruth",
            "description": "The plant's true state, inputs and IMU sample of one tick",
            "type": "object", "properties": props, "required": list(TRUTH_FIELDS)}


def declare(log: Any) -> None:
    """Declare ``/plant/truth`` on a logger (before the first :func:`row` is logged)."""
    log.declare_row(TOPIC, TRUTH_FIELDS, truth_schema())
