"""Frames <-> estimator samples: a decoder that never raises, and the output-frame encoder.

The decoder runs, per mapped message, an extractor compiled from the DBC's signal
definitions (gradientd.can.extract; cantools' whole-message decode costs far more per
frame). A malformed frame is counted by (message, reason) and skipped, never used, never
raised:

    unknown_id    the ID carries no mapped input
    bad_dlc       more payload than the DBC message has, or not a CAN/CAN FD length
    short_data    less payload than the DBC message has
    out_of_range  a mapped signal's raw value outside the DBC's [min|max] (not checked
                  when the DBC says [0|0], which means "no range"; the config's
                  `can.ranges` replaces a wrong one: gradientd.can.ranges)
    duplicate     the same payload again: on a message with a counter, the same frame
                  whenever it comes back; without one, within a tenth of its cycle (a log
                  with every frame twice, a gateway echo): dropped, never estimated twice
    bad_checksum  the checksum is not what the message's scheme computes (gradientd.can.integrity)
    bad_counter   the rolling counter continues no sequence, or is evidence of a second
                  sender (a fork, interleaving: gradientd.can.sequence)
    second_sender two pieces of such evidence within a window: another node sends the ID
                  with valid counters and checksums; every frame is refused until a window
                  passes without evidence, and the message's inputs are withdrawn (a NaN
                  sample each: INPUT_INVALID) meanwhile
    in_doubt      held (below), then dropped: a bad counter came before it was used
    decode_error  anything else (e.g. payload that is not bytes, a NaN time stamp)

A lossy bus is not an attack (issue #28): a frame rejected for its checksum, or with a
NaN time stamp, is a lost frame for the counter, and the next good frame, whose counter
jumped ahead, is used; lost frames are counted (`lost`), never a second sender.

The hold: a forged frame that continues the real sequence cannot be told from the real
one until the real sender's frame with that counter (or one continuing the frame before
it) arrives, at most a cycle later. So where a message has a counter, every mapped frame
is used `hold_s` (HOLD_CYCLES of the slowest protected message's cycle) after it came,
with its own time stamp (the estimator sees the same stream, that much later), and a
message's held frames are dropped (`in_doubt`) when a bad counter comes: a forged frame
is used only if the real sender's frame with its counter and the one after it never came.

Integrity cannot be switched off from the bus: a mapped message whose DBC has a counter
or checksum is checked from the first frame with the scheme the config names
(`can.integrity`), unless the config declares it `unprotected`. The first CONFIRM_FRAMES
of a counter sequence (at start, after a gap) are not used (`unconfirmed`, not a reject).
Replay's opt-in `lenient` mode checks and counts (`lenient_failures`) but uses the frames
at once, for hand-encoded logs.
"""

from __future__ import annotations

import contextlib
import math
from collections import Counter, deque
from collections.abc import Callable, Mapping
from typing import Any

from gradientd.can.bits import BitField
from gradientd.can.extract import Codec, _generic_extractor, _in_range, compile_extractor
from gradientd.can.integrity import Protection, ProtectionSpec, detect_fields
from gradientd.can.mapping import CanSettings, MessageMapping, SignalMap, SignalSource
from gradientd.can.ranges import Ranges, apply_range
from gradientd.can.sequence import (
    ACCEPT,
    CONFIRM_FRAMES,
    LOCKED,
    START,
    CounterTrack,
)
from gradientd.samples import Estimate, Sample, Signal, Status

__all__ = [
    "CONFIRM_FRAMES",
    "REASONS",
    "BitField",
    "Codec",
    "FrameDecoder",
    "MessagePacker",
    "OutputEncoder",
    "_generic_extractor",
    "_in_range",
    "checksum",
    "compile_extractor",
    "default_protection",
    "frame_key",
    "id_label",
]

