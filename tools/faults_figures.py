"""Figures and verdicts of one ``bench faults`` case, from the nodes' stats and MCAP files.

Per case: frames affected (the injector's counts), E2E detections (the receiving codec's
verdict counters that see this fault), safe-state entries (plant ``actuator_timeout`` plus
controller ``imu_timeout`` events), peak body acceleration and peak friction use against the
fault-free run, stability (every metric finite, RMS heave acceleration at most 1.5x the
fault-free passive run), frames lost from the logs (frames handed to a node minus its MCAP
``rx`` records; only for nodes that closed their file), the case's own checks and ``passed``.
MCAP files are read with the tolerant scan of :mod:`bridge.mcap_io` (a killed node's file too).
"""

from __future__ import annotations

import itertools
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.reader import make_reader

from bridge.codec import Codec
from bridge.fault_spec import RATE_KINDS, FaultSpec
from bridge.mcap_io import McapScan, scan_mcap
from sim.integrity import invalid_reasons
from sim.node_config import PlantNodeConfig
from sim.truth import FORCE_FIELDS
from tools.faults_campaign import ACT, CaseRun
from tools.nodelog import EXIT_LOG_FAILED

IMU = ("IMU_X", "IMU_Y", "IMU_Z")
IMU_IDS = (0x18, 0x19, 0x1A)
INJECTED = (*RATE_KINDS, "burst", "delay", "fail")
DT_NS = 2_000_000  # one tick at 500 Hz
#: ticks of the plant's default fallback ramp at 500 Hz
RAMP_TICKS = max(1, math.ceil(PlantNodeConfig().force_ramp_s * 500.0 - 1e-9))
DROP_TOLERANCE = 3  # the last frame of each IMU ID has no successor to reveal its loss
_ACT_MSG = {i: Codec().spec(n).message for i, n in zip(range(0x10, 0x14), ACT, strict=True)}


@dataclass
class LogView:
    """What the campaign needs from one node's MCAP file."""

    complete: bool = False  # closed properly (summary written)
    exists: bool = False
    rx: int = 0  # /can/frames records (rx and tx) per the summary
    events: list[dict[str, Any]] = field(default_factory=list)
    last_imu_rx_ns: int | None = None
    act_tx: list[tuple[int, float]] = field(default_factory=list)  # (t_ns, |force| max)
    truth: list[tuple[int, list[float]]] = field(default_factory=list)  # road-test ticks


def read_log(path: Path, frames: bool = False) -> LogView:
    """Events (and with ``frames`` the frame and truth records) of ``path``; the rx count from
    the file's summary statistics (``/can/frames`` messages minus the frames the node sent,
    all of which it logs). A file without summary (a killed node) is scanned tolerantly."""
    view = LogView()
    if not path.is_file():
        return view
    view.exists = True
    topics = ["/events", "/can/frames", "/plant/truth"] if frames else ["/events"]
    with path.open("rb") as fh:
        try:
            reader = make_reader(fh)
            summary = reader.get_summary()
        except Exception:  # the mcap package raises its own errors on a cut file
            summary = None
        if summary is None or summary.statistics is None:
            fh.seek(0)
            scan = McapScan()
            for ch, msg in scan_mcap(fh, scan):
                if ch.topic in topics:
                    _take(view, ch.topic, msg.data, frames)
            return view
        view.complete = True
        counts = summary.statistics.channel_message_counts
        view.rx = sum(n for cid, n in counts.items()
                      if summary.channels[cid].topic == "/can/frames")  # minus sent: figures()
        for _, ch, msg in reader.iter_messages(topics=topics):
            _take(view, ch.topic, msg.data, frames)
    return view


def _take(view: LogView, topic: str, data: bytes, frames: bool) -> None:
    rec = json.loads(data)
    if topic == "/events":
        view.events.append(rec)
    elif topic == "/can/frames":
        if rec["direction"] == "rx":
            if rec["id"] in IMU_IDS:
                view.last_imu_rx_ns = rec["t_ns"]
        elif rec["id"] in _ACT_MSG:
            sig: Any = _ACT_MSG[rec["id"]].decode(
                bytes.fromhex(rec["data"])[:5] + bytes(3))  # SecOC trailer zeroed
            view.act_tx.append((rec["t_ns"], abs(float(sig["Force"]))))
    elif topic == "/plant/truth" and int(rec["mode"]) == 2:
        view.truth.append((int(rec["tick"]), [rec[f] for f in FORCE_FIELDS]))


