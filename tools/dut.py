"""``bench run --dut controller|plant``: test a device that is not ours on the bus.

``--dut controller``: ``bench run`` starts the plant and the rig console and no controller
process; whatever answers the IMU frames on the bus (a real ECU, another process) is the
controller under test. No campaign unless ``--campaign`` (the device brings its own tuning); a
device that sends ``CTRL_Status`` is waited for until it reports ``closed_loop``, one that does
not is tested as it is. ``--dut plant``: ``bench run`` starts the controller and the rig against
an external plant or rig (it must send ``PLANT_Status`` and, for Table 2, ``PLANT_Result``); the
metrics then come from its ``PLANT_Result`` frames as the rig received them.
"""

from __future__ import annotations

import argparse
from typing import Any

from fullcar import FullCarParams
from tools.checks import add_option_argument

DUTS = ("controller", "plant")
#: PLANT_Result signal -> (metric, corner index or None); tyre loads become eta = load / static.
_RESULT_METRICS = {
    "HeaveAccPeak": ("peak_zddot_m", None), "HeaveAccRms": ("rms_zddot_m", None),
    "PitchAccPeak": ("peak_thetaddot", None), "PitchAccRms": ("rms_thetaddot", None),
    "RollAccPeak": ("peak_phiddot", None), "RollAccRms": ("rms_phiddot", None),
    **{f"PeakMu{i + 1}": ("peak_mu", i) for i in range(4)},
    **{f"TyreLoadRms{i + 1}": ("rms_eta", i) for i in range(4)},
}


def add_dut_arguments(p: argparse.ArgumentParser) -> None:
    """``--dut``, ``--campaign`` and ``--controller`` of ``bench run``."""
    p.add_argument("--dut", default=None, choices=DUTS,
                   help="device under test on the bus: 'controller' (start no controller: "
                   "whatever answers is tested) or 'plant' (start no plant)")
    p.add_argument("--campaign", action="store_true",
                   help="--dut controller: command a campaign too (default none: the device "
                   "brings its own tuning)")
    p.add_argument("--controller", default=None, metavar="NAME|PKG.MODULE:CLASS",
                   help="bench control --controller (default lqg)")
    add_option_argument(p)


def dut_frames(dut: str | None) -> frozenset[str]:
    """Frames the device under test sends (expected on the bus before the run starts)."""
    return {"controller": frozenset({"ACT_FL", "CTRL_FD", "CTRL_Status", "POST_FL", "AUTH_CTRL"}),
            "plant": frozenset({"IMU_X", "PLANT_FD", "PLANT_Status", "AUTH_PLANT"})
            }.get(dut or "", frozenset())


def started(dut: str | None) -> tuple[str, ...]:
    """The node processes ``bench run`` starts."""
    return tuple(n for n in ("plant", "controller") if n != dut)


def appeared(rig: Any, dut: str | None) -> bool:
    """The nodes the run needs are on the bus (a device under test need not send a status)."""
    plant = rig.plant_mode is not None
    return plant if dut == "controller" else plant and rig.phase is not None


def wants_campaign(rig: Any, args: argparse.Namespace) -> bool:
    """Command a campaign: asked for a device under test, else a controller that waits."""
    if args.dut == "controller":
        return bool(args.campaign)
    return not args.model and rig.phase == "waiting"


def roads_from_rig(ids: dict[str, dict[str, int]], results: dict[int, dict[str, float]],
                   nominal: FullCarParams) -> dict[str, dict[str, dict[str, Any]]]:
    """Table 2 metrics from the ``PLANT_Result`` frames the rig received (``--dut plant``).

    ``ids``: road -> mode -> TestId; tyre loads (N) become ``rms_eta`` by the nominal vehicle's
    static wheel loads.
    """
    roads: dict[str, dict[str, dict[str, Any]]] = {}
    for road, modes in ids.items():
        for mode, test_id in modes.items():
            roads.setdefault(road, {})[mode] = result_metrics(results.get(test_id, {}), nominal)
    return roads


def result_metrics(signals: dict[str, float], nominal: FullCarParams) -> dict[str, Any]:
    """The metrics of one test's ``PLANT_Result`` signals (tyre loads as ``rms_eta``)."""
    static = nominal.static_wheel_loads()
    m: dict[str, Any] = {"peak_mu": [None] * 4, "rms_eta": [None] * 4}
    for sig, value in signals.items():
        if sig not in _RESULT_METRICS:
            continue
        name, i = _RESULT_METRICS[sig]
        if i is None:
            m[name] = float(value)
        else:
            m[name][i] = float(value) / static[i] if name == "rms_eta" else float(value)
    return m
