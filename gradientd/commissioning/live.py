"""The daemon's commissioning from live traffic: the same findings as `check-config --log`,
logged once, after the first `daemon.commissioning_after_s` of driving.

The daemon keeps the frames it receives (the kernel passes only the mapped messages, so
what needs the others, a stuck gear's substitute, is left to check-config on a full
recording) until the car has driven that long (speed above MOVING_MPS, from its own
estimates) or MAX_FRAMES are kept; then the checks run once, on the reload worker thread
(a second or two of numpy: never on the event loop), and each finding is one log line.
The frames are dropped after it: memory is bounded and nothing is kept for later.
"""

from __future__ import annotations

import logging
import time
from array import array
from collections.abc import Callable
from pathlib import Path
from typing import Any

from gradientd.commissioning.motion import MIN_DRIVING_S
from gradientd.commissioning.recording import from_frames

log = logging.getLogger("gradientd")

MOVING_MPS = 3.0
MAX_FRAMES = 150_000  # at most ~3.5 MB held (FrameBuffer), ~5 s of checks on the worker thread
MAX_STEP_S = 1.0  # a longer gap between two estimates is no driving time
_EXTENDED = 1 << 31


class FrameBuffer:
    """Frames kept compactly while the daemon waits for enough driving: ~22 bytes a classic
    frame in flat arrays, where a tuple of Python objects takes ~170 (the soak's RSS bound:
    tests/hil/test_faults_soak.py)."""

    __slots__ = ("_data", "_ids", "_lens", "_t")

    def __init__(self) -> None:
        self._t = array("d")
        self._ids = array("I")  # frame id, bit 31 the extended flag
        self._lens = array("B")
        self._data = bytearray()

    def append(self, frame: tuple[float, int, bool, bytes]) -> None:
        t_s, fid, ext, data = frame
        self._t.append(t_s)
        self._ids.append(fid | _EXTENDED if ext else fid)
        self._lens.append(len(data))
        self._data += data

    def __len__(self) -> int:
        return len(self._t)

    def frames(self) -> list[tuple[float, int, bool, bytes]]:
        """The frames as (t_s, frame_id, is_extended, data), in the order kept."""
        out = []
        pos = 0
        data = bytes(self._data)
        for t_s, key, n in zip(self._t, self._ids, self._lens, strict=True):
            out.append((t_s, key & ~_EXTENDED, bool(key & _EXTENDED), data[pos : pos + n]))
            pos += n
        return out


def live_commissioning(config: Any) -> LiveCommissioning | None:
    """The config's one-shot check (None: `daemon.commissioning_after_s` is 0)."""
    after_s = float(getattr(config.daemon, "commissioning_after_s", 0.0) or 0.0)
    return LiveCommissioning(config, after_s) if after_s > 0 else None


class LiveCommissioning:
    """One config's one-shot check of its first drive (see the module docstring)."""

    def __init__(self, config: Any, after_s: float, max_frames: int = MAX_FRAMES) -> None:
        self.config = config
        # the physics checks need MIN_DRIVING_S of it (counted from the frames' speed)
        self.after_s = max(after_s, MIN_DRIVING_S + 5.0)
        self.max_frames = max_frames
        self.frames = FrameBuffer()
        self.driven_s = 0.0
        self._last_t = -1.0
        self.started = False  # the check was handed to the worker (or ran)
        self.lines: list[str] = []  # what it logged (for tests and STATUS)

    @property
    def keep(self) -> Callable[[tuple[float, int, bool, bytes]], None] | None:
        """The per-frame hook while frames are still wanted (None after)."""
        return None if self.started else self.frames.append

    def moving(self, t_s: float, speed_mps: float) -> bool:
        """One estimate's time and speed; True when the check is due now."""
        if self.started:
            return False
        if speed_mps > MOVING_MPS and 0.0 < t_s - self._last_t < MAX_STEP_S:
            self.driven_s += t_s - self._last_t
        self._last_t = t_s
        return self.driven_s >= self.after_s or len(self.frames) >= self.max_frames

    def take(self) -> list[tuple[float, int, bool, bytes]]:
        """The frames kept, handed over once (nothing is kept after)."""
        self.started = True
        frames, self.frames = self.frames, FrameBuffer()
        return frames.frames()

    def run(self, frames: list[tuple[float, int, bool, bytes]]) -> list[str]:
        """The checks on the frames (blocking: the worker thread's job); logs each line."""
        from gradientd.commissioning import check_recording

        started = time.monotonic()
        config = self.config
        try:
            text = Path(config.path).read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError):
            text = ""  # which keys the user wrote is unknown: the checks assume none
        frames.sort(key=lambda f: f[0])
        recording = from_frames(frames, config.can.db, ["live traffic"])
        findings, _ = check_recording(config, text, recording)
        lines = [
            f"commissioning: {len(findings.faults)} findings on the first {self.driven_s:.0f} s "
            f"of driving ({len(frames)} frames of the mapped messages, checked in "
            f"{time.monotonic() - started:.1f} s); `gradientd check-config {config.path} --log "
            "RECORDING --write-config OUT` writes the fixes"
        ]
        if not findings.faults:
            partly = any(n.check == "physics" for n in findings.notes)
            why = "; too little driving for the physics checks" if partly else ""
            lines[0] = (f"commissioning: no finding on the first {self.driven_s:.0f} s of "
                        f"driving ({len(frames)} frames of the mapped messages{why})")  # fmt: skip
        log.log(logging.WARNING if findings.faults else logging.INFO, "%s", lines[0])
        for f in findings.faults:
            lines.append(f"commissioning: {f.line()}")
            log.warning("%s", lines[-1])
        for n in findings.notes:
            lines.append(f"commissioning: {n.line()}")
            log.info("%s", lines[-1])
        self.lines = lines
        return lines
