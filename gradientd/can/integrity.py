"""Rolling counters and checksums as real cars compute them, one scheme per message.

A `Protection` is built once per protected message from the config (`can.integrity`)
and the DBC: where the counter and checksum sit (one or more DBC signals, least
significant part first), and a scheme that computes the checksum a payload must carry.
Per frame it costs a few table lookups: every constant (CRC tables, ID bytes, masks) is
precomputed, CRCs go byte by byte through a 256-entry table.

Schemes (the algorithms as opendbc and AUTOSAR document them; written here from those
descriptions, checked by known-answer tests in tests/can/test_integrity.py):

  gradientd        8-bit: (sum of the other bytes + ID low byte + ID high byte) mod 256, XOR 0xFF
  toyota           8-bit: (length + the ID's bytes + sum of the other bytes) mod 256
  honda            4-bit: 8 - (sum of the nibbles of the ID and of the payload, checksum
                   nibble left out) mod 16, +3 for an extended ID
  e2e_p2           AUTOSAR E2E profile 2: CRC-8/AUTOSAR (poly 0x2F, init and final XOR 0xFF)
                   over the bytes after the CRC byte, then data_ids[counter]
  vw_mqb, vw_mlb, vw_meb   Volkswagen's name for E2E profile 2 (data_ids: the 16 per message)
  e2e_p5           AUTOSAR E2E profile 5: CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF) over
                   the bytes after the 16-bit CRC, then data_id low byte, high byte
  hyundai          Hyundai/Kia classic CAN: hyundai_bitcount for WHL_SPD11 (0x386), else
                   hyundai_nibble (TCS13, 0x394, leaves byte 7 out)
  hyundai_nibble   4-bit: -(sum of the payload's nibbles, checksum left out) mod 16
  hyundai_bitcount 4-bit: (number of 1 bits, checksum and counter left out) XOR 9, mod 16
  hyundai_canfd    16-bit: CRC-16/XMODEM over bytes 2.., then ID low, high byte, XOR a
                   constant for the frame length
  subaru           8-bit: (the ID's bytes + sum of the other bytes) mod 256
  tesla            8-bit: (ID low + ID high byte + sum of the other bytes) mod 256
  chrysler         8-bit: CRC-8/SAE-J1850 (poly 0x1D, init and final XOR 0xFF) over the other bytes
  fca_giorgio      8-bit: CRC-8 poly 0x1D, init 0, over the other bytes, XOR xor_out (0x0A)
  psa              4-bit: (init - sum of the payload's nibbles, checksum left out) mod 16
  xor, vw_pq       8-bit: init XOR every other byte
  crc8             8-bit CRC with poly/init/xor_out given, optional data_ids

Counters: +counter_step (1) modulo counter_modulus (2**bits) from one frame to the next.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

from gradientd.can.bits import BitField
from gradientd.can.field_names import find as find_fields

Compute = Callable[[bytes, int], int]


class SchemeError(ValueError):
    """The scheme cannot be used on this message as the DBC lays it out (a config error)."""


# -- CRC tables ------------------------------------------------------------------------


def crc8_table(poly: int) -> tuple[int, ...]:
    """Table for a non-reflected CRC-8: table[b] = the CRC register after shifting in b."""
    out = []
    for i in range(256):
        crc = i
        for _ in range(8):
            crc = ((crc << 1) ^ poly) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        out.append(crc)
    return tuple(out)


def crc16_table(poly: int) -> tuple[int, ...]:
    """Table for a non-reflected CRC-16 (MSB first)."""
    out = []
    for i in range(256):
        crc = i << 8
        for _ in range(8):
            crc = ((crc << 1) ^ poly) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
        out.append(crc)
    return tuple(out)


_CRC8_TABLES: dict[int, tuple[int, ...]] = {}
_CRC16_TABLES: dict[int, tuple[int, ...]] = {}


def _crc8(poly: int) -> tuple[int, ...]:
    if poly not in _CRC8_TABLES:
        _CRC8_TABLES[poly] = crc8_table(poly)
    return _CRC8_TABLES[poly]


def _crc16(poly: int) -> tuple[int, ...]:
    if poly not in _CRC16_TABLES:
        _CRC16_TABLES[poly] = crc16_table(poly)
    return _CRC16_TABLES[poly]


_NIBBLES = tuple((b >> 4) + (b & 0xF) for b in range(256))  # sum of a byte's two nibbles


# -- where a counter or checksum sits ------------------------------------------------------


class Field:
    """A counter or checksum: one or more DBC bit fields, least significant part first."""

    __slots__ = ("bits", "byte_index", "length", "mask_bytes", "parts")

    def __init__(self, signals: Sequence[Any], length: int) -> None:
        if not signals:
            raise SchemeError("no signal")
        self.length = length
        self.parts: tuple[tuple[BitField, int], ...] = ()
        offset = 0
        parts = []
        for sig in signals:
            if sig.is_float or sig.is_signed:
                raise SchemeError(f"{sig.name} is signed or a float")
            f = BitField(sig, length)
            parts.append((f, offset))
            offset += f.bits
        self.parts = tuple(parts)
        self.bits = offset
        ones = self.insert(bytes(length), (1 << offset) - 1)
        self.mask_bytes = ones  # 0xFF where every bit is the field's, per byte
        whole = [i for i, b in enumerate(ones) if b]
        self.byte_index = (
            whole[0] if self.bits == 8 and len(whole) == 1 and ones[whole[0]] == 0xFF else None
        )

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(f.name for f, _ in self.parts)

    def getter(self) -> Callable[[bytes], int]:
        """A function payload -> value, specialised for this layout (the per-frame path)."""
        if self.byte_index is not None:
            i = self.byte_index

            def byte(data: bytes) -> int:
                return data[i]

            return byte
        if len(self.parts) == 1:
            f = self.parts[0][0]
            order: Literal["little", "big"] = "big" if f.big_endian else "little"
            shift, mask = f.shift, f.mask
            from_bytes = int.from_bytes

            def single(data: bytes) -> int:
                return (from_bytes(data, order) >> shift) & mask

            return single
        return self.value

    def value(self, data: bytes) -> int:
        if self.byte_index is not None:
            return data[self.byte_index]
        le, be = int.from_bytes(data, "little"), int.from_bytes(data, "big")
        out = 0
        for f, offset in self.parts:
            out |= (((be if f.big_endian else le) >> f.shift) & f.mask) << offset
        return out

    def insert(self, data: bytes | bytearray, value: int) -> bytes:
        """`data` with this field set to `value` (the other bits kept)."""
        n = self.length
        for f, offset in self.parts:
            part = (value >> offset) & f.mask
            if f.big_endian:
                be = int.from_bytes(data, "big")
                be = (be & ~(f.mask << f.shift)) | (part << f.shift)
                data = be.to_bytes(n, "big")
            else:
                le = int.from_bytes(data, "little")
                le = (le & ~(f.mask << f.shift)) | (part << f.shift)
                data = le.to_bytes(n, "little")
        return bytes(data)


@dataclass(frozen=True)
class Context:
    """What a scheme may precompute from: the message, its fields, the config's options."""

    name: str
    frame_id: int
    is_extended: bool
    length: int
    checksum: Field | None
    counter: Field | None
    options: Mapping[str, Any] = field(default_factory=dict)

    def checksum_byte(self, scheme: str) -> int:
        if self.checksum is None or self.checksum.byte_index is None:
            raise SchemeError(f"{scheme} needs an 8-bit, byte-aligned checksum signal")
        return self.checksum.byte_index

    def checksum_bits(self, scheme: str, bits: int) -> Field:
        if self.checksum is None or self.checksum.bits != bits:
            raise SchemeError(f"{scheme} needs a {bits}-bit checksum signal")
        return self.checksum

    def id_bytes(self) -> list[int]:
        """The ID's bytes, low first, as many as it has (opendbc's `while addr` loop)."""
        out, addr = [], self.frame_id
        while addr:
            out.append(addr & 0xFF)
            addr >>= 8
        return out

    def keep_masks(self, *fields: Field | None) -> tuple[int, ...]:
        """Per byte, the bits that are not in `fields` (to leave a checksum out of a sum)."""
        masks = [0xFF] * self.length
        for f in fields:
            if f is not None:
                for i, b in enumerate(f.mask_bytes):
                    masks[i] &= ~b & 0xFF
        return tuple(masks)

    def other_bytes(self, index: int) -> tuple[int, ...]:
        return tuple(i for i in range(self.length) if i != index)

    def data_ids(self, scheme: str) -> tuple[int, ...]:
        ids = self.options.get("data_ids")
        if not ids:
            raise SchemeError(
                f"{scheme} needs the message's data IDs: data_ids: [16 numbers, one per counter "
                "value] (or one number for all)"
            )
        if len(ids) == 1:
            ids = tuple(ids) * 16
        if len(ids) != 16 or not all(0 <= int(i) <= 0xFF for i in ids):
            raise SchemeError(f"{scheme}: data_ids must be 16 numbers 0-255 (or one)")
        return tuple(int(i) for i in ids)


