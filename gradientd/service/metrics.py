"""Prometheus metrics of the daemon, on a registry of its own, served over HTTP.

Names follow the Prometheus conventions (`promtool check metrics` is clean on a live
scrape, tests/test_promtool_metrics.py): `gradientd_` prefix, base units in the name
(`_seconds`, `_degrees`, `_grams`, `_bytes`), `_total` on counters, no `_created`
series. New metrics: add them here, named the same way, and add them to the README's
metrics table.

One `DaemonMetrics` per daemon instance (tests run several), with the process, platform
and GC collectors. Values that change per frame but matter only when scraped (input
ages, the decoder's reject counts) are read at scrape time through callbacks, so the
hot path pays nothing for them.
"""

from __future__ import annotations

import contextlib
import ipaddress
import logging
import math
import selectors
import socket
import threading
import time
from bisect import bisect_left
from collections.abc import Callable, Iterable, Mapping

from prometheus_client import (
    CollectorRegistry,
    Counter,
    Enum,
    Gauge,
    GCCollector,
    Info,
    PlatformCollector,
    ProcessCollector,
    disable_created_metrics,
)
from prometheus_client.core import (
    CounterMetricFamily,
    GaugeMetricFamily,
    HistogramMetricFamily,
)
from prometheus_client.exposition import choose_encoder
from prometheus_client.registry import Collector
from prometheus_client.utils import floatToGoString

from gradientd import __version__
from gradientd.samples import Status

log = logging.getLogger(__name__)

# rx-to-tx latency: sub-millisecond resolution where the 2 ms budget lives, then coarser.
LATENCY_BUCKETS_S = (
    0.0001,
    0.00025,
    0.0005,
    0.00075,
    0.001,
    0.0015,
    0.002,
    0.003,
    0.005,
    0.01,
    0.02,
    0.05,
    0.1,
    0.5,
)

STATUS_NAMES = [s.name for s in Status]
BUS_STATES = ("error_active", "error_warning", "error_passive", "bus_off")
# CAN error classes (<linux/can/error.h> CAN_ERR_* bits of the error frame's ID), as labelled
ERROR_CLASSES = (
    (0x001, "tx_timeout"),
    (0x002, "lost_arbitration"),
    (0x004, "controller"),
    (0x008, "protocol"),
    (0x010, "transceiver"),
    (0x020, "no_ack"),
    (0x040, "bus_off"),
    (0x080, "bus_error"),
    (0x100, "restarted"),
)


