"""Signal faults: inputs that stop, never come, or come malformed, forged or spoofed.

Each mapped message stops in turn: the output goes INPUT_STALE within the staleness
timeout of its signals (from the DBC cycle times) and recovers on its own; never seen
since start it says INPUT_MISSING. Malformed frames (wrong DLC, short data, out-of-range
raw values, bad counters, bad checksums) and a spoofing sender at twice the rate are
counted by reason and never used: they carry values (3000 N*m, 300 bar) that would put
the estimate OUTSIDE_ENVELOPE if any were.
"""

from __future__ import annotations

import math
import time
from collections import Counter

import faultkit
import hilkit
import pytest
from faultkit import MESSAGE_SIGNALS, Car, OutputMonitor

from gradientd.config import load_config
from gradientd.samples import Signal, Status

REQUIRED = ("ENGINE_DATA", "WHEEL_SPEEDS", "TRANSMISSION_DATA", "BRAKE_DATA")
SLACK_S = 0.15  # UML scheduling and the 1.5-period output tick on top of the timeout


def _ages(m) -> dict[str, float]:
    return {
        dict(labels)["signal"]: value
        for (name, labels), value in m.items()
        if name == "gradientd_input_age_seconds"
    }


def _rejects(m) -> Counter[tuple[str, str]]:
    out: Counter[tuple[str, str]] = Counter()
    for (name, labels), value in m.items():
        if name == "gradientd_frames_rejected_total":
            lab = dict(labels)
            out[(lab["message"], lab["reason"])] = int(value)
    return out


def test_each_input_stops_goes_stale_and_recovers(vcan, daemon_config, start_daemon):
    staleness = load_config(daemon_config).estimator.staleness_s
    results = []
    with OutputMonitor(vcan) as mon, Car(vcan) as car:
        d = start_daemon(daemon_config)
        d.wait_ready()
        mon.pid = d.proc.pid
        mon.wait_status(Status.VALID, 0.0, 20.0, stable=10)
        for name in (*REQUIRED, "INCLINOMETER"):
            timeout = max(staleness[Signal(s)] for s in MESSAGE_SIGNALS[name])
            car.enabled[name] = False
            t_stop = time.monotonic()
            waited_stop = faultkit.runqueue_wait_s(d.proc.pid)
            if name == "INCLINOMETER":  # the benchmark reference only: the estimate goes on
                time.sleep(1.0)
                assert {o.status for o in mon.since(t_stop)} == {Status.VALID}
                ages = _ages(d.metrics())
                assert ages["inclinometer"] > timeout
                car.enabled[name] = True
                results.append(f"{name}: stays VALID")
                continue
            stale = mon.wait_status(Status.INPUT_STALE, t_stop, 3.0, stable=3)
            ages = _ages(d.metrics())
            t_resume = time.monotonic()
            # what load took meanwhile (the guest stalled, the daemon waited for its CPU)
            stalled = faultkit.load_taken_s(
                car, t_stop, stale.mono_s, waited_stop, stale.loop_waited_s
            )
            stalled_before_ages = car.stalled_s(t_resume - 1.0, t_resume, longest=True)
            car.enabled[name] = True
            valid = mon.wait_status(Status.VALID, t_resume, 5.0, stable=5)
            between = mon.since(stale.mono_s)
            between = [o for o in between if o.mono_s < t_resume]
            delay = stale.mono_s - t_stop
            results.append(
                f"{name}: INPUT_STALE {delay * 1e3:.0f} ms after it stopped "
                f"(timeout {timeout * 1e3:.0f} ms), VALID {(valid.mono_s - t_resume) * 1e3:.0f} "
                f"ms after it resumed"
            )
            assert delay - stalled <= timeout + SLACK_S
            # nothing valid while it was away, and the stale input is the one named by age
            assert {o.status for o in between} == {Status.INPUT_STALE}
            for s in MESSAGE_SIGNALS[name]:
                assert ages[s] > staleness[Signal(s)]
            others = [s for n in REQUIRED if n != name for s in MESSAGE_SIGNALS[n]]
            assert all(ages[s] < 0.5 + stalled_before_ages for s in others)
    print("; ".join(results))
    assert faultkit.daemon_log_problems(d.log_text()) == []


