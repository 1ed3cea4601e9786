"""The daemon's life (Lifecycle): start, sd_notify and the watchdog, signals, shutdown.

Start (`run`, on the loop): the loop's exception handler; the signal handlers (SIGTERM,
SIGINT -> `_begin_stop`; SIGHUP -> Reloader._reload); the metrics server (cannot bind:
MetricsBindError, exit 71); the reload worker thread (now, while a thread can be had);
the bus (BusConnection._try_open; READY=1 once it is open, not at the first frame: a car
that is off sends nothing); the cycle timer; the periodic timers (clock step, watchdog,
STATUS=, learned-state save); gc.freeze(). Then it waits for the stop event.

Stop, in two steps. `_begin_stop` (a signal handler, or `stop()` from any thread, or a
fatal open) is the cut-off: from it on nothing is read or sent (the reader is removed;
the cycle, reconnect and reload timers cancelled) and the stop event is set, so `run`
goes on after the current callback (the receive callbacks are bounded: intake.py).
`_shutdown` (run's finally) then saves the learned state, sends STOPPING=1, cancels every
timer, lets the worker thread go (a reload still loading is not waited for; its answer is
dropped), removes the signal handlers, closes the bus and stops the metrics server. A
ConfigError met on the way (an interface python-can cannot load) is raised from `run`
after that (exit 78).

The watchdog pings only while the pipeline makes progress (`_progress_seq` moves: the
estimator took a sample, or a cycle ran); a stalled pipeline gets no pings and systemd
restarts it. What the estimator learned (mass, offsets) is kept across restarts
(gradientd.service.state): restored at construction, saved periodically and at the end.
"""

from __future__ import annotations

import asyncio
import contextlib
import gc
import logging
import signal
import time
from collections.abc import Callable

from gradientd.service.base import DaemonBase
from gradientd.service.metrics_http import MetricsServer
from gradientd.service.state import StateStore
from gradientd.service.worker import WorkerUnavailable

log = logging.getLogger("gradientd")


class MetricsBindError(OSError):
    """The /metrics endpoint could not be bound (address in use, not permitted...)."""