class DaemonMetrics:
    """Every metric `gradientd run` exports, each named after Prometheus conventions."""

    def __init__(self) -> None:
        # No `<name>_created` series: they double the counters' series for nothing a
        # dashboard or alert uses (process_start_time_seconds says when counting began).
        disable_created_metrics()
        r = self.registry = CollectorRegistry(auto_describe=True)
        ProcessCollector(registry=r)
        PlatformCollector(registry=r)
        GCCollector(registry=r)
        Info("gradientd_build", "gradientd version", registry=r).info({"version": __version__})
        self.send_errors = Counter(
            "gradientd_send_errors_total",
            "Output frames that could not be sent and were dropped, by reason "
            "(tx_queue_full = ENOBUFS, bus_down, other)",
            ["reason"],
            registry=r,
        )
        self.hot = HotCounts()
        self.reconnects = Counter(
            "gradientd_reconnects_total",
            "Times the bus was reopened after it was lost (interface down or gone)",
            registry=r,
        )
        self.bus_up = Gauge(
            "gradientd_bus_up", "1 while the CAN socket is open and bound, else 0", registry=r
        )
        self.queue_dropped = Counter(
            "gradientd_queue_dropped_frames_total",
            "Frames dropped because the daemon's receive queue was full",
            registry=r,
        )
        self.kernel_dropped = Counter(
            "gradientd_kernel_dropped_frames_total",
            "Frames the kernel dropped on the daemon's socket (SO_RXQ_OVFL)",
            registry=r,
        )
        self.pipeline_errors = Counter(
            "gradientd_pipeline_errors_total",
            "Unexpected exceptions caught in the pipeline (logged, then skipped), by stage",
            ["stage"],
            registry=r,
        )
        self.reloads = Counter(
            "gradientd_config_reloads_total",
            "SIGHUP config reloads, by result (applied, refused)",
            ["result"],
            registry=r,
        )
        self.ready = Gauge(
            "gradientd_ready",
            "1 once the config is loaded and the bus was opened (READY=1)",
            registry=r,
        )
        self.output_withheld = Counter(
            "gradientd_output_frames_withheld_total",
            "Output frames not sent because the output period's frame had gone out already "
            "(the speed message faster than the output period: a flood)",
            registry=r,
        )
        self.listen_only = Gauge(
            "gradientd_listen_only",
            "1 if the daemon never transmits (listen-only bring-up), else 0",
            registry=r,
        )
        for reason in ("tx_queue_full", "bus_down", "other"):
            self.send_errors.labels(reason)
        self.bus_state = Enum(
            "gradientd_bus_state",
            "CAN controller state from error frames (error_active until told otherwise)",
            states=list(BUS_STATES),
            registry=r,
        )
        for stage in ("receive", "decode", "estimate", "output", "loop"):
            self.pipeline_errors.labels(stage)
        for result in ("applied", "refused"):
            self.reloads.labels(result)
        self.protection = Gauge(
            "gradientd_message_protection",
            "1 for each mapped message, labelled with what is checked on it (e.g. "
            "gradientd+counter; unprotected (config) for one the config declares unprotected)",
            ["message", "protection"],
            registry=r,
        )
        self.second_sender = Gauge(
            "gradientd_second_sender",
            "1 while a second sender interleaves on a protected message (its frames are not used)",
            ["message"],
            registry=r,
        )
        self._scrape = _ScrapeCollector(self.hot)
        r.register(self._scrape)

    def set_protection(self, labels: Mapping[str, str]) -> None:
        """What the decoder checks on each mapped message (replaced on every reload)."""
        self.protection.clear()
        self.second_sender.clear()
        for message, label in labels.items():
            self.protection.labels(message, label).set(1)
            self.second_sender.labels(message).set(0)

    def set_scrape_sources(
        self,
        input_ages: Callable[[], Mapping[str, float]],
        rejects: Callable[[], Iterable[tuple[str, str, int]]],
        ignored: Callable[[], Mapping[str, int]] | None = None,
        implausible: Callable[[], Mapping[str, int]] | None = None,
    ) -> None:
        """Callbacks run at scrape time: signal -> age in s; (message, reason, count) rows;
        samples the estimator ignored, by reason; IMPLAUSIBLE_INPUT estimates, by reason."""
        self._scrape.input_ages = input_ages
        self._scrape.rejects = rejects
        self._scrape.ignored = ignored
        self._scrape.implausible = implausible


class HotCounts:
    """Per-frame counts of the hot path: plain numbers, updated by the daemon's one thread
    without locks, turned into Prometheus metrics only when scraped."""

    __slots__ = (
        "bus_errors",
        "estimates",
        "grade_deg",
        "grade_std_deg",
        "latency_counts",
        "latency_sum",
        "mass_kg",
        "received",
        "sent",
        "status",
    )

    def __init__(self) -> None:
        self.received: dict[str, int] = {"unmapped": 0}  # message -> frames received
        self.estimates = [0] * 16  # by Status value
        self.sent = 0  # output frames sent
        self.grade_deg = 0.0  # in the last output frame
        self.grade_std_deg = 0.0  # its one-sigma uncertainty (0 when the method gives none)
        self.mass_kg = 0.0  # estimated mass (0 when the method does not estimate it)
        self.status = Status.NOT_AVAILABLE  # of the last output frame
        self.latency_counts = [0] * (len(LATENCY_BUCKETS_S) + 1)  # per bucket, last = +Inf
        self.latency_sum = 0.0
        self.bus_errors = [0] * len(ERROR_CLASSES)  # error frames by class (ERROR_CLASSES)

    def count_error_frame(self, can_id: int) -> None:
        counts = self.bus_errors
        for i, (bit, _) in enumerate(ERROR_CLASSES):
            if can_id & bit:
                counts[i] += 1

    def set_messages(self, names: Iterable[str]) -> None:
        """Make every mapped message appear (at 0) and keep the counts of known ones."""
        old = self.received
        self.received = {n: old.get(n, 0) for n in [*names, "unmapped"]} | {
            n: c for n, c in old.items() if c
        }

    def observe_latency(self, seconds: float) -> None:
        self.latency_counts[bisect_left(LATENCY_BUCKETS_S, seconds)] += 1
        self.latency_sum += seconds


