"""Soak, short: scripts/soak-live.py's run for a few tens of seconds (the hour is not CI).

Resident memory flat and no counter anomaly: every frame the car sent received, one
estimate per speed frame, no rejects, drops or pipeline errors, counters monotonic.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import hilkit

SOAK_S = 30.0


def _soak_module():
    path = hilkit.REPO / "scripts" / "soak-live.py"
    spec = importlib.util.spec_from_file_location("soak_live", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["soak_live"] = module  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module


def test_short_live_soak_memory_flat_no_counter_anomaly(vcan, can_utils, tmp_path: Path, premise):
    soak = _soak_module()
    res = soak.soak(SOAK_S, tmp_path, channel=vcan, sample_s=2.0, background_gap_ms=2.0)
    print(
        f"soak {SOAK_S:.0f} s: RSS {res.rss_start_mib:.1f} -> {res.rss_end_mib:.1f} MiB "
        f"(max {res.rss_max_mib:.1f}), CPU {res.cpu_share:.1%}, car frames "
        f"{sum(res.car_sent.values())}, background {res.background_frames}, estimates "
        f"{res.estimates}, statuses {res.statuses}; anomalies {res.anomalies}"
    )
    assert res.anomalies == []  # among them: one estimate per speed frame the car sent
    assert res.rss_end_mib - res.rss_start_mib < 1.0
    # the test's premise, not the daemon's promise: the car (a Python thread in the
    # guest) sends fewer frames than its 50 Hz when the host is slow; a soak at under
    # half the rate soaks too little (skipped outside CI, failed in CI)
    speed_sent = res.car_sent.get("WHEEL_SPEEDS", 0)
    premise(speed_sent > 0.4 * 50 * SOAK_S, f"the car sent {speed_sent} speed frames")
    assert res.statuses.get("VALID", 0) > 0.8 * res.outputs_seen
