"""Metrics scraped for real over HTTP on 127.0.0.1, port 0."""

from __future__ import annotations

import math
import time
import urllib.error
import urllib.request

import pytest
from prometheus_client.parser import text_string_to_metric_families

from gradientd.samples import Signal, Status
from gradientd.service.metrics import DaemonMetrics
from gradientd.service.metrics_http import MetricsServer


def scrape(url: str) -> dict[tuple[str, tuple], float]:
    text = urllib.request.urlopen(url, timeout=5).read().decode()
    out = {}
    for family in text_string_to_metric_families(text):
        for s in family.samples:
            out[(s.name, tuple(sorted(s.labels.items())))] = s.value
    return out


@pytest.fixture
def served():
    metrics = DaemonMetrics()
    server = MetricsServer(metrics.registry, "127.0.0.1", 0)
    server.start()
    yield metrics, server
    server.stop()


def test_bound_port_is_reported_and_names_follow_conventions(served):
    _metrics, server = served
    assert server.port > 0
    assert server.url == f"http://127.0.0.1:{server.port}/metrics"
    text = urllib.request.urlopen(server.url, timeout=5).read().decode()
    types = {f.name: f.type for f in text_string_to_metric_families(text)}
    for name, kind in (
        ("gradientd_frames_received", "counter"),  # exposed as ..._total
        ("gradientd_frames_sent", "counter"),
        ("gradientd_send_errors", "counter"),
        ("gradientd_estimates", "counter"),
        ("gradientd_gradient_degrees", "gauge"),
        ("gradientd_status", "stateset"),
        ("gradientd_rx_to_tx_latency_seconds", "histogram"),
        ("gradientd_reconnects", "counter"),
        ("gradientd_bus_errors", "counter"),
        ("gradientd_queue_dropped_frames", "counter"),
        ("gradientd_kernel_dropped_frames", "counter"),
        ("gradientd_input_age_seconds", "gauge"),
        ("process_resident_memory_bytes", "gauge"),
        ("python_info", "gauge"),
    ):
        assert types.get(name) in (kind, "gauge" if kind == "stateset" else kind), name
    values = scrape(server.url)
    # Initialised label sets appear at zero before anything happened.
    assert values[("gradientd_send_errors_total", (("reason", "tx_queue_full"),))] == 0
    assert values[("gradientd_status", (("gradientd_status", "NOT_AVAILABLE"),))] == 1


def test_values_and_scrape_callbacks_reach_the_scrape(served):
    metrics, server = served
    hot = metrics.hot
    hot.set_messages(["WHEEL_SPEEDS", "ENGINE_DATA"])
    hot.received["WHEEL_SPEEDS"] += 3
    hot.estimates[Status.VALID] += 2
    hot.sent += 5
    hot.grade_deg = 2.5
    hot.grade_std_deg = 0.3
    hot.mass_kg = 2150.0
    hot.status = Status.VALID
    hot.source = 1  # FUSED
    hot.observe_latency(0.0003)
    hot.observe_latency(0.0018)
    hot.observe_latency(7.0)
    metrics.set_scrape_sources(
        lambda: {"vehicle_speed": 0.02, "engine_torque": math.inf},
        lambda: [("ENGINE_DATA", "checksum", 4)],
    )
    v = scrape(server.url)
    assert v[("gradientd_frames_received_total", (("message", "WHEEL_SPEEDS"),))] == 3
    assert v[("gradientd_frames_received_total", (("message", "ENGINE_DATA"),))] == 0
    assert v[("gradientd_estimates_total", (("status", "VALID"),))] == 2
    assert v[("gradientd_estimates_total", (("status", "INPUT_STALE"),))] == 0
    assert v[("gradientd_frames_sent_total", ())] == 5
    assert v[("gradientd_status_code", ())] == 0
    assert v[("gradientd_gradient_degrees", ())] == 2.5
    assert v[("gradientd_gradient_stddev_degrees", ())] == 0.3
    assert v[("gradientd_estimated_mass_grams", ())] == 2150000.0
    assert v[("gradientd_status", (("gradientd_status", "VALID"),))] == 1
    assert v[("gradientd_status", (("gradientd_status", "NOT_AVAILABLE"),))] == 0
    assert v[("gradientd_gradient_source", (("source", "FUSED"),))] == 1
    assert v[("gradientd_gradient_source", (("source", "FORCE_BALANCE"),))] == 0
    bucket = "gradientd_rx_to_tx_latency_seconds_bucket"
    assert v[(bucket, (("le", "0.0005"),))] == 1
    assert v[(bucket, (("le", "0.002"),))] == 2
    assert v[(bucket, (("le", "+Inf"),))] == 3
    assert v[("gradientd_rx_to_tx_latency_seconds_count", ())] == 3
    assert v[("gradientd_rx_to_tx_latency_seconds_sum", ())] == pytest.approx(7.0021)
    assert v[("gradientd_input_age_seconds", (("signal", "vehicle_speed"),))] == 0.02
    assert v[("gradientd_input_age_seconds", (("signal", "engine_torque"),))] == math.inf
    key = ("gradientd_frames_rejected_total", (("message", "ENGINE_DATA"), ("reason", "checksum")))
    assert v[key] == 4


