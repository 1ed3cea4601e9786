"""A lossy, noisy bus and a spoofer, on a drive's `candump -L` log (issue #28's sweep).

Faults, each frame hit independently with probability `rate` (one seeded generator):

  loss        the frame never arrives (any mapped message)
  bit_error   one random bit of its payload flipped, on messages with a checksum only (a
              flipped bit elsewhere goes unseen by any receiver: CAN's own CRC is what
              catches those on a real bus)
  bad_time    its log line's time stamp is (inf) or (nan), as a broken logger writes it
              (the reader skips the line: a lost frame)

Forged frames (`forge`): episodes of a second sender on the messages that carry the
vehicle speed and the engine torque, where they have a counter: valid counters and
checksums (the config's own scheme), forged values (speed x 1.5 + 10, torque x 2 + 100
in DBC units), one of three kinds in turn: its own counter at twice the rate, the real
counter + 1 just after each real frame (a spoofer that reads the bus), the counter the
real sender just sent (replayed frames). Every forged frame gets its own time stamp, so
a decoded sample with that time and one of that message's signals is a forged value used.
"""

from __future__ import annotations

import math
import random
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

from gradientd.can.codec import MessagePacker, id_label
from gradientd.can.encode import protections
from gradientd.samples import Sample, Signal

KINDS = ("loss", "bit_error", "bad_time")
SPOOF_MODES = ("own_2x", "follow", "replay")
EPISODE_S = 2.0  # a spoofer's episode
EPISODE_EVERY_S = 15.0  # one every 15 s of the drive, the first 10 s in
FIRST_EPISODE_S = 10.0
PHASES = {"own_2x": (0.3, 0.7), "follow": (0.4,), "replay": (0.2,)}  # of the real cycle
TARGETS = (Signal.VEHICLE_SPEED, Signal.ENGINE_TORQUE)


@dataclass
class FaultStats:
    mapped_frames: int = 0  # frames of mapped messages in the log
    hit: int = 0  # frames the fault hit
    forged: int = 0  # forged frames inserted
    forged_times: dict[str, set[float]] = field(default_factory=dict)  # message -> times


def _parse(line: str) -> tuple[float, str, str, str] | None:
    """(time, channel, ID text, payload hex) of a `candump -L` line."""
    try:
        stamp, channel, frame = line.split()
        ident, data = frame.split("#", 1)
        return float(stamp[1:-1]), channel, ident, data
    except ValueError:
        return None


def _mapped_ids(config: Any) -> dict[str, str]:
    """ID text as candump writes it -> message name, for the mapped messages."""
    db = config.can.db
    out = {}
    for name in config.signals.messages:
        m = db.get_message_by_name(name)
        out[id_label(m.frame_id, bool(m.is_extended_frame))[2:]] = name
    return out


def with_checksum(config: Any) -> set[str]:
    """The mapped messages whose frames carry a checksum the config checks."""
    return {n for n, spec in config.can.protections.items() if spec.scheme is not None}


