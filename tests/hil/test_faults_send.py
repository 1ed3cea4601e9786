"""Send failures: the tx queue is full and nobody takes frames off it (ENOBUFS).

On a real controller this happens when no node ACKs: the driver stops the queue, the
qdisc fills (txqueuelen, default 10) and `send` fails with ENOBUFS. vcan never stops
its queue: `ip link set vcan0 txqueuelen 1` alone does NOT reproduce it (measured:
20,000 back-to-back sends, no error), because vcan transmits synchronously. What does is
a qdisc that holds frames and never releases them: a `prio` root whose band for socket
priority 0 (the daemon's) is a `plug` qdisc of 64 bytes, i.e. a tx queue of 4 frames
that nobody drains. The car's socket has SO_PRIORITY 6 (band 0), so its frames flow.
"""

from __future__ import annotations

import time

import faultkit
import hilkit
import pytest
from faultkit import Car, OutputMonitor, rss_bytes, sh

from gradientd.samples import Status

JAM_S = 6.0


def _jam(channel: str) -> None:
    sh("tc", "qdisc", "add", "dev", channel, "root", "handle", "1:", "prio")
    plug = ("plug", "limit", "64")  # bytes: 4 frames
    sh("tc", "qdisc", "add", "dev", channel, "parent", "1:2", "handle", "20:", *plug)


def _unjam(channel: str) -> None:
    sh("tc", "qdisc", "del", "dev", channel, "root", check=False)


def test_enobufs_counted_bounded_and_estimate_keeps_running(vcan, daemon_config, start_daemon):
    if not (faultkit.modprobe("sch_prio") and faultkit.modprobe("sch_plug")):
        missing = "sch_prio/sch_plug kernel modules not available"
        (pytest.fail if faultkit.required() else pytest.skip)(missing)
    with OutputMonitor(vcan) as mon, Car(vcan):
        d = start_daemon(daemon_config)
        d.wait_ready()
        mon.wait_status(Status.VALID, 0.0, 20.0, stable=10)
        assert d.proc is not None
        pid = d.proc.pid
        before = d.metrics()
        _jam(vcan)
        try:
            t_jam = time.monotonic()
            time.sleep(1.0)
            m1 = d.metrics()
            rss1 = rss_bytes(pid)
            time.sleep(JAM_S - 1.0)
            m2 = d.metrics()
            rss2 = rss_bytes(pid)
            d.check_alive()
            through = len(mon.since(t_jam + 0.1))
        finally:
            _unjam(vcan)
        t_free = time.monotonic()
        back = mon.wait_status(Status.VALID, t_free, 5.0, stable=5)

    def delta(m, name, **labels):
        return hilkit.metric_sum(m, name, **labels) - hilkit.metric_sum(before, name, **labels)

    full = delta(m2, "gradientd_send_errors_total", reason="tx_queue_full")
    sent = delta(m2, "gradientd_frames_sent_total")
    # from 1 s into the jam on (the queue's 4 frames long taken): not one frame went out
    sent_jammed = sent - delta(m1, "gradientd_frames_sent_total")
    est1 = delta(m1, "gradientd_estimates_total")
    est2 = delta(m2, "gradientd_estimates_total")
    valid2 = delta(m2, "gradientd_estimates_total", status="VALID")
    print(
        f"jammed {JAM_S:.0f} s: send errors tx_queue_full {full:.0f}, frames sent {sent:.0f} "
        f"({sent_jammed:.0f} after the first second), estimates {est2:.0f} ({valid2:.0f} VALID), "
        f"RSS {rss1 / 2**20:.1f} -> {rss2 / 2**20:.1f} MiB, frames through {through}, "
        f"VALID frames again {(back.mono_s - t_free) * 1e3:.0f} ms after the queue drained"
    )
    # every output frame of the jam failed and was counted (50 Hz), none got through
    assert full >= 0.8 * 50 * JAM_S
    assert sent_jammed == 0
    assert through == 0
    # the estimate kept running at the speed-frame rate (50 Hz) and stayed valid
    assert est2 - est1 >= 0.8 * 50 * (JAM_S - 1.0)
    assert valid2 >= 0.8 * est2
    # nothing piles up: no queue drops, no memory growth while sends fail
    assert delta(m2, "gradientd_queue_dropped_frames_total") == 0
    assert rss2 - rss1 < 1 << 20
    log = d.log_text()
    assert faultkit.daemon_log_problems(log) == []
    # rate limited: one line per send_error_log_interval_s (10 s), not one per frame
    assert log.count("output frame dropped") <= 2
