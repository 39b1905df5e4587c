"""Assemble the report: tables and figures from the study results, then the page and JSON.

``report.json`` holds every table (the same numbers the page shows, unformatted), the observer
and identification summaries, the study specs and the run times, so that tests can check each
number against a re-run of the study that made it. Only glue is written here.
"""

from __future__ import annotations

import json
import subprocess
from pathlib import Path
from typing import Any

import numpy as np

from tools.report import figures as fg
from tools.report import tables as tb
from tools.report.limits import fig_limits, limits_table
from tools.report.page import Page
from tools.report.plan import ROBUSTNESS, TABLE2_ROADS, road_key, settings

NOT_RUN = [
    "MPC: not built in controller/, so not shown.",
    "Fig. 5 per single input: the campaign excites all 8 inputs at once on interleaved "
    "multisine lines (not one channel at a time as in the paper), so one response is shown.",
    "The black-box route's oracle (its acceleration-only design on the true model) is not "
    "shown; the oracle column is the physical (grey-box) design on the true model.",
]


def _git_rev() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                              text=True, timeout=5, check=False).stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def _jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, (np.floating, float)):
        v = float(x)
        return v if np.isfinite(v) else None
    if isinstance(x, np.integer):
        return int(x)
    return x


def _fit_table(results: dict[str, Any], run_summary: dict[str, Any] | None) -> dict[str, Any]:
    rows = [[f"{sid}", *results[sid]["fit_percent"], results[sid]["order"],
             results[sid]["campaign_s"]] for sid in ("sedan grey-box", "sedan black-box")]
    if run_summary is not None and run_summary.get("fit_percent"):
        rows.append(["bench run (--from)", *run_summary["fit_percent"], None, None])
    return {"title": "Fig. 11: open-loop validation fit on the bumpy road (NRMSE %)",
            "columns": ["route", "az", "q", "p", "order", "campaign (s)"], "rows": rows,
            "note": "100 = perfect; identified model driven by the road alone against the true "
                    "noise-free outputs."}


def _observer_table(obs: dict[str, Any]) -> dict[str, Any]:
    rows = [[f"{100 * s['shift']:g}%", *s["accuracy_percent"], *s["error_rms"]]
            for s in obs["shifts"].values()]
    return {"title": "Fig. 13: observer accuracy (NRMSE %) and error RMS at each CG shift",
            "columns": ["CG shift", "fit az", "fit q", "fit p", "RMS err az", "RMS err q",
                        "RMS err p"], "rows": rows,
            "note": "Observer identified on the nominal car; the true car's CG moved by the "
                    "shift (the paper's claim: 95% accuracy up to 20%)."}


class FigureStage:
    """Renders the identification, observer and road figures as soon as their studies are in.

    Fed from the executor's result callback, so the parent process draws while the workers
    are still running the other studies.
    """

    def __init__(self, out: Path) -> None:
        self.dir = out / "figures"
        self.results: dict[str, dict[str, Any]] = {}
        self.paths: dict[str, list[Path]] = {}

    def feed(self, sid: str, result: dict[str, Any]) -> None:
        self.results[sid] = result
        r = self.results
        if "ident" not in self.paths and {"sedan grey-box", "sedan black-box"} <= set(r):
            grey, black = r["sedan grey-box"], r["sedan black-box"]
            ga, ba = grey["artefacts"], black["artefacts"]
            paths = [fg.fig04_excitation(ga, self.dir), fg.fig05_imu(ga, self.dir),
                     *fg.fig06_frfs(ga, ba, self.dir), fg.fig07_poles(ga, ba, self.dir),
                     fg.fig08_hsv(ba, self.dir), fg.fig11_validation(ga, ba, self.dir)]
            for road, name, num in (("bumpy", "fig14_bumpy", 14), ("iso-C", "fig15_iso_c", 15)):
                k = road_key(TABLE2_ROADS[road])
                entries = {"grey-box": grey["roads"][k], "black-box": black["roads"][k]}
                paths.append(fg.fig_road(entries, name, f"Fig. {num}: {road} road", self.dir))
            self.paths["ident"] = paths
        if "observer" not in self.paths and "observer" in r:
            self.paths["observer"] = [fg.fig12_observer(r["observer"], self.dir),
                                      fg.fig13_cg(r["observer"], self.dir)]

    def get(self, key: str) -> list[Path]:
        if key not in self.paths:
            raise RuntimeError(f"figures {key!r}: their studies did not report")
        return self.paths[key]