def _text(path: Path) -> str:
    try:
        return path.read_text(errors="replace")
    except OSError:
        return ""


def _json(path: Path) -> dict[str, Any]:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def _verdicts(stats: dict[str, Any], names: tuple[str, ...], keys: tuple[str, ...]) -> int:
    v = stats.get("verdicts") or {}
    if "unknown_ids" in keys:
        return int(v.get("unknown_ids", 0))
    msgs = v.get("messages", {})
    return sum(int(msgs.get(n, {}).get(k, 0)) for n in names for k in keys)


def _injected(*stats: dict[str, Any]) -> dict[str, int]:
    out: dict[str, int] = {}
    for st in stats:
        for k in INJECTED:
            n = int((st.get("faults") or {}).get(k, 0))
            if n:
                out[k] = out.get(k, 0) + n
    return out


def _result(stats: dict[str, Any], mode: str) -> dict[str, Any] | None:
    found = [r["metrics"] for r in stats.get("results", []) if r.get("controller") == mode]
    return found[-1] if found else None


def held_ticks(truth: list[tuple[int, list[float]]]) -> dict[str, Any]:
    """After the last tick with a non-zero force: per actuator, how long its last command was
    held before its fallback ramp began (``held``, the worst actuator), the ramp's ticks down to
    zero (``ramp``, the longest; 1 is a one-tick drop), and whether every later tick of the road
    test is passive."""
    nonzero = [i for i, (_, f) in enumerate(truth) if any(x != 0.0 for x in f)]
    if not nonzero:
        return {"held": None, "ramp": None, "passive_after": None}
    last = nonzero[-1]
    held = ramp = 0
    for i in range(len(truth[last][1])):
        col = [f[i] for _, f in truth[:last + 1]]
        nz = [k for k, x in enumerate(col) if x != 0.0]
        if not nz:
            continue
        j = end = nz[-1]
        step = col[end]  # a linear ramp from a0 in n ticks ends at a0 / n
        while j > 0 and math.isclose(col[j - 1] - col[j], step, rel_tol=1e-6, abs_tol=1e-6):
            j -= 1
        h = 1
        while h < 10 and j - h >= 0 and col[j - h] == col[j]:
            h += 1
        held, ramp = max(held, h), max(ramp, end + 1 - j)
    return {"held": held, "ramp": ramp, "passive_after": len(truth) - 1 - last,
            "last_force_tick": truth[last][0]}


def commands_after_plant(view: LogView) -> dict[str, Any]:
    """Controller ``ACT_*`` frames sent after the last IMU frame it received: non-zero ones
    (at most the four answering that last sample), zero ones, and the ticks from that frame to
    the last non-zero one."""
    if view.last_imu_rx_ns is None:
        return {"nonzero_after": None, "zero_after": None, "force_stopped_after_ticks": None}
    t_last = view.last_imu_rx_ns
    late = [(t, f) for t, f in view.act_tx if t >= t_last]
    nonzero = [t for t, f in late if f != 0.0]
    return {"nonzero_after": len(nonzero), "zero_after": sum(1 for _, f in late if f == 0.0),
            "force_stopped_after_ticks": (max(nonzero) - t_last) / DT_NS if nonzero else 0.0}


def _kinds(view: LogView, kind: str) -> list[dict[str, Any]]:
    return [e for e in view.events if e.get("kind") == kind]


def _ratio(a: float | None, b: float | None) -> float | None:
    return None if a is None or not b else a / b


