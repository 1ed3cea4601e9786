"""Lifecycle: SIGTERM/SIGINT end it within 1 s, SIGHUP with a bad config keeps the old one,
and a hung pipeline stops the watchdog pings (so systemd's WatchdogSec restarts it).

The hung pipeline is a deliberately stalled estimator: `faultkit.FaultyEstimator`,
registered as a test-only estimator method by faultkit's launcher (production code has
no hook), blocks in push() once the test writes `hang` into its control file.
"""

from __future__ import annotations

import itertools
import os
import signal
import subprocess
import time
from collections import Counter
from collections.abc import Callable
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
    with OutputMonitor(vcan) as mon, Car(vcan) as car:
        d = start_daemon(daemon_config)
        d.wait_ready()
        mon.wait_status(Status.VALID, 0.0, 20.0, stable=5)
        assert d.proc is not None
        d.signal(sig)
        try:
            rc, took, stalled = faultkit.wait_exit(d.proc, car, 5.0)
        except subprocess.TimeoutExpired:
            pytest.fail(f"still running 5 s after {sig.name}")
    print(
        f"{sig.name}: exit {rc} after {took * 1e3:.0f} ms, of which load took "
        f"{stalled * 1e3:.0f} ms (the guest stalled, or the daemon waited for its CPU)"
    )
    assert rc == 0
    # within 1 s of the daemon's own time: what a loaded host took from it meanwhile (the
    # whole guest stalled, or its one CPU shared out too thin) does not count against it
    assert took - stalled < 1.0
    assert "STOPPING=1" in d.notify.poll() or d.notify.values("STOPPING") == ["1"]
    assert faultkit.daemon_log_problems(d.log_text()) == []


