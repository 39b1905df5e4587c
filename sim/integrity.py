"""Whose lateness it was: the plant's answer bookkeeping and each test's integrity record.

The plant sends sample ``k`` in tick ``k``; the controller's answer sets the forces from tick
``k+1`` on. Eight channels are watched: the four actuators (``ACT_*`` or ``CTRL_FD`` forces) and
the four posts (campaign only). :class:`AnswerWatch` decides, per channel and tick, whether the
channel has *fallen back* (forces to zero, posts held still), and keeps the counters of the
current road test or campaign.

Real-time clock (``wall=True``), the rule:

- a channel falls back at the start of a tick when the oldest sample it has not answered
  (the one after the newest it answered) was sent more than ``timeout_ticks - 0.5`` tick
  periods of wall time ago (3 ticks: 2.5 periods, 5 ms at 500 Hz) *plus this tick's own start
  lateness*: at the third tick after that sample, or the fourth when the sample itself left
  more than half a period after its due time (the plant's lateness, not the controller's).
  Judged on wall time since the send, the controller is blamed only for time it really had;
  the plant's own lateness is time the host took from both nodes (measured here: a
  whole-host stall of 4-6 ms freezes both processes at once), so it is not counted against the
  controller. Before the check the plant has read every frame that arrived (the real-time clock
  polls the bus once even when a tick starts late), so an answer that came while the plant was
  stalled is counted as in;
- a sample is judged from half a period after the previous one at the earliest: a catch-up
  burst comes faster than the rate, and the controller is owed half a period a sample to work
  through it (on schedule samples come a period apart, and this changes nothing);
- when the plant overran (its tick started late: a stall, then catch-up ticks back to back),
  the newest answer can be ``timeout_ticks`` or more samples old although none is late by the
  rule above: the plant keeps the last valid forces (counted in ``forces_held_ticks``) and
  counts an ``overrun`` for each tick that started one period or more late; no fallback;
- an answer is used (*fresh*) when it answers one of the last ``timeout_ticks`` samples sent,
  or a sample sent at most ``timeout_ticks - 0.5`` periods ago (the catch-up burst), and is not
  older than the newest answer already applied.

A silent or dead controller is told apart by time: its samples stay unanswered while the wall
clock runs and the plant's ticks start on time, so the fallback comes within 3 ticks; a late
plant runs its ticks closer together than the wall clock (its unanswered samples are young) and
knows how late each tick started. A controller that dies while the plant overruns keeps its
last forces for the overrun's ticks and gets its fallback once the plant is back on schedule.

Re-admission (both clocks): an actuator is *engaged* (its commands are applied) only after
fresh answers came in :data:`RESYNC_TICKS` consecutive ticks with no out-of-window answer
(stale, from the future, from before the sequence) between them; it starts every sequence
disengaged and is disengaged by every fallback. A controller that wakes from a stall drains its
queue of old samples in a burst whose ``ReplySeq`` walks through all 256 values: the few that
look fresh modulo 256 sit between stale ones, within one tick, and never re-admit it; a live
controller answers one sample a tick and is back after two. An engaged actuator is not
disengaged by a stray out-of-window frame (a flood's frame that passed the CRC by chance is
dropped and counted, it does not switch a working loop off).

Lockstep clock (``wall=False``): ticks have no wall time; the rule is in ticks, as it always
was: a channel falls back when no fresh answer came in the last ``timeout_ticks`` ticks, and an
answer is fresh when it answers one of the last ``timeout_ticks`` samples.

Integrity record of a road test or a campaign (one dict, JSON ready): ``ticks``,
``deadline_misses``, ``overruns``, ``late_answers`` (complete answers, all four actuators, that
arrived after the tick they should act on started), ``missing_answers`` (samples whose answer,
apart from the last sample's, never came complete), ``fallbacks`` (actuator onsets),
``fallback_ticks`` (actuators: a post without an answer holds still, and the controller stops
commanding posts after its excitation), ``forces_held_ticks``, ``max_start_jitter_us``,
``auth_rejected`` (frames refused as forged: wrong MAC, untagged), ``second_talker`` (reports of
a second sender on one ID, at its onset and every 250 frames while it lasts, the plant's or
the controller's finding), ``stale_answers`` (valid command frames outside the answer window:
old, lookalike or forged), ``rejected_frames`` (command frames dropped before use: bad CRC,
length, unknown ID; counted by the node), ``suspect_frames`` (command frames with a valid CRC
but an alive counter out of step: a second sender's, e.g. a flood's frame that passed CRC-8 by
chance), and ``valid``: no fallback, no forged or suspect frame, nobody else on the bench's
IDs, and at most :data:`MAX_MISS_SHARE` of the ticks missed their deadline.

Written by hand: bookkeeping of this node's own protocol, no library has it.
"""

