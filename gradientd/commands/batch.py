"""Replay many drives (a fleet's logs) in parallel: one Parquet file per drive, a fleet summary.

Each drive (one or more consecutive log files) runs through the very pipeline of
`gradientd replay` (same decoder, streaming estimator and summary), in a local process
pool (--jobs N, the default) or on Dask distributed (--scheduler ADDRESS for a cluster of
machines, --scheduler alone for a LocalCluster). Outputs in --out DIR:

  drives/<id>.parquet   one row per estimate: t_s, grade_deg, valid, status, status_code,
                        reason, grade_std_deg (sigma), speed_mps, gear, the two
                        accelerations, mass_kg; inclinometer_deg and reference_deg when the
                        config maps an inclinometer; latitude_deg, longitude_deg,
                        altitude_m, gnss_fix, gnss_age_s when it maps a GNSS position
  drives/<id>.json      the drive's record (written last: the drive is done)
  fleet_summary.parquet, fleet_summary.csv
                        per drive: state (ok / empty / failed), issues, duration,
                        distance, coverage (valid share at or above the speed gate), valid
                        share, frames rejected and log lines skipped by reason, learned
                        mass, benchmark error (when an inclinometer is mapped), attempts,
                        worker, time, peak RSS

Drives come from directories (searched recursively; --group file: each log a drive,
--group dir: each folder of logs a drive), globs, and manifests (.yaml or .csv listing
each drive's logs in order, and per drive an optional config; see gradientd.fleet.drives).

A drive that fails is reported and the rest go on; a re-run skips every drive whose
output is complete and whose logs and config are unchanged (--force redoes them), so a
killed run is resumed by running it again. Progress (drives, frames/s, ETA) on stderr.

Exit status: 0 every drive done, 65 some drives failed (listed; run again to retry
them), 64 a bad argument, 66 an input does not exist, 69 the Dask scheduler cannot be
reached (within --connect-timeout) or Dask is not installed, 71 no worker pool could be
started, 73 --out cannot be created or written, 74 an I/O error while writing it, 75
another batch is writing into --out (one batch per folder: a lock file there), 78 config
error; stopped by SIGTERM, SIGINT or SIGHUP: 128 + the signal's number, the workers
killed with it (the drives done are kept: the same command again does the rest). Every
error is one line.

Examples:
  gradientd batch recordings/ --out fleet/ --jobs 2
  gradientd batch manifest.yaml --out fleet/ --scheduler tcp://10.0.0.5:8786
  gradientd batch 'logs/**/*.log' --out fleet/ --scheduler      # a Dask LocalCluster
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from gradientd.commands.exits import (
    EX_CANTCREAT,
    EX_DATAERR,
    EX_IOERR,
    EX_NOINPUT,
    EX_OSERR,
    EX_TEMPFAIL,
    EX_UNAVAILABLE,
    UsageError,
)

STOP_SIGNALS = (signal.SIGTERM, signal.SIGHUP)  # SIGINT raises KeyboardInterrupt already


class Stopped(BaseException):
    """The batch got a stop signal: unwinds like KeyboardInterrupt, through the engines'
    cleanup (they kill their workers), to one line and exit 128 + the signal."""

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = signum


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "inputs",
        nargs="+",
        metavar="INPUT",
        help="a directory of logs, a glob (quote it), a manifest (.yaml/.csv) or a log file",
    )
    parser.add_argument("--out", metavar="DIR", type=Path, required=True, help="output folder")
    parser.add_argument(
        "--config",
        metavar="FILE",
        help="config for drives whose manifest entry names none (default: the bundled "
        "Jaguar XKR example on the bundled dbc/gradientd.dbc; gradientd:NAME.yaml names a "
        "bundled config)",
    )
    parser.add_argument(
        "--group",
        choices=("file", "dir"),
        default="file",
        help="in directories and globs: each log file is a drive (file, the default), or "
        "each folder of log files is one drive, its files in name order (dir)",
    )
    parser.add_argument(
        "--jobs",
        "-j",
        type=int,
        metavar="N",
        default=None,
        help="worker processes (local pool, or a Dask LocalCluster's workers); default: "
        "the CPUs this process may use",
    )
    parser.add_argument(
        "--scheduler",
        nargs="?",
        const="local",
        metavar="ADDRESS",
        help="run on Dask distributed: the scheduler's address (tcp://host:8786), or no "
        "address for a LocalCluster of --jobs workers",
    )
    parser.add_argument(
        "--connect-timeout",
        type=float,
        default=10.0,
        metavar="S",
        help="give up on a --scheduler ADDRESS that does not answer within S s (default 10)",
    )
    parser.add_argument(
        "--max-attempts",
        type=int,
        default=3,
        metavar="N",
        help="a drive whose worker dies this many times is reported failed (default 3)",
    )
    parser.add_argument(
        "--force", action="store_true", help="redo every drive, also those already done"
    )
    parser.add_argument(
        "--progress",
        action="store_true",
        help="show progress on stderr even when it is not a terminal",
    )
    parser.add_argument(
        "--quiet", action="store_true", help="no progress and no report, only errors"
    )


def _say(the_plan: Any, engine: Any) -> None:
    print(f"batch: {len(the_plan.todo)} drive(s) to run on {engine.describe()}", file=sys.stderr)


@contextmanager
def _stop_signals() -> Iterator[None]:
    """SIGTERM and SIGHUP raise Stopped in the main thread while the batch runs."""

    def stop(signum: int, frame: object) -> None:
        raise Stopped(signum)

    old = {sig: signal.signal(sig, stop) for sig in STOP_SIGNALS}
    try:
        yield
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)


def _error(message: object) -> None:
    print(f"gradientd batch: error: {message}", file=sys.stderr)


def run(args: argparse.Namespace) -> int:
    from gradientd.commands._checks import config_path, require
    from gradientd.config import default_config_path, load_config
    from gradientd.files import describe
    from gradientd.fleet.batch import OutInUse, OutUnusable, locked
    from gradientd.fleet.drives import DriveSpecError, discover
    from gradientd.fleet.engines import EngineError

    jobs = args.jobs or len(os.sched_getaffinity(0))
    if jobs < 1 or args.max_attempts < 1 or not args.connect_timeout > 0:
        raise UsageError("--jobs and --max-attempts must be >= 1, --connect-timeout > 0")
    require("pyarrow", "batch")  # before any work: one line, exit 69
    if args.scheduler is not None:
        require("distributed", "--scheduler")
    default_config = str(config_path(args.config, default_config_path()))
    if args.config is not None:
        load_config(default_config)  # a bad --config: one line, exit 78, not one per drive
    try:
        drives = discover(args.inputs, args.group)
    except DriveSpecError as exc:
        print(f"gradientd: error: {exc}", file=sys.stderr)
        return EX_NOINPUT if exc.missing else EX_DATAERR
    done: list[Any] = []
    total = [0]
    try:
        with _stop_signals(), locked(args.out):
            return _run(args, drives, default_config, jobs, done, total)
    except OutInUse as exc:
        _error(exc)
        return EX_TEMPFAIL
    except OutUnusable as exc:
        _error(exc)
        return EX_CANTCREAT
    except EngineError as exc:
        _error(exc)
        return EX_UNAVAILABLE if args.scheduler is not None else EX_OSERR
    except ModuleNotFoundError as exc:
        _error(f"{exc.name} is not installed: pip install 'gradientd[fleet]'")
        return EX_UNAVAILABLE
    except OSError as exc:
        where = f"{exc.filename}: " if exc.filename else ""
        _error(f"{where}{describe(exc)}")
        return EX_IOERR
    except (Stopped, KeyboardInterrupt) as exc:
        signum = exc.signum if isinstance(exc, Stopped) else signal.SIGINT
        name = signal.Signals(signum).name
        print(
            f"gradientd batch: stopped by {name}, its workers with it: {len(done)} of "
            f"{total[0]} drive(s) done in this run and kept; the same command again does "
            "the rest",
            file=sys.stderr,
        )
        return 128 + signum


def _run(
    args: argparse.Namespace,
    drives: Any,
    default_config: str,
    jobs: int,
    done: list[Any],
    total: list[int],
) -> int:
    from gradientd.fleet.batch import RunProgress, finish, plan, report, run_batch
    from gradientd.fleet.engines import DaskEngine, LocalPool

    the_plan = plan(drives, args.out, default_config, force=args.force)
    total[0] = len(the_plan.todo)
    show = not args.quiet and (args.progress or sys.stderr.isatty())
    progress = RunProgress(the_plan.todo, sys.stderr) if show and the_plan.todo else None
    engine: Any
    if args.scheduler is not None:
        address = None if args.scheduler == "local" else args.scheduler
        engine = DaskEngine(address, jobs, args.max_attempts, timeout_s=args.connect_timeout)
    else:
        engine = LocalPool(jobs, args.max_attempts)
    try:
        with engine:
            if not args.quiet:
                _say(the_plan, engine)
            for rec in run_batch(the_plan, engine, progress):
                done.append(rec)
    finally:
        if progress is not None:
            progress.close()  # ends a terminal's progress line
    everything = finish(the_plan, done)
    if not args.quiet:
        report(everything, len(the_plan.done))
        print(f"fleet summary: {args.out / 'fleet_summary.parquet'} (and .csv)", file=sys.stderr)
    return EX_DATAERR if any(r.state == "failed" for r in everything) else 0
