"""`python -m gradientd` with the daemon's receive path timed from inside (diagnosis).

Used by `bench_live.py --probe FILE`. Inside user-mode-linux the kernel accounts CPU
time by 10 ms timer ticks, so /proc's utime+stime of a process that runs ~0.5 ms every
20 ms is a sampling guess; this times every call of the daemon's receive callbacks (the
doorbell's, or the bus socket's without one) and the cycle timer with perf_counter, split
into reading the socket and the rest (decode, estimator, output frame), and every GC
pause, and writes them to $GRADIENTD_PROBE_OUT as JSON when the daemon exits.

The probe's own clock reads cost ~4 syscalls per callback (~0.1 ms inside UML): it slows
a little what it measures.
"""

from __future__ import annotations

import atexit
import gc
import json
import os
import runpy
import sys
import time

import gradientd.service.daemon as daemon

try:
    import gradientd.can.socket_reader as socket_reader
except ImportError:  # a daemon from before the readers had their own module
    socket_reader = None

perf = time.perf_counter
calls: list[tuple[str, float, float, float, int, int]] = []  # name, wall t, s, read s, frames, gcs
gc_pauses: list[tuple[float, int, float]] = []  # wall t, generation, s
_read = [0.0, 0]  # seconds reading, frames read, since the callback began
_gc_start = [0.0]


def _on_gc(phase: str, info: dict) -> None:
    if phase == "start":
        _gc_start[0] = perf()
    else:
        gc_pauses.append((time.time(), info["generation"], perf() - _gc_start[0]))


def _timed_read(original):
    def read(self, max_frames):
        t0 = perf()
        out = original(self, max_frames)
        _read[0] += perf() - t0
        _read[1] += len(out)
        return out

    return read


_depth = [0]  # _on_bell and _tick call _on_readable: only the outermost call is recorded


def _timed_callback(name, original):
    def callback(self):
        if _depth[0]:
            return original(self)
        _depth[0] += 1
        _read[0], _read[1] = 0.0, 0
        n_gc = len(gc_pauses)
        t0 = perf()
        try:
            return original(self)
        finally:
            _depth[0] -= 1
            calls.append(
                (name, time.time(), perf() - t0, _read[0], _read[1], len(gc_pauses) - n_gc)
            )

    return callback


def _dump() -> None:
    path = os.environ.get("GRADIENTD_PROBE_OUT")
    if path:
        with open(path, "w") as f:
            json.dump({"calls": calls, "gc": gc_pauses}, f)


def main() -> None:
    readers = [getattr(daemon, "_SocketcanReader", None)]
    if socket_reader is not None:
        readers += [socket_reader.MmsgReader, socket_reader.SocketcanReader]
    for cls in filter(None, readers):
        cls.read = _timed_read(cls.__dict__["read"])
    for name in ("_on_bell", "_on_readable", "_tick", "_prepump"):
        original = getattr(daemon.Daemon, name, None)
        if original is not None:
            setattr(daemon.Daemon, name, _timed_callback(name, original))
    gc.callbacks.append(_on_gc)
    atexit.register(_dump)
    sys.argv = ["gradientd", *sys.argv[1:]]
    runpy.run_module("gradientd", run_name="__main__", alter_sys=True)


if __name__ == "__main__":
    main()