class Lifecycle(DaemonBase):
    """The Daemon's start, stop and systemd conversation (see the module docstring)."""

    async def run(self) -> int:
        """Serve until SIGTERM/SIGINT (or `stop()`); returns the exit status (0).

        Raises ConfigError if the configured interface cannot be used at all (exit 78)."""
        self._loop = asyncio.get_running_loop()
        self._stop = asyncio.Event()
        self._loop.set_exception_handler(self._on_loop_exception)
        if self._install_signals:
            self._loop.add_signal_handler(signal.SIGTERM, self._begin_stop, "SIGTERM")
            self._loop.add_signal_handler(signal.SIGINT, self._begin_stop, "SIGINT")
            self._loop.add_signal_handler(signal.SIGHUP, self._reload)
        try:
            self._start_metrics()
            try:  # now, while threads can be started: a reload then needs none (TasksMax)
                self._worker.start()
            except WorkerUnavailable as exc:
                log.warning("no reload thread yet (%s); SIGHUP will try again", exc)
            if self.config.daemon.listen_only:
                log.info("listen-only: estimating and serving metrics, never transmitting")
            self._try_open(first=True)
            self._arm_tick(time.monotonic())
            self._every(1.0, self._check_clock_step)
            self._start_watchdog()
            self._every(self.config.daemon.status_interval_s, self._report_status)
            self._every(self.config.state.save_interval_s, self._save_learned)
            # Everything built so far (DBC, config, code) lives as long as the daemon: take
            # it out of the cyclic GC so full collections stay short (latency tail).
            gc.freeze()
            await self._stop.wait()
        finally:
            self._shutdown()
        if self._fatal is not None:
            raise self._fatal
        return 0

    def stop(self) -> None:
        """Ask the daemon to end (thread-safe)."""
        if self._loop is not None and self._stop is not None:
            with contextlib.suppress(RuntimeError):  # the loop is already closed
                self._loop.call_soon_threadsafe(self._begin_stop)

    def _begin_stop(self, why: str = "stop requested") -> None:
        """SIGTERM/SIGINT, on the loop: from here on nothing is read or sent, and the loop
        ends after this iteration (the receive callbacks are bounded, so under any flood
        this runs within one of them; a stuck reload is a daemon thread: not waited for)."""
        if self._stopping:
            return
        self._stopping = True
        log.info("%s: stopping, nothing is sent from now on (%d frames sent)", why,
                 self.frames_out)  # fmt: skip
        if self._fd is not None and self._loop is not None:
            with contextlib.suppress(Exception):
                self._loop.remove_reader(self._fd)
            self._fd = None
        for handle in (self._tick_handle, self._reconnect_handle, self._reload_timer):
            if handle is not None:
                handle.cancel()
        if self._stop is not None:
            self._stop.set()

    def _shutdown(self) -> None:
        self._stopping = True
        self._save_learned()
        self.notifier.stopping("stopping")
        log.info("stopping: %d frames in, %d frames out", self.frames_in, self.frames_out)
        for handle in [*self._timers, self._tick_handle, self._reconnect_handle]:
            if handle is not None:
                handle.cancel()
        if self._reload_timer is not None:
            self._reload_timer.cancel()
        self._worker.stop()
        self._timers.clear()
        if self._install_signals and self._loop is not None:
            for sig in (signal.SIGTERM, signal.SIGINT, signal.SIGHUP):
                self._loop.remove_signal_handler(sig)
        self._close_bus()
        if self._server is not None:
            self._server.stop()
            self._server = None

    def _on_loop_exception(self, loop: asyncio.AbstractEventLoop, context: dict) -> None:
        exc = context.get("exception")
        self.metrics.pipeline_errors.labels("loop").inc()
        self._limit(
            "loop",
            logging.ERROR,
            "unexpected error: %s: %s",
            type(exc).__name__ if exc else "error",
            exc or context.get("message"),
        )

    def _every(self, period_s: float, fn: Callable[[], None]) -> None:
        loop = self._loop
        assert loop is not None

        def run() -> None:
            try:
                fn()
            finally:
                self._timers.remove(handle_box[0])
                handle_box[0] = loop.call_later(period_s, run)
                self._timers.append(handle_box[0])

        handle_box = [loop.call_later(period_s, run)]
        self._timers.append(handle_box[0])

    # -- sd_notify: READY=1, STATUS=, the watchdog ----------------------------------------
    def _become_ready(self) -> None:
        """READY=1: the config is loaded and the bus open; traffic may come later (a car
        that is off), so `systemctl start` does not wait for it."""
        self._ready = True
        self.metrics.ready.set(1)
        c = self.config
        log.info("ready: bus %s open, waiting for traffic", c.can.channel)
        self.notifier.ready(f"{c.can.channel} open, waiting for traffic")

    def _first_traffic(self) -> None:
        self._traffic = True
        c = self.config
        log.info("first frame decoded on %s", c.can.channel)
        self.notifier.status(f"running on {c.can.channel}")

    def _start_watchdog(self) -> None:
        period = self.notifier.watchdog_period_s
        if period is None or not self.config.daemon.watchdog:
            return
        stall = self.config.daemon.stall_timeout_s or 2.0 * period
        log.info("watchdog: ping every %.2f s while the pipeline makes progress", period)

        def ping() -> None:
            now = time.monotonic()
            if self._progress_seq != self._seen_seq:
                self._seen_seq = self._progress_seq
                self._progress_mono = now
            idle = now - self._progress_mono
            if idle <= stall:
                self.notifier.watchdog()
            else:
                self._limit(
                    "stall",
                    logging.ERROR,
                    "pipeline stalled for %.1f s: watchdog pings withheld",
                    idle,
                )

        self.notifier.watchdog()
        self._every(period, ping)

    def _report_status(self) -> None:
        channel = self.config.can.channel
        if self.bus is None and self._link_problem is not None:
            self.notifier.status(f"waiting for {channel}: {self._link_problem}")
            return
        if self.bus is not None and not self._traffic:
            self.notifier.status(f"{channel} open, waiting for traffic")
            return
        est = self.last_output
        link = "up" if self.bus is not None else "down"
        grade = f"{est.grade_deg:+.2f} deg" if est is not None and est.valid else "invalid"
        status = est.status.name if est is not None else "no output yet"
        sent = "listen-only" if self.config.daemon.listen_only else f"{self.frames_out} out"
        self.notifier.status(
            f"{channel} {link}, gradient {grade} ({status}), {self.frames_in} frames in, {sent}"
        )

    # -- the metrics server ---------------------------------------------------------------
    def _start_metrics(self) -> None:
        m = self.config.metrics
        if not m.enabled:
            self.metrics_port = None
            return
        server = MetricsServer(self.metrics.registry, m.address, m.port)
        try:
            server.start()
        except OSError as exc:  # e.g. the port is in use: ends the start (exit 71)
            raise MetricsBindError(exc.errno, f"{m.address}:{m.port}: {exc.strerror}") from exc
        self._server = server
        self.metrics_port = server.port
        log.info("metrics on %s", server.url)

    @property
    def metrics_url(self) -> str | None:
        return self._server.url if self._server is not None else None

    # -- learned state (gradientd.service.state) ------------------------------------------
    def _restore_learned(self) -> StateStore | None:
        """The store of the learned state, restored into the estimator; None if not kept."""
        c = self.config
        store = StateStore(c.state, c.vehicle, c.estimator.method)
        if store.path is None or not store.learns(self.pipe.estimator):
            if store.learns(self.pipe.estimator):
                log.info("learned state not kept: no state.file and no $STATE_DIRECTORY")
            return None
        store.on_dropped = self.metrics.state_rejected.labels("dropped").inc
        store.restore(self.pipe.estimator, time.time())
        if store.set_aside:
            self.metrics.state_rejected.labels("set_aside").inc(store.set_aside)
        if store.ignored:
            self.metrics.state_rejected.labels("ignored").inc(store.ignored)
        return store

    def _save_learned(self) -> None:
        if self._learned is not None:
            self._learned.save(self.pipe.estimator, time.time())