def test_inputs_never_seen_are_input_missing(vcan, daemon_config, start_daemon):
    with OutputMonitor(vcan) as mon, Car(vcan) as car:
        for name in car.enabled:
            car.enabled[name] = False
        d = start_daemon(daemon_config)
        d.wait_metrics()
        order = ["ENGINE_DATA", "TRANSMISSION_DATA", "BRAKE_DATA", "WHEEL_SPEEDS"]
        missing = {s for n in order for s in MESSAGE_SIGNALS[n]} - {"engine_speed"}
        for name in order:
            t = time.monotonic()
            mon.wait_status(Status.INPUT_MISSING, t, 5.0, stable=5)
            ages = _ages(d.metrics())
            for s in missing:
                if s in ages:
                    assert math.isinf(ages[s]), (s, ages)
            car.enabled[name] = True
            missing -= set(MESSAGE_SIGNALS[name])
            time.sleep(0.3)
        t = time.monotonic()
        valid = mon.wait_status(Status.VALID, t, 10.0, stable=5)
        assert valid
    assert faultkit.daemon_log_problems(d.log_text()) == []


def test_malformed_frames_counted_by_reason_never_used(vcan, daemon_config, start_daemon):
    n = 50
    with OutputMonitor(vcan) as mon, Car(vcan) as car:
        d = start_daemon(daemon_config)
        d.wait_ready()
        mon.wait_status(Status.VALID, 0.0, 20.0, stable=10)
        time.sleep(0.5)
        before = d.metrics()
        eng = car.packers["ENGINE_DATA"].frame_id
        brk = car.packers["BRAKE_DATA"].frame_id
        inc = car.packers["INCLINOMETER"].frame_id

        def forged_engine(counter: int, t: float, bad: str) -> tuple[int, bytes]:
            if bad == "checksum":  # the next counter, right values, wrong checksum
                data = bytearray(car.pack("ENGINE_DATA", t, (counter + 1) & 0xF, EngineTorque=3000))
                data[7] ^= 0x5A
            else:  # a repeated counter with a valid checksum (a replayed frame)
                data = bytearray(car.pack("ENGINE_DATA", t, counter, EngineTorque=3000))
            return eng, bytes(data)

        def forged_brake(counter: int, t: float) -> tuple[int, bytes]:
            data = bytearray(car.pack("BRAKE_DATA", t, (counter + 1) & 0xF, BrakePressure=300))
            data[3] ^= 0xFF
            return brk, bytes(data)

        heavy = car.pack("ENGINE_DATA", 0.0, 0, EngineTorque=3000)
        expected = {
            ("ENGINE_DATA", "short_data"): lambda c, t: (eng, heavy[:5]),
            ("BRAKE_DATA", "bad_dlc"): lambda c, t: (brk, forged_brake(c, t)[1] + b"\0" * 4),
            ("INCLINOMETER", "out_of_range"): lambda c, t: (inc, b"\xff\x7f\x01\x00"),
            ("ENGINE_DATA", "bad_checksum"): lambda c, t: forged_engine(c, t, "checksum"),
            ("ENGINE_DATA", "bad_counter"): lambda c, t: forged_engine(c, t, "counter"),
            ("BRAKE_DATA", "bad_checksum"): forged_brake,
        }
        t_inject = time.monotonic()
        for (message, reason), make in expected.items():
            # a replayed counter is a fork (two frames on one counter: evidence of a second
            # sender, gradientd.can.sequence): one every 4 frames keeps ENGINE_DATA refused
            # while they come; the other faults next to every good frame
            car.add_extra(message, make, n, every=4 if reason == "bad_counter" else 1)
        hilkit.wait_until(lambda: car.extras_pending() == 0, 20.0, 0.1, "injection done")
        time.sleep(0.3)
        after = d.metrics()
        outputs = mon.since(t_inject)
    got = _rejects(after) - _rejects(before)
    statuses = Counter(Status(o.status).name for o in outputs)
    print(f"injected {n} of each; rejected by (message, reason): {dict(got)}; {statuses}")
    replayed = ("ENGINE_DATA", "bad_counter")
    for key in expected:
        if key != replayed:
            assert got[key] == n, (key, got)
    # a frame with a repeated counter every 40 ms is a second sender: after the first
    # break (bad_counter) the message is refused while they come (second_sender), the
    # real frames with them; never a replayed frame used
    assert got[replayed] >= 1 and got[("ENGINE_DATA", "second_sender")] > n // 2, got
    # never used: not one estimate left the envelope; the output VALID, or INPUT_STALE
    # while ENGINE_DATA is refused, or INPUT_INVALID where a repeated counter withdrew the
    # torque (which of the two frames was the replay cannot be told)
    envelope = hilkit.metric_sum(
        after, "gradientd_estimates_total", status="OUTSIDE_ENVELOPE"
    ) - hilkit.metric_sum(before, "gradientd_estimates_total", status="OUTSIDE_ENVELOPE")
    assert envelope == 0
    assert len(outputs) > 50
    assert {o.status for o in outputs} <= {
        Status.VALID,
        Status.INPUT_STALE,
        Status.INPUT_INVALID,
        Status.WARMING_UP,
    }
    assert Status.VALID in {o.status for o in outputs}
    assert faultkit.daemon_log_problems(d.log_text()) == []


