"""The gradientd service: CAN frames in, streaming estimate, gradient frame out, metrics.

One thread, one asyncio loop. Sockets are watched with ``loop.add_reader`` (not
can.Notifier, which hangs when the interface goes down, python-can issue 1865); each
wake-up reads the queued frames into a bounded queue, decodes them (FrameDecoder),
pushes the samples through the streaming estimator and sends the output frame at once,
so the rx-to-tx latency is one pass through Python. A cycle timer keeps the output frame
coming with the current status when no estimate came (no input -> INPUT_MISSING / STALE).

On SocketCAN the loop does not wake for every mapped frame: it sleeps on a "doorbell"
socket that passes only the speed message (each speed frame makes an estimate) and error
frames, and then reads everything queued on the bus socket in one recvmmsg(2), oldest
first (gradientd.can.socket_reader). The other inputs wait in the kernel's queue until
the next speed frame or output cycle; that is 7x fewer wake-ups, and on a small box the
cost of the live path is wake-ups and syscalls, not Python.

The daemon covers python-can's gaps itself: a socket error (ENETDOWN when the link goes
down, ENODEV when it is deleted) closes the bus and it is reopened every
``reconnect_interval_s`` once the link is back; a send that fails (ENOBUFS: tx queue full)
is counted and the frame dropped, never retried or queued; CAN error frames are
subscribed to (CAN_RAW_ERR_FILTER) and counted by class, and bus-off is reported as
BUS_FAULT. An exception anywhere in the pipeline is counted, logged on one line (rate
limited) and the pipeline goes on.
"""

from __future__ import annotations

import asyncio
import contextlib
import errno
import gc
import logging
import math
import signal
import socket
import struct
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import can

from gradientd.can.codec import FrameDecoder, OutputEncoder
from gradientd.can.socket_reader import (
    CAN_EFF_FLAG,
    CAN_EFF_MASK,
    CAN_ERR_FLAG,
    CAN_RTR_FLAG,
    CAN_SFF_MASK,
    CANFD_MTU,
    Frame,
    Reader,
    SocketcanReader,
    ThreadReader,
    bus_fileno,
    make_reader,
    open_doorbell,
)
from gradientd.config import Config, load_config
from gradientd.samples import Estimate, Signal, Status
from gradientd.service.metrics import DaemonMetrics
from gradientd.service.metrics_http import MetricsServer
from gradientd.service.notify import Notifier
from gradientd.service.state import StateStore
from gradientd.service.worker import Worker, WorkerUnavailable
from gradientd.validate import ConfigError

log = logging.getLogger("gradientd")

# <linux/can/error.h>
CAN_ERR_CRTL_WARNING = 0x04 | 0x08  # RX/TX error counter reached the warning level
CAN_ERR_CRTL_PASSIVE = 0x10 | 0x20  # RX/TX error passive
CAN_ERR_CRTL_ACTIVE = 0x40  # back to error active
# Socket errors that mean the interface went down or away: close and reopen.
LINK_ERRNOS = frozenset({errno.ENETDOWN, errno.ENODEV, errno.ENXIO, errno.EBADF, errno.ENETUNREACH})

_FRAME = struct.Struct("=IB3x8s")  # struct can_frame, the payload zero-padded to 8 bytes
# Output frames the daemon may send back to back (token bucket, refilled one per output
# period): a jittery speed message gets every answer at once, a flood of it gets no more
# than one frame per period (the daemon's transmissions never grow with an attacker's).
OUTPUT_BURST = 2.0
# Work per wake-up of the doorbell: at most PUMP_BATCHES batches, and no new batch after
# PUMP_BUDGET_S. Under a flood of the speed message every frame is an estimate (~150 us
# inside UML), so this bounds one callback, which a SIGTERM waits for, to about one
# batch; the cycle timer and the next ring read the rest (a full queue drops, counted).
PUMP_BATCHES = 4
PUMP_BUDGET_S = 0.01


class MetricsBindError(OSError):
    """The /metrics endpoint could not be bound (address in use, not permitted...)."""


def default_estimator(vehicle: Any, settings: Any) -> Any:
    """The configured streaming estimator (gradientd.estimation.make_estimator)."""
    from gradientd.estimation import make_estimator

    return make_estimator(vehicle, settings)


class Clock:
    """The estimator's time base: CLOCK_REALTIME, like the kernel's frame timestamps.

    `at(mono)` turns a time.monotonic() reading into it without another clock read (the
    offset is re-read once a second by `resync`, which also reports clock steps).
    """

    scale = 1.0  # clock seconds per wall second

    def __init__(self) -> None:
        self.offset_s = time.time() - time.monotonic()

    def now(self) -> float:
        return time.time()

    def at(self, mono: float) -> float:
        return mono + self.offset_s

    def resync(self) -> float:
        """Re-read the offset to the monotonic clock; returns how far it moved (s)."""
        offset = time.time() - time.monotonic()
        step, self.offset_s = offset - self.offset_s, offset
        return step