# -- the schemes ----------------------------------------------------------------------------


def _sum8(ctx: Context, scheme: str, constant: int, xor_out: int) -> Compute:
    c = ctx.checksum_byte(scheme)

    def compute(data: bytes, counter: int) -> int:
        return ((sum(data) - data[c] + constant) & 0xFF) ^ xor_out

    return compute


def _gradientd(ctx: Context) -> Compute:
    return _sum8(ctx, "gradientd", (ctx.frame_id & 0xFF) + ((ctx.frame_id >> 8) & 0xFF), 0xFF)


def _toyota(ctx: Context) -> Compute:
    return _sum8(ctx, "toyota", ctx.length + sum(ctx.id_bytes()), 0)


def _subaru(ctx: Context) -> Compute:
    return _sum8(ctx, "subaru", sum(ctx.id_bytes()), 0)


def _tesla(ctx: Context) -> Compute:
    return _sum8(ctx, "tesla", (ctx.frame_id & 0xFF) + ((ctx.frame_id >> 8) & 0xFF), 0)


def _nibble_sum(ctx: Context, exclude: Sequence[int] = ()) -> Callable[[bytes], int]:
    """Sum of the nibbles of the payload with the checksum's bits cleared."""
    masks = ctx.keep_masks(ctx.checksum)
    idx = tuple(i for i in range(ctx.length) if i not in set(exclude))
    pairs = tuple((i, masks[i]) for i in idx)
    nib = _NIBBLES

    def total(data: bytes) -> int:
        return sum([nib[data[i] & m] for i, m in pairs])

    return total