def test_sighup_with_a_bad_config_keeps_the_old_one(vcan, daemon_config, start_daemon):
    good = daemon_config.read_text()
    with OutputMonitor(vcan) as mon, Car(vcan) as car:
        d = start_daemon(daemon_config)
        d.wait_ready()
        mon.pid = d.proc.pid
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
        own, gap, stall = faultkit.own_gap(faultkit.output_gaps(window, car))
    print(
        f"3 bad reloads refused ({refused:.0f}), then 1 applied ({applied:.0f}); output "
        f"frames meanwhile {len(window)}, largest own gap {own * 1e3:.0f} ms (a gap of "
        f"{gap * 1e3:.0f} ms, load took {stall * 1e3:.0f} ms of it)"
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
    # 20 ms cycle: no gap of 0.5 s beyond what load took at the time (a loaded host
    # stalls the guest for up to ~0.8 s, or shares its CPU out too thin for the daemon)
    assert own < 0.5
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
        with OutputMonitor(vcan) as mon, Car(vcan) as car:
            d.start()
            d.wait_ready()
            assert d.proc is not None
            mon.pid = d.proc.pid
            mon.wait_status(Status.VALID, 0.0, 20.0, stable=5)
            healthy = [t for t in _pings(d, 2.5) if t > time.monotonic() - 2.4]
            time.sleep(0.1)  # an output frame after the last ping (its run-queue reading)
            # each interval between pings beyond what load took of it (the guest's longest
            # stall within it, or the daemon loop's wait for the CPU)
            outputs = list(mon.outputs)
            steady = [
                b - a - max(car.stalled_s(a, b, longest=True),
                            faultkit.loop_waited_s(outputs, a, b) or 0.0)
                for a, b in itertools.pairwise(healthy)
            ]  # fmt: skip
            control.write_text("hang")
            t_hang = time.monotonic()
            pings = _pings(d, 3.0)
            d.check_alive()  # hung, not dead: only the watchdog can tell
            after = [t for t in pings if t > t_hang]
            late = [t - t_hang - car.stalled_s(t_hang, t) for t in after]
            frames_after = mon.since(t_hang + 0.1)
    finally:
        d.proc.kill() if d.proc is not None else None
        d.stop()
    print(
        f"watchdog pings while healthy every {max(steady) * 1e3:.0f} ms at most (beyond what "
        f"load took); after the hang {len(after)} ping(s) in 3 s; output frames after "
        f"it {len(frames_after)}"
    )
    # every 0.5 s (WatchdogSec/2), not counting what load took (a stall of the whole
    # guest, the car's thread stopped too, or the loop waiting for the guest's CPU)
    assert len(healthy) >= 4 and max(steady) < 0.75
    # at most one ping already on its way when the estimator hung, then silence: systemd
    # with WatchdogSec=1 kills and restarts the service (Restart=on-failure)
    assert len(after) <= 1
    assert not late or late[-1] < 0.2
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


# -- bounded reload and start (issue #15 item 3, issue #14 item 1) ------------------------


def _refused_count(d: hilkit.Daemon) -> float:
    return hilkit.metric_sum(d.metrics(), "gradientd_config_reloads_total", result="refused")


def _applied_count(d: hilkit.Daemon) -> float:
    return hilkit.metric_sum(d.metrics(), "gradientd_config_reloads_total", result="applied")


def _refused(d: hilkit.Daemon) -> int:
    return d.log_text().count("reload refused, keeping the running config")


def _reloaded(d: hilkit.Daemon) -> int:
    return d.log_text().count("config reloaded from")


def _bomb(good: str) -> str:
    """A "billion laughs" document: 9 aliases of 9 aliases, 9**9 values once expanded."""
    lines = ["laugh0: &l0 [x, x, x, x, x, x, x, x, x]"]
    lines += [f"laugh{k}: &l{k} [{', '.join([f'*l{k - 1}'] * 9)}]" for k in range(1, 9)]
    return good + "\n" + "\n".join(lines) + "\n"


def test_hostile_configs_by_sighup_are_refused_at_once(vcan, tmp_path, daemon_config, start_daemon):
    """Every case a reload must refuse within a second, the output never stalling: before,
    an alias bomb stalled the output for 27.8 s, /dev/zero as the config or DBC ended in
    a MemoryError, and a FIFO blocked the reload (and every later one) for ever."""
    good = daemon_config.read_text()
    dbc_line = next(line for line in good.splitlines() if line.strip().startswith("dbc:"))
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    big_dbc = tmp_path / "big.dbc"
    big_dbc.write_text(
        hilkit.DBC.read_text().replace(
            "BO_ 224 INCLINOMETER: 4 INC", "BO_ 224 INCLINOMETER: 100000 INC"
        )
    )
    cases: dict[str, Callable[[], None]] = {
        "alias bomb": lambda: daemon_config.write_text(_bomb(good)),
        "nested 5,000 deep": lambda: daemon_config.write_text(
            good + "deep: " + "[" * 5000 + "]" * 5000 + "\n"
        ),
        "5,000-digit number": lambda: daemon_config.write_text(
            good.replace("mass_kg: 1950.0", "mass_kg: " + "9" * 5000, 1)
        ),
        "config is /dev/zero": lambda: _link(daemon_config, Path("/dev/zero")),
        "config is a FIFO": lambda: _link(daemon_config, fifo),
        "DBC is a FIFO": lambda: daemon_config.write_text(good.replace(dbc_line, f"  dbc: {fifo}")),
        "DBC is /dev/zero": lambda: daemon_config.write_text(
            good.replace(dbc_line, "  dbc: /dev/zero")
        ),
        "DBC message of 100,000 bytes": lambda: daemon_config.write_text(
            good.replace(dbc_line, f"  dbc: {big_dbc}")
        ),
    }
    took: dict[str, float] = {}
    with OutputMonitor(vcan) as mon, Car(vcan) as car:
        d = start_daemon(daemon_config)
        d.wait_ready()
        mon.pid = d.proc.pid
        mon.wait_status(Status.VALID, 0.0, 20.0, stable=5)
        t_first = time.monotonic()
        for name, inject in cases.items():
            before = _refused_count(d)
            inject()
            t0 = time.monotonic()
            waited0 = faultkit.runqueue_wait_s(d.proc.pid)
            d.signal(signal.SIGHUP)
            try:
                hilkit.wait_until(lambda b=before: _refused_count(d) > b, 5.0, 0.02, name)
            except TimeoutError:
                pytest.fail(f"{name}: no 'reload refused' within 5 s")
            took[name] = time.monotonic() - t0
            took[name] -= faultkit.load_taken_s(  # the daemon's own time
                car, t0, t0 + took[name], waited0, faultkit.runqueue_wait_s(d.proc.pid)
            )
            _link(daemon_config, None, good)  # the good config back for the next case
        window = mon.since(t_first)
        # and the daemon still applies a good reload afterwards
        applied0 = _applied_count(d)
        d.signal(signal.SIGHUP)
        hilkit.wait_until(lambda: _applied_count(d) > applied0, 5.0, 0.05, "good reload")
        rss = faultkit.rss_bytes(d.proc.pid)
        d.check_alive()
        own, gap, stall = faultkit.own_gap(faultkit.output_gaps(window, car))
    print(
        "refused in (beyond what load took): "
        + ", ".join(f"{k} {v * 1e3:.0f} ms" for k, v in took.items())
        + f"; output frames meanwhile {len(window)}, largest own gap {own * 1e3:.0f} ms "
        f"(a gap of {gap * 1e3:.0f} ms, load took {stall * 1e3:.0f} ms of it); "
        f"RSS after {rss / 2**20:.1f} MiB"
    )
    assert all(v < 1.0 for v in took.values()), took
    # the output never stalled (20 ms cycle) beyond what load took
    assert own < 0.5
    assert rss < 100 * 2**20  # no expansion happened (48-50 MiB normally)
    log = d.log_text()
    assert log.count("reload refused, keeping the running config") == len(cases)
    assert "nested deeper than" in log or "exceeded maximum nesting depth" in log  # (libyaml)
    for needle in (
        "aliases expand to more than",
        "a number of 5,000 characters",
        "is a character device, not a regular file",
        "is a FIFO (named pipe), not a regular file",
        "length 100000 is more than 64 bytes",
    ):
        assert needle in log, needle
    assert faultkit.daemon_log_problems(log) == []


def _link(path: Path, target: Path | None, text: str = "") -> None:
    """Make `path` a symlink to `target`, or (target None) a regular file with `text`."""
    path.unlink()
    if target is None:
        path.write_text(text)
    else:
        path.symlink_to(target)


@pytest.mark.parametrize("how", ["dbc-fifo", "hanging-estimator"])
def test_stuck_reload_is_abandoned_and_sigterm_still_ends_it(how, vcan, tmp_path, metrics_port):
    """A reload that blocks (a DBC path that is a FIFO; an estimator whose construction
    never returns, standing for a file system that hangs) must neither stop later
    reloads nor the exit: it is abandoned after daemon.reload_timeout_s. Before, every
    later SIGHUP waited behind it and SIGTERM left the process alive (joined at exit)."""
    control = tmp_path / "fault"
    control.write_text("")
    config = hilkit.write_config(
        tmp_path / "stuck.yaml",
        metrics_port=metrics_port,
        overrides={"estimator": {"method": faultkit.TEST_METHOD}},
    )
    good = config.read_text()
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    dbc_line = next(line for line in good.splitlines() if line.strip().startswith("dbc:"))

    def stick() -> None:
        if how == "dbc-fifo":
            config.write_text(good.replace(dbc_line, f"  dbc: {fifo}"))
        else:
            control.write_text("hang_init")

    def unstick() -> None:
        config.write_text(good)
        control.write_text("")

    d = FaultyDaemon(
        config=config,
        log_path=tmp_path / "stuck.log",
        metrics_port=metrics_port,
        env={faultkit.FAULT_FILE_ENV: str(control)},
    )
    try:
        with OutputMonitor(vcan) as mon, Car(vcan) as car:
            d.start()
            d.wait_ready()
            assert d.proc is not None
            mon.pid = d.proc.pid
            mon.wait_status(Status.VALID, 0.0, 20.0, stable=5)
            # 0. the yardstick: a good reload of the same config, its output meanwhile (a
            #    reload's work shares the daemon's CPU and GIL with the output: gaps of up
            #    to 89 ms at rest, 430 ms at host load 10 with the car's thread on time)
            # (waits read the daemon's log: scraping /metrics every 0.1 s costs the daemon
            # CPU and GIL time, which under host load held its output up by 0.5 s)
            t_base = time.monotonic()
            d.signal(signal.SIGHUP)
            # (the waits are hang guards: the bounds are asserted below, beyond what load
            # took; at host load 16 a good reload took more than 15 s of the guest's time)
            hilkit.wait_until(lambda: _reloaded(d) >= 1, 60.0, 0.05, "good reload applied")
            time.sleep(max(0.0, t_base + 1.0 - time.monotonic()))
            base_own, _, _ = faultkit.own_gap(faultkit.output_gaps(mon.since(t_base), car))
            # 1. a stuck reload: refused (at once for the FIFO, after the timeout for the
            #    hang), the output meanwhile unchanged
            stick()
            t0 = time.monotonic()
            waited0 = faultkit.runqueue_wait_s(d.proc.pid)
            d.signal(signal.SIGHUP)
            hilkit.wait_until(lambda: _refused(d) >= 1, 60.0, 0.05, "stuck reload refused")
            t_refused = time.monotonic() - t0
            refused_stalled = faultkit.load_taken_s(
                car, t0, t0 + t_refused, waited0, faultkit.runqueue_wait_s(d.proc.pid)
            )
            time.sleep(max(0.0, t0 + 1.0 - time.monotonic()))  # at least 1 s of output
            window = mon.since(t0)
            window_s = time.monotonic() - t0
            own, gap, stall = faultkit.own_gap(faultkit.output_gaps(window, car))
            # 2. a good reload after it is applied
            unstick()
            d.signal(signal.SIGHUP)
            hilkit.wait_until(lambda: _reloaded(d) >= 2, 60.0, 0.05, "later reload applied")
            # 2b. the yardstick for a window that long: the largest gap of as long a window
            #     without a stuck reload grows with its length under host load (the hang's
            #     ~10 s against the good reload's 1 s: 0.81 s beside two CPU hogs)
            t_quiet = time.monotonic()
            time.sleep(window_s)
            quiet_own, _, _ = faultkit.own_gap(faultkit.output_gaps(mon.since(t_quiet), car))
            # 3. SIGTERM while a reload is stuck ends the process within a second
            stick()
            d.signal(signal.SIGHUP)
            time.sleep(0.5)
            d.signal(signal.SIGTERM)
            try:
                rc, took, stalled = faultkit.wait_exit(d.proc, car, 5.0)
            except subprocess.TimeoutExpired:
                pytest.fail("still running 5 s after SIGTERM with a reload stuck")
    finally:
        if d.proc is not None and d.proc.poll() is None:
            d.proc.kill()
        d.stop()
    print(
        f"{how}: stuck reload refused after {t_refused:.2f} s ({refused_stalled:.2f} s of it "
        f"taken by load), output meanwhile {len(window)} frames (largest own gap "
        f"{own * 1e3:.0f} ms: a gap of {gap * 1e3:.0f} ms, load took "
        f"{stall * 1e3:.0f} ms of it; during a good reload {base_own * 1e3:.0f} ms, in as "
        f"long a window after it {quiet_own * 1e3:.0f} ms), a "
        f"later reload applied; SIGTERM during a stuck reload: exit {rc} after "
        f"{took * 1e3:.0f} ms ({stalled * 1e3:.0f} ms taken by load)"
    )
    assert rc == 0
    # the daemon's own times, beyond what load took meanwhile (the whole guest stalled,
    # or its CPU shared out too thin): a 0.78 s output gap under host load once failed a
    # plain 0.5 s bound, gaps of 1.1 s came with the car on time and the daemon's loop
    # waiting for the CPU.
    # The output: no gap of 0.5 s more than a good reload's, or an as long window's, in the
    # same run (a reload that blocked the loop would stop it for the whole second, or for
    # ever)
    assert took - stalled < 1.0
    assert own < 0.5 + max(base_own, quiet_own)
    log = d.log_text()
    assert "reload refused" in log
    if how == "hanging-estimator":
        assert "abandoned" in log  # timed out (daemon.reload_timeout_s, 10 s by default)
        assert t_refused - refused_stalled < 10.0 + 1.0
    else:
        assert t_refused - refused_stalled < 1.0 and "is a FIFO (named pipe)" in log
    assert faultkit.daemon_log_problems(log) == []


def test_ready_once_the_bus_is_open_and_status_waits_for_traffic(vcan, daemon_config, start_daemon):
    """Issue #14: READY=1 once the config is loaded and the bus open, not at the first
    frame (a car that is off would keep `systemctl start` waiting); STATUS= says "waiting
    for traffic" until frames come, then the usual status."""
    d = start_daemon(daemon_config)
    t_ready = d.wait_ready(30.0)
    assert d.notify is not None
    time.sleep(0.3)
    ready_status = [f.get("STATUS", "") for _, f in d.notify.snapshot() if f.get("READY") == "1"]
    m = d.metrics()
    with OutputMonitor(vcan) as mon, Car(vcan):
        valid = mon.wait_status(Status.VALID, 0.0, 20.0, stable=5)
        hilkit.wait_until(
            lambda: any("running on" in v for v in d.notify.values("STATUS")),
            10.0,
            0.1,
            "STATUS running",
        )
    print(
        f"READY=1 with no traffic ({ready_status}); VALID {valid.mono_s - t_ready:.1f} s "
        f"after READY once the car started"
    )
    assert ready_status and "waiting for traffic" in ready_status[0]
    assert hilkit.metric_sum(m, "gradientd_frames_received_total") == 0  # truly no traffic
    assert hilkit.metric_sum(m, "gradientd_ready") == 1


def test_listen_only_estimates_but_never_transmits(vcan, tmp_path, daemon_config, start_daemon):
    """Issue #14: `--listen-only` (and daemon.listen_only) estimates and serves metrics
    but sends no frame: candump sees none of gradientd's ID while the car runs."""
    capture = tmp_path / "listen.log"
    with hilkit.candump(capture, vcan, ["3A0:7FF"]), Car(vcan):
        d = start_daemon(daemon_config, "--listen-only")
        d.wait_ready()
        m = hilkit.wait_until(
            lambda: (
                m
                if hilkit.metric_sum(m := d.metrics(), "gradientd_estimates_total", status="VALID")
                >= 100
                else None
            ),
            30.0,
            0.2,
            "100 VALID estimates",
        )
        time.sleep(1.0)
        m = d.metrics()
    frames, dropped = hilkit.read_candump(capture)
    estimates = hilkit.metric_sum(m, "gradientd_estimates_total")
    print(
        f"listen-only: {estimates:.0f} estimates, gradient "
        f"{hilkit.metric_sum(m, 'gradientd_gradient_degrees'):+.2f} deg, "
        f"{len(frames)} frames of 0x3A0 on the bus"
    )
    assert frames == [] and dropped == 0
    assert hilkit.metric_sum(m, "gradientd_frames_sent_total") == 0
    assert hilkit.metric_sum(m, "gradientd_listen_only") == 1
    assert hilkit.metric_sum(m, "gradientd_gradient_valid") == 1
    assert "listen-only" in d.log_text()


def test_a_missing_interface_is_explained_with_the_fix(vcan, tmp_path, metrics_port, start_daemon):
    """Issue #14: the log names the reason (errno) and the fix; READY=1 once it exists."""
    channel = "vcan7"
    faultkit.sh("ip", "link", "delete", channel, check=False)
    config = hilkit.write_config(
        tmp_path / "vcan7.yaml", channel=channel, metrics_port=metrics_port
    )
    d = start_daemon(config)
    try:
        line = hilkit.wait_until(
            lambda: next((x for x in d.log_text().splitlines() if "cannot open" in x), None),
            30.0,
            0.1,
            "the reason in the log",
        )
        assert d.notify is not None
        assert d.notify.values("READY") == []
        faultkit.sh("ip", "link", "add", "dev", channel, "type", "vcan")
        faultkit.sh("ip", "link", "set", channel, "up")
        d.wait_ready(10.0)
    finally:
        faultkit.sh("ip", "link", "delete", channel, check=False)
    print(f"missing interface: {line.split(' ', 2)[-1]}")
    assert f"no such interface {channel} (ENODEV)" in line
    assert f"ip link add dev {channel} type vcan" in line
