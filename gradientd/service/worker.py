"""One long-lived worker thread for the daemon's blocking jobs (SIGHUP reloads, and the
one-shot commissioning of a config's first drive: gradientd.commissioning.live).

A reload reads the config and the DBC and builds a pipeline: 0.1-1 s of work that must
not stall the event loop, so it runs on a thread. Two things went wrong with a thread
pool: under a task limit (systemd's TasksMax) no new thread could be started, the
failure latched the reload state and no reload was ever applied again; and a job that
blocked for ever (a DBC path that was a FIFO) kept the pool busy, so every later reload
waited behind it and interpreter exit joined it (SIGTERM no longer ended the process).

Here the thread is started once, early (while threads can be started), and reused for
every job, so a reload needs no new thread. The caller times a job out and `abandon()`s
a stuck one: its thread is a daemon thread, forgotten (it never delays exit), and the
next job gets a fresh thread. At most `max_abandoned` stuck threads are tolerated; past
that `submit` refuses instead of piling up threads.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Callable
from typing import Any

Done = Callable[[Any, BaseException | None], None]

_STOP = object()


class WorkerUnavailable(RuntimeError):
    """No worker thread could be had (none can be started, or too many are stuck)."""


class Worker:
    """Runs `submit`ted jobs one at a time, in order, on one reusable daemon thread."""

    def __init__(self, name: str, max_abandoned: int = 2) -> None:
        self.name = name
        self.max_abandoned = max_abandoned
        self._jobs: queue.SimpleQueue | None = None
        self._thread: threading.Thread | None = None
        self._abandoned: list[threading.Thread] = []
        self._running: set[int] = set()  # idents of the threads running a job now

    @property
    def busy(self) -> bool:
        """A job is running (on the current thread, or on an abandoned one): exiting must
        not wait for it (gradientd.commands.run ends the process without it)."""
        return bool(self._running) or self.stuck > 0

    @property
    def stuck(self) -> int:
        """Abandoned threads that are still running their job."""
        self._abandoned = [t for t in self._abandoned if t.is_alive()]
        return len(self._abandoned)

    def start(self) -> None:
        """Start the thread now if there is none (raises WorkerUnavailable if it cannot)."""
        if self._thread is not None and self._thread.is_alive():
            return
        if self.stuck >= self.max_abandoned:
            raise WorkerUnavailable(f"{self.stuck} earlier jobs are still stuck")
        jobs: queue.SimpleQueue = queue.SimpleQueue()
        thread = threading.Thread(
            target=self._main, args=(jobs, self._running), name=self.name, daemon=True
        )
        try:
            thread.start()
        except RuntimeError as exc:  # "can't start new thread": a task limit
            raise WorkerUnavailable(f"cannot start a thread: {exc}") from exc
        self._jobs, self._thread = jobs, thread

    def submit(self, job: Callable[[], Any], done: Done) -> None:
        """Queue `job`; `done(result, exception)` is then called on the worker thread."""
        self.start()
        assert self._jobs is not None
        self._jobs.put((job, done))

    def abandon(self) -> None:
        """The running job is stuck: leave its thread to it, start afresh next time."""
        if self._thread is not None and self._jobs is not None:
            self._jobs.put(_STOP)  # it ends after the stuck job, if that ever returns
            self._abandoned.append(self._thread)
        self._thread = self._jobs = None

    def stop(self) -> None:
        """Let the thread end after its current job (never waits for it)."""
        if self._jobs is not None:
            self._jobs.put(_STOP)
        self._thread = self._jobs = None

    @staticmethod
    def _main(jobs: queue.SimpleQueue, running: set[int]) -> None:
        me = threading.get_ident()
        while True:
            item = jobs.get()
            if item is _STOP:
                return
            job, done = item
            running.add(me)
            try:
                result = job()
            except Exception as exc:  # handed to the caller, who decides
                running.discard(me)
                done(None, exc)
            else:
                running.discard(me)
                done(result, None)
