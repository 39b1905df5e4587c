"""``bench report`` end to end at its smallest setting: numbers against the runs that made them.

One report is built (``--tiny``, 2 workers) with ``--from`` a run folder whose summary.json this
test writes from offline runs (``tools.offline.run_controlled``). Every number checked here is
recomputed by re-running the study spec the report recorded, never typed in.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
from pathlib import Path
from typing import Any

import matplotlib.image
import numpy as np
import pytest

from tools import cmd_report
from tools.errors import BenchError
from tools.report.executor import run_all
from tools.report.limits import LOOKAHEAD_LABEL
from tools.report.page import fmt
from tools.report.plan import TABLE2_ROADS, road_key
from tools.report.studies import run_study

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
# The report's studies run in spawned workers with one BLAS thread, the reruns here with the
# default pool: summation order differs, and the iterative fits carry that to ~1e-7. 1e-6
# still catches any number that did not come from the run (the page shows 3-4 digits).
SAME = 1e-6


def _write_run_dir(path: Path) -> dict[str, Any]:
    """A `bench run`-style folder: summary.json from offline runs on the two paper roads."""
    roads, fit = {}, None
    for road, r in TABLE2_ROADS.items():
        res = run_study({"kind": "offline", "id": road, "road": r[:3], "campaign_periods": 2})
        roads[road] = {"passive": res["passive_metrics"], "active": res["metrics"]}
        fit = res["identification"]["fit_percent"]
    summary = {"roads": roads, "identification": {"fit_percent": fit}}
    path.mkdir(parents=True, exist_ok=True)
    (path / "summary.json").write_text(json.dumps(summary), encoding="utf-8")
    return summary


@pytest.fixture(scope="module")
def report(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    base = tmp_path_factory.mktemp("report")
    summary = _write_run_dir(base / "run")
    out = base / "out"
    args = argparse.Namespace(out=str(out), quick=True, tiny=True, jobs=2, executor="process",
                              from_dir=str(base / "run"), no_progress=True)
    assert cmd_report.run(args) == 0
    data = json.loads((out / "report.json").read_text(encoding="utf-8"))
    return {"out": out, "json": data, "md": (out / "report.md").read_text(encoding="utf-8"),
            "html": (out / "report.html").read_text(encoding="utf-8"), "summary": summary}


def _row(table: dict[str, Any], label: str) -> list[Any]:
    rows = [r for r in table["rows"] if r[0] == label]
    assert len(rows) == 1, f"{label!r} not (uniquely) in {table['title']!r}"
    return rows[0]


def _col(table: dict[str, Any], name: str) -> int:
    return list(table["columns"]).index(name)


def test_table2_numbers_are_the_studys_numbers(report: dict[str, Any]) -> None:
    spec = report["json"]["studies"]["sedan grey-box"]
    rerun = run_study(spec)
    for road, r in TABLE2_ROADS.items():
        table = report["json"]["tables"][f"table2 {road} offline"]
        entry = rerun["roads"][road_key(r)]
        row = _row(table, "RMS z''_m (m/s^2)")
        active, passive = entry["active"]["rms_zddot_m"], entry["passive"]["rms_zddot_m"]
        assert row[_col(table, "ours active")] == pytest.approx(active, rel=SAME)
        assert row[_col(table, "ours passive")] == pytest.approx(passive, rel=SAME)
        assert row[_col(table, "ours ratio")] == pytest.approx(active / passive, rel=SAME)
        oracle = entry["oracle"]["rms_phiddot"] / entry["passive"]["rms_phiddot"]
        assert _row(table, "RMS phi'' (rad/s^2)")[_col(table, "oracle ratio")] == \
            pytest.approx(oracle, rel=SAME)
        wk = _row(table, "ISO 2631-1 Wk RMS (m/s^2)")
        assert wk[_col(table, "ours active")] == pytest.approx(entry["active"]["iso2631_wk_rms"])
        # the Markdown shows the same number, formatted by the page's one formatter
        assert f"| {fmt(active)} |" in report["md"]


def test_pipeline_matches_the_offline_runner(report: dict[str, Any]) -> None:
    """On one road the report's pipeline gives what `bench simulate --controller lqg` gives."""
    table = report["json"]["tables"]["table2 bumpy offline"]
    ref = report["summary"]["roads"]["bumpy"]["active"]
    for name in ("rms_zddot_m", "rms_thetaddot"):
        label = {"rms_zddot_m": "RMS z''_m (m/s^2)", "rms_thetaddot": "RMS theta'' (rad/s^2)"}
        assert _row(table, label[name])[_col(table, "ours active")] == \
            pytest.approx(ref[name], rel=SAME)


def test_from_run_dir_table(report: dict[str, Any]) -> None:
    summary = report["summary"]
    for road in TABLE2_ROADS:
        table = report["json"]["tables"][f"table2 {road}"]
        assert "bench run" in table["note"]
        row = _row(table, "RMS eta1 FL (dyn/static load)")
        want = summary["roads"][road]["active"]["rms_eta"][0]
        assert row[_col(table, "ours active")] == pytest.approx(want, rel=1e-12)
    fit = _row(report["json"]["tables"]["fit"], "bench run (--from)")
    assert fit[1:4] == pytest.approx(summary["identification"]["fit_percent"])