class ScaledClock(Clock):
    """A clock that runs `scale` times faster than the wall, from `start_s` (demo, tests)."""

    def __init__(self, start_s: float, scale: float) -> None:
        self.scale = float(scale)
        self._start_s = start_s
        self._m0 = time.monotonic()

    def now(self) -> float:
        return self.at(time.monotonic())

    def at(self, mono: float) -> float:
        return self._start_s + (mono - self._m0) * self.scale

    def resync(self) -> float:
        return 0.0


@dataclass(frozen=True)
class Overrides:
    """Command-line values that win over the config, on start and on every reload."""

    interface: str | None = None
    channel: str | None = None
    metrics_address: str | None = None
    metrics_port: int | None = None
    metrics_enabled: bool | None = None
    output_period_s: float | None = None
    listen_only: bool | None = None

    def apply(self, config: Config) -> Config:
        can_s = config.can
        if self.interface is not None:
            can_s = replace(can_s, interface=self.interface)
        if self.channel is not None:
            can_s = replace(can_s, channel=self.channel)
        if self.output_period_s is not None:
            can_s = replace(can_s, output_period_s=self.output_period_s)
        m = config.metrics
        if self.metrics_address is not None:
            m = replace(m, address=self.metrics_address)
        if self.metrics_port is not None:
            m = replace(m, port=self.metrics_port)
        if self.metrics_enabled is not None:
            m = replace(m, enabled=self.metrics_enabled)
        d = config.daemon
        if self.listen_only is not None:
            d = replace(d, listen_only=self.listen_only)
        return replace(config, can=can_s, metrics=m, daemon=d)


class _Pipeline:
    """Decoder, estimator and encoder built from one config; replaced whole on reload."""

    def __init__(self, config: Config, estimator_factory: Callable[..., Any]) -> None:
        self.config = config
        self.decoder = FrameDecoder(config.can.db, config.signals, can_settings=config.can)
        self.encoder = OutputEncoder(config.can.db, config.can)
        self.estimator = estimator_factory(config.vehicle, config.estimator)
        self.names = {(m.frame_id, m.is_extended): m.name for m in config.signals.messages.values()}
        self.output_id = self.encoder.frame_id
        self.output_extended = self.encoder.is_extended
        self.output_can_id = self.output_id | (CAN_EFF_FLAG if self.output_extended else 0)

    def bus_key(self) -> tuple:
        c = self.config
        filters = tuple(sorted((f["can_id"], f["can_mask"]) for f in c.signals.receive_filters()))
        return (
            c.can.interface,
            c.can.channel,
            filters,
            c.daemon.error_frames,
            c.daemon.rcvbuf_bytes,
        )


def build_pipeline(
    config: Config, estimator_factory: Callable[..., Any] | None = None
) -> _Pipeline:
    """The decoder, estimator and encoder a config gives, or a ConfigError (exit 78).

    A config that validates but cannot be built (a value no check foresaw) is a config
    problem too: one line, exit 78 at start, "reload refused" on SIGHUP. check-config
    calls this to prove a config would run."""
    try:
        return _Pipeline(config, estimator_factory or default_estimator)
    except ConfigError:
        raise
    except Exception as exc:
        raise ConfigError(
            f"cannot build the pipeline: {type(exc).__name__}: {exc}", file=config.path
        ) from exc


class _Limiter:
    """At most one log line per key and interval; says how many were suppressed."""

    def __init__(self, interval_s: float) -> None:
        self.interval_s = interval_s
        self._last: dict[str, float] = {}
        self._suppressed: dict[str, int] = {}

    def __call__(self, key: str, level: int, msg: str, *args: Any) -> None:
        now = time.monotonic()
        last = self._last.get(key)
        if last is not None and now - last < self.interval_s:
            self._suppressed[key] = self._suppressed.get(key, 0) + 1
            return
        self._last[key] = now
        n = self._suppressed.pop(key, 0)
        suffix = f" ({n} more since the last report)" if n else ""
        log.log(level, msg + suffix, *args)


def link_state(channel: str) -> bool | None:
    """True if the interface exists, is up and has carrier; None if sysfs cannot tell."""
    base = Path("/sys/class/net")
    if not base.is_dir():
        return None
    dev = base / channel
    try:
        flags = int((dev / "flags").read_text().strip(), 16)
    except FileNotFoundError:
        return False
    except (OSError, ValueError):
        return None
    if not flags & 0x1:  # IFF_UP
        return False
    try:
        return (dev / "carrier").read_text().strip() == "1"
    except OSError:  # EINVAL while down
        return False


