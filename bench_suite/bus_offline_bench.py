"""Bus against offline: a real-time ``bench run``'s Table 2 against ``bench simulate --model``.

For each rate (``BUS_OFFLINE_RATES``, default ``500,1000`` Hz): one real-time ``bench run``
(campaign and the paper roads, seed ``BUS_OFFLINE_SEED``, default 0; ``--allow-invalid`` so a
glitched run is still compared), then for each road ``bench simulate --model RUN/model.npz``
with the same seed and rate, offline. Every Table 2 row of both modes, peaks included, is
compared: ``ratio`` = bus / offline and whether it is within 2 %. Each test's integrity record
(``roads.<road>.<mode>.integrity``) is kept beside its rows: an invalid test is expected to
differ. The run folders are temporary unless ``BUS_OFFLINE_OUT`` names a folder to keep them in.
``BUS_OFFLINE_FD=1`` runs the bus with the CAN FD frame profile (``bench run --fd``).
Must run under ``scripts/hostlocal`` (``make bench`` does).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
TOLERANCE = 0.02


def _rates() -> list[float]:
    return [float(r) for r in os.environ.get("BUS_OFFLINE_RATES", "500,1000").split(",") if r]


def _cli(*argv: str, timeout: float) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "tools.cli", *argv], cwd=ROOT,
                          capture_output=True, text=True, timeout=timeout)


def compare_rows(bus: dict[str, Any], offline: dict[str, Any]) -> list[dict[str, Any]]:
    """Table 2 rows of one test: ``row, bus, offline, ratio, within_2pct``."""
    from tools.summary import TABLE2_ROWS

    out = []
    for name, i in TABLE2_ROWS:
        if name not in bus or name not in offline:
            continue
        b = float(bus[name] if i is None else bus[name][i])
        o = float(offline[name] if i is None else offline[name][i])
        ratio = b / o if o else float("nan")
        out.append({"row": name if i is None else f"{name}[{i + 1}]", "bus": b, "offline": o,
                    "ratio": ratio, "within_2pct": bool(abs(ratio - 1.0) <= TOLERANCE)})
    return out


def one_rate(rate: float, seed: int, folder: Path, fd: bool = False) -> dict[str, Any]:
    """The bus run at ``rate`` (CAN FD profile if ``fd``) and its offline twin, compared."""
    run = _cli("run", "--rate", f"{rate:g}", "--seed", str(seed), "--out", str(folder),
               "--json", "-", "--allow-invalid", "--start-timeout", "180",
               *(["--fd"] if fd else []), timeout=1800)
    try:
        summary = json.loads(run.stdout)
    except ValueError:
        summary = {}
    complete = bool(summary.get("roads")) and all(
        {"passive", "active"} <= set(m) for m in summary["roads"].values())
    if not complete:  # a run that failed but has every result (from plant.json) is compared
        raise RuntimeError(f"bench run at {rate:g} Hz exited {run.returncode}: "
                           f"{run.stderr[-400:]}")
    model = folder / "model.npz"
    roads: dict[str, Any] = {}
    n_rows = n_within = 0
    for road, modes in summary["roads"].items():
        sim = _cli("simulate", "--model", str(model), "--road", road, "--seed", str(seed),
                   "--rate", f"{rate:g}", "--json", "-", timeout=600)
        if sim.returncode != 0:
            raise RuntimeError(f"bench simulate --model on {road}: {sim.stderr[-400:]}")
        off = json.loads(sim.stdout)
        roads[road] = {}
        for mode, key in (("passive", "passive_metrics"), ("active", "metrics")):
            if mode not in modes:
                continue
            rows = compare_rows(modes[mode], off[key])
            n_rows += len(rows)
            n_within += sum(r["within_2pct"] for r in rows)
            roads[road][mode] = {"integrity": modes[mode].get("integrity"), "rows": rows,
                                 "all_within_2pct": all(r["within_2pct"] for r in rows)}
    return {"run": str(folder), "seed": seed, "valid": summary.get("valid"),
            "exit_code": run.returncode, "error": summary.get("error"),
            "campaign_integrity": (summary.get("campaign") or {}).get("integrity"),
            "deadline_misses": summary.get("deadline_misses"), "roads": roads,
            "rows": n_rows, "rows_within_2pct": n_within,
            "all_within_2pct": n_rows > 0 and n_within == n_rows}


def _print(rate: float, res: dict[str, Any]) -> None:
    print(f"   {rate:g} Hz: {res['rows_within_2pct']}/{res['rows']} rows within 2 %, "
          f"run valid: {res['valid']}", flush=True)
    for road, modes in res["roads"].items():
        for mode, r in modes.items():
            rec = r["integrity"] or {}
            bad = [f"{x['row']} {x['ratio']:.4f}" for x in r["rows"] if not x["within_2pct"]]
            print(f"     {road} {mode}: valid {rec.get('valid')}, fallbacks "
                  f"{rec.get('fallbacks')}, misses {rec.get('deadline_misses')}; "
                  f"outside 2 %: {', '.join(bad) or 'none'}", flush=True)


def run() -> dict[str, Any]:
    seed = int(os.environ.get("BUS_OFFLINE_SEED", "0"))
    fd = os.environ.get("BUS_OFFLINE_FD", "") not in ("", "0")
    out: dict[str, Any] = {"tolerance": TOLERANCE, "fd": fd, "rates": {}}
    keep = os.environ.get("BUS_OFFLINE_OUT")
    with tempfile.TemporaryDirectory(prefix="bus_offline_") as tmp:
        for rate in _rates():
            res = one_rate(rate, seed, Path(keep or tmp) / f"run{rate:g}", fd=fd)
            if not keep:
                res["run"] = f"(temporary) run{rate:g}"
            out["rates"][f"{rate:g}"] = res
            _print(rate, res)
    out["all_within_2pct"] = all(r["all_within_2pct"] for r in out["rates"].values())
    out["valid_tests_within_2pct"] = all(
        m["all_within_2pct"] for r in out["rates"].values() for modes in r["roads"].values()
        for m in modes.values() if (m["integrity"] or {}).get("valid"))
    return out
