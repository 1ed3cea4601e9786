"""The daemon's time base: the estimator's clock (CLOCK_REALTIME, like the kernel's frame
timestamps) read without a syscall per frame, and a faster one for the demo and tests."""

from __future__ import annotations

import time


class Clock:
    """The estimator's time base: CLOCK_REALTIME, like the kernel's frame timestamps.

    `at(mono)` turns a time.monotonic() reading into it without another clock read (the
    offset is re-read once a second by `resync`, which also reports clock steps).
    """

    scale = 1.0  # clock seconds per wall second

    def __init__(self) -> None:
        self.offset_s = time.time() - time.monotonic()

    def now(self) -> float:
        return time.time()

    def at(self, mono: float) -> float:
        return mono + self.offset_s

    def resync(self) -> float:
        """Re-read the offset to the monotonic clock; returns how far it moved (s)."""
        offset = time.time() - time.monotonic()
        step, self.offset_s = offset - self.offset_s, offset
        return step


class ScaledClock(Clock):
    """A clock that runs `scale` times faster than the wall, from `start_s` (demo, tests)."""

    def __init__(self, start_s: float, scale: float) -> None:
        self.scale = float(scale)
        self._start_s = start_s
        self._m0 = time.monotonic()

    def now(self) -> float:
        return self.at(time.monotonic())

    def at(self, mono: float) -> float:
        return self._start_s + (mono - self._m0) * self.scale

    def resync(self) -> float:
        return 0.0