def socketcan_problem(channel: str) -> str | None:
    """Why a SocketCAN `channel` cannot be opened now, with the fix; None if it can be tried.

    Checked before python-can tries (it only says "[Errno 97]" or "No such device"):
    the kernel has no CAN (EAFNOSUPPORT), the interface does not exist (ENODEV), or it
    exists but is down."""
    try:
        probe = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
    except AttributeError:
        return "this Python has no AF_CAN support (SocketCAN needs Linux)"
    except OSError as exc:
        return f"cannot create a CAN socket: {_reason(exc)}{open_hint(exc.errno, channel)}"
    probe.close()
    state = link_state(channel)
    if state is False:
        if not (Path("/sys/class/net") / channel).exists():
            return f"no such interface {channel} (ENODEV){open_hint(errno.ENODEV, channel)}"
        return (
            f"interface {channel} is down: bring it up with "
            f"`ip link set {channel} up type can bitrate 500000` (vcan: `ip link set {channel} up`)"
        )
    return None


def open_hint(code: int | None, channel: str) -> str:
    """The fix for an errno of opening a CAN socket, as '; ...' (empty if none is known)."""
    if code in (errno.EAFNOSUPPORT, errno.EPROTONOSUPPORT):
        return (
            "; this kernel has no CAN support: load it with `modprobe can-raw` and the "
            "controller's driver (`modprobe vcan` for a virtual bus)"
        )
    if code == errno.ENODEV:
        return (
            f"; bring it up with `ip link set {channel} up type can bitrate 500000` "
            f"(a USB adapter: plug it in), or for a virtual bus "
            f"`ip link add dev {channel} type vcan && ip link set {channel} up`"
        )
    if code in (errno.ENETDOWN, errno.ENXIO):
        return f"; bring it up with `ip link set {channel} up type can bitrate 500000`"
    if code in (errno.EPERM, errno.EACCES):
        return "; the sandbox forbids AF_CAN: the unit's RestrictAddressFamilies= must list it"
    return ""


def open_bus(interface: str, channel: str, filters: list[dict], error_frames: bool) -> can.BusABC:
    """Open the bus through python-can with kernel filters for exactly the mapped IDs."""
    return can.Bus(
        interface=interface,
        channel=channel,
        can_filters=filters,
        receive_own_messages=False,
        ignore_rx_error_frames=not error_frames,
    )


