"""Frames <-> estimator samples: a decoder that never raises, and the output-frame encoder.

The decoder precomputes, from the DBC's signal definitions, a shift/mask extraction for
each mapped signal of each mapped message (cantools' whole-message decode costs far more
per frame); `tests/can/test_codec.py` checks it against cantools. A malformed frame is
counted by (message, reason) and skipped, never used, never raised:

    unknown_id    the ID carries no mapped input
    bad_dlc       more payload than the DBC message has, or not a CAN/CAN FD length
    short_data    less payload than the DBC message has
    out_of_range  a mapped signal's raw value outside the DBC's [min|max] (not checked
                  when the DBC says [0|0], which means "no range")
    duplicate     the same payload again: on a message with a counter, the same frame
                  whenever it comes back; without one, within a tenth of its cycle (a log
                  with every frame twice, a gateway echo): dropped, never estimated twice
    bad_checksum  the checksum is not what the message's scheme computes (gradientd.can.integrity)
    bad_counter   rolling counter not previous + step (mod its modulus)
    resync        in sequence, but within RESYNC_FRAMES of a bad counter
    second_sender two or more counter breaks within a window: two senders interleave on the ID
                  (a spoofer with its own counter and valid checksums); every frame is
                  refused until a window passes without a break
    decode_error  anything else (e.g. payload that is not bytes)

A break cannot say which frame was foreign: a spoofer's frame that continued the sequence
was used. Unless the counter jumped ahead as lost frames make it, and whenever a second
sender is detected, the message's last values are withdrawn (a NaN sample for each of
its inputs: INPUT_INVALID), so a forged value lasts at most until the real sender's next
frame, not until it would go stale.

Integrity cannot be switched off from the bus: a mapped message whose DBC has a counter
or checksum is checked from the first frame with the scheme the config names
(`can.integrity`), unless the config declares it `unprotected`. The first frame of a
counter sequence (at start, after a gap) is held back, not used: it cannot yet be told
from a second sender's (`unconfirmed`, not a reject). Replay's opt-in `lenient` mode
checks and counts (`lenient_failures`) but uses the frames, for hand-encoded logs.
"""

from __future__ import annotations

import contextlib
import math
from collections import Counter
from collections.abc import Callable, Mapping
from typing import Any

from gradientd.can.bits import BitField
from gradientd.can.integrity import Protection, ProtectionSpec, detect_fields
from gradientd.can.mapping import CanSettings, MessageMapping, SignalMap, SignalSource
from gradientd.samples import Estimate, Sample, Status

REASONS = (
    "unknown_id",
    "bad_dlc",
    "short_data",
    "out_of_range",
    "duplicate",
    "bad_counter",
    "bad_checksum",
    "resync",
    "second_sender",
    "decode_error",
)
INTEGRITY_MODES = ("strict", "lenient")
CAN_LENGTHS = frozenset((*range(9), 12, 16, 20, 24, 32, 48, 64))
RESYNC_FRAMES = 2  # in-sequence frames dropped after a bad counter (beats a 2x-rate spoofer)
CONFIRM_FRAMES = 3  # frames held at the start of a sequence: a spoofer's frame just after the
# real one is in sequence once, but the real sender's next frame breaks it (see _integrity_ok)
LOST_CYCLES_TOLERANCE = 1.5  # a long jump is lost frames if the time gap says as many cycles
SECOND_SENDER_BREAKS = 2  # counter breaks within the window that mean two senders
SECOND_SENDER_WINDOW_S = 1.0  # at least; 10 message cycles where that is longer
DUPLICATE_FRACTION = 0.1  # an unprotected message's duplicate window: this x its cycle
DUPLICATE_DEFAULT_S = 0.001  # ... where the DBC gives no cycle time
_STATUS_CODES = frozenset(int(s) for s in Status)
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