def figures(run: CaseRun, base: dict[str, Any] | None) -> dict[str, Any]:
    """The row of ``faults.json`` for ``run``; ``base`` is the baseline's row (or None)."""
    case, folder = run.case, run.folder
    if run.skipped:
        return skipped_row(run)
    ps, cs = _json(folder / "plant.json"), _json(folder / "controller.json")
    victim = case.kill or case.gone or case.writer or case.disk
    pv = read_log(folder / "plant.mcap", frames=victim == "controller" or case.flood)
    cv = read_log(folder / "controller.mcap", frames=victim == "plant")
    injected = _injected(ps, cs)
    active = _result(ps, "active")
    peak = None if active is None else float(active["peak_zddot_m"])
    peak_mu = None if active is None else float(max(active["peak_mu"]))
    rms = None if active is None else float(active["rms_zddot_m"])
    ref = (base or {}).get("reference", {})
    finite = active is not None and all(math.isfinite(x) for x in (peak, peak_mu, rms)
                                        if x is not None)
    passive_rms = ref.get("passive_rms_zddot")
    stable = None if active is None else bool(finite and (passive_rms is None
                                                          or rms <= 1.5 * passive_rms))
    lost = {}
    for name, st, view in (("plant", ps, pv), ("controller", cs, cv)):
        if view.complete and "rx_frames" in st:
            sent = sum(int(v) for v in (st.get("frames") or {}).get("sent", {}).values())
            lost[name] = int(st["rx_frames"]) - (view.rx - sent)
    row: dict[str, Any] = {
        "case": case.name, "rate": case.rate, "plant_faults": case.plant_faults,
        "controller_faults": case.controller_faults, "auth": case.auth,
        "injected": injected, "frames_affected": sum(injected.values()),
        "e2e_detections": 0,
        "safe_state_entries": len(_kinds(pv, "actuator_timeout")) + len(_kinds(cv, "imu_timeout")),
        "peak_zddot_m": peak, "peak_zddot_vs_fault_free": _ratio(peak, ref.get("peak_zddot")),
        "peak_mu": peak_mu, "peak_mu_vs_fault_free": _ratio(peak_mu, ref.get("peak_mu")),
        "rms_zddot_m": rms, "rms_zddot_vs_fault_free": _ratio(rms, ref.get("rms_zddot")),
        "stable": stable, "frames_lost_from_logs": lost,
        "exit_codes": run.codes, "error": run.error, "wall_s": round(run.wall_s, 1),
        "timeline_s": run.timeline, "retries": run.retries, "first_error": run.first_error,
        "lockstep_timeouts": (ps.get("clock") or {}).get("timeouts"),
        "road_test_safe_state_entries": sum(1 for e in _kinds(pv, "actuator_timeout")
                                            if e.get("mode") == "road_test"),
        "logs_closed": {"plant": pv.complete, "controller": cv.complete},
    }
    checks: dict[str, bool] = {"logs_complete": all(v == 0 for v in lost.values())}
    if case.name == "baseline":
        passive = _result(ps, "passive")
        row["reference"] = {
            "peak_zddot": peak, "peak_mu": peak_mu, "rms_zddot": rms,
            "passive_rms_zddot": None if passive is None else float(passive["rms_zddot_m"]),
            "passive_peak_zddot": None if passive is None else float(passive["peak_zddot_m"])}
    _case_checks(run, row, checks, ps, cs, pv, cv)
    if victim is None:
        checks["result"] = active is not None
        checks["stable"] = bool(stable)
        checks["exit_codes_0"] = run.codes == {"plant": 0, "controller": 0}
    row["checks"] = checks
    row["passed"] = run.error is None and all(checks.values())
    return row


def skipped_row(run: CaseRun) -> dict[str, Any]:
    """The row of a case that could not run on this host (``passed`` None, not a failure)."""
    return {"case": run.case.name, "rate": run.case.rate, "skipped": run.skipped,
            "injected": {}, "frames_affected": 0, "e2e_detections": 0, "safe_state_entries": 0,
            "peak_zddot_m": None, "peak_zddot_vs_fault_free": None, "peak_mu": None,
            "peak_mu_vs_fault_free": None, "stable": None, "frames_lost_from_logs": {},
            "checks": {}, "passed": None}


FLOOD_RMS_MAX = 1.25  # flood: active RMS heave acceleration at most this times fault-free


