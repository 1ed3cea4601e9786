"""Bus errors: CAN error frames of every class, bus-off, and a storm of them.

On vcan a controller's error frames are injected as a driver would deliver them: frames
with CAN_ERR_FLAG in the ID (`cansend vcan0 20000040#...` is bus-off). The daemon must
count them by class, report bus-off (output status BUS_FAULT, gradientd_bus_state), come
back after the controller's restart, and not spin: its CPU is read from /proc/PID/stat.
"""

from __future__ import annotations

import time
from collections import Counter

import faultkit
import hilkit
from faultkit import Car, OutputMonitor, cpu_share, raw_socket

from gradientd.samples import Status

# (class name as the daemon labels it, can_id class bits, data)
SINGLE = [
    ("tx_timeout", 0x001, bytes(8)),
    ("lost_arbitration", 0x002, bytes(8)),
    ("controller", 0x004, bytes([0, 0x04, 0, 0, 0, 0, 0, 0])),  # rx error warning
    ("controller", 0x004, bytes([0, 0x10, 0, 0, 0, 0, 0, 0])),  # rx error passive
    ("protocol", 0x008, bytes([0, 0, 0x02, 0, 0, 0, 0, 0])),  # form error
    ("transceiver", 0x010, bytes(8)),
    ("no_ack", 0x020, bytes(8)),
    ("bus_error", 0x080, bytes(8)),
]
STORM_RATE_HZ = 2000  # error frames per second: a bus full of bit errors at 500 kbit/s
STORM_S = 3.0


def _state(samples, state: str) -> float:
    return hilkit.metric_sum(samples, "gradientd_bus_state", gradientd_bus_state=state)


def _classes(samples) -> Counter[str]:
    out: Counter[str] = Counter()
    for (name, labels), value in samples.items():
        if name == "gradientd_bus_errors_total":
            out[dict(labels)["error_class"]] += int(value)
    return out


def test_error_frames_bus_off_and_storm(vcan, daemon_config, start_daemon):
    injector = raw_socket(vcan, [], faultkit.CAR_PRIORITY)
    sent: Counter[str] = Counter()

    def inject(name: str, bits: int, data: bytes = bytes(8)) -> None:
        injector.send(faultkit.error_frame(bits, data))
        sent[name] += 1

    with OutputMonitor(vcan) as mon, Car(vcan) as car:
        d = start_daemon(daemon_config)
        d.wait_ready()
        mon.wait_status(Status.VALID, 0.0, 20.0, stable=10)
        assert d.proc is not None
        pid = d.proc.pid
        mon.pid = pid
        with cpu_share(pid) as base:
            time.sleep(2.0)

        # 1. one error frame of each class: counted by class, the controller state followed
        for name, bits, data in SINGLE:
            inject(name, bits, data)
        hilkit.wait_until(lambda: _classes(d.metrics()) == sent, 5.0, 0.1, "classes counted")
        assert _state(d.metrics(), "error_passive") == 1

        # 2. bus-off: the output says BUS_FAULT at once, until the controller restarts
        t_off = time.monotonic()
        inject("bus_off", 0x040)
        fault = mon.wait_status(Status.BUS_FAULT, t_off, 2.0)
        assert _state(d.metrics(), "bus_off") == 1
        time.sleep(1.5)  # bus-off holds: no valid frame while the controller is off
        assert {o.status for o in mon.since(fault.mono_s)} == {Status.BUS_FAULT}
        t_restart = time.monotonic()
        inject("restarted", 0x100)
        # (deadlines, not promises: 20 s as for the first VALID; a loaded host took > 5 s)
        back = mon.wait_status(Status.VALID, t_restart, 20.0, stable=5)
        assert _state(d.metrics(), "error_active") == 1

        # 3. a storm: bus-off / restart cycles and protocol errors at STORM_RATE_HZ
        burst = 20
        n_bursts = int(STORM_RATE_HZ * STORM_S / burst)
        t_storm = time.monotonic()
        waited_storm = faultkit.runqueue_wait_s(pid)
        with cpu_share(pid) as storm:
            m0 = time.monotonic()
            for k in range(n_bursts):
                for j in range(burst):
                    if j == 0:
                        inject("bus_off", 0x040)
                    elif j == 1:
                        inject("restarted", 0x100)
                    else:
                        inject("protocol", 0x008, bytes([0, 0, 0x04, 0, 0, 0, 0, 0]))
                delay = m0 + (k + 1) * burst / STORM_RATE_HZ - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
            storm_wall = time.monotonic() - m0
        during = mon.since(t_storm)
        inject("restarted", 0x100)  # the controller is back
        t_end = time.monotonic()
        final = mon.wait_status(Status.VALID, t_end, 20.0, stable=5)

        # 4. bus-off and a silent bus (the car's frames stop too): nothing to do, so the
        # daemon must sleep between its output cycles, not spin on the socket
        inject("bus_off", 0x040)
        for name in car.enabled:
            car.enabled[name] = False
        time.sleep(0.5)
        with cpu_share(pid) as idle:
            time.sleep(3.0)
        for name in car.enabled:
            car.enabled[name] = True
        inject("restarted", 0x100)

        m = hilkit.wait_until(
            lambda: m if _classes(m := d.metrics()) == sent else None,
            10.0,
            0.2,
            "every error frame counted",
        )
        kernel_drops = hilkit.metric_sum(m, "gradientd_kernel_dropped_frames_total")
        d.check_alive()
        n_storm = n_bursts * burst
        per_frame_us = (storm["cpu_s"] - base["share"] * storm["wall_s"]) / n_storm * 1e6
        print(
            f"error frames sent {dict(sent)}; storm {n_storm} frames in {storm_wall:.2f} s "
            f"({n_storm / storm_wall:.0f}/s); daemon CPU (share of one core): with the car "
            f"{base['share']:.1%}, in the storm {storm['share']:.1%} "
            f"({per_frame_us:.0f} us per error frame above the baseline), bus-off on a "
            f"silent bus {idle['share']:.1%}; BUS_FAULT {(fault.mono_s - t_off) * 1e3:.0f} ms "
            f"after bus-off, VALID {(back.mono_s - t_restart):.2f} s after the restart and "
            f"{(final.mono_s - t_end):.2f} s after the storm; kernel drops {kernel_drops:.0f}"
        )
        # no valid frame during the storm once its first bus-off was read (it is held
        # BUS_FAULT for bus_fault_hold_s after each bus-off and restart), every frame counted
        first_fault = next(o.mono_s for o in during if o.status == Status.BUS_FAULT)
        # read within 0.2 s of the daemon's own time (what load took meanwhile, the guest
        # stalled or the daemon waiting for its CPU, does not count against it)
        first = next(o for o in during if o.status == Status.BUS_FAULT)
        taken = faultkit.load_taken_s(car, t_storm, first_fault, waited_storm, first.loop_waited_s)
        assert first_fault - t_storm - taken < 0.2
        assert Status.VALID not in {o.status for o in during if first_fault <= o.mono_s < t_end}
        assert kernel_drops == 0
        # does not spin: bounded work per error frame, and asleep when there is nothing
        # UML: ~25 us per syscall, and a loaded host inflates the guest's CPU accounting
        # (measured 133-411 us here); a real kernel is far cheaper. A sanity bound only:
        # the spin test proper is the silent bus below.
        assert per_frame_us < 1500
        # a spinning loop reads ~100 %; the output cycle alone (a BUS_FAULT frame every
        # 20 ms) is a few % in UML, inflated by tick-sampled accounting on a loaded host
        # (10.3 % seen at host load 7): the bound tells spinning from sleeping, no more
        assert idle["share"] < 0.25
    injector.close()
    log = d.log_text()
    assert faultkit.daemon_log_problems(log) == []
    # state changes are logged, rate limited: not one line per error frame
    assert log.count("bus vcan0:") < 20