def build_report(results: dict[str, dict[str, Any]], out: Path, *, mode: str, jobs: int,
                 executor: str, studies_s: float,
                 run_summary: dict[str, Any] | None = None,
                 stage: FigureStage | None = None) -> tuple[Path, Path]:
    """Write figures, ``report.md``, ``report.html`` and ``report.json`` into ``out``."""
    figs = out / "figures"
    if stage is None:
        stage = FigureStage(out)
        for sid, res in results.items():
            stage.feed(sid, res)
    ident_figs, obs_figs = stage.get("ident"), stage.get("observer")
    obs = results["observer"]
    ran = settings(mode == "quick", mode == "tiny")["robustness"]
    offline_t2 = tb.table2_from_studies(results)
    tables: dict[str, Any] = {}
    for road in TABLE2_ROADS:
        if run_summary is not None and road in run_summary["roads"]:
            tables[f"table2 {road}"] = tb.table2(road, run_summary["roads"][road],
                                                f"the bench run {run_summary['source']}")
        tables[f"table2 {road} offline"] = tb.table2(
            road, offline_t2[road], "offline lockstep, grey-box LQG (realistic IMU)")
    tables["fit"] = _fit_table(results, run_summary)
    tables["observer"] = _observer_table(obs)
    tables["routes"] = tb.routes(results)
    tables["speeds"] = tb.speeds(results)
    tables["noise"] = tb.noise_profiles(results)
    tables["parameters"] = tb.parameters(results)
    tables["iso classes"] = tb.iso_classes(results)
    tables["vehicles"] = tb.vehicles(results)
    tables["robustness"] = tb.robustness(results, ran)
    tables["limits"] = limits_table(results)
    not_run = list(NOT_RUN)
    if not any(k.startswith("preview-lqg") for k in results):
        not_run.append(f"preview-LQG: not run in --{mode} (or not available in controller/)")
    not_run += [f"robustness '{n}': not run in --{mode}" for n in ROBUSTNESS
                               if n not in ran]

    page = Page("suspension-bench against Attia et al. 2018")
    page.p(f"Mode {mode}; {len(results)} independent studies on {jobs} {executor} workers in "
           f"{studies_s:.1f} s; commit {_git_rev()}. Offline lockstep runs (tools.offline "
           "building blocks), sedan of Table 1, 500 Hz, realistic (ASM330-class) IMU unless "
           "said otherwise. Paper columns are the paper's Table 2; ISO class C here has "
           "Gd(n0) = 256e-6 m^3 (the class mean; the paper's passive values match ~160e-6).")
    page.h(1, "Table 2")
    for key in [k for k in tables if k.startswith("table2")]:
        page.table(tables[key])
    page.h(1, "Identification")
    f4, f5, f6q, f6f, f6c, f7, f8, f11, f14, f15 = ident_figs
    page.fig(f4, "Fig. 4: excitation signals (one multisine period)")
    page.fig(f5, "Fig. 5: IMU responses during the campaign and their amplitude spectra, with "
                 "the noise at rest")
    for path, what in ((f6q, "from the wheel-post velocities"),
                       (f6f, "from the actuator forces")):
        page.fig(path, f"Fig. 6: Bode plots of the FRFs {what} (magnitude in dB, phase wrapped): "
                       "estimated (grey dots), grey-box fit, black-box full fit and reduced "
                       "model, true model")
    page.fig(f6c, "Fig. 6: coherence of the 24 estimated FRFs")
    page.fig(f7, "Fig. 7: poles in the z-plane")
    page.fig(f8, "Fig. 8: Hankel singular values of the black-box fit and the cut")
    page.table(tables["fit"])
    page.fig(f11, "Fig. 11: open-loop validation, bumpy road")
    page.h(1, "Observer")
    page.p(f"From a wrong initial state the output estimate is within 5% of the peak output "
           f"after {obs['output_time_to_5pct_s']:.2f} s; the state error falls to 5% of its "
           f"initial value after {obs['time_to_5pct_s']:.2f} s (inf: not within the "
           f"{obs['t'][-1]:.1f} s run); slowest error time constant "
           f"{obs['slowest_error_time_constant_s']:.2f} s. The paper claims 0.3 s.")
    page.fig(obs_figs[0], "Fig. 12: observer convergence")
    page.table(tables["observer"])
    page.fig(obs_figs[1], "Fig. 13: observer error and its distribution per CG shift")
    page.h(1, "Closed loop, passive vs active")
    for path, road in ((f14, "bumpy"), (f15, "iso-C")):
        page.fig(path, f"{path.stem[:5].replace('fig', 'Fig. ')}: accelerations, deflections, "
                       f"tyre loads and forces, passive vs grey-box and black-box LQG, {road}")
    page.table(tables["speeds"])
    page.fig(fg.fig16_speeds(tables["speeds"]["rows"], tables["speeds"]["columns"], figs),
             "Fig. 16: RMS reductions against speed, bumpy road")
    page.h(1, "Beyond the paper")
    for key in ("routes", "noise", "parameters", "iso classes", "vehicles", "robustness"):
        page.table(tables[key])
        if key in ("iso classes", "vehicles", "robustness"):
            name = "bars_" + key.replace(" ", "_")
            page.fig(fg.fig_bars(tables[key], name, figs), tables[key]["title"])
    page.h(1, "The ladder of limits")
    page.p("From the clairvoyant bounds (the whole road and the true model known in advance) "
           "through the full-state LQR (true state, no observer) to the product's LQG and "
           "preview LQG; bus-free, offline lockstep, 5 kN, rattle space a hard bound.")
    page.table(tables["limits"])
    page.fig(fig_limits(tables["limits"], figs), "The ladder of limits: worst / paper per "
             "design (dashed: the paper's LQG)")
    page.h(1, "Not run or left out")
    for line in not_run:
        page.p(line)
    md, html_path = page.write(out)
    summary = {
        "mode": mode, "jobs": jobs, "executor": executor, "studies_s": studies_s,
        "tables": tables, "not_run": not_run,
        "observer": {k: obs[k] for k in ("time_to_5pct_s", "output_time_to_5pct_s",
                                         "slowest_error_time_constant_s")},
        "studies": {sid: r["spec"] for sid, r in results.items()},
        "study_wall_s": {sid: r.get("wall_s") for sid, r in results.items()},
        "figures": sorted(p.name for p in figs.glob("*.png")),
    }
    (out / "report.json").write_text(json.dumps(_jsonable(summary), indent=1) + "\n",
                                     encoding="utf-8")
    return md, html_path
