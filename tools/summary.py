"""A run's summary: ``summary.json`` from the nodes' stats files, Table 2 beside the paper and
the integrity table, printed (rich) and as ``summary.md``.

- :func:`build_summary`: the summary dict of a ``bench run`` folder;
- :func:`print_summary`, :func:`write_markdown`: Table 2, the integrity table, the headline;
- :func:`validation_fit`: the identified model's fit against the true passive response.
"""

from __future__ import annotations

import argparse
import zipfile
from pathlib import Path
from typing import Any

from tools.run_integrity import (
    campaign_integrity,
    integrity_table,
    mode_valid,
    road_entry,
    run_valid,
)
from tools.runfiles import read_json, write_atomic
from tools.units import metric_label

#: The rows of Table 2: (metric, corner or None).
TABLE2_ROWS = (("peak_zddot_m", None), ("rms_zddot_m", None), ("peak_thetaddot", None),
               ("rms_thetaddot", None), ("peak_phiddot", None), ("rms_phiddot", None),
               *(("rms_eta", i) for i in range(4)), *(("peak_mu", i) for i in range(4)),
               ("iso2631_wk_rms", None))


def validation_fit(model: Path, vehicle_spec: str | None, rate: float, seed: int) -> list[float]:
    """NRMSE fit (%) of the identified model against the true passive bumpy-road response.

    The rig has the truth (like ``tools.offline``): the passive plant re-run over the same road
    and seed, compared with the identified model driven by the same road velocities.
    """
    import numpy as np

    from sim.plant import Plant
    from tools.cmd_simulate import build_road, build_vehicle
    from tools.offline import nrmse_percent

    vehicle = build_vehicle(vehicle_spec)
    road = build_road("bumpy", None, None, vehicle, rate, seed)
    trace = Plant(vehicle, rate_hz=rate, seed=seed).run(road.v)
    truth = np.column_stack([trace.az_imu, trace.imu_truth[:, 4], trace.imu_truth[:, 3]])
    with np.load(model, allow_pickle=False) as z:
        A, Bq, C, Dq = (np.array(z[k]) for k in ("model_A", "model_Bq", "model_C", "model_Dq"))
    x = np.zeros(A.shape[0])
    yhat = np.empty((road.v.shape[0], 3))
    for k, q in enumerate(road.v):
        yhat[k] = C @ x + Dq @ q
        x = A @ x + Bq @ q
    return nrmse_percent(truth, yhat)


def build_summary(args: argparse.Namespace, folder: Path, rig_results: dict[int, Any],
                  codes: dict[str, int], bus: dict[str, Any], wall_s: float,
                  error: str | None, *, campaign_ran: bool | None = None) -> dict[str, Any]:
    """``summary.json`` from the nodes' stats files, the model and the rig's view.

    ``campaign_ran``: whether the rig commanded a campaign (None: unless ``args.model``); a
    campaign that ran must have left a valid integrity record for the run to be valid.
    """
    from fullcar.paper import PAPER_ACTIVE, PAPER_PASSIVE

    plant, ctrl = read_json(folder / "plant.json"), read_json(folder / "controller.json")
    roads: dict[str, dict[str, Any]] = {}
    for res in plant.get("results", []):
        roads.setdefault(res["road"], {})[res["controller"]] = road_entry(res)
    ident: dict[str, Any] = {"fit_percent": None}
    model = folder / "model.npz"
    if model.is_file():
        try:
            ident["fit_percent"] = validation_fit(model, args.vehicle, args.rate, args.seed)
        except (ValueError, KeyError, OSError, EOFError, zipfile.BadZipFile) as exc:
            ident["fit_error"] = f"{model}: {exc}"  # a model file cut short (disk full)
        ident["model"] = str(model)
    by_phase = ctrl.get("latency_us_by_phase", {})
    clock = plant.get("clock", {})
    summary = {
        "bus": bus, "rate_hz": args.rate, "clock": args.clock, "seed": args.seed,
        "campaign_s": ctrl.get("campaign_s"), "identification": ident, "roads": roads,
        "campaign": {"ran": (not getattr(args, "model", None)) if campaign_ran is None
                     else campaign_ran,
                     "integrity": campaign_integrity(plant)},
        "paper": {"passive": PAPER_PASSIVE, "active": PAPER_ACTIVE},
        "latency_us": {
            "controller": by_phase.get("closed_loop_active", ctrl.get("latency_us")),
            "controller_all": ctrl.get("latency_us"),
            "round_trip": plant.get("round_trip_us")},
        "deadline_misses": {"plant": clock.get("misses"), "ticks": clock.get("ticks"),
                            "slips": clock.get("slips"), "jitter_us": clock.get("jitter_us"),
                            "lockstep_timeouts": clock.get("timeouts"),
                            "lockstep_timeouts_by_mode": plant.get("lockstep_timeouts_by_mode")},
        "frames": {"plant": plant.get("frames"), "controller": ctrl.get("frames")},
        "results_seen_by_rig": len(rig_results),
        "exit_codes": codes, "wall_s": wall_s, "error": error, "folder": str(folder),
    }
    summary["valid"] = run_valid(summary)
    return summary