@pytest.mark.parametrize("follow", [False, True], ids=["own_counter", "follows_real_counter"])
def test_spoofing_sender_at_twice_the_rate_is_never_used(
    vcan, daemon_config, start_daemon, premise, follow: bool
):
    """A second node sends ENGINE_DATA at twice its rate with its own valid counter and
    checksum sequence (MessagePacker fills both) and a forged torque. Interleaved with the
    real ECU's frames the two sequences fork or take turns at every real frame (evidence
    of a second sender, gradientd.can.sequence): the output must never carry a gradient
    computed from the forged torque; it says INPUT_INVALID (the torque withdrawn at the
    verdict) or INPUT_STALE instead. The spoofer's first frame continues the real
    sequence by chance once in 16 runs, and always when its counters follow the real ones
    (`follow`): it is held 2.5 cycles like every frame (gradientd.can.codec) and dropped
    when the real ECU's next frame contradicts it, so no output sees its torque."""
    with OutputMonitor(vcan) as mon, Car(vcan) as car:
        d = start_daemon(daemon_config)
        d.wait_ready()
        mon.wait_status(Status.VALID, 0.0, 20.0, stable=10)
        time.sleep(0.5)
        before = d.metrics()
        t_spoof = time.monotonic()
        car.spoof("ENGINE_DATA", {"EngineTorque": 3000}, follow=follow)
        time.sleep(3.0)
        car.spoof("ENGINE_DATA", None)
        spoofed = car.spoofed["ENGINE_DATA"]
        t_end = time.monotonic()
        during = [o for o in mon.since(t_spoof) if o.mono_s < t_end]
        after = d.metrics()
        back = mon.wait_status(Status.VALID, t_end, 5.0, stable=5)
    got = _rejects(after) - _rejects(before)
    envelope = hilkit.metric_sum(
        after, "gradientd_estimates_total", status="OUTSIDE_ENVELOPE"
    ) - hilkit.metric_sum(before, "gradientd_estimates_total", status="OUTSIDE_ENVELOPE")
    statuses = Counter(Status(o.status).name for o in during)
    # the torque's last value withdrawn by the codec (a NaN sample the estimator counts)
    withdrawn = hilkit.metric_sum(
        after, "gradientd_samples_ignored_total", reason="invalid"
    ) - hilkit.metric_sum(before, "gradientd_samples_ignored_total", reason="invalid")
    print(
        f"spoofer sent {spoofed} ENGINE_DATA frames in 3 s; rejected {dict(got)}; "
        f"{withdrawn:.0f} withdrawn; output statuses while spoofed {dict(statuses)}; VALID "
        f"again {(back.mono_s - t_end) * 1e3:.0f} ms after it stopped"
    )
    # the spoofer's rate is the test's premise (600 frames nominal; 247 at host load 16):
    # outside CI a shortfall skips with the load, in CI it fails (conftest.premise)
    premise(spoofed > 300, f"the spoofer sent {spoofed} ENGINE_DATA frames in 3 s, not > 300")
    assert withdrawn >= 1
    refused = got[("ENGINE_DATA", "bad_counter")] + got[("ENGINE_DATA", "second_sender")]
    assert refused > spoofed // 2 and got[("ENGINE_DATA", "second_sender")] > 0
    assert envelope == 0, "a spoofed torque reached the estimator"
    # invalid rather than spoofed: withdrawn or stale (or warming up again when a run of
    # real frames got through while the spoofer's thread lagged), never a value computed
    # from the forgery
    assert {Status.INPUT_INVALID, Status.INPUT_STALE} & {o.status for o in during}
    assert statuses["IMPLAUSIBLE_INPUT"] == 0  # (one could, before the hold: the forgery)
    assert {o.status for o in during} <= {
        Status.VALID, Status.INPUT_STALE, Status.INPUT_INVALID, Status.WARMING_UP,
        Status.IMPLAUSIBLE_INPUT,
    }  # fmt: skip
