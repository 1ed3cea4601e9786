"""One message's rolling counter: lost frames told from a second sender (issue #28).

A sender counts +step (mod its modulus) per frame. What a lossy bus does to that is a
jump ahead: frames lost on the wire, or rejected for their checksum (the decoder drops
those before they reach here, so they are lost frames too). A jump of k steps is taken
as k - 1 lost frames when the time since the last frame could hold them; lost frames,
however many and however close together, are never a second sender.

What one sender cannot make is two sequences at once. `CounterTrack` follows a main
sequence A and, after a frame that continues neither, a second one B:

- a *stray*: a frame that continues no sequence (a step back, a jump the time cannot
  explain). Refused; it starts B. On its own it is not evidence: one frame corrupted
  under a checksum that still matched, or a sender that restarted its counter.
- *evidence* of a second sender, which one sender cannot produce:
  * a fork: a frame with the counter of one of A's last FORK_DEPTH frames, less than
    FORK_CYCLES after it (duplicates, the same payload again, never get here): two frames
    claiming one counter within a cycle;
  * interleaving: a frame continues one sequence after the other one moved on since its
    last frame, and both have continued (B at least twice): two senders take turns.
- Two pieces of evidence within the window: a second sender (`LOCKED`): every frame is
  refused until a window passes without evidence.
- B continued twice while A stayed silent: B is the sender's sequence now (it restarted
  its counter, an ECU reset) and starts afresh (the first frames held back, `START`).

The decoder holds every accepted frame for `hold_s` (HOLD_CYCLES of the slowest
protected message) before using it, and drops what it holds of a message at each stray
or piece of evidence: a forged frame that continues the real sequence is followed,
within one cycle, by the real sender's frame with the same counter (a fork) or by one
that continues the frame before it (interleaving), so it is dropped before it is used.
"""

from __future__ import annotations

import math
from collections import deque

ACCEPT = 0  # continues the sequence (directly or after lost frames): hold, then use
START = 1  # the start of a sequence, or one of its first CONFIRM_FRAMES: not used
STRAY = 2  # continues no sequence: refused (not evidence of a second sender)
EVIDENCE = 3  # a fork or interleaving: refused, evidence of a second sender
LOCKED = 4  # a second sender is there: refused

CONFIRM_FRAMES = 3  # frames not used at the start of a sequence: a sender's frames just
# before the real first one continue it (nothing before them to contradict them); three
# of them would have to come in the gap before the real sender's first frame
LOST_CYCLES_TOLERANCE = 1.5  # a jump past half the counter's range is lost frames if the
# time gap says as many cycles (k whole rounds of the counter more), within 1.5 cycles
LOSS_MIN_SHARE = 0.5  # k - 1 lost frames take at least half their k - 1 cycles: a jump
# of 3 steps 1 ms after a 10 ms sender's frame is not two lost frames
EVIDENCE_COUNT = 2  # pieces of evidence within the window that mean a second sender
SECOND_SENDER_WINDOW_S = 1.0  # at least; 10 message cycles where that is longer
FORK_DEPTH = 4  # A's recent counters a fork is looked for in (a 3x spoofer's run ahead)
FORK_CYCLES = 0.75  # a fork's two frames less than this many cycles apart is evidence: a
# second sender's frame comes between two of the real sender's. A bit error in counter
# bits the checksum leaves out (Hyundai's WHL_SPD11) repeats the counter of a frame a
# whole cycle or more before (less a quarter cycle of jitter): such a far fork is
# evidence only if another came within FAR_FORK_RUN cycles (a spoofer just after each
# real frame makes one every cycle or two; bit errors in the counter, 4 of 64 bits at a
# 5 % bit error rate, one in ~500 frames)
FAR_FORK_RUN = 4.0
PERIOD_GAPS = 16  # in-sequence gaps the learned period is the median of (no DBC cycle)
PERIOD_MIN_GAPS = 2  # ... and how many it needs (the CONFIRM_FRAMES at a start give 2)


