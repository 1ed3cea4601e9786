"""A batch run: drives in, one Parquet file and one record per drive out, a fleet summary.

    plan(drives, out_dir, default_config)  -> which drives to run, which are already done
    run_batch(plan, engine, progress)      -> records as drives finish
    finish(plan, records)                  -> fleet_summary.parquet/.csv over every drive

Idempotent and resumable: a drive is done when `drives/<id>.json` exists, says ok or
empty, and carries the fingerprint of the drive's logs and config as they are now; a
re-run skips it. Every file is written through a temporary name and renamed, the record
last, so a run killed at any moment leaves only complete outputs under real names.

One batch at a time per output folder (`locked`): a second one would take the first's
temporary files for a killed run's and its drives in flight for lost workers.
"""

from __future__ import annotations

import contextlib
import datetime as dt
import fcntl
import os
import socket
import sys
import time
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from gradientd import __version__
from gradientd.fleet.drives import DriveSpec, file_digest, fingerprint, total_bytes
from gradientd.fleet.records import DriveRecord, format_report, read_record, write_summary
from gradientd.fleet.worker import DriveJob, parquet_path, record_path


@dataclass
class Plan:
    """The drives of a batch: to run, and already done (with their records)."""

    out_dir: Path
    todo: list[DriveJob] = field(default_factory=list)
    done: list[DriveRecord] = field(default_factory=list)
    order: list[str] = field(default_factory=list)  # every drive id, input order


LOCK_NAME = ".gradientd-batch.lock"  # in the output folder; holds the holder's pid


class OutInUse(Exception):
    """Another batch is writing into the output folder (one line: who, since when)."""


class OutUnusable(Exception):
    """The output folder cannot be created or its lock file written (one line)."""


@contextlib.contextmanager
def locked(out_dir: str | Path) -> Iterator[Path]:
    """Hold the output folder for this batch (an flock on OUT/.gradientd-batch.lock, let go
    when the process ends, however it ends); OutInUse if another batch holds it,
    OutUnusable if the folder or the lock file cannot be made."""
    out = Path(out_dir)
    path = out / LOCK_NAME
    try:
        out.mkdir(parents=True, exist_ok=True)
        fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
    except OSError as exc:
        raise OutUnusable(f"--out {out}: {exc.strerror or exc}") from None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 200, 0).decode("utf-8", "replace").strip() or "unknown"
            raise OutInUse(
                f"{out} is in use by another gradientd batch ({holder}): wait for it to "
                "end, or give another --out"
            ) from None
        stamp = dt.datetime.now(dt.UTC).isoformat(timespec="seconds")
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"pid {os.getpid()} on {socket.gethostname()} since {stamp}\n".encode(), 0)
        yield path
    finally:
        os.close(fd)


def config_digest(config_path: str) -> str:
    """What of a config a drive's output depends on: the file and the DBCs it loads."""
    from gradientd.fleet.worker import _config

    config = _config(config_path)  # also validates it here, before any worker starts
    can = config.can
    named = (can.dbc_path, *([can.output_dbc_path] if can.output_dbc_path else []))
    dbc_files = dict.fromkeys((*named, *can.dbc_files, *can.output_dbc_files))
    # every DBC file read, includes too (a generator script's output is no file: skipped)
    parts = [file_digest(config_path), *(file_digest(p) for p in dbc_files if p.is_file())]
    return "-".join(p[:16] for p in parts)


def plan(
    drives: Sequence[DriveSpec], out_dir: str | Path, default_config: str, force: bool = False
) -> Plan:
    """Split the drives into those to run and those whose output is up to date."""
    out = Path(out_dir)
    result = Plan(out)
    digests: dict[str, str] = {}
    for spec in drives:
        config_path = str(Path(spec.config or default_config))
        if config_path not in digests:
            digests[config_path] = config_digest(config_path)
        fp = fingerprint(spec, digests[config_path], __version__)
        result.order.append(spec.drive_id)
        rec = None if force else read_record(record_path(out, spec.drive_id))
        if (
            rec is not None
            and rec.done
            and rec.fingerprint == fp
            and (rec.state == "empty" or parquet_path(out, spec.drive_id).is_file())
        ):
            result.done.append(rec)
            continue
        result.todo.append(DriveJob(spec, str(out), config_path, fp, total_bytes(spec)))
    return result


def _hms(seconds: float) -> str:
    s = max(round(seconds), 0)
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}"


class RunProgress:
    """One line for the whole run: drives done of total, failures, frames/s, ETA.

    The ETA is the remaining log bytes over the rate at which bytes have been done (drives
    differ in length by orders of magnitude; bytes are the work). At most one line per
    `interval_s`; `\\r`-updated on a terminal, one line each in a log file.
    """

    def __init__(self, jobs: Sequence[DriveJob], stream: IO[str], interval_s: float = 1.0):
        self.stream = stream
        self.total = len(jobs)
        self.total_bytes = sum(j.log_bytes for j in jobs)
        self.interval_s = interval_s
        self.done = self.failed = 0
        self.frames = 0
        self.bytes = 0
        self.start = time.monotonic()
        self._next = self.start
        isatty = getattr(stream, "isatty", None)
        self._end = "\r" if isatty is not None and isatty() else "\n"

    def update(self, rec: DriveRecord) -> None:
        self.done += 1
        self.failed += rec.state == "failed"
        self.frames += rec.frames
        self.bytes += rec.log_bytes
        self.show(self.done == self.total)

    def line(self) -> str:
        elapsed = max(time.monotonic() - self.start, 1e-9)
        rate = self.frames / elapsed
        eta = "-"
        if self.done == self.total:
            eta = _hms(0.0)
        elif self.bytes:
            eta = _hms((self.total_bytes - self.bytes) * elapsed / self.bytes)
        return (
            f"batch: {self.done}/{self.total} drives ({self.failed} failed), "
            f"{self.frames:,} frames, {rate:,.0f} frames/s, elapsed {elapsed:.1f} s, ETA {eta}"
        )

    def restart(self) -> None:
        """Start the clock (when the engine is up: a cluster's start-up is not drive work)."""
        self.start = time.monotonic()
        self._next = self.start

    def show(self, force: bool = False) -> None:
        now = time.monotonic()
        if not force and now < self._next:
            return
        self._next = now + self.interval_s
        self.stream.write(self.line() + self._end)
        self.stream.flush()

    def close(self) -> None:
        if self._end == "\r":
            self.stream.write("\n")
        self.stream.flush()


def run_batch(
    the_plan: Plan, engine: Any, progress: RunProgress | None = None
) -> Iterator[DriveRecord]:
    """Run the plan's drives on the engine; yields each record as its drive finishes (the
    caller closes `progress`)."""
    if not the_plan.todo:
        return
    if progress is not None:
        progress.restart()
    for rec in engine.run(the_plan.todo):
        if progress is not None:
            progress.update(rec)
        yield rec


def finish(the_plan: Plan, records: Iterable[DriveRecord]) -> list[DriveRecord]:
    """The fleet summary over every drive of the plan (this run's and those skipped), in
    input order; returns the records."""
    by_id = {r.drive: r for r in the_plan.done}
    by_id.update({r.drive: r for r in records})
    ordered = [by_id[d] for d in the_plan.order if d in by_id]
    the_plan.out_dir.mkdir(parents=True, exist_ok=True)
    write_summary(ordered, the_plan.out_dir)
    return ordered


def report(records: Sequence[DriveRecord], skipped: int, stream: IO[str] | None = None) -> None:
    print(format_report(records, skipped), file=stream or sys.stderr)
