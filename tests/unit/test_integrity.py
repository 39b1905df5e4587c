"""The plant's answer bookkeeping (sim/integrity.py): a late plant is not a late controller.

Times are given explicitly (the watch takes them as arguments), so these are exact."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import pytest

from sim.integrity import RESYNC_TICKS, AnswerWatch, integrity_valid, invalid_reasons, new_record
from tools.run_integrity import (
    EXIT_INVALID,
    final_exit_code,
    integrity_header,
    integrity_rows,
    integrity_table,
    run_valid,
)
from tools.summary import build_summary

DT = 1.0 / 500.0
ALL = (0, 1, 2, 3)


def _tick(w: AnswerWatch, k: int, t: float, late: float = 0.0,
          mode: str = "road_test") -> list[bool]:
    """Tick ``k`` starting at ``t``: judge the forces, send the sample; returns the fallback."""
    w.start_tick(mode, late)
    out = w.timed_out(0, k, t)
    w.sent(k, t + 1e-4)
    w.end_tick(False)
    return out


def _on_schedule(w: AnswerWatch, n: int = 10) -> None:
    """A new road-test sequence of ``w`` whose first ``n`` samples were answered on time."""
    w.new_sequence("road_test")
    for k in range(n):
        _tick(w, k, k * DT)
        w.answer(k, ALL, (), k + 1, k * DT + 5e-4)


def test_on_time_answers_never_fall_back_and_count_nothing() -> None:
    w = AnswerWatch(500.0, 3, wall=True)
    w.new_sequence("road_test")
    for k in range(100):
        assert _tick(w, k, k * DT) == [False] * 4
        assert w.answer(k & 0xFF, ALL, (), k + 1, k * DT + 5e-4) == k
    rec = w.close()
    assert rec is not None
    assert (rec["ticks"], rec["late_answers"], rec["missing_answers"], rec["fallbacks"],
            rec["overruns"], rec["forces_held_ticks"]) == (100, 0, 0, 0, 0, 0)
    assert rec["valid"] and w.records == [rec]


def test_a_silent_controller_falls_back_within_three_ticks() -> None:
    w = AnswerWatch(500.0, 3, wall=True)
    _on_schedule(w)
    # the controller dies after answering sample 9: ticks 10, 11, 12 hold, tick 13 falls back
    outs = [_tick(w, k, k * DT)[0] for k in range(10, 20)]
    assert outs == [False, False, False] + [True] * 7
    rec = w.close()
    assert rec is not None
    assert rec["fallbacks"] == 4 and rec["fallback_ticks"] == 7  # onsets: one per actuator
    assert rec["missing_answers"] == 9  # samples 10..18 (19's would act after the test)
    assert not rec["valid"]


@pytest.mark.parametrize(("late", "onset"), [(0.4, 3), (0.7, 4)])
def test_a_sample_the_plant_sent_late_gives_the_controller_its_time(late: float,
                                                                    onset: int) -> None:
    # sample 10 left `late` periods after its due time (a busy tick): the controller still gets
    # 2.5 periods from the send, so the fallback comes at the 3rd tick, or the 4th when the
    # sample left more than half a period late (the plant's lateness, not the controller's)
    w = AnswerWatch(500.0, 3, wall=True)
    _on_schedule(w)
    outs = []
    for k in range(10, 16):
        w.start_tick("road_test", 0.0)
        outs.append(w.timed_out(0, k, k * DT)[0])
        w.sent(k, k * DT + (late * DT if k == 10 else 1e-4))
        w.end_tick(False)
    assert outs == [False] * onset + [True] * (6 - onset)


def test_a_dead_controller_stays_out_when_the_sample_ring_wraps() -> None:
    # 256 ticks after its last answer the ring slot of the oldest unanswered sample holds a new
    # send time: the watch must not take the dead controller for a fresh one then
    w = AnswerWatch(500.0, 3, wall=True)
    _on_schedule(w)
    outs = [_tick(w, k, k * DT) for k in range(10, 800)]
    assert all(o == [True] * 4 for o in outs[3:])
    rec = w.close()
    assert rec is not None and rec["fallbacks"] == 4


def test_a_stalled_plant_keeps_the_forces_and_counts_overruns() -> None:
    w = AnswerWatch(500.0, 3, wall=True)
    _on_schedule(w)
    # a 20 ms stall after tick 9: ticks 10..19 run back to back from t = 38 ms, 0.2 ms apart;
    # the controller answers each sample 0.8 ms after it was sent (four ticks behind here)
    t0 = 9 * DT + 20e-3
    for n, k in enumerate(range(10, 20)):
        t = t0 + n * 2e-4
        assert _tick(w, k, t, late=t - k * DT) == [False] * 4
        if k >= 14:
            w.answer((k - 4) & 0xFF, ALL, (), k + 1, t)
    rec = w.close()
    assert rec is not None
    # ticks 10..18 started a period or more late; 19 (1.8 ms late) is back within one
    assert rec["fallbacks"] == 0 and rec["overruns"] == 9 and rec["forces_held_ticks"] > 0
    assert rec["late_answers"] > 0 and rec["max_start_jitter_us"] > 15_000


def test_a_catch_up_burst_gives_the_controller_half_a_period_per_sample() -> None:
    w = AnswerWatch(500.0, 3, wall=True)
    _on_schedule(w)
    # a 30 ms stall after tick 9: ticks 10..24 back to back, 0.1 ms apart, then on schedule;
    # the controller answers in order, 0.8 ms a sample (slower than the burst, faster than the
    # rate): 2.5 periods after the send would fail the burst's later samples
    t0 = 9 * DT + 30e-3
    starts = {k: (t0 + (k - 10) * 1e-4 if k < 25 else k * DT) for k in range(10, 45)}
    done, answers = 0.0, []
    for k, t in starts.items():
        done = max(t + 1e-4, done) + 8e-4
        answers.append((done, k))
    outs = []
    for k, t in starts.items():
        while answers and answers[0][0] <= t:
            ta, j = answers.pop(0)
            w.answer(j & 0xFF, ALL, (), k, ta)
        outs.append(_tick(w, k, t, late=max(0.0, t - k * DT))[0])
    rec = w.close()
    assert rec is not None
    assert not any(outs) and rec["fallbacks"] == 0 and rec["overruns"] > 0, outs
    # a controller that is really dead after the burst still falls back within 3 ticks
    _on_schedule(w)
    assert [_tick(w, k, k * DT)[0] for k in range(10, 16)] == [False] * 3 + [True] * 3


def test_answers_too_old_in_wall_time_are_not_used() -> None:
    w = AnswerWatch(500.0, 3, wall=True)
    w.new_sequence("road_test")
    for k in range(10):
        _tick(w, k, k * DT)
    # sample 5 answered 10 ms after it was sent, on schedule: 4 samples old and late in time
    assert w.answer(5, ALL, (), 10, 15 * DT) is None
    # a young sample is fresh; an older answer after it never replaces it
    assert w.answer(9, ALL, (), 10, 9 * DT + 5e-4) == 9
    assert w.answer(8, ALL, (), 10, 9 * DT + 6e-4) == 8 and not w.applies(0, 8)
    # the future and the previous sequence are not answers
    assert w.answer(200, ALL, (), 10, 9 * DT) is None
    w.new_sequence("road_test")
    assert w.answer(0, ALL, (), 0, 0.0) is None


def test_lockstep_counts_in_ticks_whatever_the_wall_time() -> None:
    w = AnswerWatch(500.0, 3, wall=False)
    w.new_sequence("campaign")
    outs = []
    for k in range(8):
        outs.append(_tick(w, k, 100.0 * k, mode="campaign")[0])  # wall time means nothing
        if k < 3:
            w.answer(k, ALL, (), k + 1, 100.0 * k)
    # last answer during tick 3's wait (node_k 3): out from tick 6 on, as the tick rule says
    assert outs == [False] * 6 + [True] * 2
    # posts have no grace: not live until answered
    assert w.timed_out(4, 8, 800.0) == [True] * 4


def test_a_terminal_shows_only_the_integrity_columns_with_something_in_them() -> None:
    clean = {**new_record("road_test"), "ticks": 2150, "max_start_jitter_us": 0.0}
    forged = {**clean, "auth_rejected": 7, "valid": False}
    summary = {"roads": {"bumpy": {"passive": {"integrity": clean},
                                   "active": {"integrity": forged}}}}
    full_head, full_rows = integrity_table(summary)
    head, rows = integrity_table(summary, compact=True)
    assert full_head == integrity_header() and len(full_rows[0]) == len(full_head)
    assert head == ["test", "valid", "ticks", "misses", "fallbacks", "forged", "why"]
    assert rows[1][head.index("forged")] == "7" and rows[1][1] == "INVALID"
    assert rows[1][-1] == "7 frames refused as forged"


def test_record_validity_and_the_run_exit_code() -> None:
    ok = {"ticks": 10_000, "deadline_misses": 10, "fallbacks": 0}
    assert integrity_valid(ok)
    assert not integrity_valid({**ok, "deadline_misses": 11})
    assert not integrity_valid({**ok, "fallbacks": 1})
    rec = {**ok, "valid": True, "overruns": 0, "late_answers": 0, "missing_answers": 0,
           "max_start_jitter_us": 12.5}
    summary = {"campaign": {"ran": True, "integrity": rec},
               "roads": {"bumpy": {"passive": {"integrity": rec},
                                   "active": {"integrity": {**rec, "valid": False}}}}}
    assert not run_valid(summary)
    rows = integrity_rows(summary)
    assert [r[0] for r in rows] == ["campaign", "bumpy passive", "bumpy active"]
    assert rows[2][1] == "INVALID" and rows[0][1] == "yes"
    assert final_exit_code(summary, 0, allow_invalid=False) == EXIT_INVALID
    assert final_exit_code(summary, 0, allow_invalid=True) == 0
    assert final_exit_code(summary, 1, allow_invalid=False) == 1  # a failed run stays failed
    summary["roads"]["bumpy"]["active"]["integrity"]["valid"] = True
    assert run_valid(summary) and final_exit_code(summary, 0, allow_invalid=False) == 0
    summary["campaign"]["integrity"] = None  # a campaign ran but left no record: not valid
    assert not run_valid(summary)


def test_a_host_stall_of_both_nodes_is_the_plants_lateness_not_the_controllers() -> None:
    w = AnswerWatch(500.0, 3, wall=True)
    _on_schedule(w)
    # both processes frozen 6 ms after sample 10 was sent: tick 11 starts 4 ms late and the
    # answer to sample 10 comes just after it; judged by wall time alone it would be 6 ms late
    _tick(w, 10, 10 * DT)
    assert _tick(w, 11, 10 * DT + 6e-3, late=4e-3) == [False] * 4
    w.answer(10, ALL, (), 12, 10 * DT + 6.2e-3)
    assert _tick(w, 12, 12 * DT) == [False] * 4
    rec = w.close()
    assert rec is not None and rec["fallbacks"] == 0 and rec["late_answers"] == 1


def test_another_sender_makes_the_test_invalid() -> None:
    for kind, key in (("auth_reject", "auth_rejected"), ("second_talker", "second_talker")):
        w = AnswerWatch(500.0, 3, wall=False)
        w.new_sequence("road_test")
        w.start_tick("road_test", 0.0)
        w.intruder(kind)
        rec = w.close()
        assert rec is not None and rec[key] == 1 and rec["valid"] is False
    w = AnswerWatch(500.0, 3, wall=False)
    w.intruder("second_talker")  # no open test: nothing to mark
    assert w.records == []


def _run(w: AnswerWatch, k: int, t: float) -> list[bool]:
    """Tick ``k`` at wall time ``t``: which actuators are engaged; then the sample is sent."""
    w.start_tick("road_test", 0.0)
    eng = w.engage(k, w.timed_out(0, k, t))
    w.sent(k, t + 1e-4)
    w.end_tick(False)
    return eng


def test_an_actuator_is_engaged_after_answers_in_two_consecutive_ticks() -> None:
    assert RESYNC_TICKS == 2
    w = AnswerWatch(500.0, 3, wall=True)
    w.new_sequence("road_test")
    eng = []
    for k in range(5):
        eng.append(_run(w, k, k * DT)[0])
        w.answer(k, ALL, (), k + 1, k * DT + 5e-4)
    assert eng == [False, False, True, True, True]  # answers during ticks 1 and 2's waits
    rec = w.close()
    assert rec is not None and rec["fallback_ticks"] == 0 and rec["fallbacks"] == 0


def test_stale_lookalikes_after_a_stall_never_re_engage() -> None:
    """A controller stopped for 2 s drains its queue at 10 samples a tick: 1,000 old answers
    whose ReplySeq walks through all 256 values, some of them fresh modulo 256."""
    w = AnswerWatch(500.0, 3, wall=True)
    w.new_sequence("road_test")
    for k in range(10):
        _run(w, k, k * DT)
        w.answer(k, ALL, (), k + 1, k * DT + 5e-4)
    for k in range(10, 1010):  # the stall: no answer; out at the 3rd tick
        assert _run(w, k, k * DT) == ([True] * 4 if k < 13 else [False] * 4)
    fresh_lookalikes = 0
    for n, k in enumerate(range(1010, 1110)):
        assert _run(w, k, k * DT) == [False] * 4, f"re-engaged at tick {k} by an old answer"
        for old in range(10 + 10 * n, 20 + 10 * n):  # samples 10.., in order
            t = k * DT + 1e-4 + (old % 10) * 1e-4
            fresh_lookalikes += w.answer(old & 0xFF, ALL, (), k + 1, t) is not None
    assert fresh_lookalikes > 0  # the modulo-256 lookalikes the old rule applied
    rec = w.record
    assert rec is not None and rec["stale_answers"] > 900  # of 1,000 frames
    # caught up: answering each sample as it comes, engaged after two ticks
    eng = []
    for k in range(1110, 1115):
        eng.append(_run(w, k, k * DT)[0])
        w.answer(k & 0xFF, ALL, (), k + 1, k * DT + 5e-4)
    assert eng == [False, False, True, True, True]


def test_a_stray_frame_does_not_switch_an_engaged_actuator_off() -> None:
    w = AnswerWatch(500.0, 3, wall=True)
    w.new_sequence("road_test")
    for k in range(6):
        _run(w, k, k * DT)
        w.answer(k, ALL, (), k + 1, k * DT + 5e-4)
        if k == 4:
            assert w.answer((k + 100) & 0xFF, ALL, (), k + 1, k * DT + 6e-4) is None  # future
    assert _run(w, 6, 6 * DT) == [True] * 4


def test_a_previous_sequence_cannot_engage_the_next() -> None:
    w = AnswerWatch(500.0, 3, wall=False)
    w.new_sequence("road_test")
    for k in range(20):
        _run(w, k, 0.0)
        w.answer(k, ALL, (), k + 1, 0.0)
    w.new_sequence("road_test")
    assert w.answer(19, ALL, (), 0, 0.0) is None  # before sample 0: old
    assert _run(w, 0, 0.0) == [False] * 4
    assert w.answer(0, ALL, (), 1, 0.0) == 0  # a lookalike of sample 0, alone...
    assert _run(w, 1, 0.0) == [False] * 4  # ...does not engage


def test_suspect_frames_make_a_record_invalid_and_say_why() -> None:
    w = AnswerWatch(500.0, 3, wall=False)
    w.new_sequence("road_test")
    w.start_tick("road_test", 0.0)
    w.count("rejected_frames", 250)
    w.count("suspect_frames")
    rec = w.close()
    assert rec is not None and not rec["valid"] and not integrity_valid(rec)
    assert invalid_reasons(rec) == ["1 command frames out of counter step (a second sender; "
                                    "250 frames rejected)"]
    assert integrity_valid({"ticks": 100, "rejected_frames": 8000})  # dropped cleanly: valid


def test_the_integrity_table_says_why_a_test_is_invalid() -> None:
    rec = {"ticks": 1000, "deadline_misses": 0, "fallbacks": 2, "suspect_frames": 3,
           "rejected_frames": 900}
    summary = {"roads": {"bumpy": {"active": {"integrity": {**rec, "valid": False}}}}}
    row = integrity_rows(summary)[0]
    assert row[1] == "INVALID" and row[-3:-1] == ["900", "3"]
    assert row[-1] == ("2 actuator fallbacks; 3 command frames out of counter step "
                       "(a second sender; 900 frames rejected)")


def test_a_run_without_a_campaign_is_judged_by_its_road_tests_alone(tmp_path: Path) -> None:
    """``bench run --dut controller`` (no campaign commanded) or a controller that never asks
    for one: no campaign record is expected, so the valid road tests make a valid run."""
    w = AnswerWatch(500.0, 3, wall=True)
    w.new_sequence("road_test")
    for k in range(50):
        _tick(w, k, k * DT)
        w.answer(k, ALL, (), k + 1, k * DT + 5e-4)
    rec = w.close()
    assert rec is not None and integrity_valid(rec)
    results = [{"road": "bumpy", "controller": mode, "metrics": {"rms_zddot_m": 1.0},
                "integrity": rec} for mode in ("passive", "active")]
    (tmp_path / "plant.json").write_text(json.dumps({"results": results, "integrity": [rec]}))
    args = argparse.Namespace(model=None, vehicle=None, rate=500.0, seed=0, clock="lockstep")

    def summary(ran: bool | None) -> dict[str, object]:
        return build_summary(args, tmp_path, {}, {"plant": 0}, {}, 1.0, None, campaign_ran=ran)

    assert summary(False)["valid"] is True
    assert [r[0] for r in integrity_rows(summary(False))] == ["bumpy passive", "bumpy active"]
    assert summary(True)["valid"] is False  # commanded, yet no campaign record: not valid
