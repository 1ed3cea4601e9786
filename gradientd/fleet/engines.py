"""Where the drives run: a local process pool (default) or Dask distributed.

Both take `DriveJob`s and yield one `DriveRecord` per drive as drives finish, in any
order; neither schedules anything itself:

- `LocalPool(jobs)`: `concurrent.futures.ProcessPoolExecutor` (forkserver workers with
  gradientd preloaded), at most `jobs` drives in flight. A worker that dies (killed,
  out of memory), or the forkserver (its workers die with it), breaks a
  ProcessPoolExecutor and every drive in flight with it: those drives are run again,
  one at a time on a fresh pool (and forkserver), so that a drive that kills its worker
  is known; one that does so `max_attempts` times is reported failed and the rest go
  on. The workers and the forkserver end with the batch however it ends
  (gradientd.fleet.lifeline); a batch interrupted (SIGTERM, SIGINT) kills its workers.
- `DaskEngine(address)`: a `distributed.Client` on a running scheduler
  (`dask scheduler` + `dask worker` on each machine), or on a `LocalCluster` of `jobs`
  single-threaded worker processes when no address is given. Dask's scheduler places,
  balances and reschedules the drives; a task whose worker dies is rerun elsewhere up
  to `distributed.scheduler.allowed-failures` times (set to `max_attempts - 1` on a
  LocalCluster), then reported failed (KilledWorker). Workers need gradientd installed
  and the logs, configs and output folder at the same paths (a shared file system).
"""

from __future__ import annotations

import collections
import concurrent.futures as cf
import contextlib
import logging
import multiprocessing
import os
import sys
from collections.abc import Iterator, Sequence
from multiprocessing import forkserver
from typing import Any

from gradientd.fleet.lifeline import worker_init
from gradientd.fleet.records import DriveRecord
from gradientd.fleet.worker import DriveJob, failed_record, run_drive, write_record

DEFAULT_MAX_ATTEMPTS = 3
POOL_STARTS = 3  # fresh pools in a row that break before any drive is done: give up
_QUIET_TRACKER = "ignore::UserWarning:multiprocessing.resource_tracker"
CONNECT_TIMEOUT_S = 10.0  # a Dask scheduler that does not answer within this is unreachable


class EngineError(RuntimeError):
    """The engine cannot run drives at all (no worker pool, no scheduler): one line."""


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0][:300] if text else type(exc).__name__


def _quiet_tracker() -> None:
    """multiprocessing's resource tracker (started with the first queue) cleans up the
    semaphores of workers killed with the batch; its warning that it did is noise."""
    if _QUIET_TRACKER not in sys.warnoptions:
        sys.warnoptions.append(_QUIET_TRACKER)


def _warm() -> int:
    return 0