class Daemon:
    """`gradientd run`: see the module docstring. Create, then `await run()`."""

    def __init__(
        self,
        config: Config,
        *,
        overrides: Overrides | None = None,
        notifier: Notifier | None = None,
        clock: Clock | None = None,
        bus_factory: Callable[[Config], can.BusABC] | None = None,
        estimator_factory: Callable[..., Any] = default_estimator,
        install_signal_handlers: bool = True,
    ) -> None:
        self.overrides = overrides or Overrides()
        self.config = self.overrides.apply(config)
        self.notifier = notifier or Notifier()
        self.clock = clock or Clock()
        self.metrics = DaemonMetrics()
        self._bus_factory = bus_factory
        self._estimator_factory = estimator_factory
        self._install_signals = install_signal_handlers
        self.pipe = build_pipeline(self.config, estimator_factory)
        # What the estimator learned online (mass, offsets) lasts across restarts (issue #13)
        self._learned = self._restore_learned()
        # Called after each output frame was sent: (estimate, rx time of the speed frame it
        # answers or None for a cycle frame, payload). For the demo and tests.
        self.on_output: Callable[[Estimate, float | None, bytes], None] | None = None
        self._init_state()

    def _init_state(self) -> None:
        d = self.config.daemon
        self.bus: can.BusABC | None = None
        self._reader: Reader | None = None
        self._fd: int | None = None  # the fd the loop watches for frames (bus or doorbell)
        self._bell: socket.socket | None = None  # rings for speed and error frames only
        self._rxq: deque = deque()
        self._rxq_max = d.rx_queue_frames
        self._wake_pending = False
        self._thread_drops = 0
        self._server: MetricsServer | None = None
        self.metrics_port: int | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stop: asyncio.Event | None = None
        self._ever_opened = False
        self._lost_at: float | None = None
        self._reconnect_handle: asyncio.TimerHandle | None = None
        self._tick_handle: asyncio.TimerHandle | None = None
        self._timers: list[asyncio.TimerHandle] = []
        self._ready = False  # READY=1 sent: the bus opened with the config loaded
        self._traffic = False  # a frame was decoded since the start
        self._stopping = False  # SIGTERM/SIGINT handled: nothing is sent any more
        self._tokens = OUTPUT_BURST  # output token bucket (see OUTPUT_BURST)
        self._token_t = -math.inf  # clock time of its last refill
        self._last_sent_mono = -math.inf
        self._progress_mono = time.monotonic()  # when the watchdog last saw progress
        self._progress_seq = 0  # +1 whenever the estimator took a sample or a cycle ran
        self._seen_seq = 0
        self._last_status: Status | None = None
        self._last_sample_t: dict[Signal, float] = {}
        self._bus_state = "error_active"
        self._bus_fault_until = -math.inf
        self._kernel_drops_seen = 0
        self._limit = _Limiter(d.send_error_log_interval_s)
        self._reloading = False
        self._reload_again = False
        self._reload_gen = 0  # which reload a worker's answer belongs to
        self._reload_timer: asyncio.TimerHandle | None = None
        self._worker = Worker("gradientd-reload")
        self._link_problem: str | None = None  # why the bus is not open, for STATUS=
        self._fatal: ConfigError | None = None  # ends run() with exit 78
        self.frames_in = 0
        self.frames_out = 0
        self.last_output: Estimate | None = None
        self._raw_tx: socket.socket | None = None
        self._bind_metric_children()

    def _bind_metric_children(self) -> None:
        self.metrics.hot.set_messages(self.pipe.names.values())
        self.metrics.listen_only.set(1 if self.config.daemon.listen_only else 0)
        self.metrics.set_scrape_sources(
            self._input_ages, self._rejects, self._ignored, self._implausible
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

    # -- lifecycle --------------------------------------------------------------------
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

    def reload(self) -> None:
        """Re-read the config file (SIGHUP); a bad one is refused and the old one kept."""
        if self._loop is not None:
            self._loop.call_soon_threadsafe(self._reload)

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

    # -- learned state (gradientd.service.state) -----------------------------------------------
    def _restore_learned(self) -> StateStore | None:
        """The store of the learned state, restored into the estimator; None if not kept."""
        c = self.config
        store = StateStore(c.state, c.vehicle, c.estimator.method)
        if store.path is None or not store.learns(self.pipe.estimator):
            if store.learns(self.pipe.estimator):
                log.info("learned state not kept: no state.file and no $STATE_DIRECTORY")
            return None
        store.restore(self.pipe.estimator, time.time())
        return store

    def _save_learned(self) -> None:
        if self._learned is not None:
            self._learned.save(self.pipe.estimator, time.time())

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

    # -- metrics server -------------------------------------------------------------------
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

    # -- bus ------------------------------------------------------------------------------
    def _open(self) -> can.BusABC:
        c = self.config
        if self._bus_factory is not None:
            return self._bus_factory(c)
        return open_bus(
            c.can.interface, c.can.channel, c.signals.receive_filters(), c.daemon.error_frames
        )

    def _try_open(self, first: bool = False) -> None:
        """Open the bus now or schedule another try; counts a reconnect after a loss.

        Why it cannot be opened is logged with the fix (a kernel without CAN, a missing
        or down interface), once and then every `send_error_log_interval_s`. An
        interface type python-can cannot load at the first open is a config error."""
        self._reconnect_handle = None
        if self._stopping:
            return
        c = self.config
        if c.can.interface == "socketcan":
            problem = socketcan_problem(c.can.channel)
            if problem is not None:
                self._cannot_open(problem, first)
                return
        bell = self._open_bell()  # before the bus socket: see open_doorbell
        try:
            bus = self._open()
        except Exception as exc:  # OSError, CanError, CanInterfaceNotImplementedError...
            if bell is not None:
                bell.close()
            if isinstance(exc, can.CanInterfaceNotImplementedError) and not self._ever_opened:
                # python-can knows the name but cannot load it (a vendor library missing):
                # retrying cannot help, and systemd must not restart it in a loop either
                self._fatal = ConfigError(
                    f"cannot use interface {c.can.interface!r}: {_reason(exc)}",
                    file=c.path,
                    key="can.interface",
                )
                self._begin_stop()
                return
            self._cannot_open(f"{_reason(exc)}{open_hint(_errno(exc), c.can.channel)}", first)
            return
        self._attach(bus, bell)
        self._link_problem = None
        if self._bus_state != "error_active" or self._bus_fault_until != -math.inf:
            # Opening again follows a link down/up, which resets the controller: a
            # bus-off that no restart frame ended must not latch BUS_FAULT for ever.
            log.info("bus %s: controller state %s cleared by the reopen", c.can.channel,
                     self._bus_state)  # fmt: skip
            self._bus_state = "error_active"
            self._bus_fault_until = -math.inf
            self.metrics.bus_state.state("error_active")
        if self._ever_opened:
            self.metrics.reconnects.inc()
            down_s = time.monotonic() - self._lost_at if self._lost_at is not None else 0.0
            log.info("bus %s reopened after %.2f s", c.can.channel, down_s)
        else:
            log.info("bus %s open (%s)", c.can.channel, c.can.interface)
        self._ever_opened = True
        self._lost_at = None
        if not self._ready:
            self._become_ready()

    def _cannot_open(self, problem: str, first: bool) -> None:
        c = self.config
        self._link_problem = problem
        self._limit(
            "open",
            logging.WARNING,
            "cannot open %s %s: %s; retrying every %g s",
            c.can.interface,
            c.can.channel,
            problem,
            c.daemon.reconnect_interval_s,
        )
        if first:
            self.notifier.status(f"waiting for {c.can.channel}: {problem}")
        self._schedule_reconnect()

    def _open_bell(self) -> socket.socket | None:
        """The doorbell for a socketcan bus opened by the daemon itself; else None (the
        loop then watches the bus's own file descriptor)."""
        c = self.config
        if self._bus_factory is not None or c.can.interface != "socketcan":
            return None
        speed = [
            (m.frame_id, m.is_extended)
            for m in c.signals.messages.values()
            if any(src.signal is Signal.VEHICLE_SPEED for src in m.sources)
        ]
        return open_doorbell(c.can.channel, speed, c.daemon.error_frames)

    def _attach(self, bus: can.BusABC, bell: socket.socket | None = None) -> None:
        assert self._loop is not None
        self.bus = bus
        reader = make_reader(
            bus, self.config.daemon.rcvbuf_bytes, self._deliver_from_thread, self._lost_from_thread
        )
        self._reader = reader
        if isinstance(reader, SocketcanReader):
            log.debug("%s, socket receive buffer %d bytes", type(reader).__name__, reader.rcvbuf)
            self._raw_tx = reader.sock
        if bell is not None and not isinstance(reader, SocketcanReader):
            bell.close()  # not a raw socket after all: nothing the bell could stand for
            bell = None
        if bell is not None:
            self._bell = bell
            self._fd = bell.fileno()
            self._loop.add_reader(self._fd, self._on_bell)
        elif not isinstance(reader, ThreadReader) and bus_fileno(bus) >= 0:
            self._fd = bus_fileno(bus)
            self._loop.add_reader(self._fd, self._on_readable)
        self.metrics.bus_up.set(1)

    def _close_bus(self) -> None:
        if self._fd is not None and self._loop is not None:
            with contextlib.suppress(Exception):
                self._loop.remove_reader(self._fd)
        self._fd = None
        if self._bell is not None:
            self._bell.close()
            self._bell = None
        if isinstance(self._reader, ThreadReader):
            self._reader.stop()
        self._reader = None
        self._raw_tx = None
        if self.bus is not None:
            with contextlib.suppress(Exception):
                self.bus.shutdown()
        self.bus = None
        self.metrics.bus_up.set(0)

    def _bus_lost(self, exc: BaseException) -> None:
        if self.bus is None:
            return
        log.warning(
            "bus %s lost: %s; reopening every %g s",
            self.config.can.channel,
            _reason(exc),
            self.config.daemon.reconnect_interval_s,
        )
        self._close_bus()
        self._lost_at = time.monotonic()
        self._schedule_reconnect()

    def _schedule_reconnect(self) -> None:
        assert self._loop is not None
        if self._reconnect_handle is None:
            self._reconnect_handle = self._loop.call_later(
                self.config.daemon.reconnect_interval_s, self._try_open
            )

    # -- receive path ---------------------------------------------------------------------
    def _deliver_from_thread(self, frame: Frame) -> None:
        """Called on the reader thread: bounded queue, one wake-up per batch."""
        q = self._rxq
        if len(q) >= self._rxq_max:
            if self.config.daemon.queue_overflow == "drop_newest":
                self._thread_drops += 1
                return
            with contextlib.suppress(IndexError):
                q.popleft()
            self._thread_drops += 1
        q.append(frame)
        if not self._wake_pending and self._loop is not None:
            self._wake_pending = True
            with contextlib.suppress(RuntimeError):  # loop closed while stopping
                self._loop.call_soon_threadsafe(self._drain)

    def _lost_from_thread(self, exc: BaseException) -> None:
        if self._loop is not None:
            bus = self.bus
            with contextlib.suppress(RuntimeError):
                self._loop.call_soon_threadsafe(self._bus_lost_if, bus, exc)

    def _bus_lost_if(self, bus: can.BusABC | None, exc: BaseException) -> None:
        if bus is not None and bus is self.bus:
            self._bus_lost(exc)

    def _on_bell(self) -> None:
        """A speed (or error) frame arrived: read all the bus socket holds, answer at once,
        and only then take the ring off the bell (one syscall less before the answer)."""
        self._pump()
        bell = self._bell
        if bell is None:  # the pump found the link gone
            return
        try:
            bell.recv(CANFD_MTU)  # one per call: the loop calls again while more are queued
        except (BlockingIOError, InterruptedError):
            pass
        except OSError as exc:  # the link went down or away: the bell hears it too
            self._receive_error(exc)

    def _pump(self) -> None:
        """Read the bus socket until it is empty, within PUMP_BATCHES and PUMP_BUDGET_S
        (the clock is read only when a full batch came: the normal case reads none)."""
        batch = self.config.daemon.rx_batch_frames
        start = None
        for _ in range(PUMP_BATCHES):
            if self._reader is None or self._stopping or self._on_readable() < batch:
                return
            now = time.monotonic()
            if start is None:
                start = now
            elif now - start > PUMP_BUDGET_S:
                return

    def _receive_error(self, exc: OSError) -> None:
        if exc.errno in LINK_ERRNOS:
            self._bus_lost(exc)
            return
        self.metrics.pipeline_errors.labels("receive").inc()
        self._limit("recv", logging.WARNING, "receive error: %s", _reason(exc))
        if exc.errno not in (errno.EAGAIN, errno.EINTR):
            self._bus_lost(exc)

    def _on_readable(self) -> int:
        """Read a batch off the bus and process it; returns the number of frames read."""
        reader = self._reader
        if reader is None:
            return 0
        try:
            frames = reader.read(self.config.daemon.rx_batch_frames)
        except OSError as exc:
            self._receive_error(exc)
            return 0
        except can.CanError as exc:
            self._bus_lost(exc)
            return 0
        except Exception as exc:
            self.metrics.pipeline_errors.labels("receive").inc()
            self._limit("recv", logging.ERROR, "receive error: %s: %s", type(exc).__name__, exc)
            return 0
        if reader.kernel_drops != self._kernel_drops_seen:
            self.metrics.kernel_dropped.inc(reader.kernel_drops - self._kernel_drops_seen)
            self._kernel_drops_seen = reader.kernel_drops
        q = self._rxq
        for frame in frames:
            if len(q) >= self._rxq_max:
                self.metrics.queue_dropped.inc()
                if self.config.daemon.queue_overflow == "drop_newest":
                    continue
                q.popleft()
            q.append(frame)
        self._drain()
        return len(frames)

    def _drain(self) -> None:
        """Decode, estimate and publish what is queued (a bounded batch per call)."""
        self._wake_pending = False
        if self._thread_drops:
            self.metrics.queue_dropped.inc(self._thread_drops)
            self._thread_drops = 0
        q = self._rxq
        if not q or self._stopping:
            return
        pipe = self.pipe
        decode = pipe.decoder.decode
        push = pipe.estimator.push
        names = pipe.names
        hot = self.metrics.hot
        received = hot.received
        estimates = hot.estimates
        last_seen = self._last_sample_t
        newest: Estimate | None = None
        newest_rx_t = 0.0
        decoded_any = progressed = False
        budget = self.config.daemon.rx_batch_frames
        while q and budget:
            budget -= 1
            t_s, can_id, data = q.popleft()
            if can_id & CAN_ERR_FLAG:
                self._on_error_frame(can_id, data)
                continue
            if can_id & CAN_RTR_FLAG:
                continue
            ext = bool(can_id & CAN_EFF_FLAG)
            fid = can_id & (CAN_EFF_MASK if ext else CAN_SFF_MASK)
            self.frames_in += 1
            received[names.get((fid, ext), "unmapped")] += 1
            try:
                samples = decode(fid, data, t_s, ext)
            except Exception as exc:
                self._pipeline_error("decode", exc)
                continue
            for sample in samples:
                decoded_any = True
                last_seen[sample.signal] = sample.t_s
                try:
                    est = push(sample)
                except Exception as exc:
                    self._pipeline_error("estimate", exc)
                    continue
                progressed = True
                if est is not None:
                    estimates[est.status] += 1
                    newest = est
                    newest_rx_t = t_s
        if progressed:  # the estimator took a sample: the pipeline moves
            self._progress_seq += 1
        if decoded_any and not self._traffic:
            self._first_traffic()
        if newest is not None:
            self._send(newest, newest_rx_t)
        if q and self._loop is not None and not self._wake_pending:
            self._wake_pending = True
            self._loop.call_soon(self._drain)

    def _on_error_frame(self, can_id: int, data: bytes) -> None:
        """Count CAN error frames by class and follow the controller's bus state."""
        m = self.metrics
        m.hot.count_error_frame(can_id)
        crtl = data[1] if len(data) > 1 else 0
        state = self._bus_state
        if can_id & 0x040:
            state = "bus_off"
        elif can_id & 0x100:
            state = "error_active"
        elif can_id & 0x004:
            if crtl & CAN_ERR_CRTL_PASSIVE:
                state = "error_passive"
            elif crtl & CAN_ERR_CRTL_WARNING:
                state = "error_warning"
            elif crtl & CAN_ERR_CRTL_ACTIVE:
                state = "error_active"
        if can_id & (0x040 | 0x100):  # bus-off, and a while after its restart
            hold_s = self.config.daemon.bus_fault_hold_s
            self._bus_fault_until = time.monotonic() + hold_s
        if state != self._bus_state:
            level = logging.WARNING if state in ("bus_off", "error_passive") else logging.INFO
            self._limit("bus_state_" + state, level, "bus %s: %s", self.config.can.channel, state)
            self._bus_state = state
            m.bus_state.state(state)

    def _pipeline_error(self, stage: str, exc: Exception) -> None:
        self.metrics.pipeline_errors.labels(stage).inc()
        self._limit(
            stage, logging.ERROR, "%s error (skipped): %s: %s", stage, type(exc).__name__, exc
        )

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

    # -- output path ----------------------------------------------------------------------
    def _send(self, est: Estimate, rx_t_s: float | None, next_in: float = 1.5) -> None:
        """Encode and send one output frame now; never blocks, never queues, never raises.

        rx_t_s: receive time of the speed frame this estimate answers (for the latency),
        None for a cycle frame. The cycle timer is re-armed `next_in` periods from now.
        The clock is read after the send (the latency then counts it), and before it only
        while a bus-off hold runs: a clock read is a syscall where there is no vDSO (UML).
        """
        bus = self.bus
        if bus is None or self._stopping:
            return
        if rx_t_s is not None:
            # An answer to a speed frame: the token bucket (OUTPUT_BURST), refilled by the
            # kernel's receive times of the frames answered, so no clock read is added
            # before the send. Cycle frames need none: the cycle timer runs only when no
            # answer went out for 1.5 periods, and a withheld answer does not re-arm it.
            t = rx_t_s
            if t > self._token_t:
                gained = (t - self._token_t) / self.config.can.output_period_s
                self._tokens = min(OUTPUT_BURST, self._tokens + gained)
                self._token_t = t
            elif t < self._token_t - 1.0:  # the clock stepped back: start the refill again
                self._token_t = t
            if self._tokens < 1.0:  # a second answer within one period: withhold it
                self.metrics.output_withheld.inc()
                return
            self._tokens -= 1.0
        if self.config.daemon.listen_only:  # estimate and count, never transmit
            self._record(est, None)
            self._arm_tick(time.monotonic() + next_in * self._period_wall)
            return
        pipe = self.pipe
        if self._bus_fault_until != -math.inf and time.monotonic() >= self._bus_fault_until:
            self._bus_fault_until = -math.inf  # the hold after a bus-off or restart is over
        if self._bus_state == "bus_off" or self._bus_fault_until != -math.inf:
            est = Estimate(est.t_s, 0.0, False, Status.BUS_FAULT, speed_mps=est.speed_mps)
        try:
            payload = pipe.encoder.encode(est)
            raw = self._raw_tx
            if raw is not None and len(payload) <= 8:
                # straight onto python-can's raw socket: one syscall, no select, no Message
                raw.send(_FRAME.pack(pipe.output_can_id, len(payload), payload))
            else:
                msg = can.Message(
                    timestamp=self.clock.now(),
                    arbitration_id=pipe.output_id,
                    is_extended_id=pipe.output_extended,
                    data=payload,
                )
                bus.send(msg, timeout=0.0)
        except (can.CanError, OSError) as exc:  # BlockingIOError/ENOBUFS: tx queue full
            self._on_send_error(exc)
            self._arm_tick(time.monotonic() + next_in * self._period_wall)
            return
        except Exception as exc:
            self._pipeline_error("output", exc)
            self._arm_tick(time.monotonic() + next_in * self._period_wall)
            return
        mono = time.monotonic()
        self._last_sent_mono = mono
        self._arm_tick(mono + next_in * self._period_wall)
        self.frames_out += 1
        hot = self.metrics.hot
        hot.sent += 1
        if rx_t_s is not None:
            hot.observe_latency(max(0.0, (self.clock.at(mono) - rx_t_s) / self.clock.scale))
        self._record(est, payload, rx_t_s)

    def _record(self, est: Estimate, payload: bytes | None, rx_t_s: float | None = None) -> None:
        """The output's metrics and hooks (payload None: listen-only, nothing was sent)."""
        hot = self.metrics.hot
        hot.grade_deg = est.grade_deg if est.valid else 0.0
        hot.grade_std_deg = est.grade_std_deg if est.valid else 0.0
        hot.mass_kg = est.mass_kg
        hot.status = est.status
        self.last_output = est
        if self.on_output is not None and payload is not None:
            try:
                self.on_output(est, rx_t_s, payload)
            except Exception as exc:
                self._pipeline_error("output", exc)

    def _on_send_error(self, exc: BaseException) -> None:
        code = _errno(exc)
        if code == errno.ENOBUFS or code == errno.EAGAIN or "buffer full" in str(exc).lower():
            reason = "tx_queue_full"
        elif code in LINK_ERRNOS:
            reason = "bus_down"
        else:
            reason = "other"
        self.metrics.send_errors.labels(reason).inc()
        self._limit(
            "send_" + reason, logging.WARNING, "output frame dropped (%s): %s", reason, _reason(exc)
        )
        if reason == "bus_down":
            self._bus_lost(exc)

    @property
    def _period_wall(self) -> float:
        return self.config.can.output_period_s / self.clock.scale

    def _arm_tick(self, when_mono: float) -> None:
        """(Re)arm the cycle timer: it fires only if no frame went out until then."""
        if self._loop is None:
            return
        if self._tick_handle is not None:
            self._tick_handle.cancel()
        self._tick_handle = self._loop.call_at(when_mono, self._tick)

    def _tick(self) -> None:
        """The output cycle: a frame follows each estimate at once (which re-arms this
        timer 1.5 periods ahead, so a jittery input never doubles frames up); when none
        came, this sends the current status every period, valid or not."""
        self._tick_handle = None
        if self._stopping:
            return
        if self._bell is not None:
            self._pump()  # the frames that rang no bell (no speed frame came for a while)
            if self._tick_handle is not None:  # the pump sent a frame and re-armed the cycle
                return
        mono = time.monotonic()
        try:
            if self.bus is not None:
                estimate = self.pipe.estimator.current(self.clock.at(mono))
                self._send(estimate, None, next_in=1.0)
            self._progress_seq += 1
        except Exception as exc:
            self._pipeline_error("output", exc)
        if self._tick_handle is None:
            self._arm_tick(mono + self._period_wall)

    def _check_clock_step(self) -> None:
        """A stepped wall clock (NTP, RTC) would make new frames look out of order or stale
        for as long as the step: restart the estimator instead."""
        step = self.clock.resync()
        if abs(step) > 1.0:
            log.warning("wall clock stepped by %+.1f s; estimator restarted", step)
            self.pipe.estimator = self._estimator_factory(
                self.config.vehicle, self.config.estimator
            )
            self._last_sample_t.clear()
            self._token_t = -math.inf

    # -- watchdog and status --------------------------------------------------------------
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

    # -- scrape-time metrics --------------------------------------------------------------
    def _input_ages(self) -> dict[str, float]:
        now = self.clock.now()
        ages = {}
        for sig in self.config.signals.mapped:
            t = self._last_sample_t.get(sig)
            ages[sig.value] = math.inf if t is None else max(0.0, (now - t) / self.clock.scale)
        return ages

    def _rejects(self) -> list[tuple[str, str, int]]:
        return list(decoder_rejects(self.pipe.decoder))

    def _ignored(self) -> dict[str, int]:
        counts = getattr(self.pipe.estimator, "counts", None)
        return dict(counts()) if callable(counts) else {}

    def _implausible(self) -> dict[str, int]:
        counts = getattr(self.pipe.estimator, "plausibility_counts", None)
        return dict(counts()) if callable(counts) else {}

    # -- reload ---------------------------------------------------------------------------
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

        def load() -> tuple[Config, _Pipeline]:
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

    def _apply(self, new: Config, pipe: _Pipeline) -> None:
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


def decoder_rejects(decoder: FrameDecoder) -> list[tuple[str, str, int]]:
    """(message, reason, count) rows from the decoder's reject counters."""
    return [(str(k[0]), str(k[1]), int(v)) for k, v in list(decoder.rejects.items())]


def _errno(exc: BaseException) -> int | None:
    code = getattr(exc, "error_code", None) or getattr(exc, "errno", None)
    if code is None and exc.__cause__ is not None:
        code = getattr(exc.__cause__, "errno", None)
    return code


def _reason(exc: BaseException) -> str:
    """The exception's text with its errno named: "[Errno 97] ... (EAFNOSUPPORT)"."""
    code = _errno(exc)
    text = str(exc) or type(exc).__name__
    if isinstance(code, int) and code:
        name = errno.errorcode.get(code, str(code))
        if name not in text:
            return f"{text} ({name})"
    return text
