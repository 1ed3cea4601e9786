"""Counters and checksums against the recording: what holds on what share of frames, and,
where the config's do not hold or nothing is checked, which signals and which scheme do.

A checksum "holds" on a frame when the payload carries what the scheme computes
(gradientd.can.integrity.Protection, the decoder's own computation); a counter when it is
the previous frame's + step (mod its modulus) across a gap of at most a few cycles. A
share of HOLDS or more is a scheme that fits; below FAILS the decoder loses the message.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from gradientd.can.integrity import (
    SCHEME_OPTIONS,
    SCHEMES,
    Protection,
    ProtectionSpec,
    SchemeError,
    crc8_table,
)
from gradientd.commissioning.recording import MessageFrames

HOLDS = 0.98  # a scheme or counter that fits holds on at least this share of frames
FAILS = 0.90  # below this the decoder rejects enough frames to lose the input
QUICK_FRAMES = 24  # frames a candidate is tried on first...
SEARCH_FRAMES = 400  # ... then these, before it is checked on all
_E2E_P2 = ("vw_mqb", "vw_mlb", "vw_meb", "e2e_p2")  # CRC-8/AUTOSAR then a data ID byte


@dataclass(frozen=True)
class Holding:
    """What holds on one message: the checksum's and the counter's share (None: none)."""

    spec: ProtectionSpec | None
    checksum_share: float | None
    counter_share: float | None
    frames: int


def _sample(frames: MessageFrames, n: int) -> list[bytes]:
    if frames.n <= n:
        return frames.payloads
    idx = np.linspace(0, frames.n - 1, n).astype(int)
    return [frames.payloads[i] for i in idx]


def checksum_share(protection: Protection, payloads: Sequence[bytes]) -> float:
    if not payloads:
        return 0.0
    ok = protection.checksum_ok
    return sum(1 for p in payloads if ok(p)) / len(payloads)


def counter_share(
    values: np.ndarray, t_s: np.ndarray, modulus: int, step: int = 1, max_gap_s: float = 1.0
) -> float:
    """The share of consecutive frames (closer than `max_gap_s`) whose counter steps on."""
    if values.size < 3:
        return 0.0
    dv = np.mod(np.diff(values.astype(np.int64)) - step, modulus)
    close = np.diff(t_s) <= max_gap_s
    if not close.any():
        return 0.0
    return float(np.mean(dv[close] == 0))


def _max_gap(frames: MessageFrames) -> float:
    cycle = frames.cycle_s() or 0.1
    return max(5.0 * cycle, 0.05)


def holding(spec: ProtectionSpec | None, message: Any, frames: MessageFrames) -> Holding:
    """The shares on which the config's counter and checksum hold."""
    if spec is None:
        return Holding(None, None, None, frames.n)
    protection = Protection(spec, message)
    cs = checksum_share(protection, frames.payloads) if protection.compute is not None else None
    cnt = None
    if protection.counter is not None:
        values = np.array([protection.counter_of(p) for p in frames.payloads], dtype=np.int64)
        cnt = counter_share(values, frames.t_s, protection.modulus, protection.step,
                            _max_gap(frames))  # fmt: skip
    return Holding(spec, cs, cnt, frames.n)


def counter_candidates(message: Any, frames: MessageFrames) -> list[tuple[str, int | None]]:
    """(signal, modulus) of each signal that counts +1 on HOLDS of the frames (modulus
    None: 2**bits, the default)."""
    out = []
    for sig in message.signals:
        if sig.is_float or sig.is_signed or sig.multiplexer_ids or not 2 <= sig.length <= 8:
            continue
        raw = frames.raw(sig.name)
        top = int(raw.max()) if raw.size else 0
        for modulus in dict.fromkeys((1 << sig.length, top + 1)):
            if modulus < 4 or np.unique(raw).size < min(modulus, 4):
                continue
            if counter_share(raw, frames.t_s, modulus, 1, _max_gap(frames)) >= HOLDS:
                out.append((sig.name, None if modulus == 1 << sig.length else modulus))
                break
    return out


