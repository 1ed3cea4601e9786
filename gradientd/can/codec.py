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
    bad_checksum  checksum = (sum of the other payload bytes + ID low byte + ID high byte)
                  mod 256 XOR 0xFF, on an 8-bit byte-aligned signal named *checksum*/*crc*
    bad_counter   rolling counter (signal named *counter*) not previous + 1 mod 2**bits
    resync        in sequence, but within RESYNC_FRAMES of a bad counter: a second sender
                  (a spoofer) interleaved with the real one breaks the sequence at least
                  once per real frame, so its in-sequence runs are never used
    decode_error  anything else (e.g. payload that is not bytes)

Integrity policy (`can.integrity`): `strict` checks counter and checksum from the first
frame; `off` never; `auto` (default) first watches the sender: after 4 consecutive frames
that pass, the message is checked strictly from then on; after 4 failures before that,
the sender is taken not to implement them (e.g. frames encoded with plain cantools leave
both at 0) and the message is treated as unprotected (noted once in `unprotected`).
Frames seen while learning are used.
"""

from __future__ import annotations

import contextlib
import math
import re
import struct
from collections import Counter
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from gradientd.can.mapping import CanSettings, MessageMapping, SignalMap, SignalSource
from gradientd.samples import Estimate, Sample, Status

REASONS = (
    "unknown_id",
    "bad_dlc",
    "short_data",
    "out_of_range",
    "bad_counter",
    "bad_checksum",
    "resync",
    "decode_error",
)
CAN_LENGTHS = frozenset((*range(9), 12, 16, 20, 24, 32, 48, 64))
LEARN_FRAMES = 4  # auto integrity: consecutive good frames to trust, failures to give up
RESYNC_FRAMES = 2  # in-sequence frames dropped after a bad counter (beats a 2x-rate spoofer)
_STATUS_CODES = frozenset(int(s) for s in Status)
MAX_UNKNOWN_KEYS = 256  # distinct unknown IDs counted separately; the rest as "other"
EXTENDED_FLAG = 0x80000000  # key bit separating 29-bit IDs from 11-bit ones
LEARNING, CHECKED, UNPROTECTED = "learning", "checked", "unprotected"  # integrity states

_COUNTER_RE = re.compile(r"counter|alive|rolling|(^|_)cnt($|_)", re.IGNORECASE)
_CHECKSUM_RE = re.compile(r"checksum|chksum|crc|(^|_)chk($|_)", re.IGNORECASE)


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


class BitField:
    """Raw-bit access to one DBC signal in a payload of `length` bytes (Intel or Motorola)."""

    __slots__ = ("big_endian", "bits", "is_float", "mask", "name", "shift", "signed")

    def __init__(self, dbc_signal: Any, length: int) -> None:
        self.name = dbc_signal.name
        self.bits = dbc_signal.length
        self.mask = (1 << self.bits) - 1
        self.signed = bool(dbc_signal.is_signed)
        self.is_float = bool(dbc_signal.is_float)
        self.big_endian = dbc_signal.byte_order == "big_endian"
        start = dbc_signal.start
        if self.big_endian:
            # DBC Motorola: start is the MSB, bit (start % 8) of byte (start // 8); in the
            # payload read as one big-endian integer that bit sits at this position from the top.
            msb_from_top = 8 * (start // 8) + (7 - start % 8)
            self.shift = 8 * length - (msb_from_top + self.bits)
        else:
            self.shift = start  # Intel: start is the LSB of the little-endian integer

    def extract(self, le: int, be: int) -> int:
        """The raw (two's-complement-decoded) integer, or float bits as a float."""
        raw = ((be if self.big_endian else le) >> self.shift) & self.mask
        if self.is_float:
            fmt = "<f" if self.bits == 32 else "<d"
            return struct.unpack(fmt, raw.to_bytes(self.bits // 8, "little"))[0]
        if self.signed and raw >> (self.bits - 1):
            raw -= 1 << self.bits
        return raw

    def insert(self, le: int, be: int, raw: int | float) -> tuple[int, int]:
        """Put a raw value (already in range) into the little/big-endian payload integers."""
        if self.is_float:
            fmt = "<f" if self.bits == 32 else "<d"
            raw = int.from_bytes(struct.pack(fmt, raw), "little")
        bits = (int(raw) & self.mask) << self.shift
        keep = ~(self.mask << self.shift)
        if self.big_endian:
            return le, (be & keep) | bits
        return (le & keep) | bits, be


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


@dataclass(frozen=True)
class Integrity:
    """Where a message's rolling counter and checksum are, if it has them."""

    counter: BitField | None
    checksum_byte: int | None  # byte index of an 8-bit, byte-aligned checksum

    @classmethod
    def of(cls, message: Any) -> Integrity:
        counter = checksum_byte = None
        for sig in message.signals:
            if sig.multiplexer_ids:
                continue
            if checksum_byte is None and _CHECKSUM_RE.search(sig.name):
                aligned = sig.length == 8 and sig.start % 8 == (
                    7 if sig.byte_order == "big_endian" else 0
                )
                if aligned and not sig.is_signed:
                    checksum_byte = sig.start // 8
            elif counter is None and _COUNTER_RE.search(sig.name) and not sig.is_float:
                counter = BitField(sig, message.length)
        return cls(counter, checksum_byte)

    @property
    def present(self) -> bool:
        return self.counter is not None or self.checksum_byte is not None


def _generic_extractor(
    codecs: tuple[Codec, ...], sources: tuple[tuple[SignalSource, tuple[int, ...]], ...]
) -> Callable[[bytes, float], list[Sample] | None]:
    """Reference extractor: loops over the codecs (used for float signals, and in tests)."""

    def extract(data: bytes, t_s: float) -> list[Sample] | None:
        le, be = int.from_bytes(data, "little"), int.from_bytes(data, "big")
        values = []
        for codec in codecs:
            raw = codec.field.extract(le, be)
            if not codec.range_min <= raw <= codec.range_max:
                return None
            values.append(raw * codec.scale + codec.offset)
        out = []
        for src, idx in sources:
            value = src.convert([values[i] for i in idx])
            if value is not None:
                out.append(Sample(t_s, src.signal, value))
        return out

    return extract


def compile_extractor(
    codecs: tuple[Codec, ...], sources: tuple[tuple[SignalSource, tuple[int, ...]], ...]
) -> Callable[[bytes, float], list[Sample] | None]:
    """payload, t_s -> Samples (None if a raw value is out of range), as straight-line code.

    Generated from the DBC signal definitions: one shift and mask per signal, no loops,
    about a third of the cost of the generic loop. Float signals use the generic path.
    """
    if any(c.field.is_float for c in codecs):
        return _generic_extractor(codecs, sources)
    env: dict[str, Any] = {"Sample": Sample, "_isfinite": math.isfinite}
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
        if (c.range_min, c.range_max) != (c.field_min, c.field_max):
            lines.append(f"    if not {c.range_min} <= r{i} <= {c.range_max}: return None")
        lines.append(f"    p{i} = r{i} * {c.scale!r} + {c.offset!r}")
    lines.append("    out = []")
    for k, (s, idx) in enumerate(sources):
        env[f"sig{k}"] = s.signal
        x = f"p{idx[0]}" if len(idx) == 1 else f"({' + '.join(f'p{i}' for i in idx)}) / {len(idx)}"
        if s.gear_codes is not None:
            env[f"gears{k}"] = {code: float(g) for code, g in s.gear_codes.items()}
            lines.append(f"    g = gears{k}.get(round({x}))")
            lines.append(f"    if g is not None: out.append(Sample(t_s, sig{k}, g))")
        else:
            lines.append(f"    out.append(Sample(t_s, sig{k}, {x} * {s.scale!r} + {s.offset!r}))")
    lines.append("    return out")
    exec(compile("\n".join(lines), "<gradientd.can.codec extractor>", "exec"), env)
    return env["extract"]


class _Plan:
    """Everything needed to decode one mapped message quickly."""

    __slots__ = (
        "any_be",
        "any_le",
        "codecs",
        "fails",
        "fast",
        "frame_id",
        "integrity",
        "last_counter",
        "last_t_s",
        "length",
        "mode",
        "name",
        "reset_s",
        "resync",
        "sources",
        "state",
        "streak",
        "used",
    )

    def __init__(self, mm: MessageMapping, message: Any, mode: str, reset_s: float) -> None:
        self.name = mm.name
        self.frame_id = mm.frame_id
        self.length = mm.length
        self.codecs = tuple(Codec(message.get_signal_by_name(n), mm.length) for n in mm.dbc_signals)
        index = {c.field.name: i for i, c in enumerate(self.codecs)}
        self.sources: tuple[tuple[SignalSource, tuple[int, ...]], ...] = tuple(
            (s, tuple(index[n] for n in s.dbc_signals)) for s in mm.sources
        )
        self.integrity = Integrity.of(message)
        fields = [c.field for c in self.codecs]
        if self.integrity.counter is not None:
            fields.append(self.integrity.counter)
        self.any_le = any(not f.big_endian for f in fields)
        self.any_be = any(f.big_endian for f in fields)
        self.mode = mode if self.integrity.present else "off"
        self.state = {"strict": CHECKED, "off": UNPROTECTED, "auto": LEARNING}[self.mode]
        self.used = 0
        self.reset_s = reset_s
        self.last_counter: int | None = None
        self.last_t_s = -math.inf
        self.streak = 0
        self.fails = 0
        self.resync = 0
        self.fast = compile_extractor(self.codecs, self.sources)


class FrameDecoder:
    """Frame -> Samples for the mapped messages; never raises, counts rejects by reason.

    `rejects[(message name or hex ID, reason)]` counts skipped frames; `on_reject(message,
    reason)` is called for each (the daemon turns it into Prometheus counters).
    """

    def __init__(
        self,
        db: Any,
        signal_map: SignalMap,
        on_reject: Callable[[str, str], None] | None = None,
        *,
        can_settings: CanSettings | None = None,
        integrity: str | None = None,
    ) -> None:
        self.signal_map = signal_map
        self.on_reject = on_reject
        self.rejects: Counter[tuple[str, str]] = Counter()
        self.unprotected: set[str] = set()
        self._plans: dict[int, _Plan] = {}
        self._labels: dict[int, str] = {}
        for mm in signal_map.messages.values():
            message = db.get_message_by_name(mm.name)
            if can_settings is not None:
                mode = can_settings.integrity_for(mm.name)
            else:
                mode = integrity or "auto"
            # a gap longer than this (e.g. a reconnect) restarts the counter sequence
            reset_s = max(
                (signal_map.staleness_s.get(s.signal, 0.0) for s in mm.sources), default=0.0
            )
            plan = _Plan(mm, message, mode, max(reset_s, 0.1))
            self._plans[frame_key(mm.frame_id, mm.is_extended)] = plan

    @property
    def keys(self) -> frozenset[int]:
        """Lookup keys (`frame_key`) of the mapped IDs, for fast prefilters."""
        return frozenset(self._plans)

    def integrity_state(self, message_name: str) -> str:
        """learning | checked | unprotected for a mapped message."""
        for plan in self._plans.values():
            if plan.name == message_name:
                return plan.state
        raise KeyError(message_name)

    def reject(self, message: str, reason: str) -> None:
        """Count one skipped frame (also used by log readers for lines they cannot parse)."""
        self.rejects[(message, reason)] += 1
        if self.on_reject is not None:
            with contextlib.suppress(Exception):  # a metrics callback must not break decoding
                self.on_reject(message, reason)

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
            if plan.state is not UNPROTECTED and not self._integrity_ok(plan, data, t_s):
                return []
            out = plan.fast(data, t_s)
            if out is None:
                self.reject(plan.name, "out_of_range")
                return []
            plan.used += 1
            return out
        except Exception:
            self.reject(plan.name if plan is not None else "other", "decode_error")
            return []

    @property
    def used(self) -> Counter[str]:
        """Frames decoded and used, by message name."""
        return Counter({p.name: p.used for p in self._plans.values() if p.used})

    def _integrity_ok(self, plan: _Plan, data: bytes, t_s: float) -> bool:
        integ = plan.integrity
        reason = None
        if integ.checksum_byte is not None and data[integ.checksum_byte] != checksum(
            data, integ.checksum_byte, plan.frame_id
        ):
            reason = "bad_checksum"
        counter_ok = True
        if integ.counter is not None:
            le = int.from_bytes(data, "little")
            counter = integ.counter.extract(le, int.from_bytes(data, "big"))
            last = plan.last_counter
            fresh = 0.0 <= t_s - plan.last_t_s <= plan.reset_s
            if last is not None and fresh and counter != (last + 1) & integ.counter.mask:
                counter_ok = False
            if reason is None:  # a frame with a bad checksum does not advance the sequence
                plan.last_counter = counter
                plan.last_t_s = t_s
        if reason is None and not counter_ok:
            reason = "bad_counter"
        if plan.state is LEARNING:
            if reason is None:
                plan.streak += 1
                if plan.streak >= LEARN_FRAMES:
                    plan.state = CHECKED
            else:
                plan.streak = 0
                plan.fails += 1
                if plan.fails >= LEARN_FRAMES:
                    plan.state = UNPROTECTED
                    self.unprotected.add(plan.name)
            return True
        if reason is not None:
            self.reject(plan.name, reason)
            if reason == "bad_counter":
                plan.resync = RESYNC_FRAMES
            return False
        if plan.resync:
            plan.resync -= 1
            self.reject(plan.name, "resync")
            return False
        return True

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

    def __init__(self, message: Any) -> None:
        self.message = message
        self.name = message.name
        self.frame_id = message.frame_id
        self.is_extended = bool(message.is_extended_frame)
        self.length = message.length
        self.codecs = {s.name: Codec(s, message.length) for s in message.signals}
        self.integrity = Integrity.of(message)
        self._counter_name = None
        if self.integrity.counter is not None:
            self._counter_name = self.integrity.counter.name
        self._defaults = {
            name: c.raw_clamped(c.physical(0)) for name, c in self.codecs.items()
        }  # raw 0, clamped into the DBC range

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
        if counter is not None and self._counter_name is not None:
            raws[self._counter_name] = counter & self.integrity.counter.mask
        for name, raw in raws.items():
            le, be = self.codecs[name].field.insert(le, be, raw)
        data = bytearray(
            (le | int.from_bytes(be.to_bytes(self.length, "big"), "little")).to_bytes(
                self.length, "little"
            )
        )
        if self.integrity.checksum_byte is not None:
            i = self.integrity.checksum_byte
            data[i] = checksum(data, i, self.frame_id)
        return bytes(data)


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
        except (TypeError, ValueError, AttributeError, OverflowError):
            grade, status, std, mass = 0.0, int(Status.NOT_AVAILABLE), 0.0, 0.0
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
        }
        data = self.packer.pack(values, self.counter)
        self.counter = (self.counter + 1) & 0xFF
        return data