class Codec:
    """Physical <-> raw for one DBC signal: scaling, range, clamping."""

    __slots__ = (
        "field",
        "field_max",
        "field_min",
        "offset",
        "range_max",
        "range_min",
        "scale",
    )

    def __init__(self, dbc_signal: Any, length: int) -> None:
        self.field = BitField(dbc_signal, length)
        self.scale = float(dbc_signal.scale)
        self.offset = float(dbc_signal.offset)
        f = self.field
        if f.is_float:
            lo, hi = -math.inf, math.inf
        elif f.signed:
            lo, hi = -(1 << (f.bits - 1)), (1 << (f.bits - 1)) - 1
        else:
            lo, hi = 0, (1 << f.bits) - 1
        self.field_min, self.field_max = lo, hi  # what the bits can hold
        mn, mx = dbc_signal.minimum, dbc_signal.maximum
        # DBC range in raw units (cantools gives None for [0|0], i.e. "no range")
        self.range_min, self.range_max = lo, hi
        if mn is not None and mx is not None and self.scale != 0 and not f.is_float:
            a = (float(mn) - self.offset) / self.scale
            b = (float(mx) - self.offset) / self.scale
            a, b = min(a, b), max(a, b)
            self.range_min = max(lo, math.ceil(a - 1e-6))
            self.range_max = min(hi, math.floor(b + 1e-6))
        elif mn is not None and mx is not None and f.is_float:
            self.range_min, self.range_max = float(mn), float(mx)

    def physical(self, raw: float) -> float:
        return raw * self.scale + self.offset

    def in_range(self, raw: float) -> bool:
        return self.range_min <= raw <= self.range_max

    def raw_clamped(self, physical: float) -> float:
        """The raw value nearest to `physical` within the DBC range (NaN -> 0 physical)."""
        if not math.isfinite(physical):
            physical = 0.0 if math.isnan(physical) else physical
        if self.field.is_float:
            return min(max(physical, self.range_min), self.range_max)
        if self.scale == 0:
            return 0
        x = (physical - self.offset) / self.scale
        if not math.isfinite(x):
            x = math.copysign(float(1 << 64), x)
        return min(max(round(x), self.range_min), self.range_max)


def _in_range(codec: Codec, raw: float) -> bool:
    """Within the DBC range; a float's NaN passes (it is the sender's 'invalid': a NaN sample)."""
    return codec.range_min <= raw <= codec.range_max or raw != raw


def _generic_extractor(
    codecs: tuple[Codec, ...], sources: tuple[tuple[SignalSource, tuple[int, ...]], ...]
) -> Callable[[bytes, float], list[Sample] | None]:
    """Reference extractor: loops over the codecs (used for float signals, and in tests)."""
    index = {c.field.name: i for i, c in enumerate(codecs)}

    def extract(data: bytes, t_s: float) -> list[Sample] | None:
        le, be = int.from_bytes(data, "little"), int.from_bytes(data, "big")
        raws = [c.field.extract(le, be) for c in codecs]
        phys = {c.field.name: r * c.scale + c.offset for c, r in zip(codecs, raws, strict=True)}
        out = []
        for src, idx in sources:
            raw_mux = None
            if src.mux_signal is not None:
                raw_mux = raws[index[src.mux_signal]]
                if raw_mux not in src.mux_ids:
                    continue
            if not all(_in_range(codecs[i], raws[i]) for i in idx):
                return None
            sample = src.sample(t_s, phys, raw_mux)
            if sample is not None:
                out.append(sample)
        return out

    return extract


