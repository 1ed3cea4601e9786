#!/usr/bin/env python3
"""Replay throughput: gradientd's replay pipeline vs python-can's LogReader alone, same file.

Simulates a drive (default: the 30-minute `long_mixed` scenario), writes it as a
`candump -L` log with unrelated background traffic (default 4,000 frames/s, a loaded
500 kbit/s bus, so most frames are on IDs gradientd does not use), then times, on one
core, in this order:
  1. python-can's `can.LogReader` iterating over the file (the baseline: reading only);
  2. gradientd's `replay()` (read, decode, run the streaming estimator: everything but
     writing the CSV).
Prints frames/s for both and the ratio. Issue #7 asks for >= 100,000 frames/s and at
least 1.5x the baseline.

  .venv/bin/python scripts/bench_replay.py [--duration-s 1800] [--background-fps 4000]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="long_mixed", help="simulator scenario")
    parser.add_argument("--seed", type=int, default=0, help="simulator seed")
    parser.add_argument("--duration-s", type=float, default=None, help="drive length (s)")
    parser.add_argument(
        "--background-fps",
        type=float,
        default=4000.0,
        help="unrelated frames per second mixed into the log",
    )
    parser.add_argument("--log", type=Path, help="write/keep the log here (default: a temp file)")
    parser.add_argument("--reuse", action="store_true", help="reuse --log if it exists")
    args = parser.parse_args()

    import can

    from gradientd.can.logs import BackgroundTraffic, write_drive_log
    from gradientd.config import load_config
    from gradientd.replay import replay

    config = load_config(Path(__file__).resolve().parents[1] / "configs" / "jaguar-xkr.yaml")
    tmp = tempfile.TemporaryDirectory()
    log = args.log or Path(tmp.name) / "bench.log"
    if not (args.reuse and log.exists()):
        from gradientd.sim import build_drive

        t0 = time.perf_counter()
        drive = build_drive(args.scenario, args.seed, duration_s=args.duration_s)
        t1 = time.perf_counter()
        n = write_drive_log(
            drive, config.can.db, log, background=BackgroundTraffic(args.background_fps)
        )
        t2 = time.perf_counter()
        print(
            f"simulated {drive.duration_s:.0f} s in {t1 - t0:.1f} s; wrote {n:,} frames "
            f"({log.stat().st_size / 1e6:.0f} MB) in {t2 - t1:.1f} s"
        )

    # CPU time of this process (one core), and wall time, which other load inflates
    c0, t0 = time.process_time(), time.perf_counter()
    frames = sum(1 for _ in can.LogReader(str(log)))
    base_cpu, base_wall = time.process_time() - c0, time.perf_counter() - t0
    print(
        f"python-can LogReader alone: {frames:,} frames in {base_cpu:.2f} s CPU "
        f"({base_wall:.2f} s wall) = {frames / base_cpu:,.0f} frames/s"
    )

    c0 = time.process_time()
    summary = replay([log], config)
    ours_cpu = time.process_time() - c0
    n = summary.log_stats.frames
    print(
        f"gradientd replay (read + decode + estimate): {n:,} frames in {ours_cpu:.2f} s CPU "
        f"({summary.elapsed_s:.2f} s wall) = {n / ours_cpu:,.0f} frames/s; "
        f"{summary.samples:,} samples, {summary.estimates:,} estimates"
    )
    print(
        f"ratio to LogReader alone (CPU): {base_cpu / ours_cpu * n / frames:.2f}x "
        "(issue #7: >= 100,000 frames/s and >= 1.5x)"
    )
    tmp.cleanup()
    return 0


if __name__ == "__main__":
    sys.exit(main())