def _honda(ctx: Context) -> Compute:
    ctx.checksum_bits("honda", 4)
    addr = 0
    a = ctx.frame_id
    while a:
        addr += a & 0xF
        a >>= 4
    total = _nibble_sum(ctx)
    extra = 3 if ctx.is_extended else 0

    def compute(data: bytes, counter: int) -> int:
        return (8 - addr - total(data) + extra) & 0xF

    return compute


def _hyundai_nibble(ctx: Context) -> Compute:
    ctx.checksum_bits("hyundai_nibble", 4)
    total = _nibble_sum(ctx, ctx.options.get("exclude_bytes", ()))

    def compute(data: bytes, counter: int) -> int:
        return -total(data) & 0xF

    return compute


def _hyundai_bitcount(ctx: Context) -> Compute:
    ctx.checksum_bits("hyundai_bitcount", 4)
    keep = int.from_bytes(bytes(ctx.keep_masks(ctx.checksum, ctx.counter)), "little")

    def compute(data: bytes, counter: int) -> int:
        return ((int.from_bytes(data, "little") & keep).bit_count() ^ 9) & 0xF

    return compute


def _hyundai(ctx: Context) -> Compute:
    if ctx.frame_id == 0x386:  # WHL_SPD11
        return _hyundai_bitcount(ctx)
    if ctx.frame_id == 0x394 and "exclude_bytes" not in ctx.options:  # TCS13
        ctx = Context(**{**ctx.__dict__, "options": {**ctx.options, "exclude_bytes": (7,)}})
    return _hyundai_nibble(ctx)


def _psa(ctx: Context) -> Compute:
    ctx.checksum_bits("psa", 4)
    init = int(ctx.options.get("init", 0xB))
    total = _nibble_sum(ctx)

    def compute(data: bytes, counter: int) -> int:
        return (init - total(data)) & 0xF

    return compute


def _crc8_scheme(
    ctx: Context, scheme: str, poly: int, init: int, xor_out: int, ids: Sequence[int] | None
) -> Compute:
    c = ctx.checksum_byte(scheme)
    order = ctx.other_bytes(c)
    table = _crc8(poly)
    if ids is None:

        def compute(data: bytes, counter: int) -> int:
            crc = init
            for i in order:
                crc = table[crc ^ data[i]]
            return crc ^ xor_out

        return compute

    ids = tuple(ids)

    def compute_with_ids(data: bytes, counter: int) -> int:
        crc = init
        for i in order:
            crc = table[crc ^ data[i]]
        return table[crc ^ ids[counter & 15]] ^ xor_out

    return compute_with_ids


def _e2e_p2(ctx: Context, scheme: str = "e2e_p2") -> Compute:
    if ctx.counter is None:
        raise SchemeError(f"{scheme} needs a counter signal (its data ID depends on it)")
    return _crc8_scheme(ctx, scheme, 0x2F, 0xFF, 0xFF, ctx.data_ids(scheme))


def _chrysler(ctx: Context) -> Compute:
    return _crc8_scheme(ctx, "chrysler", 0x1D, 0xFF, 0xFF, None)