def apply_faults(
    lines: Sequence[str], config: Any, kind: str, rate: float, seed: int
) -> tuple[list[str], FaultStats]:
    """The log's lines with `kind` applied to each mapped frame with probability `rate`."""
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {', '.join(KINDS)}")
    rng = random.Random(seed)
    ids = _mapped_ids(config)
    checked = with_checksum(config)
    stats = FaultStats()
    out = []
    for line in lines:
        parsed = _parse(line)
        name = ids.get(parsed[2]) if parsed is not None else None
        if parsed is None or name is None:
            out.append(line)
            continue
        stats.mapped_frames += 1
        if kind == "bit_error" and name not in checked:
            out.append(line)
            continue
        if rng.random() >= rate:
            out.append(line)
            continue
        stats.hit += 1
        t, channel, ident, data = parsed
        if kind == "loss":
            continue
        if kind == "bad_time":
            out.append(f"({rng.choice(['inf', 'nan'])}) {channel} {ident}#{data}\n")
            continue
        payload = bytearray.fromhex(data)
        bit = rng.randrange(8 * len(payload))
        payload[bit // 8] ^= 1 << (bit % 8)
        out.append(f"({t:.6f}) {channel} {ident}#{payload.hex().upper()}\n")
    return out, stats


def targets(config: Any) -> list[str]:
    """The messages forged: those carrying the speed or the torque whose counter the
    config checks (one it declares unprotected is used as it comes, by its choice)."""
    prots = protections(config)
    out = []
    for name, mm in config.signals.messages.items():
        prot = prots.get(name)
        carried = {s.signal for s in mm.sources}
        checked = name in config.can.protections
        if checked and prot is not None and prot.counter is not None and carried & set(TARGETS):
            out.append(name)
    return out


def _forged_values(packer: MessagePacker, data: bytes, mm: Any) -> dict[str, float]:
    le, be = int.from_bytes(data, "little"), int.from_bytes(data, "big")
    codecs = packer.codecs
    values = {n: c.physical(c.field.extract(le, be)) for n, c in codecs.items()}
    for src in mm.sources:
        for name in src.dbc_signals:
            if src.signal is Signal.VEHICLE_SPEED:
                values[name] = values[name] * 1.5 + 10.0
            elif src.signal is Signal.ENGINE_TORQUE:
                values[name] = values[name] * 2.0 + 100.0
    return values


def forge(
    lines: Sequence[str], config: Any, seed: int, stats: FaultStats | None = None
) -> tuple[list[str], FaultStats]:
    """The log's lines with spoofer episodes inserted (see the module doc)."""
    rng = random.Random(seed)
    stats = stats if stats is not None else FaultStats()
    db = config.can.db
    prots = protections(config)
    ids = _mapped_ids(config)
    wanted = set(targets(config))
    frames = [(i, p) for i, line in enumerate(lines) if (p := _parse(line)) is not None]
    t0 = frames[0][1][0] if frames else 0.0
    by_name: dict[str, list[tuple[float, str, str, str]]] = {}
    for _, p in frames:
        name = ids.get(p[2])
        if name in wanted:
            by_name.setdefault(name, []).append(p)
    extra: list[tuple[float, str]] = []
    for name, real in sorted(by_name.items()):
        message = db.get_message_by_name(name)
        prot = prots[name]
        assert prot is not None and prot.counter is not None
        packer = MessagePacker(message, None)
        mm = config.signals.messages[name]
        own = rng.randrange(prot.modulus)
        times = stats.forged_times.setdefault(name, set())
        for k, (t, channel, ident, data) in enumerate(real[:-1]):
            rel = t - t0 - FIRST_EPISODE_S
            if rel < 0.0 or rel % EPISODE_EVERY_S >= EPISODE_S:
                continue
            mode = SPOOF_MODES[int(rel // EPISODE_EVERY_S) % len(SPOOF_MODES)]
            cycle = real[k + 1][0] - t
            payload = bytes.fromhex(data)
            counter = prot.counter_of(payload)
            base = packer.pack(_forged_values(packer, payload, mm))
            for phase in PHASES[mode]:
                if mode == "own_2x":
                    own = (own + prot.step) % prot.modulus
                    c = own
                elif mode == "follow":
                    c = (counter + prot.step) % prot.modulus
                else:
                    c = counter
                forged = prot.fill(base, c)
                tf = round(t + phase * cycle, 6)
                if tf in times:
                    continue
                times.add(tf)
                extra.append((tf, f"({tf:.6f}) {channel} {ident}#{forged.hex().upper()}\n"))
                stats.forged += 1
    merged = [(p[0], line) for line in lines if (p := _parse(line)) is not None]
    merged += extra
    merged.sort(key=lambda x: x[0])
    return [line for _, line in merged], stats


def forged_used(samples: Iterable[Sample], config: Any, stats: FaultStats) -> int:
    """Decoded samples that came from a forged frame: its time stamp, its message's signal."""
    signals = {
        name: {s.signal for s in config.signals.messages[name].sources}
        for name in stats.forged_times
    }
    n = 0
    for s in samples:
        for name, times in stats.forged_times.items():
            if s.t_s in times and s.signal in signals[name] and not math.isnan(s.value):
                n += 1
    return n