from __future__ import annotations

from typing import Any

MAX_MISS_SHARE = 0.001  # a test with more deadline misses than 0.1 % of its ticks is invalid
RESYNC_TICKS = 2  # consecutive ticks with fresh answers before an actuator is engaged again
N_CHANNELS = 8  # actuators 0..3, posts 4..7
_NEVER = -(10**9)


def invalid_reasons(record: dict[str, Any]) -> list[str]:
    """Why a record is not valid (empty: valid): fallbacks, deadline misses over
    :data:`MAX_MISS_SHARE` of the ticks, forged frames, a second talker, suspect command
    frames."""
    ticks = max(1, int(record.get("ticks", 0)))
    out = []
    if int(record.get("fallbacks", 0)):
        out.append(f"{record['fallbacks']} actuator fallbacks")
    if int(record.get("deadline_misses", 0)) > MAX_MISS_SHARE * ticks:
        out.append(f"{record['deadline_misses']} deadline misses in {ticks} ticks")
    if int(record.get("auth_rejected", 0)):
        out.append(f"{record['auth_rejected']} frames refused as forged")
    if int(record.get("second_talker", 0)):
        out.append(f"a second sender on the bench's IDs ({record['second_talker']} reports)")
    if int(record.get("suspect_frames", 0)):
        out.append(f"{record['suspect_frames']} command frames out of counter step"
                   f" (a second sender; {record.get('rejected_frames', 0)} frames rejected)")
    return out


def integrity_valid(record: dict[str, Any]) -> bool:
    """No fallback, no forged or suspect frame, no second talker, deadline misses within
    :data:`MAX_MISS_SHARE` of the ticks."""
    return not invalid_reasons(record)


def new_record(mode: str) -> dict[str, Any]:
    """An empty integrity record of a ``"road_test"`` or ``"campaign"`` sequence."""
    return {"mode": mode, "ticks": 0, "deadline_misses": 0, "overruns": 0, "late_answers": 0,
            "missing_answers": 0, "fallbacks": 0, "fallback_ticks": 0, "forces_held_ticks": 0,
            "max_start_jitter_us": 0.0, "auth_rejected": 0, "second_talker": 0,
            "stale_answers": 0, "rejected_frames": 0, "suspect_frames": 0, "valid": True}