REASONS = (
    "unknown_id",
    "bad_dlc",
    "short_data",
    "out_of_range",
    "duplicate",
    "bad_counter",
    "bad_checksum",
    "second_sender",
    "in_doubt",
    "decode_error",
)
INTEGRITY_MODES = ("strict", "lenient")
CAN_LENGTHS = frozenset((*range(9), 12, 16, 20, 24, 32, 48, 64))
HOLD_CYCLES = 2.5  # the hold, in cycles of the slowest protected message: the real
# sender's frame with a forged frame's counter is due at most one cycle after the forged
# one (one cycle after the frame before it); where that real frame was lost, the real
# sender's next one contradicts the forgery a cycle later; half a cycle more for jitter
# (bus arbitration, the sender's task scheduling). Two real frames lost in a row let a
# forged frame in their slot through (p^2: 0.25 % of frames at 5 % loss)
MAX_HOLD_S = 0.25  # the hold at most (the output's added latency): a protected message
# slower than 100 ms is held this long, and a forged frame of it may be used when the real
# one comes later than that; the evidence that follows then withdraws its inputs
TIME_BACK_S = 1.0  # time going back by more than this (another log, a clock step) drops
# what is held (it belongs to the other time line)
DUPLICATE_FRACTION = 0.1  # an unprotected message's duplicate window: this x its cycle
DUPLICATE_DEFAULT_S = 0.001  # ... where the DBC gives no cycle time
_STATUS_CODES = frozenset(int(s) for s in Status)
# SuspectSignal in GRADIENTD_OUTPUT (issue #25): 0 none, then the estimator's inputs in
# gradientd.samples.Signal's order (its VAL_ table in dbc/gradientd.dbc), 31 another
SUSPECT_CODES: dict[Signal, int] = {
    s: i
    for i, s in enumerate(
        (
            Signal.VEHICLE_SPEED,
            Signal.ENGINE_TORQUE,
            Signal.ENGINE_SPEED,
            Signal.TURBINE_SPEED,
            Signal.TC_SLIP,
            Signal.GEAR,
            Signal.BRAKE_PRESSURE,
            Signal.INCLINOMETER,
            Signal.GEAR_RATIO,
            Signal.BRAKE_SWITCH,
            Signal.LONGITUDINAL_ACCEL,
        ),
        start=1,
    )
}
SUSPECT_OTHER = 31
MAX_UNKNOWN_KEYS = 256  # distinct unknown IDs counted separately; the rest as "other"
EXTENDED_FLAG = 0x80000000  # key bit separating 29-bit IDs from 11-bit ones


def frame_key(frame_id: int, is_extended: bool = False) -> int:
    """The lookup key of an ID: 11-bit and 29-bit IDs with the same number differ."""
    return frame_id | EXTENDED_FLAG if is_extended else frame_id


def id_label(frame_id: int, is_extended: bool = False) -> str:
    """Hex ID as candump writes it (3 digits standard, 8 digits extended)."""
    return f"0x{frame_id:08X}" if is_extended else f"0x{frame_id:03X}"


def checksum(data: bytes | bytearray, checksum_byte: int, frame_id: int) -> int:
    """gradientd's checksum: (sum of the other bytes + ID low + ID high) mod 256, XOR 0xFF."""
    total = sum(data) - data[checksum_byte] + (frame_id & 0xFF) + ((frame_id >> 8) & 0xFF)
    return (total & 0xFF) ^ 0xFF


def default_protection(message: Any, scheme: str = "gradientd") -> Protection | None:
    """The message's counter/checksum as its DBC names them, with one scheme (gradientd's
    own DBC; tools and tests that have no config)."""
    counter, checksum = detect_fields(message)
    if not counter and not checksum:
        return None
    spec = ProtectionSpec(scheme if checksum else None, counter, checksum)
    return Protection(spec, message)