def test_black_box_route_and_speeds_rerun(report: dict[str, Any]) -> None:
    spec = report["json"]["studies"]["speeds black-box"]
    rerun = run_study(spec)
    table = report["json"]["tables"]["speeds"]
    for entry in rerun["roads"].values():
        row = _row(table, f"{entry['speed_mps']:g} m/s black-box")
        want = entry["active"]["rms_thetaddot"] / entry["passive"]["rms_thetaddot"]
        assert row[_col(table, "pitch")] == pytest.approx(want, rel=SAME)


def test_observer_numbers_rerun(report: dict[str, Any]) -> None:
    obs = run_study(report["json"]["studies"]["observer"])
    got = report["json"]["observer"]
    for key in ("output_time_to_5pct_s", "slowest_error_time_constant_s"):
        want = obs[key]
        assert (got[key] is None and not np.isfinite(want)) or got[key] == pytest.approx(want)
    table = report["json"]["tables"]["observer"]
    for s in obs["shifts"].values():
        row = _row(table, f"{100 * s['shift']:g}%")
        assert row[1:4] == pytest.approx(s["accuracy_percent"])


def test_every_figure_is_a_valid_png(report: dict[str, Any]) -> None:
    out, names = report["out"], report["json"]["figures"]
    assert len(names) >= 15
    for name in names:
        path = out / "figures" / name
        assert path.read_bytes()[:8] == PNG_MAGIC, name
        img = matplotlib.image.imread(path)
        assert img.ndim == 3 and img.shape[0] > 100 and img.shape[1] > 100, name
        assert f"](figures/{name})" in report["md"]
    assert report["html"].count("src='data:image/png;base64,") == len(names)


def test_left_out_is_said(report: dict[str, Any]) -> None:
    not_run = report["json"]["not_run"]
    assert any("IMU noise x5" in line for line in not_run)  # not in the tiny setting
    for line in not_run:
        assert line.split(":")[0] in report["md"]


def test_bad_inputs_give_clear_errors(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match=r"summary\.json"):
        cmd_report.load_run_summary(tmp_path)
    (tmp_path / "summary.json").write_text("{not json", encoding="utf-8")
    with pytest.raises(ValueError, match="not valid JSON"):
        cmd_report.load_run_summary(tmp_path)
    (tmp_path / "summary.json").write_text('{"roads": {"bumpy": {"passive": 1}}}',
                                           encoding="utf-8")
    with pytest.raises(ValueError, match=r"roads\.bumpy"):
        cmd_report.load_run_summary(tmp_path)
    with pytest.raises(ValueError, match="study kind"):
        run_study({"kind": "nope", "id": "x"})
    with pytest.raises(BenchError, match="--executor"):
        run_all(run_study, [], 1, "spark")
    if importlib.util.find_spec("ray") is None:
        with pytest.raises(BenchError, match="ray"):
            run_all(run_study, [{"kind": "nope", "id": "x"}], 1, "ray", quiet=True)


def test_skyhook_baseline_beside_passive_and_lqg(report: dict[str, Any]) -> None:
    """The example skyhook's Table 2 column and routes row are its offline run's numbers."""
    spec = report["json"]["studies"]["baseline skyhook"]
    rerun = run_study(spec)
    for road, r in TABLE2_ROADS.items():
        table = report["json"]["tables"][f"table2 {road} offline"]
        entry = rerun["roads"][road_key(r)]
        want = entry["active"]["rms_thetaddot"] / entry["passive"]["rms_thetaddot"]
        row = _row(table, "RMS theta'' (rad/s^2)")
        assert row[_col(table, "skyhook ratio")] == pytest.approx(want, rel=SAME)
        assert row[_col(table, "skyhook ratio")] < 1.0
        routes = report["json"]["tables"]["routes"]
        assert _row(routes, f"{road}: skyhook (examples.skyhook:Skyhook)")[1] < 1.0


def test_limits_table_puts_every_design_above_the_clairvoyant_bound(
        report: dict[str, Any]) -> None:
    table = report["json"]["tables"]["limits"]
    cost = _col(table, "cost / QP")
    bound = _row(table, "paper_sedan bumpy: clairvoyant, LQR cost (QP bound on the cost)")
    assert bound[cost] == pytest.approx(1.0)
    causal = [_row(table, f"paper_sedan bumpy: {label}") for label in
              ("full-state LQR (true state, no preview)", "LQG (identified, the product)",
               "oracle (the LQG's design on the true model)")]
    for row in causal:
        assert row[cost] > 1.0, row[0]
        assert row[_col(table, "worst/paper")] > bound[_col(table, "worst/paper")], row[0]
    # the look-ahead LQG knows the road 10 m ahead, still not the whole run: above the QP too
    ahead = _row(table, f"paper_sedan bumpy: {LOOKAHEAD_LABEL}")
    assert 1.0 < ahead[cost] < min(row[cost] for row in causal)
    assert "limits.png" in report["json"]["figures"]
