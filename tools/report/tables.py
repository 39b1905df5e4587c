"""The report's tables, built from study results (numbers only; :mod:`page` formats them).

A table is ``{"title", "columns", "rows", "note"}`` with ``rows`` a list of lists (first cell a
label, then floats or ``None`` for "not available"); every number comes from a study result
or, for the paper's columns, from the paper's Table 2.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from fullcar.paper import PAPER_ACTIVE, PAPER_PASSIVE
from tools.report.plan import ROBUSTNESS, TABLE2_ROADS, road_key
from tools.units import metric_label

Table = dict[str, Any]
Results = dict[str, dict[str, Any]]
METRIC_ROWS: list[tuple[str, int | None, str]] = [
    (name, idx, metric_label(name, idx))
    for name, idx in (("peak_zddot_m", None), ("rms_zddot_m", None), ("peak_thetaddot", None),
                      ("rms_thetaddot", None), ("peak_phiddot", None), ("rms_phiddot", None),
                      *[("rms_eta", i) for i in range(4)], *[("peak_mu", i) for i in range(4)],
                      ("iso2631_wk_rms", None), *[("peak_force_n", i) for i in range(4)])
]
RATIO_ROWS = [("rms_zddot_m", None, "heave"), ("rms_thetaddot", None, "pitch"),
              ("rms_phiddot", None, "roll"), *[("rms_eta", i, f"eta{i + 1}") for i in range(4)],
              ("iso2631_wk_rms", None, "Wk")]


def metric(m: dict[str, Any] | None, name: str, idx: int | None) -> float | None:
    """One number of a metrics dict (``None`` if absent)."""
    if m is None or name not in m:
        return None
    v = m[name]
    return float(v[idx] if idx is not None else v)


def ratio(a: float | None, b: float | None) -> float | None:
    return None if a is None or b is None or b == 0 else a / b


def table2(road: str, ours: dict[str, Any], source: str) -> Table:
    """Table 2 for one road: the paper's passive/active and ours, with active/passive ratios.

    ``ours`` holds metrics dicts under ``passive``, ``active`` (grey-box LQG or the run's
    controller) and optionally ``black-box``, ``oracle`` and ``skyhook`` (a classic baseline on
    the same road and seed).
    """
    pp, pa = PAPER_PASSIVE.get(road), PAPER_ACTIVE.get(road)
    extra = [k for k in ("black-box", "oracle", "skyhook") if ours.get(k) is not None]
    columns = ["measure", "paper passive", "paper active", "paper ratio", "ours passive",
               "ours active", "ours ratio"]
    for k in extra:
        columns += [f"{k} active", f"{k} ratio"]
    rows = []
    for name, idx, label in METRIC_ROWS:
        a, b = metric(pp, name, idx), metric(pa, name, idx)
        p, g = metric(ours["passive"], name, idx), metric(ours["active"], name, idx)
        row: list[Any] = [label, a, b, ratio(b, a), p, g, ratio(g, p)]
        for k in extra:
            v = metric(ours[k], name, idx)
            row += [v, ratio(v, p)]
        rows.append(row)
    return {"title": f"Table 2, {road} road", "columns": columns, "rows": rows,
            "note": f"Ours: {source}. Ratios are active / passive."}


def table2_from_studies(results: Results) -> dict[str, dict[str, Any]]:
    """Per paper road: passive, grey-box active, black-box active, oracle and skyhook metrics."""
    grey, black = results["sedan grey-box"], results.get("sedan black-box")
    out = {}
    for road, r in TABLE2_ROADS.items():
        g = grey["roads"][road_key(r)]
        b = None if black is None else black["roads"][road_key(r)]["active"]
        sky = results.get("baseline skyhook")
        out[road] = {"passive": g["passive"], "active": g["active"], "black-box": b,
                     "oracle": g.get("oracle"),
                     "skyhook": None if sky is None else sky["roads"][road_key(r)]["active"]}
    return out


def ratio_row(label: str, entry: dict[str, Any], which: str = "active") -> list[Any]:
    return [label, *[ratio(metric(entry.get(which), n, i), metric(entry["passive"], n, i))
                     for n, i, _ in RATIO_ROWS]]


def _ratio_table(title: str, rows: list[list[Any]], note: str = "",
                 first: str = "case") -> Table:
    return {"title": title, "columns": [first, *[lab for *_, lab in RATIO_ROWS]],
            "rows": rows, "note": note or "RMS active / passive (lower is better)."}


def routes(results: Results) -> Table:
    """The three routes (black-box LQG, grey-box LQG, oracle) on both paper roads."""
    rows = []
    for road, r in TABLE2_ROADS.items():
        g = results["sedan grey-box"]["roads"][road_key(r)]
        b = results["sedan black-box"]["roads"][road_key(r)]
        rows += [ratio_row(f"{road}: black-box LQG (paper's route)", b),
                 ratio_row(f"{road}: grey-box LQG", g),
                 ratio_row(f"{road}: oracle (same design, true model)", g, "oracle")]
        if f"preview-lqg {road}" in results:
            rows.append(ratio_row(f"{road}: grey-box preview-LQG",
                                  results[f"preview-lqg {road}"]["roads"][road_key(r)]))
        rows += [ratio_row(f"{road}: {sid.removeprefix('baseline ')} "
                           f"({res['spec']['controller']})", res["roads"][road_key(r)])
                 for sid, res in sorted(results.items()) if sid.startswith("baseline ")]
    return _ratio_table("Three routes side by side, and classic baselines", rows)


def speeds(results: Results) -> Table:
    rows = []
    for sid, label in (("speeds black-box", "black-box"), ("speeds grey-box", "grey-box")):
        for e in results[sid]["roads"].values():
            rows.append(ratio_row(f"{e['speed_mps']:g} m/s {label}", e))
    return _ratio_table("Fig. 16: RMS reductions against speed, bumpy road", rows)


def iso_classes(results: Results) -> Table:
    """ISO 8608 classes A-E at 10 m/s (mean ratio over the road seeds)."""
    by_class: dict[str, list[list[Any]]] = {}
    for e in results["ISO classes grey-box"]["roads"].values():
        by_class.setdefault(e["road"], []).append(ratio_row(e["road"], e))
    rows = [[c, *[float(np.mean([r[j] for r in rs])) for j in range(1, len(rs[0]))]]
            for c, rs in sorted(by_class.items())]
    n = len(next(iter(by_class.values())))
    return _ratio_table("ISO 8608 classes A-E, 10 m/s, grey-box LQG", rows,
                        f"RMS active / passive, mean over {n} road seed(s).", "class")


def vehicles(results: Results) -> Table:
    rows = []
    for sid in [k for k in results if k.startswith("vehicle ")]:
        for road, r in TABLE2_ROADS.items():
            e = results[sid]["roads"][road_key(r)]
            rows += [ratio_row(f"{sid[8:]} {road} grey-box", e),
                     ratio_row(f"{sid[8:]} {road} oracle", e, "oracle")]
    return _ratio_table("The two extra vehicles", rows)


def robustness(results: Results, ran: list[str]) -> Table:
    rows = []
    for name in ROBUSTNESS:
        sid = "sedan grey-box" if name == "nominal" else f"robustness {name}"
        for road, r in TABLE2_ROADS.items():
            if sid in results and name in ran:
                rows.append(ratio_row(f"{name}, {road}", results[sid]["roads"][road_key(r)]))
                peak = metric(results[sid]["roads"][road_key(r)]["active"], "peak_mu", 3)
                rows[-1].append(peak)
    t = _ratio_table("Robustness (grey-box LQG; the knob acts on the plant side only)", rows)
    t["columns"].append("peak mu4")
    return t


def noise_profiles(results: Results) -> Table:
    """The two IMU noise profiles through the whole pipeline and the measurement choice."""
    rows = []
    for road, r in TABLE2_ROADS.items():
        for sid, label in (("sedan grey-box", "realistic (ASM330)"),
                           ("paper IMU noise grey-box", "paper's"),
                           ("paper IMU noise black-box", "paper's, black-box")):
            if sid in results:
                rows.append(ratio_row(f"{road}: {label} IMU, grey-box pipeline"
                                      if "black" not in sid else f"{road}: {label} pipeline",
                                      results[sid]["roads"][road_key(r)]))
    for sid in [k for k in results if k.startswith("measurement ")]:
        noise, kind = sid.split()[1:]
        what = "differentiated gyro" if kind == "diff" else "gyro rates as measured"
        rows.append(ratio_row(f"bumpy: {noise} IMU, {what}, true-model LQG", results[sid]))
    return _ratio_table("IMU noise profiles and what differentiating the gyro costs", rows)


def parameters(results: Results) -> Table:
    """Grey-box parameters with standard errors against the truth (and a seed spread)."""
    main = results["sedan grey-box"]["parameters"]
    seeds = [results[k]["parameters"] for k in results if k.startswith("grey-box seed ")]
    rows = []
    for name, p in main.items():
        err = 100.0 * (p["estimate"] - p["truth"]) / p["truth"] if p["truth"] else None
        spread = (float(np.std([s[name]["estimate"] for s in seeds] + [p["estimate"]], ddof=1))
                  if seeds else None)
        rows.append([name, p["truth"], p["estimate"], p["stderr"], err, spread])
    return {"title": "Grey-box parameters against the truth", "rows": rows,
            "columns": ["parameter", "truth", "estimate", "std error", "error %",
                        "seed spread (std)"],
            "note": "Std error from the fit's Jacobian; seed spread over campaign seeds "
                    "(full report only)."}