class _Plan:
    """Everything needed to decode one mapped message quickly, and its integrity state."""

    __slots__ = (
        "codecs",
        "dup_s",
        "fast",
        "frame_id",
        "gen",
        "hold_s",
        "last_data",
        "last_t_s",
        "length",
        "live",
        "name",
        "pending",
        "protection",
        "released_t",
        "reset_s",
        "signals",
        "sources",
        "track",
        "used",
    )

    def __init__(
        self,
        mm: MessageMapping,
        message: Any,
        protection: Protection | None,
        reset_s: float,
        lenient: bool = False,
        ranges: Ranges | None = None,
    ) -> None:
        self.name = mm.name
        self.frame_id = mm.frame_id
        self.length = mm.length
        self.codecs = tuple(Codec(message.get_signal_by_name(n), mm.length) for n in mm.dbc_signals)
        for codec in self.codecs:  # can.ranges: the config's range where the DBC's is wrong
            if ranges and (mm.name, codec.field.name) in ranges:
                apply_range(codec, ranges[(mm.name, codec.field.name)])
        index = {c.field.name: i for i, c in enumerate(self.codecs)}
        self.sources: tuple[tuple[SignalSource, tuple[int, ...]], ...] = tuple(
            (s, tuple(index[n] for n in s.needed)) for s in mm.sources
        )
        # the logical inputs it carries, withdrawn together (a NaN sample each) while a
        # second sender is there
        self.signals = tuple(dict.fromkeys(s.signal for s, _ in self.sources))
        self.protection = protection
        cycle = mm.cycle_time_s or 0.0  # the DBC's cycle time (0: not given)
        self.track: CounterTrack | None = None
        if protection is not None and protection.counter is not None:
            self.track = CounterTrack(protection.modulus, protection.step, cycle, reset_s)
        # The same payload again: with a checked counter in it, it is the same frame
        # whenever it comes (a replay or a doubled log; no counter break); without one
        # (or leniently, where counters may be stuck at 0), only within a small part of
        # the cycle (two real frames may carry the same values).
        if self.track is not None and not lenient:
            self.dup_s = reset_s
        else:
            self.dup_s = DUPLICATE_FRACTION * cycle if cycle else DUPLICATE_DEFAULT_S
        self.used = 0
        self.reset_s = reset_s
        self.last_data = b""
        self.last_t_s = -math.inf  # last frame of any kind (duplicates)
        self.hold_s = 0.0  # how long this message's frames must be held (0: not seen yet)
        self.gen = 0  # held frames of an older generation were dropped
        self.pending = 0  # frames held now
        self.released_t = -math.inf  # arrival time of the last frame used
        self.live = False  # a frame was used since the message's values were last withdrawn
        self.fast = compile_extractor(self.codecs, self.sources)


