"""A second talker on one frame ID, told from its E2E alive counters.

One sender's ``Counter`` goes +1 (mod 16) frame after frame; a lost frame makes it jump once,
a duplicate or a late frame repeats or reorders one value. Two senders on one ID (a rogue node
answering after the controller, a second plant or bench on the channel) each keep their own
sequence, so the frames of the ID form *two* sequences that both go on. :class:`TalkerWatch`
keeps two tracks per ID: a frame continues the track whose last counter is one below its own,
else it starts a new track in place of the one continued least recently. A frame *resumes* a
track when it continues it right after a frame of the other track (or a start) and the track
had been continued before. One sender resumes an old track once per reordered or duplicated
frame and never after a loss (the lost frame's successor starts a track, its own successor
continues that one); two senders at similar rates resume a track on nearly every frame. A
second talker is reported when at least :data:`MIN_RESUMED` of the last :data:`WINDOW` frames
of an ID resumed a track (simulated: one sender with 20 % loss 2, 5 % duplicates 7, 4 ms of
jitter at a 2 ms period 6; two senders, the second at half the rate or more, 12 to 16).

Hand-written: bookkeeping of the bench's own E2E counters, no library has it.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterable

WINDOW = 16
MIN_RESUMED = 10
QUIET = 256  # frames without a finding before a new episode is reported
REPORT_EVERY = 250  # frames of an ID between reports while its episode lasts


class _Id:
    __slots__ = ("episode", "hits", "last", "prev", "quiet", "recent", "since", "used")

    def __init__(self) -> None:
        self.last: list[int | None] = [None, None]
        self.used = [0, 0]  # frame index at which each track was last continued or started
        self.hits = [0, 0]  # continuations of each track since it started
        self.prev = -1  # the track the previous frame continued (-1: it started one)
        self.recent: deque[int] = deque(maxlen=WINDOW)  # 1: the frame resumed a track
        self.episode = False
        self.quiet = 0
        self.since = 0  # frames since the last report


class TalkerWatch:
    """Second-talker detector over the frame IDs ``ids`` (module docstring)."""

    def __init__(self, ids: Iterable[int]) -> None:
        self._ids = {i: _Id() for i in ids}
        self.found: dict[int, int] = {}  # frame ID -> episodes reported
        self._n = 0

    def feed(self, frame_id: int, counter: int) -> bool:
        """One E2E-valid frame; True when it starts a second-talker episode on its ID, and
        every :data:`REPORT_EVERY` frames of the ID while the episode lasts (so each test it
        spans is told)."""
        st = self._ids.get(frame_id)
        if st is None:
            return False
        self._n += 1
        hit = -1
        for t in (0, 1):
            last = st.last[t]
            if last is not None and counter == (last + 1) & 0xF:
                hit = t
                break
        resumed = 0
        if hit < 0:
            t = 0 if st.used[0] <= st.used[1] else 1
            st.last[t], st.used[t], st.hits[t] = counter, self._n, 0
        else:
            resumed = int(st.prev != hit and st.hits[hit] >= 1)
            st.last[hit], st.used[hit] = counter, self._n
            st.hits[hit] += 1
        st.prev = hit
        st.recent.append(resumed)
        if sum(st.recent) >= MIN_RESUMED:
            st.quiet = 0
            if not st.episode:
                st.episode, st.since = True, 0
                self.found[frame_id] = self.found.get(frame_id, 0) + 1
                return True
        elif st.episode:
            st.quiet += 1
            if st.quiet >= QUIET:
                st.episode = False
        if st.episode:
            st.since += 1
            if st.since >= REPORT_EVERY:
                st.since = 0
                return True
        return False