def _fca(ctx: Context) -> Compute:
    return _crc8_scheme(ctx, "fca_giorgio", 0x1D, 0x00, int(ctx.options.get("xor_out", 0x0A)), None)


def _crc8_generic(ctx: Context) -> Compute:
    try:
        poly = int(ctx.options["poly"])
    except KeyError:
        raise SchemeError("crc8 needs poly: (and optionally init:, xor_out:, data_ids:)") from None
    ids = ctx.data_ids("crc8") if ctx.options.get("data_ids") else None
    init, xor_out = int(ctx.options.get("init", 0)), int(ctx.options.get("xor_out", 0))
    return _crc8_scheme(ctx, "crc8", poly, init, xor_out, ids)


def _xor(ctx: Context) -> Compute:
    c = ctx.checksum_byte("xor")
    order = ctx.other_bytes(c)
    init = int(ctx.options.get("init", 0))

    def compute(data: bytes, counter: int) -> int:
        x = init
        for i in order:
            x ^= data[i]
        return x

    return compute


def _crc16_bytes(ctx: Context, scheme: str) -> int:
    f = ctx.checksum_bits(scheme, 16)
    ones = [i for i, b in enumerate(f.mask_bytes) if b]
    if ones != [0, 1] or f.mask_bytes[0] != 0xFF or f.mask_bytes[1] != 0xFF:
        raise SchemeError(f"{scheme} needs its 16-bit CRC in bytes 0 and 1")
    return 2


def _e2e_p5(ctx: Context) -> Compute:
    start = _crc16_bytes(ctx, "e2e_p5")
    try:
        data_id = int(ctx.options["data_id"])
    except KeyError:
        raise SchemeError("e2e_p5 needs the message's data_id: (a 16-bit number)") from None
    table = _crc16(0x1021)
    tail = (data_id & 0xFF, (data_id >> 8) & 0xFF)

    def compute(data: bytes, counter: int) -> int:
        crc = 0xFFFF
        for i in range(start, len(data)):
            crc = ((crc << 8) & 0xFFFF) ^ table[(crc >> 8) ^ data[i]]
        for b in tail:
            crc = ((crc << 8) & 0xFFFF) ^ table[(crc >> 8) ^ b]
        return crc

    return compute


_CANFD_XOR = {8: 0x5F29, 16: 0x041D, 24: 0x819D, 32: 0x9F5B}


def _hyundai_canfd(ctx: Context) -> Compute:
    start = _crc16_bytes(ctx, "hyundai_canfd")
    table = _crc16(0x1021)
    tail = (ctx.frame_id & 0xFF, (ctx.frame_id >> 8) & 0xFF)
    final = _CANFD_XOR.get(ctx.length, 0)

    def compute(data: bytes, counter: int) -> int:
        crc = 0
        for i in range(start, len(data)):
            crc = ((crc << 8) & 0xFFFF) ^ table[(crc >> 8) ^ data[i]]
        for b in tail:
            crc = ((crc << 8) & 0xFFFF) ^ table[(crc >> 8) ^ b]
        return crc ^ final

    return compute


SCHEMES: dict[str, Callable[[Context], Compute]] = {
    "gradientd": _gradientd,
    "toyota": _toyota,
    "honda": _honda,
    "e2e_p2": _e2e_p2,
    "vw_mqb": lambda ctx: _e2e_p2(ctx, "vw_mqb"),
    "vw_mlb": lambda ctx: _e2e_p2(ctx, "vw_mlb"),
    "vw_meb": lambda ctx: _e2e_p2(ctx, "vw_meb"),
    "e2e_p5": _e2e_p5,
    "hyundai": _hyundai,
    "hyundai_nibble": _hyundai_nibble,
    "hyundai_bitcount": _hyundai_bitcount,
    "hyundai_canfd": _hyundai_canfd,
    "subaru": _subaru,
    "tesla": _tesla,
    "chrysler": _chrysler,
    "fca_giorgio": _fca,
    "psa": _psa,
    "xor": _xor,
    "vw_pq": _xor,
    "crc8": _crc8_generic,
}
# Options each scheme takes in the config, beyond counter/checksum/counter_modulus.
SCHEME_OPTIONS: dict[str, frozenset[str]] = {name: frozenset() for name in SCHEMES} | {
    "e2e_p2": frozenset({"data_ids"}),
    "vw_mqb": frozenset({"data_ids"}),
    "vw_mlb": frozenset({"data_ids"}),
    "vw_meb": frozenset({"data_ids"}),
    "e2e_p5": frozenset({"data_id"}),
    "hyundai": frozenset({"exclude_bytes"}),
    "hyundai_nibble": frozenset({"exclude_bytes"}),
    "fca_giorgio": frozenset({"xor_out"}),
    "psa": frozenset({"init"}),
    "xor": frozenset({"init"}),
    "vw_pq": frozenset({"init"}),
    "crc8": frozenset({"poly", "init", "xor_out", "data_ids"}),
}


