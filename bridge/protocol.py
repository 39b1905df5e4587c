"""The bench protocol's constants, generated from ``dbc/suspension.dbc`` at import.

Every frame ID and every code is defined once, in the DBC; this module turns cantools'
``frame_id`` and signal ``choices`` into :class:`enum.IntEnum` classes, so code names a frame or a
code and never writes its number:

- :data:`FrameId`: every message by its DBC name (``FrameId.ACT_FL == 0x10``);
- :data:`Phase`: ``CTRL_Status.Phase`` (``waiting`` .. ``fault``);
- :data:`PlantMode`: ``PLANT_Status.Mode`` and ``PLANT_FD.Mode`` (``idle`` .. ``fault``);
- :data:`BenchCommand`: ``BENCH_Command.Command`` (``none``, ``start_road_test``, ``stop``,
  ``reset``, ``start_campaign``);
- :data:`ControllerMode`: ``BENCH_Command.ControllerMode``, :data:`ActuatorMode`: ``ACT_*.Mode``
  (``passive``, ``active``);
- :data:`RoadId`: ``BENCH_Command.RoadId`` (``bumpy``, ``iso_A`` .. ``iso_H``).

Member names are the DBC's value labels as written (``Phase(5).name == "closed_loop"``). Derived
from the same file: :data:`ACT`, :data:`POST` (the per-corner frame names in frame-ID order),
:data:`CORNERS` and :data:`ROAD_NAMES` (the road names :func:`sim.roads.make_road` takes, in
``RoadId`` order).

The enums are built at run time, so a type checker cannot know their members: they are typed
``Any`` here (their values are plain ``int``).
"""

from __future__ import annotations

from enum import IntEnum
from typing import Any

from bridge.dbc import load_database

_DB = load_database()


def _choices(message: str, signal: str) -> dict[str, int]:
    choices = _DB.get_message_by_name(message).get_signal_by_name(signal).choices
    if not choices:
        raise ValueError(f"DBC signal {message}.{signal}: expected a VAL_ table")
    return {str(label): int(value) for value, label in sorted(choices.items())}


def _choice_enum(name: str, message: str, signal: str, *same_as: tuple[str, str]) -> Any:
    table = _choices(message, signal)
    for other in same_as:
        if _choices(*other) != table:
            raise ValueError(f"DBC signal {other[0]}.{other[1]}: expected the same VAL_ table "
                             f"as {message}.{signal}")
    return IntEnum(name, table)


def _frame_enum() -> Any:
    return IntEnum("FrameId", [(m.name, m.frame_id)
                               for m in sorted(_DB.messages, key=lambda m: m.frame_id)])


FrameId: Any = _frame_enum()
Phase: Any = _choice_enum("Phase", "CTRL_Status", "Phase")
PlantMode: Any = _choice_enum("PlantMode", "PLANT_Status", "Mode", ("PLANT_FD", "Mode"))
BenchCommand: Any = _choice_enum("BenchCommand", "BENCH_Command", "Command")
ControllerMode: Any = _choice_enum("ControllerMode", "BENCH_Command", "ControllerMode")
ActuatorMode: Any = _choice_enum("ActuatorMode", "ACT_FL", "Mode", ("ACT_FR", "Mode"),
                                 ("ACT_RL", "Mode"), ("ACT_RR", "Mode"), ("CTRL_FD", "Mode_FL"))
RoadId: Any = _choice_enum("RoadId", "BENCH_Command", "RoadId")

#: The actuator frames ``ACT_FL .. ACT_RR`` and the wheel-post frames, in frame-ID order.
ACT: tuple[str, ...] = tuple(n for n in FrameId.__members__ if n.startswith("ACT_"))
POST: tuple[str, ...] = tuple(n for n in FrameId.__members__ if n.startswith("POST_"))
IMU: tuple[str, ...] = tuple(n for n in FrameId.__members__ if n.startswith("IMU_"))
#: The corners in the order of :data:`ACT` (FL, FR, RL, RR).
CORNERS: tuple[str, ...] = tuple(n.removeprefix("ACT_") for n in ACT)
#: ``RoadId`` labels as road names (``iso_C`` -> ``iso-C``), index = the code.
ROAD_NAMES: tuple[str, ...] = tuple(r.name.replace("_", "-") for r in RoadId)
if [r.value for r in RoadId] != list(range(len(ROAD_NAMES))):
    raise ValueError("DBC signal BENCH_Command.RoadId: expected codes 0, 1, 2, ... in order")


def _invalid_raw_minimum(message: str, signal: str) -> float:
    sig = _DB.get_message_by_name(message).get_signal_by_name(signal)
    return float(sig.scale * -(1 << (sig.length - 1)) + sig.offset)


#: ``LOOKAHEAD.HeightL/HeightR`` at the raw minimum: no valid height (a dropout), m.
LOOKAHEAD_HEIGHT_INVALID: float = _invalid_raw_minimum("LOOKAHEAD", "HeightL")
#: The resolution of those heights, m.
LOOKAHEAD_HEIGHT_STEP: float = float(_DB.get_message_by_name("LOOKAHEAD")
                                     .get_signal_by_name("HeightL").scale)
if _invalid_raw_minimum("LOOKAHEAD", "HeightR") != LOOKAHEAD_HEIGHT_INVALID:
    raise ValueError("DBC signals LOOKAHEAD.HeightL/HeightR: expected the same layout")
