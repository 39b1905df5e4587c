"""Scenario files for ``bench test``: steps, pass criteria, verdicts and JUnit XML.

A scenario is a TOML file (parsed by :mod:`tomllib`)::

    name = "smoke"
    [[step]]
    kind = "campaign"          # identify first (the built-in LQG); or kind = "model", path = ...
    periods = 2                # multisine periods (optional)
    [[step]]
    name = "bumpy passive"
    kind = "road_test"
    road = "bumpy"             # bumpy, iso-A .. iso-H
    speed = 20.0               # m/s (default: the road's)
    duration = 4.3             # s (default: the road's)
    seed = 0
    mode = "passive"           # or "active"
    [[step]]
    name = "bumpy active"
    kind = "road_test"
    road = "bumpy"
    mode = "active"
    pass.rms_zddot_m = { ratio_max = 0.5 }   # active / the passive step on the same road
    pass.peak_mu = { max = 1.0 }             # every corner

Criteria per road test: ``min``, ``max`` (a bound on the metric, every element of a list) and
``ratio_max`` (the metric over that of the last passive step on the same road); and, unless the
step sets ``pass.integrity = false``, the test's integrity record (the plant's: no fallback,
deadline misses within 0.1 %) must be valid where the bench ran the plant. Metrics are the
ones the plant sends in ``PLANT_Result``: ``peak_zddot_m``, ``rms_zddot_m``, ``peak_thetaddot``,
``rms_thetaddot``, ``peak_phiddot``, ``rms_phiddot`` (m/s^2, rad/s^2), ``rms_eta`` (RMS dynamic
over static tyre load, per corner), ``peak_mu`` (per corner). Every bad file is one
:class:`BenchError` naming the file, the step and what was expected.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from xml.etree import ElementTree as ET

from bridge.protocol import ROAD_NAMES
from sim.integrity import invalid_reasons
from sim.roads import road_defaults
from tools.errors import BenchError

METRICS = ("peak_zddot_m", "rms_zddot_m", "peak_thetaddot", "rms_thetaddot", "peak_phiddot",
           "rms_phiddot", "rms_eta", "peak_mu")
BOUNDS = ("min", "max", "ratio_max")
_STEP_KEYS = {"campaign": {"kind", "name", "periods"}, "model": {"kind", "name", "path"},
              "road_test": {"kind", "name", "road", "speed", "duration", "seed", "mode", "pass"}}


@dataclass(frozen=True)
class Step:
    """One step: ``kind`` campaign, model or road_test, with its settings and criteria."""

    kind: str
    name: str
    road: str = ""
    speed: float = 0.0
    duration: float = 0.0
    seed: int = 0
    mode: str = "active"
    periods: int | None = None
    path: str | None = None
    criteria: dict[str, dict[str, float]] = field(default_factory=dict)
    integrity: bool = True  # the test's integrity record must be valid (where there is one)


@dataclass(frozen=True)
class Scenario:
    name: str
    steps: tuple[Step, ...]

    @property
    def road_tests(self) -> list[Step]:
        return [s for s in self.steps if s.kind == "road_test"]


def _num(where: str, key: str, value: Any, lo: float = 0.0) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value) \
            or value <= lo:
        raise BenchError(f"{where}: {key} = {value!r}: expected a number > {lo:g}")
    return float(value)


def _criteria(where: str, table: Any) -> dict[str, dict[str, float]]:
    if not isinstance(table, dict):
        raise BenchError(f"{where}: pass = {table!r}: expected a table of metric = {{bound}}")
    out: dict[str, dict[str, float]] = {}
    for metric, bounds in table.items():
        if metric == "integrity":
            if not isinstance(bounds, bool):
                raise BenchError(f"{where}: pass.integrity = {bounds!r}: expected true or false")
            continue
        if metric not in METRICS:
            raise BenchError(f"{where}: pass.{metric}: expected a metric of {', '.join(METRICS)}")
        if not isinstance(bounds, dict) or not bounds or set(bounds) - set(BOUNDS):
            raise BenchError(f"{where}: pass.{metric} = {bounds!r}: expected a table of "
                             f"{', '.join(BOUNDS)}")
        out[metric] = {k: _num(f"{where}: pass.{metric}", k, v, lo=-math.inf)
                       for k, v in bounds.items()}
    return out


def _step(where: str, raw: Any, index: int) -> Step:
    if not isinstance(raw, dict):
        raise BenchError(f"{where}: expected a table [[step]]")
    kind = raw.get("kind")
    if kind not in _STEP_KEYS:
        raise BenchError(f"{where}: kind = {kind!r}: expected one of {', '.join(_STEP_KEYS)}")
    unknown = set(raw) - _STEP_KEYS[kind]
    if unknown:
        raise BenchError(f"{where}: unknown key(s) {sorted(unknown)} for a {kind} step: "
                         f"expected some of {sorted(_STEP_KEYS[kind])}")
    name = str(raw.get("name", f"{kind} {index + 1}"))
    if kind == "campaign":
        periods = raw.get("periods")
        if periods is not None and (not isinstance(periods, int) or periods < 2):
            raise BenchError(f"{where}: periods = {periods!r}: expected an integer >= 2")
        return Step(kind, name, periods=periods)
    if kind == "model":
        path = raw.get("path")
        if not isinstance(path, str) or not path:
            raise BenchError(f"{where}: path = {path!r}: expected a model file (.npz)")
        return Step(kind, name, path=path)
    road = raw.get("road")
    if road not in ROAD_NAMES:
        raise BenchError(f"{where}: road = {road!r}: expected one of {', '.join(ROAD_NAMES)}")
    speed0, duration0 = road_defaults(road)
    mode = raw.get("mode", "active")
    if mode not in ("passive", "active"):
        raise BenchError(f"{where}: mode = {mode!r}: expected 'passive' or 'active'")
    seed = raw.get("seed", 0)
    if not isinstance(seed, int) or not 0 <= seed <= 0xFFFF:
        raise BenchError(f"{where}: seed = {seed!r}: expected an integer 0..65535")
    return Step(kind, name, road=road, speed=_num(where, "speed", raw.get("speed", speed0)),
                duration=_num(where, "duration", raw.get("duration", duration0)), seed=seed,
                mode=mode, criteria=_criteria(where, raw.get("pass", {})),
                integrity=raw.get("pass", {}).get("integrity", True))


def load_scenario(path: str | Path) -> Scenario:
    """Parse and check a scenario file (:class:`BenchError` on any problem)."""
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise BenchError(f"scenario {p}: not found") from None
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise BenchError(f"scenario {p}: not a TOML file ({exc})") from None
    steps = data.get("step")
    if not isinstance(steps, list) or not steps:
        raise BenchError(f"scenario {p}: expected at least one [[step]]")
    parsed = tuple(_step(f"scenario {p} step {i + 1}", s, i) for i, s in enumerate(steps))
    if not any(s.kind == "road_test" for s in parsed):
        raise BenchError(f"scenario {p}: expected at least one road_test step")
    if sum(s.kind in ("campaign", "model") for s in parsed) > 1:
        raise BenchError(f"scenario {p}: expected at most one campaign or model step")
    for i, s in enumerate(parsed):
        if s.kind in ("campaign", "model") and i > 0:
            raise BenchError(f"scenario {p} step {i + 1}: the {s.kind} step must come first")
        needs_passive = any("ratio_max" in b for b in s.criteria.values())
        if needs_passive and not any(o.kind == "road_test" and o.mode == "passive"
                                     and o.road == s.road for o in parsed[:i]):
            raise BenchError(f"scenario {p} step {i + 1}: ratio_max needs a passive step on "
                             f"{s.road} before it")
    return Scenario(str(data.get("name", p.stem)), parsed)


def _values(v: Any) -> list[float]:
    return [float(x) for x in v] if isinstance(v, list) else [float(v)]


def _integrity_check(record: dict[str, Any]) -> tuple[bool, str]:
    why = invalid_reasons(record)
    if not why:
        return True, "integrity: valid pass"
    return False, f"integrity: INVALID ({'; '.join(why)}) FAIL"


def verdicts(scenario: Scenario, metrics: list[dict[str, Any] | None],
             integrity: list[dict[str, Any] | None] | None = None) -> list[dict[str, Any]]:
    """One verdict per road test (``metrics`` in the same order; None: no result came).

    ``integrity``: each test's integrity record, same order (None: the plant kept none for
    that test, a failed check); the whole list None where the plant is not ours (``--dut
    plant``): not judged.

    Returns
    -------
    list of dict
        ``name``, ``passed``, ``checks`` (one line per criterion), ``metrics``,
        ``integrity`` (the record or None).
    """
    out: list[dict[str, Any]] = []
    passive: dict[str, dict[str, Any]] = {}
    records: list[dict[str, Any] | None] = (integrity if integrity is not None
                                            else [None] * len(metrics))
    for step, m, rec in zip(scenario.road_tests, metrics, records, strict=True):
        checks: list[str] = []
        ok = m is not None
        if m is None:
            checks.append("no result: the plant sent no PLANT_Result for this test")
        if step.integrity and integrity is not None:
            good, line = (_integrity_check(rec) if rec is not None
                          else (False, "integrity: no record from the plant FAIL"))
            ok = ok and good
            checks.append(line)
        for metric, bounds in step.criteria.items():
            if m is None or m.get(metric) is None or None in _values_or_none(m[metric]):
                ok = False
                checks.append(f"{metric}: no value")
                continue
            vals = _values(m[metric])
            for bound, limit in bounds.items():
                if bound == "ratio_max":
                    ref = _values(passive[step.road][metric])
                    got = [v / r if r else math.inf for v, r in zip(vals, ref, strict=True)]
                    good = all(g <= limit for g in got)
                else:
                    got = vals
                    good = all(g <= limit if bound == "max" else g >= limit for g in got)
                ok = ok and good
                shown = ", ".join(f"{g:.4g}" for g in got)
                checks.append(f"{metric} {bound} {limit:g}: {shown} "
                              f"{'pass' if good else 'FAIL'}")
        if step.mode == "passive" and m is not None:
            passive[step.road] = m
        out.append({"name": step.name, "passed": ok, "checks": checks, "metrics": m,
                    "integrity": rec})
    return out


def _values_or_none(v: Any) -> list[Any]:
    return list(v) if isinstance(v, list) else [v]


def write_junit(path: str | Path, scenario: Scenario, results: list[dict[str, Any]],
                wall_s: float, error: str | None = None) -> None:
    """JUnit XML: one testcase per road test (a failure lists the failed checks)."""
    failed = sum(not r["passed"] for r in results)
    suite = ET.Element("testsuite", name=scenario.name, tests=str(len(results)),
                       failures=str(failed), errors="1" if error else "0",
                       time=f"{wall_s:.3f}")
    for r in results:
        case = ET.SubElement(suite, "testcase", classname=scenario.name, name=r["name"])
        if not r["passed"]:
            ET.SubElement(case, "failure", message="; ".join(
                c for c in r["checks"] if not c.endswith("pass"))).text = "\n".join(r["checks"])
        else:
            ET.SubElement(case, "system-out").text = "\n".join(r["checks"])
    if error:
        ET.SubElement(ET.SubElement(suite, "testcase", classname=scenario.name, name="run"),
                      "error", message=error)
    ET.ElementTree(suite).write(path, encoding="utf-8", xml_declaration=True)
