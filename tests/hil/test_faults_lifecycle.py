"""Lifecycle: SIGTERM/SIGINT end it within 1 s, SIGHUP with a bad config keeps the old one,
and a hung pipeline stops the watchdog pings (so systemd's WatchdogSec restarts it).

The hung pipeline is a deliberately stalled estimator: `faultkit.FaultyEstimator`,
registered as a test-only estimator method by faultkit's launcher (production code has
no hook), blocks in push() once the test writes `hang` into its control file.
"""

from __future__ import annotations

import itertools
import signal
import subprocess
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import faultkit
import hilkit
import pytest
from faultkit import Car, OutputMonitor

from gradientd.samples import Status

WATCHDOG_USEC = 1_000_000  # WatchdogSec=1: pings every 0.5 s


@dataclass
class FaultyDaemon(hilkit.Daemon):
    """The daemon started through faultkit's launcher (test-only estimator method)."""

    @property
    def argv(self) -> list[str]:
        return faultkit.launcher_argv(self.config, *self.extra_args)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_signal_ends_it_within_a_second_under_traffic(sig, vcan, daemon_config, start_daemon):
    with OutputMonitor(vcan) as mon, Car(vcan):
        d = start_daemon(daemon_config)
        d.wait_ready()
        mon.wait_status(Status.VALID, 0.0, 20.0, stable=5)
        assert d.proc is not None
        t0 = time.monotonic()
        d.signal(sig)
        try:
            rc = d.proc.wait(5.0)
        except subprocess.TimeoutExpired:
            pytest.fail(f"still running 5 s after {sig.name}")
        took = time.monotonic() - t0
    print(f"{sig.name}: exit {rc} after {took * 1e3:.0f} ms")
    assert rc == 0
    assert took < 1.0
    assert "STOPPING=1" in d.notify.poll() or d.notify.values("STOPPING") == ["1"]
    assert faultkit.daemon_log_problems(d.log_text()) == []


def test_sighup_with_a_bad_config_keeps_the_old_one(vcan, daemon_config, start_daemon):
    good = daemon_config.read_text()
    with OutputMonitor(vcan) as mon, Car(vcan):
        d = start_daemon(daemon_config)
        d.wait_ready()
        mon.wait_status(Status.VALID, 0.0, 20.0, stable=5)
        t0 = time.monotonic()
        for bad in (
            good.replace("vehicle:", "vehicle: [", 1),  # not YAML
            good.replace("daemon:", "daemon:\n  no_such_key: 1", 1),  # unknown key
            good.replace("mass_kg: 1950.0", "mass_kg: -5", 1),  # invalid value
        ):
            assert bad != good
            daemon_config.write_text(bad)
            d.signal(signal.SIGHUP)
            time.sleep(0.5)
        refused = hilkit.metric_sum(d.metrics(), "gradientd_config_reloads_total", result="refused")
        t_last = time.monotonic()
        window = mon.since(t0)
        # the old pipeline goes on estimating after the refusals
        still = mon.wait_status(Status.VALID, t_last, 5.0, stable=5)
        daemon_config.write_text(good)
        d.signal(signal.SIGHUP)
        applied = hilkit.wait_until(
            lambda: hilkit.metric_sum(
                d.metrics(), "gradientd_config_reloads_total", result="applied"
            ),
            5.0,
            0.1,
            "good config applied",
        )
        d.check_alive()
    gaps = [b.mono_s - a.mono_s for a, b in itertools.pairwise(window)]
    print(
        f"3 bad reloads refused ({refused:.0f}), then 1 applied ({applied:.0f}); output "
        f"frames meanwhile {len(window)}, largest gap {max(gaps) * 1e3:.0f} ms"
    )
    assert refused == 3
    statuses = Counter(Status(o.status).name for o in window)
    print(
        f"statuses while the bad configs were refused: {dict(statuses)}; VALID "
        f"{(still.mono_s - t_last) * 1e3:.0f} ms after the last refusal"
    )
    # the old config kept running: frames every cycle, and estimates (a car frame late
    # under a loaded VM may make the estimate go stale or warm up for a moment)
    assert set(statuses) <= {"VALID", "WARMING_UP", "INPUT_STALE"}
    assert statuses["VALID"] > 0
    assert max(gaps) < 0.5  # 20 ms cycle; a loaded VM stalls for up to ~150 ms
    log = d.log_text()
    assert log.count("reload refused, keeping the running config") == 3
    assert "no_such_key" in log and "mass_kg" in log
    assert faultkit.daemon_log_problems(log) == []