class AnswerWatch:
    """Fallback decisions and integrity counters of the plant node (module docstring).

    Parameters
    ----------
    rate_hz : float
        The plant's tick rate, Hz.
    timeout_ticks : int
        Samples a channel may go without an answer before it falls back (>= 1).
    wall : bool
        Judge by wall time (real-time clock) or in ticks (lockstep).
    """

    def __init__(self, rate_hz: float, timeout_ticks: int, wall: bool) -> None:
        self.dt = 1.0 / float(rate_hz)
        self.timeout = int(timeout_ticks)
        self.allow_s = (self.timeout - 0.5) * self.dt
        self.wall = wall
        self.k_sent = -1  # newest sample sent in this sequence
        self._t_sent = [0.0] * 256  # wall time (s) each sample of the ring was sent
        self._mask = [0] * 256  # actuators that answered each sample (bits 0..3)
        self.newest = [-1] * N_CHANNELS  # newest sample answered per channel
        self._got = [_NEVER] * N_CHANNELS  # lockstep: tick during which the last answer came
        self.out = [False] * N_CHANNELS
        self.record: dict[str, Any] | None = None  # the open road test or campaign
        self.records: list[dict[str, Any]] = []  # closed ones, in order
        self._answered = 0
        self._fell = self._held = False  # this tick: a channel fell back / was held
        self._late = 0.0  # this tick's start lateness, s
        self.engaged = [False] * 4  # actuators whose commands are applied
        self._run = [0] * 4  # consecutive ticks with a fresh answer (re-admission)
        self._run_k = [_NEVER] * 4  # node tick of the last of them
        self._fell_seq = [False] * 4  # fallen back in this sequence (not the start's wait)

    # -- sequences ---------------------------------------------------------------------------
    def new_sequence(self, mode: str) -> None:
        """A new sequence (tick 0): answers of the old one no longer count."""
        self.close()
        self.k_sent = -1
        self.newest = [-1] * N_CHANNELS
        self._got = [0] * 4 + [_NEVER] * 4  # actuators: the first answers are due after tick 0
        self._mask = [0] * 256
        self._answered = 0
        self.engaged = [False] * 4
        self._run = [0] * 4
        self._run_k = [_NEVER] * 4
        self._fell_seq = [False] * 4
        if mode in ("road_test", "campaign"):
            self.record = new_record(mode)

    def close(self) -> dict[str, Any] | None:
        """Close the open record (missing answers and validity filled in); returns it."""
        rec, self.record = self.record, None
        if rec is None:
            return None
        last = rec["ticks"] - 1  # its answer acts after the test: not counted, nor later ones
        after = sum(1 for j in range(max(0, last), self.k_sent + 1)
                    if self._mask[j & 0xFF] == 0xF)
        rec["missing_answers"] = max(0, last - (self._answered - after))
        rec["valid"] = integrity_valid(rec)
        self.records.append(rec)
        return rec

    def intruder(self, kind: str) -> None:
        """Another sender on the bench's IDs (``auth_reject`` or ``second_talker``)."""
        if self.record is not None:
            key = "second_talker" if kind == "second_talker" else "auth_rejected"
            self.record[key] += 1

    # -- per tick ----------------------------------------------------------------------------
    def start_tick(self, mode: str, late_s: float) -> None:
        """A tick starts ``late_s`` s after its due time, the node in ``mode``."""
        self._late = late_s if self.wall else 0.0
        rec = self.record
        if rec is None:
            return
        if mode != rec["mode"]:  # the road test ended or the campaign was stopped
            self.close()
            return
        rec["ticks"] += 1
        self._fell = self._held = False
        if late_s >= self.dt:
            rec["overruns"] += 1
        us = late_s * 1e6
        if us > rec["max_start_jitter_us"]:
            rec["max_start_jitter_us"] = round(us, 1)

    def end_tick(self, missed: bool) -> None:
        """The tick's work ended (``missed``: after the next tick's start)."""
        rec = self.record
        if rec is None:
            return
        rec["deadline_misses"] += missed
        rec["fallback_ticks"] += self._fell
        rec["forces_held_ticks"] += self._held
        self._fell = self._held = False

    def sent(self, k: int, t: float) -> None:
        """Sample ``k`` of this sequence sent at wall time ``t`` (s).

        It is judged from half a period after the previous sample at the earliest: the burst
        after a plant stall comes faster than the rate, and the controller working through it
        is owed half a period a sample (on schedule samples come a period apart: no change;
        after a burst the send times overtake again within as many samples).
        """
        self.k_sent = k
        if k > 0:
            t = max(t, self._t_sent[(k - 1) & 0xFF] + 0.5 * self.dt)
        self._t_sent[k & 0xFF] = t
        self._mask[k & 0xFF] = 0

    # -- answers -----------------------------------------------------------------------------
    def answer(self, reply_seq: int, actuators: tuple[int, ...], posts: tuple[int, ...],
               node_k: int, now: float) -> int | None:
        """A valid command frame answering ``reply_seq``; returns the sample it answers when
        the frame is fresh (to be applied), else None.

        ``node_k`` is the tick the node will run next; ``now`` the wall time, s.
        """
        if self.k_sent < 0:  # nothing sent in this sequence yet: any answer is old
            self._stale(actuators)
            return None
        age = ((self.k_sent & 0xFF) - int(reply_seq)) & 0xFF
        j = self.k_sent - age
        if age > 128 or j < 0:  # from the future, or from before this sequence
            self._stale(actuators)
            return None
        if actuators:
            slot = j & 0xFF
            before = self._mask[slot]
            for i in actuators:
                self._mask[slot] = self._mask[slot] | (1 << i)
            if before != 0xF and self._mask[slot] == 0xF:
                self._answered += 1
                if node_k > j + 1 and self.record is not None:
                    self.record["late_answers"] += 1
        if age < self.timeout:
            fresh = True
        else:
            fresh = self.wall and now - self._t_sent[j & 0xFF] <= self.allow_s
        if not fresh:
            self._stale(actuators)
            return None
        for i in actuators:
            self._take(i, j, node_k)
        for i in posts:
            self._take(4 + i, j, node_k)
        return j

    def _stale(self, actuators: tuple[int, ...]) -> None:
        """An answer outside the window: counted; it breaks a re-admission run."""
        if self.record is not None:
            self.record["stale_answers"] += 1
        for i in actuators:
            self._run[i], self._run_k[i] = 0, _NEVER

    def _take(self, ch: int, j: int, node_k: int) -> None:
        if j > self.newest[ch]:
            self.newest[ch] = j
        self._got[ch] = node_k
        if ch < 4:
            last = self._run_k[ch]
            if node_k == last + 1:
                self._run[ch] += 1
            elif node_k != last:
                self._run[ch] = 1
            self._run_k[ch] = node_k

    def count(self, key: str, n: int = 1) -> None:
        """Add ``n`` to counter ``key`` of the open record (frames the node rejected)."""
        if self.record is not None:
            self.record[key] += n

    def engage(self, k: int, out: list[bool]) -> list[bool]:
        """Which actuators are engaged at tick ``k``, given their fallback state ``out``
        (:meth:`timed_out` of channels 0..3 this tick); see the module docstring."""
        eng = self.engaged
        for i in range(4):
            if out[i]:
                eng[i] = False
                self._fell_seq[i] = True
            elif not eng[i] and self._run[i] >= RESYNC_TICKS and self._run_k[i] >= k - 1:
                eng[i] = True
        if any(not e and f for e, f in zip(eng, self._fell_seq, strict=True)):
            self._fell = True  # still out after a fallback: a fallback tick
        return list(eng)

    def applies(self, ch: int, j: int) -> bool:
        """Whether an answer to sample ``j`` on channel ``ch`` is the newest (to be applied)."""
        return j >= self.newest[ch]

    def timed_out(self, first: int, k: int, now: float) -> list[bool]:
        """Fallback state of channels ``first .. first+3`` at tick ``k`` (wall time ``now``);
        counts fallback onsets and ticks, and ticks the plant's own lateness held the forces."""
        res = [False] * 4
        held = False
        rec = self.record
        allow = self.allow_s + self._late
        for n in range(4):
            ch = first + n
            if self.wall:
                m = self.newest[ch] + 1  # oldest sample not answered
                # a sample older than the ring's 256 slots: its slot holds a newer send time
                out = m <= self.k_sent and (self.k_sent - m >= 256
                                            or now - self._t_sent[m & 0xFF] > allow)
                if not out and k - m >= self.timeout and m <= self.k_sent:
                    held = True  # ticks-behind, not late in wall time: the plant's lateness
            else:
                out = k - self._got[ch] >= self.timeout
            res[n] = out
            if out and not self.out[ch] and rec is not None and ch < 4:
                rec["fallbacks"] += 1
            self.out[ch] = out
        if first == 0:  # posts not answered hold still; the controller stops sending them
            self._fell = self._fell or any(res)  # after the excitation: not a fallback
        self._held = self._held or held
        return res