def _flood_checks(run: CaseRun, row: dict[str, Any], checks: dict[str, bool],
                  ps: dict[str, Any], pv: LogView) -> None:
    """A flood: rejected frames counted, no force step over the rate limit, a test that
    let a lucky frame through says it is invalid."""
    recs = [r.get("integrity") or {} for r in ps.get("results", [])
            if r.get("controller") == "active"]
    rec = recs[-1] if recs else {}
    sent, secs = run.flood.get("sent", 0), run.flood.get("seconds") or 0.0
    row.update(flood_rate_hz=round(sent / secs) if secs else None, frames_affected=sent,
               e2e_detections=rec.get("rejected_frames", 0) + rec.get("suspect_frames", 0),
               **{k: rec.get(k) for k in ("rejected_frames", "suspect_frames", "stale_answers",
                                          "deadline_misses", "fallbacks", "valid")})
    forces = [f for _, f in pv.truth]
    steps = [abs(b - a) for f0, f1 in itertools.pairwise(forces)
             for a, b in zip(f0, f1, strict=True)]
    cfg = PlantNodeConfig()
    row["max_force_step_n"] = max(steps) if steps else None
    checks["rejected_counted"] = int(rec.get("rejected_frames", 0)) > 0 and sent > 0
    checks["force_steps_within_rate_limit"] = bool(steps) and max(steps) <= (
        cfg.force_rate_limit / cfg.rate_hz + 1e-6)
    # what gets through (CRC-8-lucky frames) must not steer the car: RMS as without the flood
    ratio = row.get("rms_zddot_vs_fault_free")
    checks["control_unaffected"] = ratio is not None and ratio <= FLOOD_RMS_MAX
    checks["invalid_says_why"] = bool(rec) and (
        rec.get("valid") is not True if invalid_reasons(rec) else rec.get("valid") is True)


def _restart_checks(run: CaseRun, row: dict[str, Any], checks: dict[str, bool],
                    ps: dict[str, Any]) -> None:
    """A controller restarted mid-test: it stopped cleanly, the running plant admitted the new
    one without refusing a frame, and the next active test ran without a fallback."""
    recs = [r.get("integrity") or {} for r in ps.get("results", [])
            if r.get("controller") == "active"]
    after = recs[-1] if len(recs) == 2 else {}
    verified = ((ps.get("auth") or {}).get("verified")) or {}
    refused = sum(int(verified.get(k, 0)) for k in ("mac", "untagged", "sync_mac"))
    row.update(restarted_exit=run.restarted_code, auth_refused=refused,
               after_restart_fallbacks=after.get("fallbacks"))
    checks["stopped_cleanly"] = run.restarted_code == 0
    checks["admitted_without_refusal"] = refused == 0 and "after_restart" in run.results
    checks["controls_again"] = bool(after) and after.get("fallbacks") == 0