def test_bus_off_without_a_restart_is_cleared_when_the_link_is_reopened(
    vcan, daemon_config, start_daemon
):
    """Issue #15 item 6: one bus-off error frame with no restart frame after it (a
    controller without restart-ms) latched BUS_FAULT for ever, even across a link down/up,
    which resets the controller. The reopen of the bus now clears it."""
    injector = raw_socket(vcan, [], faultkit.CAR_PRIORITY)
    try:
        with OutputMonitor(vcan) as mon, Car(vcan):
            d = start_daemon(daemon_config)
            d.wait_ready()
            mon.wait_status(Status.VALID, 0.0, 20.0, stable=10)
            t_off = time.monotonic()
            injector.send(faultkit.error_frame(0x040))  # bus-off, never restarted
            fault = mon.wait_status(Status.BUS_FAULT, t_off, 2.0)
            time.sleep(2.0)  # far beyond bus_fault_hold_s: still latched, as it must be
            latched = {o.status for o in mon.since(fault.mono_s)}
            faultkit.sh("ip", "link", "set", vcan, "down")
            time.sleep(0.5)
            faultkit.sh("ip", "link", "set", vcan, "up")
            t_up = time.monotonic()
            valid = mon.wait_status(Status.VALID, t_up, 10.0, stable=5)
            m = d.metrics()
            d.check_alive()
    finally:
        injector.close()
    print(
        f"bus-off without restart: BUS_FAULT {(fault.mono_s - t_off) * 1e3:.0f} ms after it, "
        f"held {sorted(Status(s).name for s in latched)} for 2 s; VALID "
        f"{(valid.mono_s - t_up) * 1e3:.0f} ms after the link came back up"
    )
    assert latched == {Status.BUS_FAULT}
    assert _state(m, "error_active") == 1
    assert "cleared by the reopen" in d.log_text()
    assert faultkit.daemon_log_problems(d.log_text()) == []
