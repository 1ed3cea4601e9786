"""One recording of a car's bus, every DBC message of it as columns (commissioning's input).

The daemon decodes only what the config maps, and drops a frame whose checksum, counter or
range fails; commissioning must see past both: a wrong scheme or a placeholder range drops
every frame, and the gear the config should read may sit in a message it does not map. So
here every frame on an ID of the DBC is kept (payload bytes), and every signal of its
message can be read as a column: raw integers and physical values (raw * scale + offset,
no range check), extracted with numpy from the payload read as one little- or big-endian
integer (the shift and mask of gradientd.can.bits.BitField).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from gradientd.can.bits import BitField
from gradientd.can.codec import frame_key
from gradientd.can.logs import Frame, LogStats, read_frames, time_ordered

MAX_FRAMES = 4_000_000  # frames kept per recording (a 30-min drive at 2000 frames/s)
CLASSIC_BYTES = 8  # columns are extracted from payloads of at most 8 bytes


@dataclass
class MessageFrames:
    """The frames of one DBC message: receive times, payloads, and columns on demand."""

    message: Any  # the cantools Message
    t_s: np.ndarray
    payloads: list[bytes]
    wrong_length: int = 0  # frames whose length is not the DBC's (kept out of the columns)
    _data: np.ndarray | None = field(default=None, repr=False)
    _raw: dict[str, np.ndarray] = field(default_factory=dict, repr=False)

    @property
    def name(self) -> str:
        return str(self.message.name)

    @property
    def n(self) -> int:
        return int(self.t_s.size)

    def cycle_s(self) -> float | None:
        """The median time between frames (None: fewer than 3 frames)."""
        if self.t_s.size < 3:
            return None
        dt = np.diff(self.t_s)
        dt = dt[dt > 0]
        return float(np.median(dt)) if dt.size else None

    def _ints(self) -> tuple[np.ndarray, np.ndarray]:
        """Each payload as one little-endian and one big-endian unsigned 64-bit integer."""
        if self._data is None:
            length = int(self.message.length)
            buf = np.zeros((self.n, CLASSIC_BYTES), dtype=np.uint8)
            if self.n and length:
                joined = b"".join(self.payloads)
                buf[:, :length] = np.frombuffer(joined, dtype=np.uint8).reshape(self.n, length)
            self._data = buf
        le = self._data.view("<u8").reshape(-1)
        be = self._data.view(">u8").reshape(-1).astype(np.uint64)
        return le.astype(np.uint64), be

    def raw(self, signal: str) -> np.ndarray:
        """The signal's raw values (two's complement decoded; floats as floats)."""
        if signal not in self._raw:
            sig = self.message.get_signal_by_name(signal)
            self._raw[signal] = _extract(BitField(sig, int(self.message.length)), *self._ints(),
                                         int(self.message.length))  # fmt: skip
        return self._raw[signal]

    def physical(self, signal: str) -> np.ndarray:
        """The signal's physical values, raw * scale + offset (no range check)."""
        sig = self.message.get_signal_by_name(signal)
        raw = self.raw(signal).astype(float)
        if sig.is_float:
            return raw
        return raw * float(sig.scale) + float(sig.offset)


def _extract(f: BitField, le: np.ndarray, be: np.ndarray, length: int) -> np.ndarray:
    if length > CLASSIC_BYTES:
        raise ValueError("columns are read from classic CAN payloads (8 bytes at most)")
    if f.big_endian:
        # BitField's shift is from the end of a `length`-byte integer; the padded 8-byte one
        # has (8 - length) more bytes below it
        x, shift = be, f.shift + 8 * (CLASSIC_BYTES - length)
    else:
        x, shift = le, f.shift
    raw = (x >> np.uint64(shift)) & np.uint64(f.mask)
    if f.is_float:
        if f.bits == 32:
            return raw.astype(np.uint32).view(np.float32).astype(float)
        return raw.view(np.float64).copy()
    if f.bits == 64:  # (as int64, an unsigned one with its top bit set would read negative)
        return raw.view(np.int64).copy() if f.signed else raw
    out = raw.astype(np.int64)
    if f.signed:
        out = np.where(out >> (f.bits - 1) & 1, out - (1 << f.bits), out)
    return out


@dataclass
class Recording:
    """Every frame of a recording on an ID the DBC defines, by message name."""

    paths: list[str]
    messages: dict[str, MessageFrames]
    stats: LogStats
    other_ids: Counter[int]  # frames on IDs the DBC does not define, by frame_key
    truncated: bool = False  # MAX_FRAMES reached: the rest of the recording was not read

    @property
    def span_s(self) -> float:
        starts = [m.t_s[0] for m in self.messages.values() if m.n]
        ends = [m.t_s[-1] for m in self.messages.values() if m.n]
        return float(max(ends) - min(starts)) if starts else 0.0

    def get(self, name: str) -> MessageFrames | None:
        m = self.messages.get(name)
        return m if m is not None and m.n else None


def from_frames(
    frames: Iterable[Frame], db: Any, paths: Sequence[str] = (), stats: LogStats | None = None,
    max_frames: int = MAX_FRAMES,
) -> Recording:  # fmt: skip
    """A Recording of the frames (in time order) on the DBC's IDs."""
    by_key = {frame_key(m.frame_id, bool(m.is_extended_frame)): m for m in db.messages}
    times: dict[str, list[float]] = {}
    payloads: dict[str, list[bytes]] = {}
    wrong: Counter[str] = Counter()
    other: Counter[int] = Counter()
    kept = 0
    truncated = False
    for t_s, frame_id, ext, data in frames:
        key = frame_key(frame_id, ext)
        message = by_key.get(key)
        if message is None:
            other[key] += 1
            continue
        if kept >= max_frames:
            truncated = True
            break
        if len(data) != message.length:
            wrong[message.name] += 1
            continue
        times.setdefault(message.name, []).append(t_s)
        payloads.setdefault(message.name, []).append(bytes(data))
        kept += 1
    messages = {}
    for m in db.messages:
        if m.name in times or m.name in wrong:
            messages[m.name] = MessageFrames(
                m,
                np.asarray(times.get(m.name, []), dtype=float),
                payloads.get(m.name, []),
                wrong[m.name],
            )
    return Recording(list(paths), messages, stats or LogStats(), other, truncated)


def read_recording(paths: Sequence[str | Path], db: Any, max_frames: int = MAX_FRAMES) -> Recording:
    """Read the logs (any format `gradientd replay` reads), in order, as one recording.

    Raises OSError when a log cannot be opened (the command's exit 66)."""
    stats = LogStats()
    wanted = frozenset(frame_key(m.frame_id, bool(m.is_extended_frame)) for m in db.messages)

    def frames() -> Iterable[Frame]:
        for path in paths:
            one = LogStats()
            yield from time_ordered(read_frames(path, None, one), 0.25, one)
            stats.merge(one)

    rec = from_frames(frames(), db, [str(p) for p in paths], stats, max_frames)
    rec.other_ids = Counter({k: n for k, n in rec.other_ids.items() if k not in wanted})
    return rec