def _case_checks(run: CaseRun, row: dict[str, Any], checks: dict[str, bool],
                 ps: dict[str, Any], cs: dict[str, Any], pv: LogView, cv: LogView) -> None:
    case = run.case
    if case.detect:
        row["e2e_detections"] = _verdicts(cs, IMU, case.detect)
        if case.exact and case.controller_faults:
            spec = FaultSpec.parse(case.controller_faults)
            kinds = [k for k in RATE_KINDS if getattr(spec, k) > 0.0]
            n = sum(row["injected"].get(k, 0) for k in kinds)
            # at the stop, the extra copy of a dup/unknown may still wait in the injector
            tol = DROP_TOLERANCE if "drop" in kinds else 1 if {"dup", "unknown"} & set(kinds) \
                else 0
            checks["detections_match_injected"] = n > 0 and abs(row["e2e_detections"] - n) <= tol
        elif case.min_share > 0.0:
            n = row["frames_affected"]
            checks["detections_share"] = n > 0 and row["e2e_detections"] >= case.min_share * n
    if case.rogue:
        flagged = _verdicts(ps, ACT, ("counter_jump", "repeated", "crc_error"))
        row["rogue_sent"] = run.rogue_sent
        if case.rogue_kind == "plane":
            held = {n: int((((st.get("auth") or {}).get("verified")) or {}).get("untagged", 0))
                    for n, st in (("plant", ps), ("controller", cs))}
            row.update(e2e_detections=sum(held.values()), auth_rejected=held)
            # forged status / posts / commands were held for a tag that never came: refused;
            # the result, stability and exit checks below say nothing was restarted or aborted
            checks["forged_all_refused"] = all(v > 0 for v in held.values())
        elif case.auth:
            verified = ((ps.get("auth") or {}).get("verified")) or {}
            rejected = sum(int(verified.get(k, 0)) for k in ("mac", "untagged", "sync_mac"))
            signed = sum(int(v) for v in ((cs.get("auth") or {}).get("signed") or {}).values())
            signed += sum(int(v) for v in run.rig_auth.values())
            forged_ok = max(0, int(verified.get("ok", 0)) - signed)
            row.update(e2e_detections=flagged + rejected, auth_rejected=rejected,
                       forged_accepted=forged_ok, legit_signed=signed)
            # every forged frame that reached the verifier was rejected, none accepted (the
            # plant verified no more frames than the controller and the rig signed): every
            # force applied came from the legitimate controller (or none: passive)
            checks["forged_all_rejected"] = forged_ok == 0 and rejected > 0
        else:
            row["e2e_detections"] = flagged
            checks["rogue_flagged"] = flagged > 0 and run.rogue_sent > 0
    if case.flood:
        _flood_checks(run, row, checks, ps, pv)
    if case.restart:
        _restart_checks(run, row, checks, ps)
    victim = case.kill or case.gone or case.writer or case.disk
    if victim == "controller":
        h = held_ticks(pv.truth)
        row.update(h)
        acts = {e.get("actuator") for e in _kinds(pv, "actuator_timeout")}
        # the fallback begins by the 3rd tick and ramps to zero within the ramp time
        checks["fallback_within_3_ticks"] = h["held"] is not None and h["held"] <= 3
        checks["ramp_within_ramp_time"] = h["ramp"] is not None and h["ramp"] <= RAMP_TICKS
        checks["plant_passive_to_the_end"] = (h["passive_after"] or 0) > 50
        checks["plant_log_says_so"] = acts == {"FL", "FR", "RL", "RR"}
        checks["plant_exit_0"] = run.codes.get("plant") == 0
    elif victim == "plant":
        c = commands_after_plant(cv)
        row.update(c)
        checks["controller_stopped_force"] = c["nonzero_after"] is not None and c[
            "nonzero_after"] <= 4 and (
            case.clock == "lockstep" or (c["zero_after"] or 0) > 0)
        if case.kill or case.writer or case.disk:
            log = _text(run.folder / "controller.log")
            checks["controller_exit_3"] = run.codes.get("controller") == 3
            checks["clear_message"] = "no IMU frame" in log
    if case.writer or case.disk:
        node = str(case.writer or case.disk)
        log = _text(run.folder / f"{node}.log")
        lines = [ln for ln in log.splitlines() if "MCAP writer" in ln and "failed" in ln]
        row["message"] = lines[-1] if lines else None
        checks["exit_5"] = run.codes.get(node) == EXIT_LOG_FAILED
        checks["clear_message"] = len(lines) == 1 and "Traceback" not in log and (
            case.disk is None or "No space left on device" in log)  # the writer's line
        checks["stats_written"] = bool((ps if node == "plant" else cs).get("mcap"))
    if case.gone:
        log = _text(run.folder / f"{case.gone}.log")
        view = pv if case.gone == "plant" else cv
        lines = [ln for ln in log.splitlines() if "bus error" in ln]
        row["message"] = lines[-1] if lines else None
        checks["exit_4"] = run.codes.get(case.gone) == 4
        checks["clear_message"] = len(lines) == 1 and "Traceback" not in log
        checks["log_closed"] = view.complete and bool(_kinds(view, "bus_error"))


def markdown(rows: list[dict[str, Any]]) -> str:
    """The campaign table (one row per case)."""
    def f(v: Any, fmt: str = "{:.3g}") -> str:
        return "-" if v is None else fmt.format(v) if isinstance(v, float) else str(v)

    out = ["| case | rate | frames affected | E2E detections | safe-state entries | "
           "peak body acc. (m/s^2, vs fault-free) | peak mu (defl/zmax, vs fault-free) | stable | "
           "frames lost from logs | passed |", "|---|---|---:|---:|---:|---:|---:|---|---|---|"]
    for r in rows:
        lost = ", ".join(f"{k} {v}" for k, v in r["frames_lost_from_logs"].items()) or "-"
        out.append(
            f"| {r['case']} | {r['rate']} | {r['frames_affected']} | {r['e2e_detections']} | "
            f"{r['safe_state_entries']} | {f(r['peak_zddot_m'])} "
            f"({f(r['peak_zddot_vs_fault_free'], '{:.2f}x')}) | {f(r['peak_mu'])} "
            f"({f(r['peak_mu_vs_fault_free'], '{:.2f}x')}) | {f(r['stable'])} | {lost} | "
            f"{'skipped' if r['passed'] is None else 'yes' if r['passed'] else '**no**'} |")
    return "\n".join(out) + "\n"