def learn_data_ids(
    spec: ProtectionSpec, message: Any, frames: MessageFrames
) -> tuple[int, ...] | None:
    """The 16 data IDs of an E2E profile 2 message (VW MQB/MLB/MEB), read off its frames.

    The profile's CRC ends with the data ID of the frame's counter value run through the
    CRC-8/AUTOSAR table (a permutation), so one frame per counter value gives its ID: the
    checksum the frame carries, back through the table, XOR the CRC of the rest. IDs that
    agree on every frame of their counter value are returned (None: they do not)."""
    if spec.scheme not in _E2E_P2 or not spec.checksum or not spec.counter:
        return None
    try:
        zero = Protection(replace(spec, options={**spec.options, "data_ids": (0,)}), message)
    except SchemeError:
        return None
    assert zero.compute is not None and zero.checksum is not None
    table = crc8_table(0x2F)
    inverse = {v: i for i, v in enumerate(table)}
    found: dict[int, set[int]] = {}
    for data in _sample(frames, 16 * 8):
        counter = zero.counter_of(data) & 15
        # compute() with data ID 0: table[crc ^ 0] ^ 0xFF, so crc = inverse[... ^ 0xFF]
        crc = inverse[zero.compute(data, counter) ^ 0xFF]
        carried = zero.checksum.value(data)
        found.setdefault(counter, set()).add(inverse[carried ^ 0xFF] ^ crc)
    if len(found) < 16 and len(found) != 1:
        return None
    if any(len(ids) != 1 for ids in found.values()):
        return None
    ids = tuple(next(iter(found[k])) for k in sorted(found))
    return ids if len(ids) == 16 and len(set(ids)) > 1 else (ids[0],)


_HINT = re.compile(r"sum|crc|chk|chks|cs$|check|pruef", re.I)


def _checksum_fields(
    message: Any, frames: MessageFrames, counters: Iterable[str]
) -> list[tuple[str, ...]]:
    """Signals that could be a checksum, most likely first.

    A checksum changes from almost every frame to the next (its counter does), and a sum
    of nibbles or bytes holds for ANY field of the sum's width once the payload adds up
    (the gear nibble "checks" as well as the checksum nibble): so fields that change on
    fewer than half of the frames are left out, and names that say checksum go first."""
    skip = set(counters)
    out = []
    for s in message.signals:
        if (s.name in skip or s.is_float or s.is_signed or s.multiplexer_ids
                or s.length not in (4, 8, 16)):  # fmt: skip
            continue
        raw = frames.raw(s.name)
        changes = float(np.mean(np.diff(raw) != 0)) if raw.size > 1 else 0.0
        if changes >= 0.5:
            out.append((not _HINT.search(s.name), -changes, s.name))
    return [(name,) for *_, name in sorted(out)]


def find_protection(
    message: Any,
    frames: MessageFrames,
    prefer: Sequence[str] = (),
    options: dict[str, Any] | None = None,
    fields: tuple[tuple[str, ...], tuple[str, ...]] | None = None,
) -> tuple[ProtectionSpec | None, float]:
    """A counter and checksum (scheme) that hold on the frames, schemes in `prefer` first.

    `fields`: (counter, checksum) to try only (the config's); else every signal that could
    be one. Returns (spec, the checksum's share) or (a counter-only spec, 1.0), or
    (None, 0.0) when nothing holds."""
    options = dict(options or {})
    if fields is not None:
        counters: list[tuple[str, ...]] = [fields[0]] if fields[0] else [()]
        checksums = [fields[1]] if fields[1] else []
    else:
        found = counter_candidates(message, frames)
        counters = [(n,) for n, _ in found] or [()]
        checksums = _checksum_fields(message, frames, (n for n, _ in found))
    quick, sample = _sample(frames, QUICK_FRAMES), _sample(frames, SEARCH_FRAMES)
    schemes = list(dict.fromkeys([*prefer, *sorted(SCHEMES)]))
    for counter in counters:
        for checksum in checksums:
            if set(checksum) & set(counter):
                continue
            for scheme in schemes:
                hit = _try(scheme, counter, checksum, options, message, frames, quick, sample)
                if hit is not None:
                    return hit
    if counters[0]:
        modulus = dict(counter_candidates(message, frames)).get(counters[0][0])
        spec = ProtectionSpec(None, counters[0], (), modulus)
        return spec, 1.0
    return None, 0.0


def _try(
    scheme: str,
    counter: tuple[str, ...],
    checksum: tuple[str, ...],
    options: dict[str, Any],
    message: Any,
    frames: MessageFrames,
    quick: list[bytes],
    sample: list[bytes],
) -> tuple[ProtectionSpec, float] | None:
    allowed = SCHEME_OPTIONS.get(scheme, frozenset())
    opts = {k: v for k, v in options.items() if k in allowed}
    spec = ProtectionSpec(scheme, counter, checksum, None, 1, opts)
    if scheme in _E2E_P2 and "data_ids" not in opts and counter:
        ids = learn_data_ids(replace(spec, options={"data_ids": (0,)}), message, frames)
        if ids is None:
            return None
        spec = replace(spec, options={"data_ids": ids})
    try:
        protection = Protection(spec, message)
    except SchemeError:
        return None
    if checksum_share(protection, quick) < 0.9 or checksum_share(protection, sample) < HOLDS:
        return None
    share = checksum_share(protection, frames.payloads)
    return (spec, share) if share >= HOLDS else None