def compile_extractor(
    codecs: tuple[Codec, ...], sources: tuple[tuple[SignalSource, tuple[int, ...]], ...]
) -> Callable[[bytes, float], list[Sample] | None]:
    """payload, t_s -> Samples (None if a raw value is out of range), as straight-line code.

    Generated from the DBC signal definitions: one shift and mask per signal, no loops,
    about a third of the cost of the generic loop; each form (multiplexer page, qualifier,
    sign bit, scale by another signal, per-wheel values) adds its few lines only where a
    config uses it. Float signals use the generic path.
    """
    if any(c.field.is_float for c in codecs) or any(s.shift_signal for s, _ in sources):
        return _generic_extractor(codecs, sources)  # (a gear's shift bit: SignalSource.sample)
    index = {c.field.name: i for i, c in enumerate(codecs)}
    env: dict[str, Any] = {"Sample": Sample, "NAN": math.nan}
    lines = ["def extract(data, t_s):"]
    if any(not c.field.big_endian for c in codecs):
        lines.append("    le = int.from_bytes(data, 'little')")
    if any(c.field.big_endian for c in codecs):
        lines.append("    be = int.from_bytes(data, 'big')")
    for i, c in enumerate(codecs):
        f = c.field
        src = "be" if f.big_endian else "le"
        lines.append(f"    r{i} = ({src} >> {f.shift}) & {f.mask}")
        if f.signed:
            lines.append(f"    if r{i} >> {f.bits - 1}: r{i} -= {1 << f.bits}")
        lines.append(f"    p{i} = r{i} * {c.scale!r} + {c.offset!r}")
    lines.append("    out = []")
    for k, (s, idx) in enumerate(sources):
        env[f"sig{k}"] = s.signal
        ind = "    "
        if s.mux_signal is not None:
            env[f"mux{k}"] = frozenset(s.mux_ids)
            lines.append(f"{ind}if r{index[s.mux_signal]} in mux{k}:")
            ind += "    "
        for i in dict.fromkeys(idx):
            c = codecs[i]
            if (c.range_min, c.range_max) != (c.field_min, c.field_max):
                lines.append(f"{ind}if not {c.range_min} <= r{i} <= {c.range_max}: return None")
        vals = [f"p{index[n]}" for n in s.dbc_signals]
        x = vals[0] if len(vals) == 1 else f"({' + '.join(vals)}) / {len(vals)}"
        if s.valid_signal is not None:
            v = f"p{index[s.valid_signal]}"
            if s.valid_values is not None:
                env[f"ok{k}"] = frozenset(s.valid_values)
                cond = f"{v} in ok{k}"
            else:
                env[f"bad{k}"] = frozenset(s.invalid_values or ())
                cond = f"{v} not in bad{k}"
            lines.append(f"{ind}if not ({cond}): out.append(Sample(t_s, sig{k}, NAN))")
            lines.append(f"{ind}else:")
            ind += "    "
        if s.gear_codes is not None:
            env[f"gears{k}"] = {code: float(g) for code, g in s.gear_codes.items()}
            lines.append(f"{ind}g = gears{k}.get(round({x}))")
            lines.append(f"{ind}if g is not None: out.append(Sample(t_s, sig{k}, g))")
            continue
        if s.pressed_values is not None:
            env[f"pressed{k}"] = frozenset(s.pressed_values)
            lines.append(f"{ind}out.append(Sample(t_s, sig{k}, 1.0 if {x} in pressed{k} else 0.0))")
            continue
        if s.subtract is not None:
            x = f"({x} - p{index[s.subtract]})"
        sc = f"{s.scale!r}" if s.scale_by is None else f"{s.scale!r} * p{index[s.scale_by]}"
        lines.append(f"{ind}sc = {sc}")
        lines.append(f"{ind}v = {x} * sc + {s.offset!r}")
        if s.sign_signal is not None:
            env[f"neg{k}"] = frozenset(s.negative_values)
            lines.append(f"{ind}if p{index[s.sign_signal]} in neg{k}: v = -v")
        if s.per_wheel:
            wheels = ", ".join(f"{p} * sc + {s.offset!r}" for p in vals)
            lines.append(f"{ind}out.append(Sample(t_s, sig{k}, v, ({wheels},)))")
        else:
            lines.append(f"{ind}out.append(Sample(t_s, sig{k}, v))")
    lines.append("    return out")
    exec(compile("\n".join(lines), "<gradientd.can.codec extractor>", "exec"), env)
    return env["extract"]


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
        "breaks",
        "codecs",
        "confirm",
        "cycle_s",
        "dup_s",
        "fast",
        "frame_id",
        "last_counter",
        "last_data",
        "last_t_counter",
        "last_t_s",
        "length",
        "live",
        "name",
        "protection",
        "reset_s",
        "resync",
        "sender_until",
        "signals",
        "sources",
        "used",
        "window_s",
    )

    def __init__(
        self,
        mm: MessageMapping,
        message: Any,
        protection: Protection | None,
        reset_s: float,
        lenient: bool = False,
    ) -> None:
        self.name = mm.name
        self.frame_id = mm.frame_id
        self.length = mm.length
        self.codecs = tuple(Codec(message.get_signal_by_name(n), mm.length) for n in mm.dbc_signals)
        index = {c.field.name: i for i, c in enumerate(self.codecs)}
        self.sources: tuple[tuple[SignalSource, tuple[int, ...]], ...] = tuple(
            (s, tuple(index[n] for n in s.needed)) for s in mm.sources
        )
        # the logical inputs it carries, withdrawn together (a NaN sample each) when its
        # counter shows that its last used frame may have been another sender's
        self.signals = tuple(dict.fromkeys(s.signal for s, _ in self.sources))
        self.protection = protection
        cycle = mm.cycle_time_s
        self.cycle_s = cycle or 0.0  # the DBC's cycle time (0: not given)
        # The same payload again: with a checked counter in it, it is the same frame
        # whenever it comes (a replay or a doubled log; no counter break); without one
        # (or leniently, where counters may be stuck at 0), only within a small part of
        # the cycle (two real frames may carry the same values).
        if protection is not None and protection.counter is not None and not lenient:
            self.dup_s = reset_s
        else:
            self.dup_s = DUPLICATE_FRACTION * cycle if cycle else DUPLICATE_DEFAULT_S
        self.window_s = (
            max(SECOND_SENDER_WINDOW_S, 10.0 * cycle) if cycle else (SECOND_SENDER_WINDOW_S)
        )
        self.used = 0
        self.reset_s = reset_s
        self.last_data = b""
        self.last_t_s = -math.inf  # last frame of any kind (duplicates)
        self.last_counter: int | None = None
        self.last_t_counter = -math.inf  # last frame that passed its checksum
        self.breaks = -math.inf  # time of the last counter break
        self.sender_until = -math.inf  # a second sender is taken to be there until then
        self.resync = 0
        self.confirm = 0
        self.live = False  # a frame was used since the message's values were last withdrawn
        self.fast = compile_extractor(self.codecs, self.sources)