def _fmt(v: Any) -> str:
    return "-" if v is None else f"{v:.3f}" if isinstance(v, float) else str(v)


def _row_value(metrics: dict[str, Any] | None, name: str, i: int | None) -> Any:
    if not metrics or name not in metrics:
        return None
    v = metrics[name]
    return v[i] if i is not None else v


def table2_header(summary: dict[str, Any], road: str) -> list[str]:
    """Table 2's columns; a road test that is not valid says so in its column."""
    cols = ["measure", "paper passive", "ours passive", "paper active", "ours active"]
    for i, mode in ((2, "passive"), (4, "active")):
        if mode_valid(summary, road, mode) is False:
            cols[i] += " (INVALID)"
    return cols


def table2_rows(summary: dict[str, Any], road: str) -> list[list[str]]:
    """Rows ``measure, paper passive, ours passive, paper active, ours active``."""
    ours = summary["roads"].get(road, {})
    paper = summary["paper"]
    rows = []
    for name, i in TABLE2_ROWS:
        label = metric_label(name, i)
        rows.append([label, _fmt(_row_value(paper["passive"].get(road), name, i)),
                     _fmt(_row_value(ours.get("passive"), name, i)),
                     _fmt(_row_value(paper["active"].get(road), name, i)),
                     _fmt(_row_value(ours.get("active"), name, i))])
    return rows


def _headline(summary: dict[str, Any]) -> list[str]:
    lat, dm = summary["latency_us"], summary["deadline_misses"]
    fit = summary["identification"].get("fit_percent")
    c, r = lat.get("controller") or {}, lat.get("round_trip") or {}
    return [
        f"bus {summary['bus']}, {summary['rate_hz']:g} Hz, clock {summary['clock']}, "
        f"wall {summary['wall_s']:.1f} s, campaign {_fmt(summary['campaign_s'])} s plant time",
        "identification fit (az, q, p) %: "
        + ("-" if not fit else ", ".join(f"{v:.1f}" for v in fit)),
        f"controller compute+send us: p50 {_fmt(c.get('p50'))} p99 {_fmt(c.get('p99'))} "
        f"max {_fmt(c.get('max'))}; round trip us: p50 {_fmt(r.get('p50'))} "
        f"p99 {_fmt(r.get('p99'))} max {_fmt(r.get('max'))}",
        f"plant deadline misses {dm.get('plant')} of {dm.get('ticks')} ticks",
        "results: " + ("every test valid" if summary.get("valid") else
                       "NOT every test valid (see Integrity: a host glitch is in them)"),
    ]


def print_summary(summary: dict[str, Any]) -> None:
    """Table 2 (paper beside ours) per road and the headline numbers, with rich."""
    from rich.console import Console
    from rich.table import Table

    console = Console()
    for road in summary["roads"]:
        t = Table(title=f"Table 2, {road}: paper beside ours")
        for col in table2_header(summary, road):
            t.add_column(col, justify="left" if col == "measure" else "right")
        for row in table2_rows(summary, road):
            t.add_row(*row)
        console.print(t)
    t = Table(title="Integrity: each result is the controller's (valid) or not")
    head, rows = integrity_table(summary, compact=True)
    for col in head:
        t.add_column(col, justify="left" if col in ("test", "why") else "right")
    for row in rows:
        t.add_row(*row)
    console.print(t)
    for line in _headline(summary):
        console.print(line)
    if summary.get("error"):
        console.print(f"[bold red]error:[/] {summary['error']}")
    console.print(f"run folder: {summary['folder']}")


def write_markdown(path: Path, summary: dict[str, Any]) -> None:
    """``summary.md``: the same content as :func:`print_summary`."""
    out = ["# bench run", ""]
    out += [f"- {line}" for line in _headline(summary)]
    if summary.get("error"):
        out.append(f"- **error**: {summary['error']}")
    for road in summary["roads"]:
        out += ["", f"## Table 2, {road}", "",
                "| " + " | ".join(table2_header(summary, road)) + " |",
                "|---|---:|---:|---:|---:|"]
        out += ["| " + " | ".join(row) + " |" for row in table2_rows(summary, road)]
    head, rows = integrity_table(summary)
    out += ["", "## Integrity", "",
            "A test is valid when no actuator fell back, no frame was refused as forged, no "
            "second sender was on the bench's IDs (a second counter track, or a command frame "
            "out of its counter step) and at most 0.1 % of its ticks missed their deadline; "
            "*why* says which (docs/bench.md).", "",
            "| " + " | ".join(head) + " |", "|---|" + "---:|" * (len(head) - 1)]
    out += ["| " + " | ".join(row) + " |" for row in rows]
    write_atomic(path, ("\n".join(out) + "\n").encode("utf-8"))