class LocalPool:
    """A ProcessPoolExecutor of `jobs` workers (see the module doc)."""

    def __init__(self, jobs: int, max_attempts: int = DEFAULT_MAX_ATTEMPTS) -> None:
        if jobs < 1:
            raise ValueError("jobs must be >= 1")
        self.jobs = jobs
        self.max_attempts = max_attempts
        self.workers_lost = 0
        self._pool: cf.ProcessPoolExecutor | None = None

    def describe(self) -> str:
        return f"local process pool, {self.jobs} worker(s)"

    def __enter__(self) -> LocalPool:
        """Start the workers now (the forkserver imports gradientd once), not at the first
        drive: a run's time is then the drives' time, as with a cluster started before."""
        self._pool = self._executor(self.jobs)
        cf.wait([self._pool.submit(_warm) for _ in range(self.jobs)])
        return self

    def __exit__(self, exc_type: object, *exc: object) -> None:
        if self._pool is not None:
            if exc_type is None:
                self._pool.shutdown(wait=True, cancel_futures=True)
            else:
                self.kill(self._pool)
            self._pool = None

    def _executor(self, workers: int) -> cf.ProcessPoolExecutor:
        _quiet_tracker()
        ctx = multiprocessing.get_context("forkserver")
        # workers fork from a server that has gradientd, numpy, cantools, pyarrow imported,
        # and that dies with this process (gradientd.fleet.lifeline)
        ctx.set_forkserver_preload(["gradientd.fleet.forkserver_preload"])
        try:
            # from this (the main) thread: the forkserver's parent-death signal follows the
            # thread that started it; and a forkserver that was killed is started afresh
            forkserver.ensure_running()
        except OSError as exc:
            raise EngineError(f"cannot start the worker pool's forkserver: {exc}") from None
        return cf.ProcessPoolExecutor(
            max_workers=workers,
            mp_context=ctx,
            initializer=worker_init,
            initargs=(os.getpid(),),
        )

    @staticmethod
    def kill(executor: cf.ProcessPoolExecutor) -> None:
        """End the pool now: its workers killed, drives in flight abandoned (their
        temporary files are cleaned by the next run of that drive)."""
        for proc in list((getattr(executor, "_processes", None) or {}).values()):
            with contextlib.suppress(Exception):
                proc.kill()
        executor.shutdown(wait=False, cancel_futures=True)

    def run(self, jobs: Sequence[DriveJob]) -> Iterator[DriveRecord]:
        pending = collections.deque(jobs)
        suspects: collections.deque[DriveJob] = collections.deque()  # in flight at a break
        strikes: collections.Counter[str] = collections.Counter()
        executor, self._pool = self._pool, None  # a pool started by __enter__, if any
        inflight: dict[cf.Future[DriveRecord], DriveJob] = {}
        starts = 0  # pools started in a row with no drive reported in between
        finished = False
        try:
            while pending or suspects or inflight:
                if executor is None:
                    starts += 1
                    if starts > POOL_STARTS:
                        raise EngineError(
                            f"the worker pool broke {POOL_STARTS} times in a row with no drive "
                            "done (its workers or forkserver killed?)"
                        )
                    executor = self._executor(self.jobs)
                source = suspects if suspects else pending
                job = None  # the one being submitted when no worker could be started
                try:
                    # suspects alone, so that a worker's death is this drive's
                    while source and len(inflight) < (1 if source is suspects else self.jobs):
                        job = source.popleft()
                        inflight[executor.submit(run_drive, job)] = job
                except (OSError, EOFError, cf.process.BrokenProcessPool):
                    # no worker could be started (the forkserver was killed): the job was
                    # never run; those in flight go as after a broken pool
                    if job is not None:
                        source.appendleft(job)
                    suspects.extend(inflight.values())
                    inflight.clear()
                    self.kill(executor)
                    executor = None
                    self.workers_lost += 1
                    continue
                done, _ = cf.wait(inflight, return_when=cf.FIRST_COMPLETED)
                broken: list[DriveJob] = []
                alone = len(inflight) == 1
                for fut in done:
                    job = inflight.pop(fut)
                    try:
                        rec = fut.result()
                    except cf.process.BrokenProcessPool:
                        broken.append(job)
                        continue
                    except Exception as exc:
                        rec = failed_record(job, f"{type(exc).__name__}: {exc}")
                        write_record(job.out_dir, rec)
                    starts = 0
                    yield rec
                if not broken:
                    continue
                # the pool is broken: every other future fails the same way
                broken += list(inflight.values())
                inflight.clear()
                self.kill(executor)
                executor = None
                self.workers_lost += 1
                if alone:
                    job = broken[0]
                    strikes[job.spec.drive_id] += 1
                    if strikes[job.spec.drive_id] >= self.max_attempts:
                        n = strikes[job.spec.drive_id]
                        rec = failed_record(job, f"worker died {n} time(s) on this drive", n)
                        write_record(job.out_dir, rec)
                        starts = 0  # the pool works; this drive kills it
                        yield rec
                        continue
                    suspects.appendleft(job)
                else:
                    suspects.extend(broken)
            finished = True
        finally:
            if executor is not None:
                if finished:
                    executor.shutdown(wait=True, cancel_futures=True)
                else:  # interrupted (SIGTERM, Ctrl-C), or the consumer stopped early
                    self.kill(executor)