class FrameDecoder:
    """Frame -> Samples for the mapped messages; never raises, counts rejects by reason.

    `rejects[(message name or hex ID, reason)]` counts skipped frames; `on_reject(message,
    reason)` is called for each (the daemon turns it into Prometheus counters);
    `on_event(message, event, active)` when a second sender appears (active=True) and when
    it has gone (False). `decode` returns the samples of the frames whose hold ended (see
    the module docstring; at once where nothing is held), `hold_s` is how far behind.
    """

    def __init__(
        self,
        db: Any,
        signal_map: SignalMap,
        on_reject: Callable[[str, str], None] | None = None,
        *,
        can_settings: CanSettings | None = None,
        integrity: str = "strict",
        on_event: Callable[[str, str, bool], None] | None = None,
    ) -> None:
        if integrity not in INTEGRITY_MODES:
            raise ValueError(f"integrity must be one of {', '.join(INTEGRITY_MODES)}")
        self.signal_map = signal_map
        self.on_reject = on_reject
        self.on_event = on_event
        self.lenient = integrity == "lenient"
        self.rejects: Counter[tuple[str, str]] = Counter()
        self.lenient_failures: Counter[tuple[str, str]] = Counter()
        self.unconfirmed: Counter[str] = Counter()
        self.protection: dict[str, str] = {}  # message -> what is checked (labels)
        self.unprotected: set[str] = set()  # declared unprotected in the config
        self.second_sender: set[str] = set()  # messages with a second sender right now
        self._plans: dict[int, _Plan] = {}
        self._labels: dict[int, str] = {}
        for mm in signal_map.messages.values():
            message = db.get_message_by_name(mm.name)
            if can_settings is not None:
                spec = can_settings.protections.get(mm.name)
                protection = Protection(spec, message) if spec is not None else None
                self.protection[mm.name] = can_settings.protection_label(mm.name)
                if can_settings.unprotected.get(mm.name) == "config":
                    self.unprotected.add(mm.name)
            else:
                protection = default_protection(message)
                self.protection[mm.name] = protection.label if protection else "unprotected (dbc)"
            # a gap longer than this (e.g. a reconnect) restarts the counter sequence
            reset_s = max(
                (signal_map.staleness_s.get(s.signal, 0.0) for s in mm.sources), default=0.0
            )
            ranges = can_settings.ranges if can_settings is not None else None
            plan = _Plan(mm, message, protection, max(reset_s, 0.1), self.lenient, ranges)
            self._plans[frame_key(mm.frame_id, mm.is_extended)] = plan
        self._tracked = tuple(p for p in self._plans.values() if p.track is not None)
        # frames are held (all of them, so that the stream keeps its order) where a
        # message has a counter; lenient replay uses them at once
        self._holding = bool(self._tracked) and not self.lenient
        self._queue: deque[tuple[float, _Plan, int, bytes | None]] = deque()
        self._hold_s = 0.0
        self._t_now = -math.inf  # the latest finite time stamp

    @property
    def keys(self) -> frozenset[int]:
        """Lookup keys (`frame_key`) of the mapped IDs, for fast prefilters."""
        return frozenset(self._plans)

    @property
    def hold_s(self) -> float:
        """How long frames are held before their samples are used (0: not at all)."""
        return self._hold_s if self._holding else 0.0

    @property
    def lost(self) -> Counter[str]:
        """Frames the rolling counters say were lost (or rejected for their checksum)."""
        return Counter({p.name: t.lost for p in self._tracked if (t := p.track) and t.lost})

    def reject(self, message: str, reason: str) -> None:
        """Count one skipped frame (also used by log readers for lines they cannot parse)."""
        self.rejects[(message, reason)] += 1
        if self.on_reject is not None:
            with contextlib.suppress(Exception):  # a metrics callback must not break decoding
                self.on_reject(message, reason)

    def _event(self, message: str, event: str, active: bool) -> None:
        if self.on_event is not None:
            with contextlib.suppress(Exception):
                self.on_event(message, event, active)

    def _unknown(self, frame_id: int, is_extended: bool) -> None:
        label = self._labels.get(frame_id | EXTENDED_FLAG if is_extended else frame_id)
        if label is None:
            label = "other"
            if len(self._labels) < MAX_UNKNOWN_KEYS:  # bounded, whatever a bus sends
                label = id_label(int(frame_id), bool(is_extended))
                self._labels[frame_key(int(frame_id), bool(is_extended))] = label
        self.reject(label, "unknown_id")

    def decode(
        self, frame_id: int, data: bytes, t_s: float, is_extended: bool = False
    ) -> list[Sample]:
        """Samples to use now (this frame's, or held ones'), or [] with the reason of a
        skipped frame counted; never raises."""
        plan = None
        try:
            if self._holding and t_s - t_s == 0.0:
                if t_s < self._t_now - TIME_BACK_S:
                    self._restart()
                if t_s > self._t_now:
                    self._t_now = t_s
            plan = self._plans.get(frame_id | EXTENDED_FLAG if is_extended else frame_id)
            if plan is None:
                self._unknown(frame_id, is_extended)
            elif len(data) != plan.length:
                self.reject(plan.name, "short_data" if len(data) < plan.length else "bad_dlc")
            elif t_s - t_s != 0.0:  # NaN or infinite time stamp: a lost frame
                self.reject(plan.name, "decode_error")
                return []
            elif self._admit(plan, data, t_s):
                if self._holding:
                    self._queue.append((t_s, plan, plan.gen, data))
                    plan.pending += 1
                else:
                    return self._use(plan, data, t_s)
            return self._release() if self._holding else []
        except Exception:
            self.reject(plan.name if plan is not None else "other", "decode_error")
            return []

    def known_until(self, now_s: float) -> float:
        """Up to when the inputs are known at now_s, the time to judge staleness at: now_s
        less the hold; but while frames still come (the newest less than a hold before
        now_s), the newest frame's time less the hold, since the frames after that are
        held, not missing: a message that came just inside its timeout is not stale."""
        hold = self.hold_s
        if not hold or not now_s - self._t_now < hold:
            return now_s - hold
        return min(now_s, self._t_now) - hold

    def advance(self, t_s: float) -> list[Sample]:
        """Time passes with no frame (the daemon's output tick): the samples of the held
        frames whose hold has ended by t_s."""
        if not self._holding or t_s - t_s != 0.0 or t_s < self._t_now:
            return []
        self._t_now = t_s
        return self._release()

    def _use(self, plan: _Plan, data: bytes, t_s: float) -> list[Sample]:
        out = plan.fast(data, t_s)
        if out is None:
            self.reject(plan.name, "out_of_range")
            return []
        plan.used += 1
        plan.live = True
        plan.released_t = t_s
        return out

    def _release(self) -> list[Sample]:
        """The samples of the held frames whose hold has ended, in the order they came."""
        q = self._queue
        cutoff = self._t_now - self._hold_s
        if not q or q[0][0] > cutoff:
            return []
        out: list[Sample] = []
        while q and q[0][0] <= cutoff:
            t_s, plan, gen, data = q.popleft()
            if data is None:  # withdrawn: a NaN sample for each input it carries
                out.extend(Sample(t_s, signal, math.nan) for signal in plan.signals)
                continue
            if gen != plan.gen:
                continue  # dropped (counted then)
            plan.pending -= 1
            out.extend(self._use(plan, data, t_s))
        return out

    def _restart(self) -> None:
        """Time went back (another log, a clock step): what is held is not used."""
        for _, plan, gen, data in self._queue:
            if data is not None and gen == plan.gen:
                self.unconfirmed[plan.name] += 1
        self._queue.clear()
        for plan in self._plans.values():
            plan.pending = 0
            plan.gen += 1
        self._t_now = -math.inf

    def _drop(self, plan: _Plan) -> None:
        """A bad counter: the message's held frames are in doubt, not used."""
        for _ in range(plan.pending):
            self.reject(plan.name, "in_doubt")
        plan.pending = 0
        plan.gen += 1

    def _withdraw(self, plan: _Plan, t_s: float) -> None:
        """The message's last values are not to be used: a NaN sample for each input, in
        the stream's order (never dropped with the held frames: `_release`)."""
        if plan.live and self._holding:
            plan.live = False
            self._queue.append((t_s, plan, plan.gen, None))

    @property
    def used(self) -> Counter[str]:
        """Frames decoded and used, by message name."""
        return Counter({p.name: p.used for p in self._plans.values() if p.used})

    def _admit(self, plan: _Plan, data: bytes, t_s: float) -> bool:
        """Checksum, duplicates, then the counter (gradientd.can.sequence); True: the frame
        is to be used (held first)."""
        prot = plan.protection
        if prot is None:
            if data == plan.last_data and 0.0 <= t_s - plan.last_t_s < plan.dup_s:
                self.reject(plan.name, "duplicate")
                return False
            plan.last_data = data
            plan.last_t_s = t_s
            return True
        get = prot.counter_get
        counter = get(data) if get is not None else 0
        compute, checksum_get = prot.compute, prot.checksum_get
        if (
            compute is not None
            and checksum_get is not None
            and checksum_get(data) != compute(data, counter)
        ):
            return self._fail(plan, "bad_checksum")  # a lost frame for the counter
        if data == plan.last_data and 0.0 <= t_s - plan.last_t_s < plan.dup_s:
            self.reject(plan.name, "duplicate")  # the same frame again: no counter break
            return False
        plan.last_data = data
        plan.last_t_s = t_s
        track = plan.track
        if track is None:
            return True
        outcome = track.observe(counter, t_s)
        hold = HOLD_CYCLES * (track.period_s or plan.reset_s)
        if hold != plan.hold_s:
            plan.hold_s = hold
            self._hold_s = min(MAX_HOLD_S, max(p.hold_s for p in self._tracked))
        name = plan.name
        if outcome == LOCKED:
            if name not in self.second_sender:
                self.second_sender.add(name)
                self._event(name, "second_sender", True)
            self._drop(plan)
            self._withdraw(plan, t_s)
            return self._fail(plan, "second_sender")
        if name in self.second_sender:  # a window without evidence: it has gone
            self.second_sender.discard(name)
            self._event(name, "second_sender", False)
        if outcome == ACCEPT:
            return True
        if outcome == START:
            self.unconfirmed[name] += 1
            return self.lenient
        # a stray frame or evidence of a second sender: what is held may be forged
        self._drop(plan)
        if t_s - plan.released_t < plan.hold_s:  # used before its hold could end (MAX_HOLD_S)
            self._withdraw(plan, t_s)
        return self._fail(plan, "bad_counter")

    def _fail(self, plan: _Plan, reason: str) -> bool:
        if self.lenient:
            self.lenient_failures[(plan.name, reason)] += 1
            return True
        self.reject(plan.name, reason)
        return False

    def decode_physical(
        self, frame_id: int, data: bytes, is_extended: bool = False
    ) -> dict[str, float] | None:
        """Physical values of the mapped DBC signals, unchecked (for tests and tools)."""
        plan = self._plans.get(frame_key(frame_id, is_extended))
        if plan is None or len(data) != plan.length:
            return None
        le, be = int.from_bytes(data, "little"), int.from_bytes(data, "big")
        return {c.field.name: c.physical(c.field.extract(le, be)) for c in plan.codecs}

    @property
    def rejected_total(self) -> int:
        return sum(self.rejects.values())


