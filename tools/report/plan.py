"""Which studies a report runs (quick or full).

The paper's Table 2 (reference data, not results of ours) is ``fullcar.paper.PAPER_PASSIVE`` and
``fullcar.paper.PAPER_ACTIVE``.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from controller.session import SessionConfig
from tools.errors import BenchError

Spec = dict[str, Any]

#: Classic baselines beside the LQG (controller spec of :mod:`tools.controllers`), if loadable.
BASELINES = {"skyhook": "examples.skyhook:Skyhook"}
#: The paper's two roads as ``[name, speed m/s, duration s, road seed]``.
TABLE2_ROADS = {"bumpy": ["bumpy", 20.0, 4.3, 0], "iso-C": ["iso-C", 10.0, 10.0, 0]}
SHIFTS = [0.0, 0.05, 0.1, 0.15, 0.2]
VEHICLES = ("light_car", "suv")
ROBUSTNESS: dict[str, dict[str, Any]] = {
    "nominal": {},
    "IMU noise x2": {"noise_scale": 2.0},
    "IMU noise x5": {"noise_scale": 5.0},
    "actuator limit halved (2.5 kN)": {"force_limit": 2500.0},
    "one extra sample of bus delay": {"extra_delay": 1},
}


def preview_available() -> bool:
    """Whether the controller has the wheelbase-preview LQG (``SessionConfig.preview_speed``)."""
    return "preview_speed" in {f.name for f in dataclasses.fields(SessionConfig)}


def _loadable(spec: str) -> bool:
    """Whether a baseline's module is found (``examples/`` is not installed with the package)."""
    from importlib.util import find_spec

    from tools.plugins import load_object

    try:
        return find_spec(spec.partition(":")[0]) is not None and bool(load_object(spec))
    except (ImportError, ValueError, BenchError):
        return False


def road_key(road: list[Any]) -> str:
    """The key a pipeline study files a road's results under."""
    seed = int(road[3]) if len(road) > 3 else 0
    return f"{road[0]}@{float(road[1]):g}m/s,{float(road[2]):g}s,seed{seed}"


def settings(quick: bool, tiny: bool = False) -> dict[str, Any]:
    """Sweep sizes: ``tiny`` is the test's setting, smaller still than ``quick``."""
    if tiny:
        return {"periods": 2, "speeds": [15.0, 50.0], "classes": "AC", "seeds": [0],
                "mc_seeds": [], "robustness": ["nominal", "one extra sample of bus delay"],
                "vehicles": VEHICLES[1:], "noises": ("realistic",)}
    if quick:
        return {"periods": 2, "speeds": [15.0, 30.0, 50.0], "classes": "ACE", "seeds": [0],
                "mc_seeds": [], "robustness": list(ROBUSTNESS), "vehicles": VEHICLES,
                "noises": ("paper", "realistic")}
    return {"periods": None, "speeds": [15.0 + 5.0 * i for i in range(8)], "classes": "ABCDE",
            "seeds": [0, 1, 2], "mc_seeds": [1, 2, 3, 4], "robustness": list(ROBUSTNESS),
            "vehicles": VEHICLES, "noises": ("paper", "realistic")}


def study_specs(quick: bool, tiny: bool = False) -> list[Spec]:
    """Every study spec of a report."""
    s = settings(quick, tiny)
    grey: Spec = {"kind": "pipeline", "method": "grey-box", "campaign_periods": s["periods"]}
    black: Spec = {"kind": "pipeline", "method": "black-box", "oracle": False}
    main_roads = list(TABLE2_ROADS.values())
    traces = [road_key(r) for r in main_roads]
    speeds = [["bumpy", v, 4.3, 0] for v in s["speeds"]]
    iso = [[f"iso-{c}", 10.0, 10.0, seed] for c in s["classes"] for seed in s["seeds"]]
    specs: list[Spec] = [
        {**grey, "id": "sedan grey-box", "roads": main_roads, "traces": traces,
         "artefacts": True},
        {**black, "id": "sedan black-box", "roads": main_roads, "traces": traces,
         "artefacts": True},
        {**grey, "id": "speeds grey-box", "roads": speeds},
        {**black, "id": "speeds black-box", "roads": speeds},
        {**grey, "id": "ISO classes grey-box", "roads": iso},
        {**grey, "id": "paper IMU noise grey-box", "imu_noise": "paper", "roads": main_roads},
        {"kind": "observer", "id": "observer", "campaign_periods": s["periods"],
         "shifts": SHIFTS},
    ]
    specs += [{"kind": "measurement", "id": f"measurement {noise} {'diff' if d else 'rates'}",
               "imu_noise": noise, "differentiate": d}
              for noise in s["noises"] for d in (False, True)]
    specs += [{**grey, "id": f"vehicle {v}", "vehicle": v, "roads": main_roads}
              for v in s["vehicles"]]
    specs += [{**grey, "id": f"robustness {name}", "roads": main_roads, **ROBUSTNESS[name]}
              for name in s["robustness"] if name != "nominal"]
    specs += [{**grey, "id": f"grey-box seed {seed}", "seed": seed, "roads": [],
               "oracle": False} for seed in s["mc_seeds"]]
    specs += [{"kind": "baseline", "id": f"baseline {name}", "controller": spec,
               "roads": main_roads} for name, spec in BASELINES.items() if _loadable(spec)]
    if preview_available() and not tiny:
        specs += [{**grey, "id": f"preview-lqg {road}", "roads": [r], "preview_speed": r[1],
                   "oracle": False} for road, r in TABLE2_ROADS.items()]
    limit_cars = ("paper_sedan",) if quick or tiny else ("paper_sedan", *VEHICLES)
    limit_roads = ["bumpy"] if tiny else list(TABLE2_ROADS)
    # the look-ahead road sensor and its preview LQG (the sensor's defaults), a causal rung
    specs += [{"kind": "baseline", "id": f"lookahead {car}", "controller": "lookahead",
               "vehicle": None if car == "paper_sedan" else car,
               "campaign_periods": s["periods"],
               "roads": [TABLE2_ROADS[road] for road in limit_roads]} for car in limit_cars]
    specs += [{"kind": "limits", "id": f"limits {car} {road}", "vehicle": car,
               "roads": [TABLE2_ROADS[road]],
               # the test's setting leaves out the minimax program (the costliest solve)
               **({"controllers": ["clairvoyant", "full-state-lqr"]} if tiny else {})}
              for car in limit_cars for road in limit_roads]
    if not quick and not tiny:
        specs.append({**black, "id": "paper IMU noise black-box", "imu_noise": "paper",
                      "roads": main_roads})
    return specs
