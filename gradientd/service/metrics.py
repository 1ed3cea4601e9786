"""Prometheus metrics of the daemon, on a registry of its own: the definitions.

Names follow the Prometheus conventions (`promtool check metrics` is clean on a live
scrape, tests/test_monitoring.py): `gradientd_` prefix, base units in the name
(`_seconds`, `_degrees`, `_grams`, `_bytes`), `_total` on counters, no `_created`
series. New metrics: add them here (or, for a value of the hot path or one read at
scrape time, to metrics_scrape.py), named the same way, and add them to the metrics
table of docs/metrics.md.

One `DaemonMetrics` per daemon instance (tests run several), with the process, platform
and GC collectors. Counts the hot path updates per frame are plain numbers (HotCounts),
and values that change per frame but matter only when scraped (input ages, the decoder's
reject counts) are read at scrape time through callbacks, so the hot path pays nothing
for them (metrics_scrape.py). The registry is served over HTTP by metrics_http.py.
"""

from __future__ import annotations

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

from gradientd import __version__
from gradientd.service.metrics_scrape import HotCounts, ScrapeCollector

BUS_STATES = ("error_active", "error_warning", "error_passive", "bus_off")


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
        self.state_rejected = Counter(
            "gradientd_learned_state_rejected_total",
            "Learned-state files not restored at start: set_aside (a bad file, renamed "
            "STATE.bad-<time>), ignored (another car's or method's, too old) or dropped "
            "(restored, then contradicted by the first minutes of driving)",
            ["action"],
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
        for action in ("set_aside", "ignored", "dropped"):
            self.state_rejected.labels(action)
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
        self._scrape = ScrapeCollector(self.hot)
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
        lost: Callable[[], tuple[Mapping[str, int], float]] | None = None,
    ) -> None:
        """Callbacks run at scrape time: signal -> age in s; (message, reason, count) rows;
        samples the estimator ignored, by reason; IMPLAUSIBLE_INPUT estimates, by reason;
        (frames lost by message, the decoder's hold in s)."""
        self._scrape.input_ages = input_ages
        self._scrape.rejects = rejects
        self._scrape.ignored = ignored
        self._scrape.implausible = implausible
        self._scrape.lost = lost
