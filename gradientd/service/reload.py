"""Config reload on SIGHUP (Reloader): loaded on the worker thread, swapped in on the loop.

    SIGHUP or reload()  ->  _reload (loop)  ->  load_config + build_pipeline (worker thread)
        ->  _reload_done (loop, by call_soon_threadsafe)  ->  _apply, or _refuse_reload

Frames keep flowing while the new config and DBC are read and built. The state
(DaemonBase._init_state, "reload.py"): `_reloading` while a reload is in flight (one at a
time: a SIGHUP meanwhile sets `_reload_again`, and one more load follows); `_reload_gen`
numbers them, so the answer of an abandoned reload is told apart and ignored;
`_reload_timer` abandons a reload still loading after `daemon.reload_timeout_s` (its thread
is left to itself, Worker.abandon). The worker thread (gradientd.service.worker) is started
by Lifecycle.run before the first SIGHUP, so a reload needs no new thread.

RELOADING=1 goes to systemd when a reload starts, READY=1 when it ends, either way.
Refused (a bad config, no thread, timed out): the running config stays, one log line,
gradientd_config_reloads_total{result="refused"}. Applied (`_apply`, on the loop, in one
callback): config and Pipeline are swapped whole; the estimator keeps its filter state
when the vehicle and estimator sections are unchanged (else the old one's learned state is
saved and restored into the new one); the bus is reopened only if `Pipeline.bus_key`
changed, the metrics server restarted only if the metrics section changed.

Stopping wins: no reload starts once `_stopping` is set, Lifecycle._begin_stop cancels
the timer, and an answer that comes after it is dropped.
"""

from __future__ import annotations

import contextlib
import gc
import logging
from typing import Any

from gradientd.commissioning.live import live_commissioning
from gradientd.config import Config, load_config
from gradientd.service.base import DaemonBase
from gradientd.service.pipeline import Pipeline, build_pipeline
from gradientd.service.worker import WorkerUnavailable

log = logging.getLogger("gradientd")


class Reloader(DaemonBase):
    """The Daemon's SIGHUP (see the module docstring)."""

    @property
    def reloading_in_background(self) -> bool:
        """A reload's load is still running on its thread (or a stuck one is): the process
        must end without waiting for it (a thread parsing a DBC holds the interpreter)."""
        return self._worker.busy

    def reload(self) -> None:
        """Re-read the config file (SIGHUP); a bad one is refused and the old one kept."""
        if self._loop is not None:
            self._loop.call_soon_threadsafe(self._reload)

    def _reload(self) -> None:
        """Load and validate the config on the worker thread (reading YAML and the DBC takes
        a while), so frames keep flowing meanwhile; then swap the pipeline on the loop.

        Bounded: a reload still running after `daemon.reload_timeout_s` is abandoned and
        refused (its thread is left to itself; a later answer from it is ignored), so a
        config or DBC on a hung file system cannot block later reloads or the exit. The
        worker thread exists before the first SIGHUP, so a reload needs no new thread
        under a task limit; if it cannot be had, the reload is refused and the next
        SIGHUP tries again."""
        assert self._loop is not None
        if self._stopping:
            return
        if self._reloading:
            self._reload_again = True  # a SIGHUP during a reload: load once more after it
            return
        self._reload_gen += 1
        gen = self._reload_gen
        loop = self._loop
        path = self.config.path
        overrides, factory = self.overrides, self._estimator_factory

        def load() -> tuple[Config, Pipeline]:
            new = overrides.apply(load_config(path))
            return new, build_pipeline(new, factory)

        def done(result: Any, exc: BaseException | None) -> None:  # on the worker thread
            with contextlib.suppress(RuntimeError):  # the loop closed meanwhile
                loop.call_soon_threadsafe(self._reload_done, gen, result, exc)

        self.notifier.reloading("reloading config")
        try:
            self._worker.submit(load, done)
        except WorkerUnavailable as exc:
            self._refuse_reload(f"no thread to load it on ({exc}); send SIGHUP again later")
            return
        self._reloading = True
        timeout_s = self.config.daemon.reload_timeout_s
        self._reload_timer = loop.call_later(timeout_s, self._reload_timed_out, gen, timeout_s)

    def _refuse_reload(self, reason: object) -> None:
        self.metrics.reloads.labels("refused").inc()
        log.error("reload refused, keeping the running config: %s", reason)
        self.notifier.ready("reload refused; running the previous config")

    def _reload_timed_out(self, gen: int, timeout_s: float) -> None:
        if gen != self._reload_gen or not self._reloading:
            return
        self._reloading = False
        self._reload_timer = None
        self._worker.abandon()
        self._refuse_reload(
            f"{self.config.path}: still loading after {timeout_s:g} s (a file on a hung file "
            "system?): abandoned"
        )
        self._reload_next()

    def _reload_done(self, gen: int, result: Any, exc: BaseException | None) -> None:
        if gen != self._reload_gen or not self._reloading:
            return  # the answer of an abandoned reload: too late, ignored
        self._reloading = False
        if self._reload_timer is not None:
            self._reload_timer.cancel()
            self._reload_timer = None
        try:
            if self._stopping:
                return
            if exc is not None:  # ConfigError above all; anything else is refused too
                self._refuse_reload(exc)
                return
            new, pipe = result
            self._apply(new, pipe)
        finally:
            self._reload_next()

    def _reload_next(self) -> None:
        if self._reload_again and not self._stopping:
            self._reload_again = False
            self._reload()

    def _apply(self, new: Config, pipe: Pipeline) -> None:
        path = new.path
        old = self.pipe
        if new.vehicle == old.config.vehicle and new.estimator == old.config.estimator:
            pipe.estimator = old.estimator  # same model: keep its filter state
        else:  # a new estimator: it takes over what the old one learned, if the car is it
            self._save_learned()
        reopen = pipe.bus_key() != old.bus_key()
        restart_metrics = new.metrics != self.config.metrics
        self.config = new
        self.pipe = pipe
        if pipe.estimator is not old.estimator or new.state != old.config.state:
            self._learned = self._restore_learned()
        self._rxq_max = new.daemon.rx_queue_frames
        self._commission = live_commissioning(new)  # a new mapping: its own first drive
        self._commission_keep = self._commission.keep if self._commission else None
        self._limit.interval_s = new.daemon.send_error_log_interval_s
        self._bind_metric_children()
        if reopen:
            self._close_bus()
            self._try_open()
        if restart_metrics:
            if self._server is not None:
                self._server.stop()
                self._server = None
            try:
                self._start_metrics()
            except OSError as exc:
                log.error("metrics server cannot start on the new address: %s", exc)
        logging.getLogger("gradientd").setLevel(new.daemon.log_level.upper())
        gc.freeze()  # the new config and DBC stay, as the first ones did
        self.metrics.reloads.labels("applied").inc()
        log.info("config reloaded from %s%s", path, " (bus reopened)" if reopen else "")
        self.notifier.ready("config reloaded")
