"""The report's ladder of limits: its study (the rungs that need the truth), table and figure.

The ``limits`` study runs :func:`tools.limits.run_limit` (clairvoyant programs, full-state LQR)
for one vehicle on the paper's roads; the table puts them beside the causal rungs the other
studies already ran (the grey-box LQG and its oracle, the preview LQG, the look-ahead preview
LQG with the road sensor's defaults): each design's 7 RMS
ratios to passive, its worst / paper (the largest ratio over the paper's, < 1 beats the paper
on all 7 rows), its distance to the clairvoyant bound on that number (worst / paper over the
minimax program's) and its objective cost over the clairvoyant QP's optimum. Only glue.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

from fullcar.paper import paper_row_ratios
from tools.cmd_simulate import build_road, build_vehicle
from tools.limits import CONTROLLERS, run_limit
from tools.report.figures import _save, plt
from tools.report.plan import TABLE2_ROADS, road_key

Spec = dict[str, Any]
RATE_HZ = 500.0
COLUMNS = ["design", "heave", "pitch", "roll", "eta1", "eta2", "eta3", "eta4", "worst/paper",
           "x bound", "cost / QP"]
LABELS = {"clairvoyant-minimax": "clairvoyant, minimax worst/paper (bound)",
          "clairvoyant": "clairvoyant, LQR cost (QP bound on the cost)",
          "full-state-lqr": "full-state LQR (true state, no preview)"}
LOOKAHEAD_LABEL = "look-ahead preview LQG (road sensor 10 m ahead, identified)"


def limits_study(spec: Spec) -> dict[str, Any]:
    """The truth-needing rungs for ``spec["vehicle"]`` on each road of ``spec["roads"]``.

    ``spec["controllers"]``: which rungs (default all of :data:`tools.limits.CONTROLLERS`).
    """
    vehicle = build_vehicle(spec.get("vehicle"), spec.get("imu_noise"))
    roads: dict[str, Any] = {}
    for r in spec.get("roads", []):
        road = build_road(r[0], float(r[1]), float(r[2]), vehicle, RATE_HZ,
                          int(r[3]) if len(r) > 3 else 0)
        entry: dict[str, Any] = {"road": r[0]}
        for c in spec.get("controllers", CONTROLLERS):
            args = argparse.Namespace(controller=c, rate=RATE_HZ, seed=int(spec.get("seed", 0)),
                                      imu_noise=spec.get("imu_noise"), cg_shift=0.0,
                                      force_limit=float(spec.get("force_limit", 5000.0)))
            out = run_limit(args, vehicle, road)
            entry["passive"] = out["passive_metrics"]
            entry[c] = {k: out[k] for k in ("metrics", "limits", "design")}
        roads[road_key(r)] = entry
    return {"roads": roads, "vehicle": vehicle.name}


def _row(label: str, lim: dict[str, Any], bound: dict[str, Any]) -> list[Any]:
    def over(rung: str, key: str) -> float | None:
        return lim[key] / bound[rung]["limits"][key] if rung in bound else None

    return [label, *lim["ratios"], lim["worst_over_paper"],
            over("clairvoyant-minimax", "worst_over_paper"), over("clairvoyant", "objective_cost")]


def _causal(results: dict[str, Any], vehicle: str, road: str) -> list[tuple[str, dict]]:
    """The causal rungs other studies ran for this vehicle and road: (label, limits)."""
    sid = "sedan grey-box" if vehicle == "paper_sedan" else f"vehicle {vehicle}"
    key = road_key(TABLE2_ROADS[road])
    out = []
    entry = results.get(sid, {}).get("roads", {}).get(key, {})
    if "limits" in entry:
        out.append(("LQG (identified, the product)", entry["limits"]))
    if "oracle_limits" in entry:
        out.append(("oracle (the LQG's design on the true model)", entry["oracle_limits"]))
    prev = results.get(f"preview-lqg {road}", {}).get("roads", {}).get(key, {})
    if vehicle == "paper_sedan" and "limits" in prev:
        out.append(("preview LQG (identified)", prev["limits"]))
    ahead = results.get(f"lookahead {vehicle}", {}).get("roads", {}).get(key, {})
    if "limits" in ahead:
        out.append((LOOKAHEAD_LABEL, ahead["limits"]))
    return out


def limits_table(results: dict[str, Any]) -> dict[str, Any]:
    """Every design of every ``limits`` study's vehicle on each paper road."""
    rows: list[list[Any]] = []
    for sid in [k for k in results if k.startswith("limits ")]:
        vehicle = results[sid]["vehicle"]
        for road, r in TABLE2_ROADS.items():
            bound = results[sid]["roads"].get(road_key(r))
            if bound is None:
                continue
            rows += [_row(f"{vehicle} {road}: {LABELS[c]}", bound[c]["limits"], bound)
                     for c in LABELS if c in bound]
            rows += [_row(f"{vehicle} {road}: {label}", lim, bound)
                     for label, lim in _causal(results, vehicle, road)]
    paper = ", ".join(f"{road} {' '.join(f'{v:.3f}' for v in paper_row_ratios(road))}"
                      for road in TABLE2_ROADS)
    return {"title": "The ladder of limits (realistic IMU, 5 kN, rattle space hard)",
            "columns": COLUMNS, "rows": rows,
            "note": "RMS active / passive; worst/paper: the largest row ratio over the paper's "
                    f"({paper}); x bound: worst/paper over the clairvoyant minimax program's "
                    "(>= 1 for any design within the force and rattle bounds); cost / QP: the "
                    "LQR objective over the clairvoyant QP's optimum. The clairvoyant rows "
                    "know the whole road and the true model in advance: bounds, not "
                    "controllers."}


def fig_limits(table: dict[str, Any], out: Path) -> Path:
    """Worst / paper of each design (log scale), one group per vehicle and road."""
    groups: dict[str, list[tuple[str, float]]] = {}
    for r in table["rows"]:
        case, design = r[0].split(": ", 1)
        groups.setdefault(case, []).append((design, float(r[8])))
    designs = list(dict.fromkeys(d for g in groups.values() for d, _ in g))
    fig, ax = plt.subplots(figsize=(11, 4.5))
    width = 0.8 / max(len(designs), 1)
    for j, d in enumerate(designs):
        vals = [dict(g).get(d, np.nan) for g in groups.values()]
        ax.bar(np.arange(len(groups)) + j * width, vals, width, label=d)
    ax.axhline(1.0, color="k", lw=0.8, ls="--")
    ax.set_yscale("log")
    ax.set_xticks(np.arange(len(groups)) + 0.4 - width / 2, list(groups))
    ax.set(ylabel="worst RMS ratio / paper's (1: the paper)", title=table["title"])
    ax.legend(fontsize=6, ncol=2)
    fig.tight_layout()
    return _save(fig, out, "limits")
