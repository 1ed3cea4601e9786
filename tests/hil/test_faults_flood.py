"""A flood of the speed message (issue #15 items 3 and 7): every speed frame makes an
estimate, and the daemon answers speed frames at once, so an attacker flooding that ID
drives the daemon harder than any other ID can.

Promises: the daemon's own transmissions do not grow with the attacker's traffic (at
most one output frame per output period), SIGTERM ends it within 1 s however hard it is
flooded, and no frame is sent once the signal is handled. Before this was bounded a
flood raised the output to 75 frames/s, SIGTERM took 4.0-5.5 s and 175-239 frames went
out after it.
"""

from __future__ import annotations

import re
import signal
import subprocess
import time

import faultkit
import hilkit
import pytest
from faultkit import Car, OutputMonitor

from gradientd.samples import Status

SPEED_ID = "0B0"  # WHEEL_SPEEDS in dbc/gradientd.dbc: no counter/checksum, forgeable
PERIOD_S = 0.02  # can.output_period_s of the example config


def test_speed_id_flood_bounds_the_output_and_sigterm_ends_it_at_once(
    vcan, daemon_config, start_daemon, can_utils, premise
):
    with OutputMonitor(vcan) as mon, Car(vcan) as car:
        d = start_daemon(daemon_config)
        d.wait_ready()
        mon.pid = d.proc.pid
        mon.wait_status(Status.VALID, 0.0, 20.0, stable=5)
        payload = car.pack("WHEEL_SPEEDS", 0.0, 0).hex().upper()  # a plausible 72 km/h
        tx0, t0 = hilkit.tx_packets(vcan), time.monotonic()
        with hilkit.cangen(vcan, SPEED_ID, gap_ms=0, burst=64, data=payload):
            time.sleep(3.0)
            t1 = time.monotonic()
            offered = (hilkit.tx_packets(vcan) - tx0) / (t1 - t0)
            window = [o for o in mon.since(t0 + 0.5) if o.mono_s <= t1]
            assert d.proc is not None
            t_sig = time.monotonic()
            d.signal(signal.SIGTERM)
            try:
                rc, took, stalled = faultkit.wait_exit(d.proc, car, 5.0)
            except subprocess.TimeoutExpired:
                pytest.fail("still running 5 s after SIGTERM under the flood")
        after = mon.since(t_sig)
    rate = len(window) / (t1 - t0 - 0.5)
    log = d.log_text()
    handled = re.search(
        r"SIGTERM: stopping, nothing is sent from now on \((\d+) frames sent\)", log
    )
    final = re.search(r"stopping: \d+ frames in, (\d+) frames out", log)
    print(
        f"speed-ID flood: {offered:,.0f} frames/s offered (car included); output "
        f"{rate:.1f} frames/s (1/period = {1 / PERIOD_S:.0f}); SIGTERM -> exit {rc} after "
        f"{took * 1e3:.0f} ms ({stalled * 1e3:.0f} ms of it taken by load); output "
        f"frames seen after the signal {len(after)}; frames sent when handled / at exit: "
        f"{handled and handled.group(1)} / {final and final.group(1)}"
    )
    # a real flood, not a trickle: 40x the speed message's own 50 frames/s, where every
    # frame answered at once would be 40x the output bound (cangen here offers ~3 k
    # frames/s in a guest at half speed, 5-10 k at full speed; 1,976 at host load 6.5).
    # Short of it the test proves nothing: skipped outside CI, failed in CI.
    premise(offered > 2_000, f"cangen offered {offered:,.0f} frames/s, 2,000 needed")
    assert rate <= 1.1 / PERIOD_S  # at most one frame per output period (+10 % jitter)
    assert rc == 0
    # within 1 s of the daemon's own time (what load took meanwhile, the whole guest
    # stalled or the daemon waiting for its CPU, does not count against it)
    assert took - stalled < 1.0
    assert handled is not None and final is not None
    assert handled.group(1) == final.group(1)  # not one frame after the handler ran
    # sent between kill(2) and the handler (a callback: <= 0.2 s of the daemon's own time,
    # at most one frame per period), and whatever load held up meanwhile
    assert len(after) <= 10 + stalled * 1.1 / PERIOD_S
    assert faultkit.daemon_log_problems(log) == []