@dataclass(frozen=True)
class ProtectionSpec:
    """How one message is protected, as the config says (validated against the DBC)."""

    scheme: str | None  # None: the message has a counter only, checked without a scheme
    counter: tuple[str, ...] = ()  # DBC signals, least significant part first
    checksum: tuple[str, ...] = ()
    counter_modulus: int | None = None  # default 2**bits
    counter_step: int = 1
    options: Mapping[str, Any] = field(default_factory=dict)

    @property
    def label(self) -> str:
        """What is checked, for logs and metrics."""
        if self.scheme and self.counter:
            return f"{self.scheme}+counter"
        return self.scheme or "counter"


class Protection:
    """One message's counter and checksum: checked per frame, filled when encoding."""

    __slots__ = (
        "checksum",
        "checksum_get",
        "compute",
        "counter",
        "counter_get",
        "label",
        "modulus",
        "name",
        "step",
    )

    def __init__(self, spec: ProtectionSpec, message: Any) -> None:
        length = message.length
        self.name = message.name
        self.label = spec.label

        def field_of(names: tuple[str, ...]) -> Field | None:
            if not names:
                return None
            return Field([message.get_signal_by_name(n) for n in names], length)

        self.counter = field_of(spec.counter)
        self.checksum = field_of(spec.checksum)
        bits = self.counter.bits if self.counter is not None else 0
        self.modulus = spec.counter_modulus or (1 << bits)
        self.step = spec.counter_step
        self.compute: Compute | None = None
        self.counter_get = self.counter.getter() if self.counter is not None else None
        self.checksum_get: Callable[[bytes], int] | None = None
        if spec.scheme is not None:
            if self.checksum is None:
                raise SchemeError(f"{spec.scheme} needs a checksum signal; the message has none")
            ctx = Context(
                name=message.name,
                frame_id=message.frame_id,
                is_extended=bool(message.is_extended_frame),
                length=length,
                checksum=self.checksum,
                counter=self.counter,
                options=dict(spec.options),
            )
            self.compute = SCHEMES[spec.scheme](ctx)
            self.checksum_get = self.checksum.getter()

    def counter_of(self, data: bytes) -> int:
        return self.counter.value(data) if self.counter is not None else 0

    def checksum_ok(self, data: bytes) -> bool:
        if self.compute is None or self.checksum is None:
            return True
        return self.checksum.value(data) == self.compute(data, self.counter_of(data))

    def fill(self, data: bytes | bytearray, counter: int | None) -> bytes:
        """`data` with the counter set (if given) and the checksum computed."""
        out = bytes(data)
        if counter is not None and self.counter is not None:
            out = self.counter.insert(out, counter % self.modulus)
        if self.compute is not None and self.checksum is not None:
            out = self.checksum.insert(out, self.compute(out, self.counter_of(out)))
        return out


# -- finding a message's counter and checksum in the DBC ------------------------------------
# (the naming conventions, from a survey of opendbc's DBCs: gradientd.can.field_names)

_PART_RE = re.compile(r"^(.*?)_?(LSB|MSB|L|H)$", re.I)
_LOW_HIGH = {"LSB": "low", "L": "low", "MSB": "high", "H": "high"}


def _pick(name: str, found: Sequence[str], what: str) -> tuple[str, ...]:
    if len(found) <= 1:
        return tuple(found)
    parts = {_LOW_HIGH[m.group(2).upper()]: s for s in found if (m := _PART_RE.match(s))}
    if len(found) == 2 and set(parts) == {"low", "high"}:
        return (parts["low"], parts["high"])  # e.g. Hyundai's WHL_SPD_Checksum_LSB/_MSB
    raise SchemeError(
        f"message {name} has several {what}-like signals ({', '.join(found)}): "
        f"name it with {what}: SIGNAL (or [LSB_PART, MSB_PART])"
    )


def detect_fields(message: Any) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """(counter signals, checksum signals) of a DBC message, found by their names."""
    found = find_fields(message)
    checksum = _pick(message.name, [f.signal for f in found["checksum"]], "checksum")
    return _pick(message.name, [f.signal for f in found["counter"]], "counter"), checksum
