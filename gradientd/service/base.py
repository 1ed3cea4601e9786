"""What every seam of the daemon shares: its state, the metrics wiring, the seam interface.

`Daemon` (gradientd.service.daemon) is one object on one thread. Its code is split by
seam into mixins, one file each, all derived from `DaemonBase`:

    bus.py              BusConnection   open the bus and its doorbell, lose it, reopen it
    intake.py           FrameIntake     frames off the socket into the receive queue; error frames
    estimation_loop.py  EstimationLoop  receive queue -> FrameDecoder -> Estimator
    output.py           OutputSender    Estimate -> OutputEncoder -> bus; the cycle timer
    reload.py           Reloader        SIGHUP: the config loaded on the worker thread, swapped in
    lifecycle.py        Lifecycle       start, sd_notify and watchdog, signals, shutdown

The state lives here (`_init_state`, grouped by the seam that writes it; the others may
read it), so mypy sees every attribute with its type in every seam. A method that one
seam calls on another is declared under "the seam interface" at the end of the class, for
the type checker only: the seam's own definition is what runs, and mypy checks it against
the declaration. No two seams define the same name (tests/service/test_daemon_layout.py),
so the order of the bases never decides which code runs.
"""

from __future__ import annotations

import asyncio
import logging
import math
import socket
import time
from collections import deque
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import can

from gradientd.can.socket_reader import Frame, Reader
from gradientd.commissioning.live import live_commissioning
from gradientd.config import Config
from gradientd.samples import Estimate, Signal, Status
from gradientd.service.clock import Clock
from gradientd.service.errors import Limiter
from gradientd.service.metrics import DaemonMetrics
from gradientd.service.metrics_http import MetricsServer
from gradientd.service.notify import Notifier
from gradientd.service.pipeline import Overrides, Pipeline, decoder_rejects
from gradientd.service.state import StateStore
from gradientd.service.worker import Worker
from gradientd.validate import ConfigError

log = logging.getLogger("gradientd")

# Output frames the daemon may send back to back (token bucket, refilled one per output
# period): a jittery speed message gets every answer at once, a flood of it gets no more
# than one frame per period (the daemon's transmissions never grow with an attacker's).
# The bucket is output.py's; it starts full.
OUTPUT_BURST = 2.0


