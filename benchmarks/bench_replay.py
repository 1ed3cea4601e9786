"""Replay throughput (log frames/s) of a long simulated drive with background traffic.

The log: a seeded simulated drive (default: the 30-minute `long_mixed` scenario) written
as `candump -L` through the project's DBC, with unrelated periodic traffic on IDs
gradientd does not use (default 4,000 frames/s, a loaded 500 kbit/s bus), so most lines
are frames the replay must skip. Measured in this run, pinned to one CPU:

  baseline   python-can's `can.LogReader` alone iterating the same file (no decoding)
  reader     gradientd.can.logs.read_frames: the prefiltered candump reader alone
  replay     gradientd.replay.replay: read, decode, streaming estimator, counters
  cli        `python -m gradientd replay LOG --out CSV --frames-out LOG` end to end
             (process start, config load, CSV rows and output frames written)

Each figure is log frames (all IDs) per second of wall time, with its ratio to the
baseline. Targets (issue #7): replay >= 100,000 frames/s and >= 1.5 x LogReader.

    .venv/bin/python benchmarks/bench_replay.py [--duration 1800] [--background-fps 4000]
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import OUT, REPO, drive_log, gradientd_command, load_default_config, machine, report

TARGET_FPS = 100_000.0
TARGET_RATIO = 1.5


class Timer:
    """Wall and CPU time (this process) of a block."""

    def __enter__(self) -> Timer:
        self.wall0, self.cpu0 = time.perf_counter(), time.process_time()
        return self

    def __exit__(self, *exc: object) -> None:
        self.wall = time.perf_counter() - self.wall0
        self.cpu = time.process_time() - self.cpu0


def bench_logreader(path: Path) -> tuple[int, Timer]:
    import can

    n = 0
    with Timer() as t:
        for _msg in can.LogReader(str(path)):
            n += 1
    return n, t


def bench_reader(path: Path, config) -> tuple[int, int, Timer]:
    from gradientd.can.codec import FrameDecoder
    from gradientd.can.logs import LogStats, read_frames

    keys = FrameDecoder(config.can.db, config.signals, can_settings=config.can).keys
    stats = LogStats()
    with Timer() as t:
        for _frame in read_frames(path, keys, stats):
            pass
    return stats.frames, stats.passed, t


def bench_replay(path: Path, config):
    from gradientd.replay import replay

    with Timer() as t:
        summary = replay([path], config)
    return summary, t


def bench_cli(path: Path, out_dir: Path) -> tuple[float, float, int]:
    csv = out_dir / "bench_replay.csv"
    frames_out = out_dir / "bench_replay.out.log"
    argv = [*gradientd_command(), "replay", str(path)]
    argv += ["--out", str(csv), "--frames-out", str(frames_out)]
    env = dict(os.environ, PYTHONPATH=str(REPO))
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run(argv, cwd=REPO, env=env, check=True, stdin=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    with open(csv) as f:
        rows = sum(1 for _ in f) - 1
    return wall, cpu, rows


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--scenario", default="long_mixed", help="simulator scenario (long_mixed)")
    p.add_argument("--duration", type=float, default=1800.0, help="drive length, s (1800)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--background-fps", type=float, default=4000.0, help="unrelated frames/s")
    p.add_argument("--cpu", type=int, default=-1, help="pin to this CPU (default: not pinned)")
    p.add_argument("--no-cli", action="store_true", help="skip the end-to-end CLI run")
    p.add_argument("--out-dir", type=Path, default=OUT, help="where logs are generated")
    args = p.parse_args(argv)

    if args.cpu >= 0 and hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {args.cpu})
    config = load_default_config()
    path, n_frames = drive_log(
        args.scenario, args.duration, args.seed, args.background_fps, args.out_dir, config
    )
    size_mb = path.stat().st_size / 1e6
    print(f"# bench_replay: {machine()}")
    pinned = f"pinned to CPU {args.cpu}" if args.cpu >= 0 else "single-threaded"
    print(f"# log {path.name}: {n_frames:,} frames, {size_mb:.0f} MB, one core ({pinned})")

    def line(n: int, t: Timer, extra: str = "") -> str:
        return (
            f"{n / t.wall:10,.0f} frames/s wall, {n / t.cpu:10,.0f} per CPU-s  "
            f"({n:,} frames in {t.wall:.2f} s, CPU {t.cpu:.2f} s{extra})"
        )

    n_lr, t_lr = bench_logreader(path)
    base_wall, base_cpu = n_lr / t_lr.wall, n_lr / t_lr.cpu
    n_rd, n_pass, t_rd = bench_reader(path, config)
    summary, t_rp = bench_replay(path, config)
    n_rp = summary.log_stats.frames

    def ratio(n: int, t: Timer) -> str:
        return f"  {n / t.wall / base_wall:.2f}x wall, {n / t.cpu / base_cpu:.2f}x CPU"

    rows = [
        ("baseline can.LogReader", line(n_lr, t_lr) + "  1.00x"),
        (
            "gradientd read_frames",
            line(n_rd, t_rd, f", {n_pass:,} on mapped IDs") + ratio(n_rd, t_rd),
        ),
        (
            "gradientd replay()",
            line(n_rp, t_rp, f", {summary.samples:,} samples, {summary.estimates:,} estimates")
            + ratio(n_rp, t_rp),
        ),
    ]
    # (frames/s, baseline frames/s, CPU share the process got) per gradientd path and clock
    cpu_figs = [(n_rp / t_rp.cpu, base_cpu)]
    wall_figs = [(n_rp / t_rp.wall, base_wall)]
    shares = [t_lr.cpu / t_lr.wall, t_rp.cpu / t_rp.wall]
    if not args.no_cli:
        wall, cpu, csv_rows = bench_cli(path, args.out_dir)
        t_cli = Timer()
        t_cli.wall, t_cli.cpu = wall, cpu
        rows.append(
            (
                "gradientd replay (CLI)",
                line(n_frames, t_cli, f", {csv_rows:,} CSV rows, with process start")
                + ratio(n_frames, t_cli),
            )
        )
        cpu_figs.append((n_frames / cpu, base_cpu))
        wall_figs.append((n_frames / wall, base_wall))
        shares.append(cpu / wall)
    report(rows)
    for label, figs in (("per CPU-second (one core)", cpu_figs), ("wall clock", wall_figs)):
        worst = min(f for f, _ in figs)
        worst_ratio = min(f / b for f, b in figs)
        ok = worst >= TARGET_FPS and worst_ratio >= TARGET_RATIO
        print(
            f"target >= {TARGET_FPS:,.0f} frames/s and >= {TARGET_RATIO:.1f}x LogReader, "
            f"{label}: {'PASS' if ok else 'FAIL'} (slowest gradientd path {worst:,.0f} "
            f"frames/s, lowest ratio {worst_ratio:.2f}x)"
        )
    print(
        f"(the timed processes got {min(shares):.0%}-{max(shares):.0%} of a core on average: "
        "below 100 % other load on this machine took the rest, and the wall figures are low "
        "by that much)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