def _faulty_config(tmp_path: Path, port: int) -> Path:
    return hilkit.write_config(
        tmp_path / "faulty.yaml",
        metrics_port=port,
        overrides={"estimator": {"method": faultkit.TEST_METHOD}},
    )


def _pings(d: hilkit.Daemon, for_s: float = 0.0) -> list[float]:
    """Receive times of WATCHDOG=1 so far, polling every 10 ms for `for_s` first (the
    notify socket stamps a datagram when it is read, so it must be read promptly)."""
    assert d.notify is not None
    end = time.monotonic() + for_s
    while True:
        d.notify.poll()
        if time.monotonic() >= end:
            break
        time.sleep(0.01)
    return [t for t, f in d.notify.messages if f.get("WATCHDOG") == "1"]


def test_hung_estimator_stops_the_watchdog_pings(vcan, tmp_path, metrics_port):
    control = tmp_path / "fault"
    control.write_text("")
    d = FaultyDaemon(
        config=_faulty_config(tmp_path, metrics_port),
        log_path=tmp_path / "faulty.log",
        metrics_port=metrics_port,
        watchdog_usec=WATCHDOG_USEC,
        env={faultkit.FAULT_FILE_ENV: str(control)},
    )
    try:
        with OutputMonitor(vcan) as mon, Car(vcan):
            d.start()
            d.wait_ready()
            mon.wait_status(Status.VALID, 0.0, 20.0, stable=5)
            healthy = [t for t in _pings(d, 2.5) if t > time.monotonic() - 2.4]
            control.write_text("hang")
            t_hang = time.monotonic()
            pings = _pings(d, 3.0)
            d.check_alive()  # hung, not dead: only the watchdog can tell
            after = [t for t in pings if t > t_hang]
            frames_after = mon.since(t_hang + 0.1)
    finally:
        d.proc.kill() if d.proc is not None else None
        d.stop()
    steady = [b - a for a, b in itertools.pairwise(healthy)]
    print(
        f"watchdog pings while healthy every {max(steady) * 1e3:.0f} ms at most; "
        f"after the hang {len(after)} ping(s) in 3 s; output frames after it {len(frames_after)}"
    )
    assert len(healthy) >= 4 and max(steady) < 0.75  # every 0.5 s (WatchdogSec/2)
    # at most one ping already on its way when the estimator hung, then silence: systemd
    # with WatchdogSec=1 kills and restarts the service (Restart=on-failure)
    assert len(after) <= 1
    assert not after or after[-1] - t_hang < 0.2
    assert len(frames_after) == 0  # a hung pipeline sends nothing, never a stale "valid"


def test_raising_estimator_is_counted_and_output_invalid(vcan, tmp_path, metrics_port):
    control = tmp_path / "fault"
    control.write_text("")
    d = FaultyDaemon(
        config=_faulty_config(tmp_path, metrics_port),
        log_path=tmp_path / "faulty.log",
        metrics_port=metrics_port,
        env={faultkit.FAULT_FILE_ENV: str(control)},
    )
    try:
        with OutputMonitor(vcan) as mon, Car(vcan):
            d.start()
            d.wait_ready()
            mon.wait_status(Status.VALID, 0.0, 20.0, stable=5)
            control.write_text("raise")
            t_raise = time.monotonic()
            stale = mon.wait_status(Status.INPUT_STALE, t_raise, 2.0, stable=3)
            time.sleep(2.0)
            m = d.metrics()
            d.check_alive()
            during = mon.since(stale.mono_s)
            control.write_text("")
            t_ok = time.monotonic()
            back = mon.wait_status(Status.VALID, t_ok, 5.0, stable=5)
    finally:
        d.stop()
    errors = hilkit.metric_sum(m, "gradientd_pipeline_errors_total", stage="estimate")
    print(
        f"raising estimator: {errors:.0f} pipeline errors counted, INPUT_STALE after "
        f"{(stale.mono_s - t_raise) * 1e3:.0f} ms, VALID {(back.mono_s - t_ok) * 1e3:.0f} ms "
        f"after the fault cleared"
    )
    assert errors > 100
    assert {o.status for o in during} == {Status.INPUT_STALE}
    log = d.log_text()
    assert log.count("estimate error (skipped)") <= 2  # rate limited
    assert "Traceback" not in log