class DaemonBase:
    """The state of a Daemon, shared by its seams (see the module docstring)."""

    # Given at construction (Daemon.__init__); config and pipe are replaced on reload.
    overrides: Overrides
    config: Config  # the running config, the overrides applied
    notifier: Notifier
    clock: Clock
    metrics: DaemonMetrics
    pipe: Pipeline
    on_output: Callable[[Estimate, float | None, bytes], None] | None
    _bus_factory: Callable[[Config], can.BusABC] | None
    _estimator_factory: Callable[..., Any]
    _install_signals: bool
    _learned: StateStore | None  # where the learned state is kept (lifecycle.py), or None

    def _init_state(self) -> None:
        """Everything that changes while the daemon runs, grouped by the seam that writes it."""
        d = self.config.daemon
        self._limit = Limiter(d.send_error_log_interval_s)  # every seam's log lines
        # lifecycle.py: the loop, the stop, the periodic timers, READY=1, the watchdog
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stop: asyncio.Event | None = None
        self._stopping = False  # SIGTERM/SIGINT handled: nothing is sent any more
        self._fatal: ConfigError | None = None  # ends run() with exit 78
        self._timers: list[asyncio.TimerHandle] = []
        self._ready = False  # READY=1 sent: the bus opened with the config loaded
        self._traffic = False  # a frame was decoded since the start
        self._progress_mono = time.monotonic()  # when the watchdog last saw progress
        self._seen_seq = 0
        self._server: MetricsServer | None = None
        self.metrics_port: int | None = None
        # bus.py: the bus, the fd the loop watches, the doorbell, reconnecting
        self.bus: can.BusABC | None = None
        self._reader: Reader | None = None
        self._fd: int | None = None  # the fd the loop watches for frames (bus or doorbell)
        self._bell: socket.socket | None = None  # rings for speed and error frames only
        self._raw_tx: socket.socket | None = None
        self._ever_opened = False
        self._lost_at: float | None = None
        self._reconnect_handle: asyncio.TimerHandle | None = None
        self._link_problem: str | None = None  # why the bus is not open, for STATUS=
        # intake.py: the receive queue and its drops, the controller's state
        self._rxq: deque = deque()
        self._rxq_max = d.rx_queue_frames
        self._wake_pending = False
        self._thread_drops = 0
        self._kernel_drops_seen = 0
        self._bus_state = "error_active"
        self._bus_fault_until = -math.inf
        # estimation_loop.py: what the estimator took
        self._progress_seq = 0  # +1 whenever the estimator took a sample or a cycle ran
        self._last_sample_t: dict[Signal, float] = {}
        self._rx_mono = -math.inf  # monotonic time frames were last taken off the queue
        self.frames_in = 0
        # ... and the one-shot commissioning of the config's first drive (issue #26)
        self._commission = live_commissioning(self.config)
        self._commission_keep = self._commission.keep if self._commission else None
        # output.py: the token bucket, the cycle timer, what went out
        self._tokens = OUTPUT_BURST  # output token bucket (see OUTPUT_BURST)
        self._token_t = -math.inf  # clock time of its last refill
        self._last_sent_mono = -math.inf
        self._tick_handle: asyncio.TimerHandle | None = None
        self._last_status: Status | None = None
        self.frames_out = 0
        self.last_output: Estimate | None = None
        # reload.py: the reload in flight, if any, and its worker thread
        self._reloading = False
        self._reload_again = False
        self._reload_gen = 0  # which reload a worker's answer belongs to
        self._reload_timer: asyncio.TimerHandle | None = None
        self._worker = Worker("gradientd-reload")
        self._bind_metric_children()

    # -- metrics wiring (at start and on every reload) ------------------------------------
    def _bind_metric_children(self) -> None:
        self.metrics.hot.set_messages(self.pipe.names.values())
        self.metrics.listen_only.set(1 if self.config.daemon.listen_only else 0)
        self.metrics.set_scrape_sources(
            self._input_ages, self._rejects, self._ignored, self._implausible, self._lost
        )
        decoder = self.pipe.decoder
        decoder.on_event = self._on_integrity_event
        self.metrics.set_protection(decoder.protection)
        log.info(
            "integrity: %s",
            ", ".join(f"{m} {label}" for m, label in sorted(decoder.protection.items())),
        )
        for name in sorted(decoder.unprotected):
            log.warning(
                "integrity: %s is declared unprotected in the config: its counter and "
                "checksum are not checked",
                name,
            )

    def _on_integrity_event(self, message: str, event: str, active: bool) -> None:
        """A second sender appeared on (or left) a protected message."""
        if event != "second_sender":
            return
        self.metrics.second_sender.labels(message).set(1 if active else 0)
        if active:
            self._limit(
                "second_sender_" + message,
                logging.WARNING,
                "integrity: a second sender interleaves on %s (counter breaks): its frames "
                "are not used while it lasts",
                message,
            )
        else:
            self._limit(
                "second_sender_gone_" + message,
                logging.INFO,
                "integrity: %s has one sender again",
                message,
            )

    # -- read when /metrics is scraped (metrics_scrape.py), never per frame ---------------
    def _input_ages(self) -> dict[str, float]:
        now = self.clock.now()
        ages = {}
        for sig in self.config.signals.mapped:
            t = self._last_sample_t.get(sig)
            ages[sig.value] = math.inf if t is None else max(0.0, (now - t) / self.clock.scale)
        return ages

    def _lost(self) -> tuple[dict[str, int], float]:
        decoder = self.pipe.decoder
        return dict(decoder.lost), decoder.hold_s

    def _rejects(self) -> list[tuple[str, str, int]]:
        return list(decoder_rejects(self.pipe.decoder))

    def _ignored(self) -> dict[str, int]:
        counts: Callable[[], dict[str, int]] | None = getattr(self.pipe.estimator, "counts", None)
        return dict(counts()) if callable(counts) else {}

    def _implausible(self) -> dict[str, int]:
        counts: Callable[[], dict[str, int]] | None
        counts = getattr(self.pipe.estimator, "plausibility_counts", None)
        return dict(counts()) if callable(counts) else {}

    # -- every seam's: an unexpected exception is counted, logged (rate limited), skipped
    def _pipeline_error(self, stage: str, exc: Exception) -> None:
        self.metrics.pipeline_errors.labels(stage).inc()
        self._limit(
            stage, logging.ERROR, "%s error (skipped): %s: %s", stage, type(exc).__name__, exc
        )

    if TYPE_CHECKING:
        # -- the seam interface: what one seam calls on another ----------------------------
        # bus.py
        def _try_open(self, first: bool = False) -> None: ...
        def _close_bus(self) -> None: ...
        def _bus_lost(self, exc: BaseException) -> None: ...

        # intake.py
        def _deliver_from_thread(self, frame: Frame) -> None: ...
        def _lost_from_thread(self, exc: BaseException) -> None: ...
        def _on_bell(self) -> None: ...
        def _on_readable(self) -> int: ...
        def _pump(self) -> None: ...
        def _on_error_frame(self, can_id: int, data: bytes) -> None: ...

        # estimation_loop.py
        def _drain(self) -> None: ...
        def _check_clock_step(self) -> None: ...

        # output.py
        def _send(self, est: Estimate, rx_t_s: float | None, next_in: float = 1.5) -> None: ...
        def _arm_tick(self, when_mono: float) -> None: ...

        # reload.py
        def _reload(self) -> None: ...

        # lifecycle.py
        def _begin_stop(self, why: str = "stop requested") -> None: ...
        def _become_ready(self) -> None: ...
        def _first_traffic(self) -> None: ...
        def _start_metrics(self) -> None: ...
        def _restore_learned(self) -> StateStore | None: ...
        def _save_learned(self) -> None: ...
