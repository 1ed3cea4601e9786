"""Prometheus metrics of the daemon, on a registry of its own, served over HTTP.

One `DaemonMetrics` per daemon instance (tests run several), with the process, platform
and GC collectors. Values that change per frame but matter only when scraped (input
ages, the decoder's reject counts) are read at scrape time through callbacks, so the
hot path pays nothing for them.
"""

from __future__ import annotations

import ipaddress
import logging
import socket
import threading
from collections.abc import Callable, Iterable, Mapping
from wsgiref.simple_server import WSGIRequestHandler, WSGIServer, make_server

from prometheus_client import (
    CollectorRegistry,
    Counter,
    Enum,
    Gauge,
    GCCollector,
    Histogram,
    Info,
    PlatformCollector,
    ProcessCollector,
)
from prometheus_client.core import CounterMetricFamily, GaugeMetricFamily
from prometheus_client.exposition import ThreadingWSGIServer, make_wsgi_app
from prometheus_client.registry import Collector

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


class DaemonMetrics:
    """Every metric `gradientd run` exports, each named after Prometheus conventions."""

    def __init__(self) -> None:
        r = self.registry = CollectorRegistry(auto_describe=True)
        ProcessCollector(registry=r)
        PlatformCollector(registry=r)
        GCCollector(registry=r)
        Info("gradientd_build", "gradientd version", registry=r).info({"version": __version__})
        self.frames_received = Counter(
            "gradientd_frames_received_total",
            "CAN frames of mapped messages received (before validation), by message",
            ["message"],
            registry=r,
        )
        self.frames_sent = Counter(
            "gradientd_frames_sent_total", "Output frames sent on the bus", registry=r
        )
        self.send_errors = Counter(
            "gradientd_send_errors_total",
            "Output frames that could not be sent and were dropped, by reason "
            "(tx_queue_full = ENOBUFS, bus_down, other)",
            ["reason"],
            registry=r,
        )
        self.estimates = Counter(
            "gradientd_estimates_total",
            "Estimates made by the streaming estimator (one per speed sample), by status",
            ["status"],
            registry=r,
        )
        self.gradient = Gauge(
            "gradientd_gradient_degrees",
            "Road gradient in the last output frame, degrees, positive uphill (0 unless valid)",
            registry=r,
        )
        self.valid = Gauge(
            "gradientd_gradient_valid", "1 if the last output frame was VALID, else 0", registry=r
        )
        self.status = Enum(
            "gradientd_status",
            "Status carried by the last output frame",
            states=STATUS_NAMES,
            registry=r,
        )
        self.status_code = Gauge(
            "gradientd_status_code",
            "Status code of the last output frame (GradientStatus in the DBC; 0 = VALID)",
            registry=r,
        )
        self.latency = Histogram(
            "gradientd_rx_to_tx_latency_seconds",
            "Kernel receive timestamp of a speed frame to the send of the frame carrying "
            "its estimate",
            buckets=LATENCY_BUCKETS_S,
            registry=r,
        )
        self.reconnects = Counter(
            "gradientd_reconnects_total",
            "Times the bus was reopened after it was lost (interface down or gone)",
            registry=r,
        )
        self.bus_up = Gauge(
            "gradientd_bus_up", "1 while the CAN socket is open and bound, else 0", registry=r
        )
        self.bus_errors = Counter(
            "gradientd_bus_errors_total",
            "CAN error frames by error class (bus_off, controller, protocol, ack, ...)",
            ["error_class"],
            registry=r,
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
            "1 once the bus is open and the first frame was decoded",
            registry=r,
        )
        for reason in ("tx_queue_full", "bus_down", "other"):
            self.send_errors.labels(reason)
        for status in STATUS_NAMES:
            self.estimates.labels(status)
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
        self.status.state(Status.NOT_AVAILABLE.name)
        self.status_code.set(int(Status.NOT_AVAILABLE))
        self._scrape = _ScrapeCollector()
        r.register(self._scrape)

    def set_scrape_sources(
        self,
        input_ages: Callable[[], Mapping[str, float]],
        rejects: Callable[[], Iterable[tuple[str, str, int]]],
        ignored: Callable[[], Mapping[str, int]] | None = None,
    ) -> None:
        """Callbacks run at scrape time: signal -> age in s; (message, reason, count) rows;
        samples the estimator ignored, by reason."""
        self._scrape.input_ages = input_ages
        self._scrape.rejects = rejects
        self._scrape.ignored = ignored


class _ScrapeCollector(Collector):
    """Metrics computed from the daemon's state when Prometheus asks, not per frame."""

    def __init__(self) -> None:
        self.input_ages: Callable[[], Mapping[str, float]] | None = None
        self.rejects: Callable[[], Iterable[tuple[str, str, int]]] | None = None
        self.ignored: Callable[[], Mapping[str, int]] | None = None

    def describe(self):
        return [
            GaugeMetricFamily("gradientd_input_age_seconds", "", labels=["signal"]),
            CounterMetricFamily("gradientd_frames_rejected", "", labels=["message", "reason"]),
            CounterMetricFamily("gradientd_samples_ignored", "", labels=["reason"]),
        ]

    def collect(self):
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
        try:
            if self.ignored is not None:
                for reason, count in sorted(self.ignored().items()):
                    ignored.add_metric([reason], count)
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


class _QuietHandler(WSGIRequestHandler):
    def log_message(self, format, *args):
        """Scrapes are not logged."""


class MetricsServer:
    """/metrics over HTTP in a small thread; `stop()` returns within ~0.1 s."""

    def __init__(self, registry: CollectorRegistry, address: str, port: int) -> None:
        self.registry = registry
        self.address = address
        self.port = port
        self._httpd: WSGIServer | None = None
        self._thread: threading.Thread | None = None

    def start(self) -> int:
        """Bind and serve; returns the bound port (useful with port 0). OSError if it cannot."""
        family = (
            socket.AF_INET6 if ipaddress.ip_address(self.address).version == 6 else socket.AF_INET
        )
        server_class = type("_Server", (ThreadingWSGIServer,), {"address_family": family})
        self._httpd = make_server(
            self.address,
            self.port,
            make_wsgi_app(self.registry),
            server_class,
            handler_class=_QuietHandler,
        )
        self.port = self._httpd.server_address[1]
        self._thread = threading.Thread(
            target=self._httpd.serve_forever,
            kwargs={"poll_interval": 0.05},
            name="gradientd-metrics",
            daemon=True,
        )
        self._thread.start()
        return self.port

    @property
    def url(self) -> str:
        host = f"[{self.address}]" if ":" in self.address else self.address
        return f"http://{host}:{self.port}/metrics"

    def stop(self) -> None:
        if self._httpd is None:
            return
        self._httpd.shutdown()
        self._httpd.server_close()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
        self._httpd = None
        self._thread = None