class DaskEngine:
    """Dask distributed: a scheduler at `address`, or a LocalCluster (see the module doc)."""

    def __init__(
        self,
        address: str | None,
        jobs: int = 2,
        max_attempts: int = DEFAULT_MAX_ATTEMPTS,
        dashboard: bool = False,
        timeout_s: float = CONNECT_TIMEOUT_S,
    ) -> None:
        self.address = address
        self.jobs = jobs
        self.max_attempts = max_attempts
        self.dashboard = dashboard
        self.timeout_s = timeout_s
        self.cluster: Any = None
        self.client: Any = None

    def describe(self) -> str:
        if self.client is None:
            return "dask (not connected)"
        n = len(self.client.scheduler_info().get("workers", {}))
        where = self.address or "LocalCluster"
        return f"dask distributed at {where}, {n} worker(s)"

    def __enter__(self) -> DaskEngine:
        import dask.config
        from distributed import Client, LocalCluster

        _quiet_tracker()
        if self.address:
            try:
                self.client = Client(self.address, timeout=self.timeout_s)
            except (ValueError, TypeError) as exc:
                raise EngineError(f"--scheduler {self.address}: {_first_line(exc)}") from None
            except Exception as exc:  # unreachable, or something else answers on the port
                raise EngineError(
                    f"cannot reach a Dask scheduler at {self.address} within "
                    f"{self.timeout_s:g} s ({_first_line(exc)}): is `dask scheduler` "
                    "running there?"
                ) from None
        else:
            with dask.config.set({"distributed.scheduler.allowed-failures": self.max_attempts - 1}):
                self.cluster = LocalCluster(
                    n_workers=self.jobs,
                    threads_per_worker=1,  # the pipeline is pure Python: one drive per process
                    processes=True,
                    # None: no dashboard (distributed's documented value; its hint says str)
                    dashboard_address=":0" if self.dashboard else None,  # pyright: ignore[reportArgumentType]
                    silence_logs=logging.ERROR,
                )
            self.client = Client(self.cluster)
        return self

    def __exit__(self, exc_type: object, *exc: object) -> None:
        if exc_type is not None and self.cluster is not None:
            # interrupted: a LocalCluster's worker processes are ours, terminated now rather
            # than retired with their drives (a graceful close took 4 s, 0.04 s so)
            for nanny in list(getattr(self.cluster, "workers", {}).values()):
                with contextlib.suppress(Exception):
                    nanny.process.process.terminate()
        timeout = 1.0 if exc_type is not None else None
        if self.client is not None:
            with contextlib.suppress(Exception):
                self.client.close(timeout=timeout)
        if self.cluster is not None:
            with contextlib.suppress(Exception):
                self.cluster.close(timeout=timeout)
        self.client = self.cluster = None

    def run(self, jobs: Sequence[DriveJob]) -> Iterator[DriveRecord]:
        from distributed import as_completed
        from distributed.scheduler import KilledWorker

        if self.client is None:
            raise RuntimeError("use DaskEngine as a context manager")
        futures = {}
        for job in jobs:
            key = f"gradientd-drive-{job.spec.drive_id}-{job.fingerprint}"
            futures[self.client.submit(run_drive, job, key=key, pure=False)] = job
        for fut in as_completed(list(futures)):
            job = futures.pop(fut)
            try:
                rec = fut.result()
            except KilledWorker:
                rec = failed_record(
                    job, f"worker died {self.max_attempts} time(s) on this drive", self.max_attempts
                )
                write_record(job.out_dir, rec)
            except Exception as exc:
                rec = failed_record(job, f"{type(exc).__name__}: {exc}".splitlines()[0])
                write_record(job.out_dir, rec)
            fut.release()
            yield rec