class FrameDecoder:
    """Frame -> Samples for the mapped messages; never raises, counts rejects by reason.

    `rejects[(message name or hex ID, reason)]` counts skipped frames; `on_reject(message,
    reason)` is called for each (the daemon turns it into Prometheus counters);
    `on_event(message, event, active)` when a second sender appears (active=True) and when
    it has gone (False).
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
            plan = _Plan(mm, message, protection, max(reset_s, 0.1), self.lenient)
            self._plans[frame_key(mm.frame_id, mm.is_extended)] = plan

    @property
    def keys(self) -> frozenset[int]:
        """Lookup keys (`frame_key`) of the mapped IDs, for fast prefilters."""
        return frozenset(self._plans)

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
        """Samples carried by one frame, or [] with the reason counted; never raises."""
        plan = None
        try:
            plan = self._plans.get(frame_id | EXTENDED_FLAG if is_extended else frame_id)
            if plan is None:
                self._unknown(frame_id, is_extended)
                return []
            n = len(data)
            if n != plan.length:
                self.reject(plan.name, "short_data" if n < plan.length else "bad_dlc")
                return []
            if t_s - t_s != 0.0:  # NaN or infinite time stamp
                self.reject(plan.name, "decode_error")
                return []
            if plan.protection is not None:
                ok = self._integrity_ok(plan, data, t_s)
                if ok is None:
                    return self._withdraw(plan, t_s)
                if not ok:
                    return []
            elif data == plan.last_data and 0.0 <= t_s - plan.last_t_s < plan.dup_s:
                self.reject(plan.name, "duplicate")
                return []
            else:
                plan.last_data = data
                plan.last_t_s = t_s
            out = plan.fast(data, t_s)
            if out is None:
                self.reject(plan.name, "out_of_range")
                return []
            plan.used += 1
            plan.live = True
            return out
        except Exception:
            self.reject(plan.name if plan is not None else "other", "decode_error")
            return []

    @property
    def used(self) -> Counter[str]:
        """Frames decoded and used, by message name."""
        return Counter({p.name: p.used for p in self._plans.values() if p.used})

    def _integrity_ok(self, plan: _Plan, data: bytes, t_s: float) -> bool | None:
        """Checksum, then counter sequence and second-sender state; False: do not use;
        None: do not use, and withdraw the values of the last frame used (see _break)."""
        prot = plan.protection
        assert prot is not None  # called for protected messages only
        get = prot.counter_get
        counter = get(data) if get is not None else 0
        compute, checksum_get = prot.compute, prot.checksum_get
        if (
            compute is not None
            and checksum_get is not None
            and checksum_get(data) != compute(data, counter)
        ):
            return self._fail(plan, "bad_checksum")
        if data == plan.last_data and 0.0 <= t_s - plan.last_t_s < plan.dup_s:
            self.reject(plan.name, "duplicate")  # the same frame again: no counter break
            return False
        plan.last_data = data
        plan.last_t_s = t_s
        if get is None:
            return True
        last = plan.last_counter
        dt = t_s - plan.last_t_counter
        fresh = last is not None and 0.0 <= dt <= plan.reset_s
        plan.last_counter = counter
        plan.last_t_counter = t_s
        if not fresh:
            if plan.sender_until > t_s:
                return self._fail(plan, "second_sender")
            plan.confirm = CONFIRM_FRAMES - 1  # the start of a sequence: held, not used yet
            self.unconfirmed[plan.name] += 1
            return self.lenient
        assert last is not None  # fresh
        if counter != (last + prot.step) % prot.modulus:
            return self._break(plan, counter, last, t_s, dt)
        if plan.sender_until > t_s:
            return self._fail(plan, "second_sender")
        if plan.name in self.second_sender:
            self.second_sender.discard(plan.name)
            self._event(plan.name, "second_sender", False)
        if plan.resync:
            plan.resync -= 1
            return self._fail(plan, "resync")
        if plan.confirm:
            plan.confirm -= 1
            self.unconfirmed[plan.name] += 1
            return self.lenient
        return True

    def _break(self, plan: _Plan, counter: int, last: int, t_s: float, dt: float) -> bool | None:
        """A counter break: refuse the frame, and say whether the last one used is suspect.

        Two senders break the sequence at least once per frame of the slower one; two
        breaks within the window mean a second sender, and the message is refused until a
        window passes without one. The break cannot tell which of the two frames was the
        other sender's: a spoofer's frame that happened to continue the real sequence (or
        one that always sends the real counter + 1) was used, and only the real sender's
        next frame shows it. So unless the counter jumped ahead as lost frames make it,
        and whenever a second sender is detected, the message's last values are withdrawn
        (None: the decoder emits a NaN sample for each of its inputs, which the estimator
        takes as INPUT_INVALID) rather than held until they go stale: a forged frame is
        used at most until the real sender's next one.
        """
        prot = plan.protection
        assert prot is not None
        if t_s - plan.breaks <= plan.window_s:
            if plan.sender_until <= t_s:
                self.second_sender.add(plan.name)
                self._event(plan.name, "second_sender", True)
            plan.sender_until = t_s + plan.window_s
        plan.breaks = t_s
        plan.resync = RESYNC_FRAMES
        plan.confirm = 0
        spoofed = plan.sender_until > t_s
        ok = self._fail(plan, "second_sender" if spoofed else "bad_counter")
        if ok:  # lenient: used anyway
            return True
        # lost frames move the counter on by a few steps, or by as many as the time since
        # the last frame holds cycles; a repeat, a step back or another jump is another
        # sender's sequence (whose frame, just after the real one, is never 2 steps on)
        ahead = (counter - last) % prot.modulus
        lost = ahead % prot.step == 0 and ahead >= 2 * prot.step
        if lost and ahead > prot.modulus // 2:
            # past half the counter's range: lost frames only where the DBC's cycle time
            # and the gap agree on how many, the gap as long as the jump or k counter
            # rounds longer (never shorter: a step back just after a frame is not 15 on)
            cycle = plan.cycle_s
            lost = False
            if cycle > 0.0:
                frames, n = ahead // prot.step, prot.modulus // prot.step
                k = round((dt / cycle - frames) / n)
                lost = k >= 0 and abs(dt / cycle - frames - k * n) <= LOST_CYCLES_TOLERANCE
        return None if (spoofed or not lost) and plan.live else False

    def _withdraw(self, plan: _Plan, t_s: float) -> list[Sample]:
        """NaN samples at t_s for each input the message carries: its last values are not
        to be used (they may be another sender's)."""
        plan.live = False
        return [Sample(t_s, signal, math.nan) for signal in plan.signals]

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
        except (TypeError, ValueError, AttributeError, OverflowError):
            grade, status, std, mass, source = 0.0, int(Status.NOT_AVAILABLE), 0.0, 0.0, 0
            valid = False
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
        }
        data = self.packer.pack(values, self.counter)
        self.counter = (self.counter + 1) & 0xFF
        return data
