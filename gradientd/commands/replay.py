"""Replay recorded CAN logs through the estimator and write the gradient as CSV.

Reads candump logs (`candump -L`, and the default format with timestamps, -ta/-tz),
ASC, BLF and TRC (through python-can), .gz-compressed candump text too, decodes the
signals the config maps through its DBC, and runs the very streaming estimator the
daemon runs. Logs given together are one recording, in order; when time goes back by
more than a second between them the estimator starts afresh. Frames out of time order
by up to 0.25 s (merged captures, jittered time stamps) are put back in order.

Bad content never stops a replay: garbage lines, lines over 4,096 characters, time
stamps that are not times (nan, inf, 1e12), damaged BLF records, truncated files and
malformed frames are counted by reason (see --summary) and skipped; memory does not grow
with line length or with how far a .gz inflates. Logs with different time bases (one
relative, one epoch) are replayed as separate recordings, and over a gap in the log the
output frames stop after 1 s (--frames-out never runs away).

Output: CSV with t_s,grade_deg,valid,status,speed_mps,accel_measured_mps2,accel_flat_mps2,
one row per estimate; when the config maps an inclinometer also inclinometer_deg (raw)
and reference_deg, the paper's benchmark (inclinometer corrected by the acceleration,
gradientd.estimation.benchmark with its default gain and zero); last reason (why not VALID:
the plausibility check that failed) and source (where a VALID one came from:
FORCE_BALANCE, FUSED, KINEMATIC). --summary counts both.
Exit status: 0 done, 65 nothing could be decoded from the logs (no sample of any mapped
input: the wrong config or DBC, or not a CAN log), 66 a log cannot be read (missing,
a directory, FIFO or device), 78 config or DBC error.

Example:
  gradientd replay drive.log --out drive.csv --frames-out gradient.log --summary
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

from gradientd.commands.exits import EX_DATAERR, EX_NOINPUT
from gradientd.samples import SOURCE_NAMES, Estimate


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "logs",
        nargs="+",
        metavar="LOG",
        help="CAN log files: candump (-L or default format with timestamps, optionally "
        ".gz), .asc, .blf or .trc; several are replayed in order as one recording",
    )
    parser.add_argument(
        "--config",
        metavar="FILE",
        help="gradientd config (vehicle, estimator, can, signals); default: the bundled "
        "Jaguar XKR example on the bundled dbc/gradientd.dbc; gradientd:NAME.yaml names a "
        "bundled config",
    )
    parser.add_argument(
        "--out",
        metavar="CSV",
        help="write the estimates as CSV to this file ('-' for stdout); default: stdout "
        "when no other output (--frames-out, --plot, --summary) is asked for",
    )
    parser.add_argument(
        "--frames-out",
        metavar="LOG",
        type=Path,
        help="also write gradientd's output frames as a candump -L log, one every output "
        "period (can.output_period_s) in log time, as the daemon would send them",
    )
    parser.add_argument(
        "--plot",
        metavar="PNG",
        type=Path,
        help="draw the estimate (and the inclinometer and its benchmark, if the log has "
        "one) with speed and gear underneath, like the paper's figures (needs matplotlib: "
        "pip install 'gradientd[plot]')",
    )
    parser.add_argument(
        "--summary",
        action="store_true",
        help="print what was read, used and skipped (by reason) to stderr at the end",
    )
    parser.add_argument(
        "--integrity",
        choices=("strict", "lenient"),
        default="strict",
        help="strict (default, as the daemon): frames failing their counter or checksum are "
        "rejected; lenient: for hand-encoded logs (e.g. cantools leaves counters and "
        "checksums at 0), such frames are used and counted, and the summary says so",
    )
    parser.add_argument(
        "--progress",
        action="store_true",
        help="show progress on stderr even when it is not a terminal (it is shown on a "
        "terminal anyway)",
    )


class _CsvSink:
    """Writes one CSV row per estimate."""

    def __init__(self, stream: IO[str], with_inclinometer: bool) -> None:
        self.stream = stream
        self.with_inclinometer = with_inclinometer
        header = "t_s,grade_deg,valid,status,speed_mps,accel_measured_mps2,accel_flat_mps2"
        extra = ",inclinometer_deg,reference_deg" if with_inclinometer else ""
        # last, so that positional readers keep their columns: why not VALID (the check
        # that failed), where a VALID one came from, the input no longer trusted (#25)
        stream.write(header + extra + ",reason,source,suspect\n")
        self.rows = 0

    def __call__(self, est: Estimate, incl: float, gear: float, ref: float) -> None:
        row = (
            f"{est.t_s:.6f},{est.grade_deg:.4f},{int(est.valid)},{est.status.name},"
            f"{est.speed_mps:.4f},{est.accel_measured_mps2:.5f},{est.accel_flat_mps2:.5f}"
        )
        if self.with_inclinometer:
            row += f",{incl:.3f}" if incl == incl else ","
            row += f",{ref:.4f}" if ref == ref else ","
        source = SOURCE_NAMES.get(est.source, str(est.source)) if est.valid else ""
        suspect = est.suspect.value if est.suspect is not None else ""  # the config key
        row += f",{est.reason},{source},{suspect}\n"
        self.stream.write(row)
        self.rows += 1


class _Keep:
    """Keeps the columns a plot needs."""

    def __init__(self) -> None:
        self.t: list[float] = []
        self.grade: list[float] = []
        self.valid: list[bool] = []
        self.speed: list[float] = []
        self.incl: list[float] = []
        self.ref: list[float] = []
        self.gear: list[float] = []

    def __call__(self, est: Estimate, incl: float, gear: float, ref: float) -> None:
        self.t.append(est.t_s)
        self.grade.append(est.grade_deg if est.valid else math.nan)
        self.valid.append(est.valid)
        self.speed.append(est.speed_mps)
        self.incl.append(incl)
        self.ref.append(ref)
        self.gear.append(gear)


def plot(keep: _Keep, path: Path, title: str) -> None:
    """Estimate vs inclinometer over time, speed and gear underneath (matplotlib Agg)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    t = np.asarray(keep.t)
    t = t - t[0] if t.size else t
    fig, (ax1, ax2) = plt.subplots(
        2, 1, sharex=True, figsize=(10, 6), gridspec_kw={"height_ratios": [2, 1]}
    )
    incl = np.asarray(keep.incl)
    if np.isfinite(incl).any():
        ax1.plot(t, incl, lw=0.6, color="0.75", label="inclinometer (raw)")
    ref = np.asarray(keep.ref, dtype=float)
    if np.isfinite(ref).any():
        ax1.plot(t, ref, lw=0.9, color="tab:orange", label="benchmark (corrected inclinometer)")
    ax1.plot(t, keep.grade, lw=1.0, color="tab:blue", label="gradientd estimate (valid)")
    core = np.concatenate([np.asarray(keep.grade, dtype=float), ref])
    core = core[np.isfinite(core)]
    if core.size:  # scale to the estimate and benchmark, not the raw inclinometer's spikes
        lo, hi = np.percentile(core, [0.5, 99.5])
        ax1.set_ylim(lo - 1.5, hi + 1.5)
    ax1.set_ylabel("gradient (deg)")
    ax1.grid(True, alpha=0.3)
    ax1.legend(loc="upper right")
    ax1.set_title(title)
    ax2.plot(t, keep.speed, lw=0.8, color="tab:green", label="speed")
    ax2.set_ylabel("speed (m/s)")
    ax2.set_xlabel("time (s)")
    ax2.grid(True, alpha=0.3)
    ax3 = ax2.twinx()
    ax3.step(t, keep.gear, where="post", lw=0.8, color="tab:gray", label="gear")
    ax3.set_ylabel("gear")
    ax3.set_ylim(-0.5, 7.5)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def run(args: argparse.Namespace) -> int:
    from gradientd.config import default_config_path, load_config
    from gradientd.files import file_problem
    from gradientd.replay import Progress, candump_line, replay
    from gradientd.samples import Signal

    if args.plot:  # before any work, not after the whole replay (ops: one line, exit 69)
        from gradientd.commands._checks import require_matplotlib

        require_matplotlib()
    for log in args.logs:
        problem = file_problem(log)  # opens nothing: a FIFO or device cannot block it
        if problem is not None:
            what = "no such log file" if problem == "no such file" else problem
            print(f"gradientd: error: {log}: {what}", file=sys.stderr)
            return EX_NOINPUT
    from gradientd.commands._checks import config_path

    config = load_config(config_path(args.config, default_config_path()))

    sinks: list[Any] = []
    opened: list[IO[str]] = []
    out = args.out
    if out is None and not (args.frames_out or args.plot or args.summary):
        out = "-"
    csv_sink = None
    try:
        if out is not None:
            stream = sys.stdout if out == "-" else open(out, "w", encoding="utf-8", newline="")  # noqa: SIM115
            if stream is not sys.stdout:
                opened.append(stream)
            csv_sink = _CsvSink(stream, Signal.INCLINOMETER in config.signals.mapped)
            sinks.append(csv_sink)
        keep = _Keep() if args.plot else None
        if keep is not None:
            sinks.append(keep)
        on_frame: Callable[[float, bytes], None] | None = None
        if args.frames_out:
            frames = open(args.frames_out, "w", encoding="ascii", newline="\n")  # noqa: SIM115
            opened.append(frames)
            encoder_id = config.can.db.get_message_by_name(config.can.output_message)
            frame_id, ext = encoder_id.frame_id, bool(encoder_id.is_extended_frame)
            channel = config.can.channel

            def write_frame(t_s: float, payload: bytes) -> None:
                frames.write(candump_line(t_s, channel, frame_id, payload, ext))

            on_frame = write_frame

        def on_estimate(est: Estimate, incl: float, gear: float, ref: float) -> None:
            for sink in sinks:
                sink(est, incl, gear, ref)

        progress = Progress(sys.stderr) if (args.progress or sys.stderr.isatty()) else None
        try:
            summary = replay(
                args.logs,
                config,
                on_estimate=on_estimate if sinks else None,
                on_output_frame=on_frame,
                progress=progress,
                integrity=args.integrity,
            )
        except OSError as exc:
            print(f"gradientd: error: cannot read log: {exc}", file=sys.stderr)
            return EX_NOINPUT
    finally:
        for stream in opened:
            stream.close()
        if out == "-":
            sys.stdout.flush()
    if keep is not None:
        plot(keep, args.plot, ", ".join(Path(p).name for p in args.logs))
    if args.summary:
        print(summary.format(), file=sys.stderr)
    elif args.integrity == "lenient":
        failed = sum(summary.lenient_failures.values())
        print(
            f"gradientd: replay with --integrity lenient: counters and checksums not enforced "
            f"({failed} frames failed them and were used)",
            file=sys.stderr,
        )
    if summary.samples == 0:
        st = summary.log_stats
        print(
            f"gradientd: error: nothing could be decoded from {', '.join(args.logs)}: "
            f"{st.lines:,} lines read, {st.frames:,} frames, {st.passed:,} on the IDs "
            f"{Path(config.path).name} maps, {summary.frames_rejected:,} of them rejected "
            "(wrong config or DBC for this car, or not a CAN log? --summary says more)",
            file=sys.stderr,
        )
        return EX_DATAERR
    return 0