def test_suspect_signal_names_the_last_output_frames_input(served):
    """Issue #25: gradientd_suspect_signal{signal} is 1 for the input the last output
    frame names (every estimator input has a series, all 0 when none is named)."""
    metrics, server = served
    v = scrape(server.url)
    speed = ("gradientd_suspect_signal", (("signal", "vehicle_speed"),))
    brake = ("gradientd_suspect_signal", (("signal", "brake_pressure"),))
    assert v[speed] == 0 and v[brake] == 0
    metrics.hot.suspect = Signal.BRAKE_PRESSURE
    metrics.hot.status = Status.IMPLAUSIBLE_INPUT
    v = scrape(server.url)
    assert v[brake] == 1 and v[speed] == 0
    assert sum(val for (name, _), val in v.items() if name == "gradientd_suspect_signal") == 1
    metrics.hot.suspect = None
    v = scrape(server.url)
    assert v[brake] == 0


def test_two_instances_do_not_share_values(served):
    _metrics, server = served
    other = DaemonMetrics()
    other.reconnects.inc()
    other.hot.sent += 1
    values = scrape(server.url)
    assert values[("gradientd_reconnects_total", ())] == 0
    assert values[("gradientd_frames_sent_total", ())] == 0


def test_a_failing_callback_does_not_break_the_scrape(served):
    metrics, server = served

    def broken():
        raise RuntimeError("boom")

    metrics.set_scrape_sources(broken, broken)
    assert ("gradientd_frames_sent_total", ()) in scrape(server.url)


def test_stop_is_quick_and_frees_the_port(monkeypatch):
    """stop() wakes the serving thread through its pipe instead of waiting for the select
    timeout: with a select that never times out on its own, the thread has still ended
    when stop() returns (stop joins it for at most 1 s). A wall-time bound (< 0.5 s) broke
    under host load, and passed about half the time without the wake-up too."""
    import selectors

    from gradientd.service import metrics_http

    class NoTimeout(selectors.DefaultSelector):  # type: ignore[misc,valid-type]
        def select(self, timeout=None):
            return super().select(None)

    monkeypatch.setattr(metrics_http.selectors, "DefaultSelector", NoTimeout)
    server = MetricsServer(DaemonMetrics().registry, "127.0.0.1", 0)
    server.start()
    url, thread = server.url, server._thread
    assert ("gradientd_frames_sent_total", ()) in scrape(url)
    t0 = time.monotonic()
    server.stop()
    print(f"stop() took {(time.monotonic() - t0) * 1e3:.1f} ms")
    assert thread is not None and not thread.is_alive()
    with pytest.raises(urllib.error.URLError):
        urllib.request.urlopen(url, timeout=1)


def test_ipv6_loopback_if_available():
    metrics = DaemonMetrics()
    server = MetricsServer(metrics.registry, "::1", 0)
    try:
        server.start()
    except OSError:
        pytest.skip("no IPv6 loopback on this machine")
    try:
        assert server.url.startswith("http://[::1]:")
        assert ("gradientd_frames_sent_total", ()) in scrape(server.url)
    finally:
        server.stop()


def test_dashboard_queries_only_exported_metrics(served):
    """dashboards/gradientd.json must not chart a metric the daemon does not export."""
    import json
    import re
    from pathlib import Path

    metrics, server = served
    metrics.hot.set_messages(["WHEEL_SPEEDS"])
    metrics.hot.count_error_frame(0x040)
    metrics.set_scrape_sources(
        lambda: {"vehicle_speed": 0.1},
        lambda: [("ENGINE_DATA", "bad_checksum", 1)],
        lambda: {"out_of_order": 0},
    )
    exported = {name for name, _ in scrape(server.url)}
    board = json.loads((Path(__file__).parents[2] / "dashboards" / "gradientd.json").read_text())
    exprs = [t["expr"] for p in board["panels"] for t in p["targets"]]
    used = {m for e in exprs for m in re.findall(r"\b((?:gradientd|process)_[a-z_]+)\b", e)}
    assert used, "no metric found in the dashboard"
    assert used <= exported, sorted(used - exported)