class MessagePacker:
    """Physical values -> payload for one DBC message, clamped to ranges, with counter/checksum.

    Used for gradientd's output frame and to write simulated drives as logs; signals not
    given are sent as their raw 0 (clamped into range).
    """

    def __init__(self, message: Any, protection: Protection | str | None = "gradientd") -> None:
        """`protection`: how to fill counter and checksum (a scheme name: the DBC's counter
        and checksum signals with that scheme; None: leave them as given)."""
        self.message = message
        self.name = message.name
        self.frame_id = message.frame_id
        self.is_extended = bool(message.is_extended_frame)
        self.length = message.length
        self.codecs = {s.name: Codec(s, message.length) for s in message.signals}
        if isinstance(protection, str):
            protection = default_protection(message, protection)
        self.protection = protection
        self._defaults = {
            name: c.raw_clamped(c.physical(0)) for name, c in self.codecs.items()
        }  # raw 0, clamped into the DBC range
        # multiplexed signals: packed only on the page their multiplexer selects (pages
        # share bits, so another page's default would overwrite the value)
        self._pages = {
            s.name: (s.multiplexer_signal, frozenset(s.multiplexer_ids))
            for s in message.signals
            if s.multiplexer_ids
        }

    def pack(self, values: Mapping[str, float], counter: int | None = None) -> bytes:
        le = be = 0
        raws = dict(self._defaults)
        for name, value in values.items():
            codec = self.codecs.get(name)
            if codec is None:
                continue
            if isinstance(value, int) and codec.scale == 1.0 and codec.offset == 0.0:
                # exact for raw integers wider than a float's 53-bit mantissa
                raws[name] = min(max(value, codec.range_min), codec.range_max)
            else:
                raws[name] = codec.raw_clamped(float(value))
        for name, (mux, ids) in self._pages.items():
            if raws.get(mux) not in ids:
                del raws[name]
        for name, raw in raws.items():
            le, be = self.codecs[name].field.insert(le, be, raw)
        data = (le | int.from_bytes(be.to_bytes(self.length, "big"), "little")).to_bytes(
            self.length, "little"
        )
        if self.protection is not None:
            data = self.protection.fill(data, counter)
        return data