class _ScrapeCollector(Collector):
    """Metrics computed from the daemon's state when Prometheus asks, not per frame."""

    def __init__(self, hot: HotCounts) -> None:
        self.hot = hot
        self.input_ages: Callable[[], Mapping[str, float]] | None = None
        self.rejects: Callable[[], Iterable[tuple[str, str, int]]] | None = None
        self.ignored: Callable[[], Mapping[str, int]] | None = None
        self.implausible: Callable[[], Mapping[str, int]] | None = None

    def describe(self):
        return [
            CounterMetricFamily("gradientd_frames_received", "", labels=["message"]),
            CounterMetricFamily("gradientd_frames_sent", ""),
            CounterMetricFamily("gradientd_estimates", "", labels=["status"]),
            CounterMetricFamily("gradientd_bus_errors", "", labels=["error_class"]),
            GaugeMetricFamily("gradientd_gradient_degrees", ""),
            GaugeMetricFamily("gradientd_gradient_valid", ""),
            GaugeMetricFamily("gradientd_gradient_stddev_degrees", ""),
            GaugeMetricFamily("gradientd_estimated_mass_grams", ""),
            GaugeMetricFamily("gradientd_status", "", labels=["gradientd_status"]),
            GaugeMetricFamily("gradientd_status_code", ""),
            HistogramMetricFamily("gradientd_rx_to_tx_latency_seconds", ""),
            GaugeMetricFamily("gradientd_input_age_seconds", "", labels=["signal"]),
            CounterMetricFamily("gradientd_frames_rejected", "", labels=["message", "reason"]),
            CounterMetricFamily("gradientd_samples_ignored", "", labels=["reason"]),
            CounterMetricFamily("gradientd_implausible_estimates", "", labels=["reason"]),
        ]

    def collect(self):
        yield from self._hot()
        ages = GaugeMetricFamily(
            "gradientd_input_age_seconds",
            "Seconds since the last accepted sample of each mapped input signal (+Inf if none yet)",
            labels=["signal"],
        )
        rejected = CounterMetricFamily(
            "gradientd_frames_rejected",
            "Frames of mapped messages rejected by the decoder, by message and reason",
            labels=["message", "reason"],
        )
        ignored = CounterMetricFamily(
            "gradientd_samples_ignored",
            "Decoded samples the estimator ignored (out of order, non-finite, implausible)",
            labels=["reason"],
        )
        implausible = CounterMetricFamily(
            "gradientd_implausible_estimates",
            "Estimates made IMPLAUSIBLE_INPUT by the cross-signal plausibility checks, by check",
            labels=["reason"],
        )
        try:
            if self.ignored is not None:
                for reason, count in sorted(self.ignored().items()):
                    ignored.add_metric([reason], count)
            if self.implausible is not None:
                for reason, count in sorted(self.implausible().items()):
                    implausible.add_metric([reason], count)
            if self.input_ages is not None:
                for signal, age in sorted(self.input_ages().items()):
                    ages.add_metric([signal], age)
            if self.rejects is not None:
                for message, reason, count in sorted(self.rejects()):
                    rejected.add_metric([message, reason], count)
        except Exception:  # a scrape must never take the daemon down
            log.exception("metrics scrape callback failed")
        yield ages
        yield rejected
        yield ignored
        yield implausible

    def _hot(self):
        h = self.hot
        received = CounterMetricFamily(
            "gradientd_frames_received",
            "CAN frames of mapped messages received (before validation), by message",
            labels=["message"],
        )
        for name, count in list(h.received.items()):
            received.add_metric([name], count)
        yield received
        yield CounterMetricFamily(
            "gradientd_frames_sent", "Output frames sent on the bus", value=h.sent
        )
        estimates = CounterMetricFamily(
            "gradientd_estimates",
            "Estimates made by the streaming estimator (one per speed sample), by status",
            labels=["status"],
        )
        counts = list(h.estimates)
        for status in Status:
            estimates.add_metric([status.name], counts[status.value])
        yield estimates
        status = h.status
        yield GaugeMetricFamily(
            "gradientd_gradient_degrees",
            "Road gradient in the last output frame, degrees, positive uphill (0 unless valid)",
            value=h.grade_deg,
        )
        yield GaugeMetricFamily(
            "gradientd_gradient_stddev_degrees",
            "One-sigma uncertainty of the gradient in the last output frame (0 when unknown)",
            value=h.grade_std_deg,
        )
        yield GaugeMetricFamily(
            "gradientd_estimated_mass_grams",  # Prometheus' base unit of mass is the gram
            "Vehicle mass estimated online, grams (method robust; 0 when not estimated)",
            value=h.mass_kg * 1000.0,
        )
        yield GaugeMetricFamily(
            "gradientd_gradient_valid",
            "1 if the last output frame was VALID, else 0",
            value=1.0 if status is Status.VALID else 0.0,
        )
        states = GaugeMetricFamily(
            "gradientd_status",
            "Status carried by the last output frame (1 for the current one)",
            labels=["gradientd_status"],
        )
        for s in Status:
            states.add_metric([s.name], 1.0 if s is status else 0.0)
        yield states
        yield GaugeMetricFamily(
            "gradientd_status_code",
            "Status code of the last output frame (GradientStatus in the DBC; 0 = VALID)",
            value=int(status),
        )
        errors = CounterMetricFamily(
            "gradientd_bus_errors",
            "CAN error frames by error class (bus_off, controller, protocol, no_ack, ...)",
            labels=["error_class"],
        )
        for (_, name), count in zip(ERROR_CLASSES, list(h.bus_errors), strict=True):
            errors.add_metric([name], count)
        yield errors
        buckets, cumulative = [], 0
        bins = list(h.latency_counts)
        for le, n in zip((*LATENCY_BUCKETS_S, math.inf), bins, strict=True):
            cumulative += n
            buckets.append((floatToGoString(le), cumulative))
        yield HistogramMetricFamily(
            "gradientd_rx_to_tx_latency_seconds",
            "Kernel receive timestamp of a speed frame to the send of the frame carrying "
            "its estimate",
            buckets=buckets,
            sum_value=h.latency_sum,
        )