class CounterTrack:
    """A message's counter sequence(s); `observe` classifies each frame (see module doc)."""

    __slots__ = (
        "a_c",
        "a_t",
        "b_c",
        "b_n",
        "b_t",
        "confirm",
        "cycle_s",
        "evidence_t",
        "far_fork_t",
        "gaps",
        "history",
        "locked_until",
        "lost",
        "modulus",
        "period_s",
        "reset_s",
        "step",
        "window_s",
    )

    def __init__(self, modulus: int, step: int, cycle_s: float, reset_s: float) -> None:
        self.modulus = max(1, int(modulus))
        self.step = max(1, int(step))
        self.cycle_s = cycle_s if cycle_s > 0.0 else 0.0  # the DBC's cycle time (0: none)
        self.reset_s = reset_s  # a gap longer than this (a reconnect) starts a sequence
        self.window_s = max(SECOND_SENDER_WINDOW_S, 10.0 * self.cycle_s)
        self.a_c: int | None = None  # the main sequence: its last counter and time
        self.a_t = -math.inf
        self.b_c: int | None = None  # the other one, after a stray
        self.b_t = -math.inf
        self.b_n = 0  # its frames
        self.confirm = 0  # frames still to hold back at the start of A
        self.evidence_t = -math.inf  # the last piece of evidence of a second sender
        self.far_fork_t = -math.inf  # the last far fork (FORK_CYCLES)
        self.locked_until = -math.inf  # a second sender is taken to be there until then
        self.lost = 0  # frames the counter says were lost
        self.gaps: deque[float] = deque(maxlen=PERIOD_GAPS)
        self.history: deque[tuple[int, float]] = deque(maxlen=FORK_DEPTH)  # A's last frames
        # the sender's cycle: the DBC's, else learned from in-sequence gaps (0: unknown)
        self.period_s = self.cycle_s

    def locked(self, t_s: float) -> bool:
        return self.locked_until > t_s

    def _steps(self, head: int | None, head_t: float, c: int, t: float) -> int:
        """Steps from `head` to `c` if one sender losing frames makes them, else 0."""
        if head is None:
            return 0
        dt = t - head_t
        if not 0.0 <= dt <= self.reset_s:
            return 0
        ahead = (c - head) % self.modulus
        if ahead == 0 or ahead % self.step:
            return 0
        k = ahead // self.step
        if k == 1:
            return 1
        period = self.period_s
        if period > 0.0 and dt < LOSS_MIN_SHARE * (k - 1) * period:
            return 0
        if 2 * ahead <= self.modulus:
            return k
        # past half the counter's range (a step back looks like a long jump ahead): lost
        # frames only where the period and the gap agree on how many, the gap as long as
        # the jump or whole rounds of the counter longer (never shorter)
        if period <= 0.0:
            return 0
        n = self.modulus // self.step
        rounds = round((dt / period - k) / n)
        if rounds >= 0 and abs(dt / period - k - rounds * n) <= LOST_CYCLES_TOLERANCE:
            return k + rounds * n
        return 0

    def _learn(self, dt: float) -> None:
        """An in-sequence gap where nothing is in doubt: the learned period (no DBC cycle)."""
        if self.cycle_s or dt <= 0.0:
            return
        gaps = self.gaps
        gaps.append(dt)
        if len(gaps) >= PERIOD_MIN_GAPS:
            ordered = sorted(gaps)
            self.period_s = ordered[len(ordered) // 2]

    def _evidence(self, t: float) -> int:
        locked = self.locked_until > t
        if locked or t - self.evidence_t <= self.window_s:
            self.locked_until = t + self.window_s
            locked = True
        self.evidence_t = t
        return LOCKED if locked else EVIDENCE

    def observe(self, c: int, t: float) -> int:
        """Classify the frame with counter `c` at `t` (it passed its checksum and is not a
        duplicate); returns ACCEPT, START, STRAY, EVIDENCE or LOCKED."""
        locked = self.locked_until > t
        calm = not locked and t - self.evidence_t > self.window_s
        ka = self._steps(self.a_c, self.a_t, c, t)
        if ka:
            # both sequences alive and B moved on since A's last frame: they take turns
            interleaved = self.b_n >= 2 and self.b_t > self.a_t and t - self.b_t <= self.reset_s
            if ka == 1 and not interleaved and (calm or not self.period_s):
                self._learn(t - self.a_t)
            self.lost += ka - 1
            self.a_c, self.a_t = c, t
            self.history.append((c, t))
            if interleaved:
                return self._evidence(t)
            if locked:
                return LOCKED
            if self.confirm:
                self.confirm -= 1
                return START
            return ACCEPT
        fresh = self.a_c is not None and 0.0 <= t - self.a_t <= self.reset_s
        fork = fresh and self._fork(c, t)
        kb = self._steps(self.b_c, self.b_t, c, t)
        if kb:
            interleaved = fork or self.a_t > self.b_t  # or A moved on since B's last frame
            self.b_c, self.b_t = c, t
            self.b_n += 1
            if interleaved:
                return self._evidence(t)
            if locked:
                return LOCKED
            # A silent since B began: B is the sender's sequence now (a counter restart)
            self._start(c, t, CONFIRM_FRAMES - 2)  # B's first frame was one of them
            return START
        if not fresh:
            # the first frame, or after a gap: a sequence starts (held back, not used)
            self._start(c, t, CONFIRM_FRAMES - 1)
            return LOCKED if locked else START
        self.b_c, self.b_t, self.b_n = c, t, 1
        if fork:
            return self._evidence(t)
        return LOCKED if locked else STRAY

    def _fork(self, c: int, t: float) -> bool:
        """Whether `c` repeats a recent counter of A close enough to be evidence."""
        ages = [t - ht for hc, ht in self.history if hc == c and t - ht <= self.reset_s]
        if not ages:
            return False
        period = self.period_s
        if not period or min(ages) < FORK_CYCLES * period:
            return True
        far, self.far_fork_t = self.far_fork_t, t
        return t - far <= FAR_FORK_RUN * period

    def _start(self, c: int, t: float, confirm: int) -> None:
        self.a_c, self.a_t, self.b_c, self.b_n = c, t, None, 0
        self.history.clear()
        self.history.append((c, t))
        self.confirm = confirm