class OutputEncoder:
    """Estimate -> gradientd's output frame (RoadGradient, GradientStatus, ...); never raises."""

    def __init__(self, db: Any, can_settings: CanSettings) -> None:
        try:
            message = db.get_message_by_name(can_settings.output_message)
        except KeyError:  # the car's DBC; the output frame is in can.output_dbc
            message = can_settings.output_database.get_message_by_name(can_settings.output_message)
        self.packer = MessagePacker(message)
        self.frame_id = message.frame_id
        self.is_extended = bool(message.is_extended_frame)
        self.period_s = can_settings.output_period_s
        self.counter = 0

    def encode(self, estimate: Estimate) -> bytes:
        """The next output frame's payload; advances the rolling counter."""
        try:
            valid = bool(estimate.valid) and estimate.status == Status.VALID
            grade = float(estimate.grade_deg) if valid else 0.0
            status = int(estimate.status)
            std = float(estimate.grade_std_deg)
            mass = float(estimate.mass_kg)
            source = int(getattr(estimate, "source", 0)) if valid else 0
            named = getattr(estimate, "suspect", None)
            suspect = 0 if named is None else SUSPECT_CODES.get(named, SUSPECT_OTHER)
        except (TypeError, ValueError, AttributeError, OverflowError):
            grade, status, std, mass, source = 0.0, int(Status.NOT_AVAILABLE), 0.0, 0.0, 0
            valid = False
            suspect = 0
        # never VALID without a valid, finite gradient behind it (in range: clamped below)
        if valid and not math.isfinite(grade):
            valid, grade, status = False, 0.0, int(Status.NOT_AVAILABLE)
        elif not valid and status == Status.VALID:
            status = int(Status.NOT_AVAILABLE)
        values = {
            "RoadGradient": grade if math.isfinite(grade) else 0.0,
            "GradientStatus": status if status in _STATUS_CODES else int(Status.NOT_AVAILABLE),
            "GradientStdDev": std if math.isfinite(std) else 0.0,
            "EstimatedMass": mass if math.isfinite(mass) else 0.0,
            # (issue #13) where a valid gradient came from; a DBC without it skips it
            "GradientSource": source if 0 <= source <= 3 and valid else 0,
            # (issue #25) the input the estimator no longer trusts, whatever the status
            "SuspectSignal": suspect,
        }
        data = self.packer.pack(values, self.counter)
        self.counter = (self.counter + 1) & 0xFF
        return data