class _Connection:
    """One client of the metrics server: its socket, what it sent, what it is owed."""

    __slots__ = ("deadline", "inbox", "outbox", "sock")

    def __init__(self, sock: socket.socket, deadline: float) -> None:
        self.sock = sock
        self.deadline = deadline
        self.inbox = b""
        self.outbox: memoryview | None = None  # the response, once the request is complete


class MetricsServer:
    """/metrics over HTTP/1.0 from ONE thread that multiplexes every connection.

    A thread per connection (prometheus-client's server) let 14 slow clients under a task
    limit make 9 of 10 scrapes fail, with a traceback per failed thread start. Here the
    thread is started once, at `start()`; sockets are non-blocking and watched with a
    selector, so a slow client holds a connection slot, never the thread. At most
    `MAX_CONNECTIONS` are open (a new one evicts the oldest, so a flood of idle
    connections cannot lock a scraper out), a request must arrive complete within
    `REQUEST_TIMEOUT_S` and be at most `MAX_REQUEST_BYTES`, the answer must be taken
    within `RESPONSE_TIMEOUT_S`. Errors are logged at most once per `LOG_INTERVAL_S`.
    `stop()` returns within ~0.1 s.
    """

    MAX_CONNECTIONS = 32
    MAX_REQUEST_BYTES = 8192
    REQUEST_TIMEOUT_S = 5.0
    RESPONSE_TIMEOUT_S = 10.0
    LOG_INTERVAL_S = 10.0

    def __init__(self, registry: CollectorRegistry, address: str, port: int) -> None:
        self.registry = registry
        self.address = address
        self.port = port
        self.served = 0  # responses completed (any status)
        self.evicted = 0  # connections closed to make room, or timed out
        self._listener: socket.socket | None = None
        self._wake_r: socket.socket | None = None
        self._wake_w: socket.socket | None = None
        self._thread: threading.Thread | None = None
        self._stopping = threading.Event()
        self._last_log: dict[str, float] = {}
        self._suppressed: dict[str, int] = {}

    def start(self) -> int:
        """Bind and serve; returns the bound port (useful with port 0). OSError if it cannot."""
        family = (
            socket.AF_INET6 if ipaddress.ip_address(self.address).version == 6 else socket.AF_INET
        )
        listener = socket.socket(family, socket.SOCK_STREAM)
        try:
            listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            listener.bind((self.address, self.port))
            listener.listen(64)
            listener.setblocking(False)
            self._wake_r, self._wake_w = socket.socketpair()
            self._wake_r.setblocking(False)
            self._wake_w.setblocking(False)
            self._thread = threading.Thread(
                target=self._main, args=(listener,), name="gradientd-metrics", daemon=True
            )
            self._thread.start()
        except BaseException:
            listener.close()
            for s in (self._wake_r, self._wake_w):
                if s is not None:
                    s.close()
            self._wake_r = self._wake_w = None
            raise
        self._listener = listener
        self.port = listener.getsockname()[1]
        return self.port

    @property
    def url(self) -> str:
        host = f"[{self.address}]" if ":" in self.address else self.address
        return f"http://{host}:{self.port}/metrics"

    def stop(self) -> None:
        if self._listener is None:
            return
        self._stopping.set()
        if self._wake_w is not None:
            with contextlib.suppress(OSError):
                self._wake_w.send(b"x")
        if self._thread is not None:
            self._thread.join(timeout=1.0)
        for s in (self._listener, self._wake_r, self._wake_w):
            if s is not None:
                s.close()
        self._listener = self._wake_r = self._wake_w = None
        self._thread = None

    # -- the serving thread ----------------------------------------------------------------
    def _log(self, kind: str, msg: str, *args: object) -> None:
        now = time.monotonic()
        if now - self._last_log.get(kind, -math.inf) < self.LOG_INTERVAL_S:
            self._suppressed[kind] = self._suppressed.get(kind, 0) + 1
            return
        self._last_log[kind] = now
        n = self._suppressed.pop(kind, 0)
        log.warning("metrics server: " + msg + (f" ({n} more since)" if n else ""), *args)

    def _main(self, listener: socket.socket) -> None:
        sel = selectors.DefaultSelector()
        conns: dict[int, _Connection] = {}
        assert self._wake_r is not None
        sel.register(listener, selectors.EVENT_READ, None)
        sel.register(self._wake_r, selectors.EVENT_READ, None)
        try:
            while not self._stopping.is_set():
                try:
                    events = sel.select(timeout=0.5)
                except OSError as exc:  # pragma: no cover - EINTR is retried by Python
                    self._log("select", "select failed: %s", exc)
                    time.sleep(0.1)
                    continue
                now = time.monotonic()
                for key, mask in events:
                    sock = key.fileobj
                    if sock is listener:
                        self._accept(listener, sel, conns, now)
                    elif sock is self._wake_r:
                        with contextlib.suppress(OSError):
                            self._wake_r.recv(64)
                    else:
                        conn = conns.get(key.fd)
                        if conn is not None:
                            self._serve(conn, mask, sel, conns)
                for fd, conn in list(conns.items()):
                    if now > conn.deadline:
                        self.evicted += 1
                        self._close(fd, sel, conns)
        except Exception as exc:  # never let the thread die silently
            log.error("metrics server stopped: %s: %s", type(exc).__name__, exc)
        finally:
            for fd in list(conns):
                self._close(fd, sel, conns)
            sel.close()

    def _accept(
        self, listener: socket.socket, sel: selectors.BaseSelector, conns: dict, now: float
    ) -> None:
        for _ in range(64):  # all pending, bounded per wake-up
            try:
                sock, _addr = listener.accept()
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:  # EMFILE, ENFILE, ENOBUFS: the backlog keeps them
                self._log("accept", "cannot accept a connection: %s", exc.strerror or exc)
                return
            sock.setblocking(False)
            if len(conns) >= self.MAX_CONNECTIONS:  # evict the oldest: newcomers get served
                oldest = min(conns, key=lambda fd: conns[fd].deadline)
                self.evicted += 1
                self._close(oldest, sel, conns)
            conn = _Connection(sock, now + self.REQUEST_TIMEOUT_S)
            conns[sock.fileno()] = conn
            sel.register(sock, selectors.EVENT_READ, None)

    def _close(self, fd: int, sel: selectors.BaseSelector, conns: dict) -> None:
        conn = conns.pop(fd, None)
        if conn is None:
            return
        with contextlib.suppress(KeyError, ValueError, OSError):
            sel.unregister(conn.sock)
        with contextlib.suppress(OSError):
            conn.sock.close()

    def _serve(
        self, conn: _Connection, mask: int, sel: selectors.BaseSelector, conns: dict
    ) -> None:
        fd = conn.sock.fileno()
        try:
            if conn.outbox is None and mask & selectors.EVENT_READ:
                data = conn.sock.recv(4096)
                if not data:
                    self._close(fd, sel, conns)
                    return
                conn.inbox += data
                end = conn.inbox.find(b"\r\n\r\n")
                if end < 0:
                    end = conn.inbox.find(b"\n\n")
                if end < 0:
                    if len(conn.inbox) > self.MAX_REQUEST_BYTES:
                        conn.outbox = memoryview(_response(431, b"request too large\n"))
                    else:
                        return
                else:
                    conn.outbox = memoryview(self._respond(conn.inbox[:end]))
                conn.inbox = b""
                conn.deadline = time.monotonic() + self.RESPONSE_TIMEOUT_S
                sel.modify(conn.sock, selectors.EVENT_WRITE, None)
            if conn.outbox is not None:
                sent = conn.sock.send(conn.outbox)
                conn.outbox = conn.outbox[sent:]
                if not len(conn.outbox):
                    self.served += 1
                    self._close(fd, sel, conns)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:  # reset by the peer, broken pipe: its problem, not ours
            self._close(fd, sel, conns)

    def _respond(self, head: bytes) -> bytes:
        lines = head.decode("latin-1", "replace").splitlines()
        parts = lines[0].split() if lines else []
        if len(parts) < 2:
            return _response(400, b"bad request\n")
        method, target = parts[0], parts[1]
        path = target.split("?", 1)[0]
        if method not in ("GET", "HEAD"):
            return _response(405, b"use GET\n", [("Allow", "GET, HEAD")])
        if path not in ("/metrics", "/"):
            return _response(404, b"not found: metrics are at /metrics\n")
        accept = ""
        for line in lines[1:]:
            name, _, value = line.partition(":")
            if name.strip().lower() == "accept":
                accept = value.strip()
        try:
            encoder, content_type = choose_encoder(accept)
            body = encoder(self.registry)
        except Exception as exc:  # a collector failed: answer 500, log (rate limited)
            self._log("render", "scrape failed: %s: %s", type(exc).__name__, exc)
            return _response(500, b"scrape failed\n")
        return _response(200, body, [("Content-Type", content_type)], head_only=method == "HEAD")


_REASONS = {
    200: "OK",
    400: "Bad Request",
    404: "Not Found",
    405: "Method Not Allowed",
    431: "Request Header Fields Too Large",
    500: "Internal Server Error",
}


def _response(
    status: int,
    body: bytes,
    headers: list[tuple[str, str]] | None = None,
    head_only: bool = False,
) -> bytes:
    fields = [("Content-Length", str(len(body))), ("Connection", "close"), *(headers or [])]
    if not any(k == "Content-Type" for k, _ in fields):
        fields.append(("Content-Type", "text/plain; charset=utf-8"))
    head = f"HTTP/1.0 {status} {_REASONS.get(status, 'Error')}\r\n" + "".join(
        f"{k}: {v}\r\n" for k, v in fields
    )
    return (head + "\r\n").encode("latin-1") + (b"" if head_only else body)
