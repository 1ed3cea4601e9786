"""The daemon's per-frame counts (HotCounts) and the metrics made of them when scraped.

The daemon's one thread updates HotCounts without locks (plain numbers, no Prometheus
call on the hot path); ScrapeCollector turns them into metric families when Prometheus
asks, together with the values read through the daemon's callbacks at that moment
(input ages, decoder rejects, samples ignored, implausible estimates).
"""

from __future__ import annotations

import logging
import math
from bisect import bisect_left
from collections.abc import Callable, Iterable, Mapping

from prometheus_client.core import (
    CounterMetricFamily,
    GaugeMetricFamily,
    HistogramMetricFamily,
)
from prometheus_client.registry import Collector
from prometheus_client.utils import floatToGoString

from gradientd.can.codec import SUSPECT_CODES
from gradientd.samples import SOURCE_NAMES, Signal, Status

SUSPECT_SIGNALS = tuple(SUSPECT_CODES)  # each has a gradientd_suspect_signal series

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
        "source",
        "status",
        "suspect",
    )

    def __init__(self) -> None:
        self.received: dict[str, int] = {"unmapped": 0}  # message -> frames received
        self.estimates = [0] * 16  # by Status value
        self.sent = 0  # output frames sent
        self.grade_deg = 0.0  # in the last output frame
        self.grade_std_deg = 0.0  # its one-sigma uncertainty (0 when the method gives none)
        self.mass_kg = 0.0  # estimated mass (0 when the method does not estimate it)
        self.status = Status.NOT_AVAILABLE  # of the last output frame
        self.suspect: Signal | None = None  # the input it names (issue #25)
        self.source = -1  # where its gradient came from (Estimate.source; -1 not VALID)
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


class ScrapeCollector(Collector):
    """Metrics computed from the daemon's state when Prometheus asks, not per frame."""

    def __init__(self, hot: HotCounts) -> None:
        self.hot = hot
        self.input_ages: Callable[[], Mapping[str, float]] | None = None
        self.rejects: Callable[[], Iterable[tuple[str, str, int]]] | None = None
        self.ignored: Callable[[], Mapping[str, int]] | None = None
        self.implausible: Callable[[], Mapping[str, int]] | None = None
        self.lost: Callable[[], tuple[Mapping[str, int], float]] | None = None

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
            GaugeMetricFamily("gradientd_gradient_source", "", labels=["source"]),
            HistogramMetricFamily("gradientd_rx_to_tx_latency_seconds", ""),
            GaugeMetricFamily("gradientd_input_age_seconds", "", labels=["signal"]),
            CounterMetricFamily("gradientd_frames_rejected", "", labels=["message", "reason"]),
            CounterMetricFamily("gradientd_samples_ignored", "", labels=["reason"]),
            CounterMetricFamily("gradientd_implausible_estimates", "", labels=["reason"]),
            CounterMetricFamily("gradientd_frames_lost", "", labels=["message"]),
            GaugeMetricFamily("gradientd_integrity_hold_seconds", ""),
            GaugeMetricFamily("gradientd_suspect_signal", "", labels=["signal"]),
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
        lost = CounterMetricFamily(
            "gradientd_frames_lost",
            "Frames of messages with a rolling counter that never arrived intact (lost on "
            "the bus or rejected for their checksum), by message, as the counter tells",
            labels=["message"],
        )
        hold = GaugeMetricFamily(
            "gradientd_integrity_hold_seconds",
            "How long frames are held before use, so that a forged frame is found first",
        )
        try:
            if self.lost is not None:
                by_message, hold_s = self.lost()
                for message, count in sorted(by_message.items()):
                    lost.add_metric([message], count)
                hold.add_metric([], hold_s)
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
        yield lost
        yield hold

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
        suspects = GaugeMetricFamily(
            "gradientd_suspect_signal",
            "1 for the input the last output frame names as no longer trusted (its "
            "SuspectSignal, issue #25), 0 for the others",
            labels=["signal"],
        )
        named = h.suspect
        for sig in SUSPECT_SIGNALS:
            suspects.add_metric([sig.value], 1.0 if sig is named else 0.0)
        if named is not None and named not in SUSPECT_CODES:
            suspects.add_metric([named.value], 1.0)
        yield suspects
        sources = GaugeMetricFamily(
            "gradientd_gradient_source",
            "Where the last output frame's VALID gradient came from (GradientSource in the "
            "DBC; 1 for the current one, all 0 when not VALID)",
            labels=["source"],
        )
        for code, name in SOURCE_NAMES.items():
            sources.add_metric([name], 1.0 if code == h.source else 0.0)
        yield sources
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
