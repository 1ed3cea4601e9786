"""The daemon pipeline on python-can's virtual bus and on a real kernel datagram socket.

Unit level: these use the virtual bus (software only), and, for the raw-socket receive
path, an AF_UNIX datagram socket pair carrying `struct can_frame`s, since this machine's
kernel has no CAN. The same daemon on a real vcan is tested in tests/hil/.
"""

from __future__ import annotations

import asyncio
import contextlib
import errno
import itertools
import math
import os
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
import urllib.request
from pathlib import Path

import can
import pytest
import yaml
from prometheus_client import generate_latest
from prometheus_client.parser import text_string_to_metric_families

from gradientd.can.codec import FrameDecoder, MessagePacker
from gradientd.can.socket_reader import CAN_ERR_FLAG
from gradientd.config import load_config
from gradientd.estimation import make_estimator
from gradientd.samples import Signal, Status
from gradientd.service.clock import ScaledClock
from gradientd.service.daemon import Daemon
from gradientd.service.notify import Notifier
from gradientd.service.pipeline import Overrides

REPO = Path(__file__).resolve().parents[2]
EXAMPLE = str(REPO / "configs" / "jaguar-xkr.yaml")
CONFIG = REPO / "configs" / "jaguar-xkr.yaml"
SPEED = 5.0  # playback speed of the synthetic drives (x real time)


@pytest.fixture(scope="module")
def config():
    return load_config(CONFIG)


def write_config(path: Path, **sections: dict) -> Path:
    doc = yaml.safe_load(CONFIG.read_text())
    for name, values in sections.items():
        doc[name] = {**(doc.get(name) or {}), **values}
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def drive_frames(config, duration_s: float, t0: float, stop_engine_at: float | None = None):
    """A synthetic drive at 65-80 km/h in 4th gear: (t_s, frame_id, payload), time-ordered."""
    db = config.can.db
    packers = {
        n: MessagePacker(db.get_message_by_name(n))
        for n in ("ENGINE_DATA", "WHEEL_SPEEDS", "TRANSMISSION_DATA", "BRAKE_DATA")
    }
    counters = dict.fromkeys(packers, 0)
    out = []
    for k in range(int(duration_s / 0.01)):
        t = k * 0.01
        kph = 72.0 + 8.0 * math.sin(0.6 * t)
        # gearbox input speed of 4th gear (ratio 1.00, final drive 3.06, r 0.335 m): the
        # cross-signal plausibility holds it against the wheels
        turbine = kph / 3.6 / 0.335 * 60.0 / (2.0 * math.pi) * 3.06
        values = {
            "ENGINE_DATA": {
                "EngineTorque": 160 + 60 * math.sin(0.6 * t + 0.5),
                "EngineSpeed": round(turbine + 10.0),
            },
            "WHEEL_SPEEDS": {f"WheelSpeed{w}": kph for w in ("FL", "FR", "RL", "RR")},
            "TRANSMISSION_DATA": {"GearPosition": 4, "TurbineSpeed": round(turbine * 4) / 4},
            "BRAKE_DATA": {"BrakePressure": 0.0},
        }
        for name, packer in packers.items():
            if name != "ENGINE_DATA" and k % 2:
                continue  # 10 ms engine, 20 ms the rest (the DBC's cycle times)
            if name == "ENGINE_DATA" and stop_engine_at is not None and t >= stop_engine_at:
                continue
            data = packer.pack(values[name], counters[name])
            counters[name] += 1
            out.append((t0 + t, packer.frame_id, data))
    return out


def offline(config, frames, by_sample: bool = False):
    """What `gradientd replay` computes: the same decoder and estimator, no bus. Each
    estimate by the time of the frame whose decoding released it (what an output frame
    answers), or with `by_sample` by its speed sample's own time."""
    decoder = FrameDecoder(config.can.db, config.signals, can_settings=config.can)
    est = make_estimator(config.vehicle, config.estimator)
    by_t = {}
    for t, fid, data in frames:
        for sample in decoder.decode(fid, data, t):
            e = est.push(sample)
            if e is not None:
                by_t[sample.t_s if by_sample else t] = e
    return by_t


def scrape(url: str) -> dict:
    return parse(urllib.request.urlopen(url, timeout=5).read().decode())


def parse(text: str) -> dict:
    out = {}
    for family in text_string_to_metric_families(text):
        for s in family.samples:
            out[(s.name, tuple(sorted(s.labels.items())))] = s.value
    return out


def total(values: dict, name: str) -> float:
    return sum(v for (n, _), v in values.items() if n == name)


class Harness:
    """A daemon on a fresh virtual channel, a player and a consumer on the same bus."""

    def __init__(self, config, channel: str, **daemon_kw) -> None:
        self.channel = channel
        self.t0 = time.time()
        self.lead_s = 0.3
        self.clock = ScaledClock(self.t0, SPEED)  # sim time = frame stamps from now on
        daemon_kw.setdefault(
            "overrides", Overrides(interface="virtual", channel=channel, metrics_port=0)
        )
        self.daemon = Daemon(config, clock=self.clock, install_signal_handlers=False, **daemon_kw)
        self.outputs: list = []
        self.daemon.on_output = lambda est, rx_t, data: self.outputs.append((est, rx_t, data))

    async def __aenter__(self) -> Harness:
        self.task = asyncio.create_task(self.daemon.run())
        self.player = can.Bus(interface="virtual", channel=self.channel, preserve_timestamps=True)
        # No can_filters: on the virtual bus they are applied in software and recv(0)
        # gives up at the first frame that does not match.
        self.consumer = can.Bus(interface="virtual", channel=self.channel)
        await asyncio.sleep(0.05)
        return self

    async def play(self, frames) -> None:
        m0 = time.monotonic() + (self.t0 - time.time())
        for t, fid, data in frames:
            delay = m0 + (t - self.t0) / SPEED - time.monotonic()
            if delay > 0.0005:
                await asyncio.sleep(delay)
            msg = can.Message(timestamp=t, arbitration_id=fid, data=data, is_extended_id=False)
            with contextlib.suppress(can.CanOperationError):  # a jammed receiver elsewhere
                self.player.send(msg, timeout=0)

    def consumed(self) -> list[can.Message]:
        out = []
        while (msg := self.consumer.recv(0)) is not None:
            if msg.arbitration_id == 0x3A0:
                out.append(msg)
        return out

    async def __aexit__(self, *exc) -> None:
        self.daemon.stop()
        await asyncio.wait_for(self.task, 2.0)
        self.final = self.consumed()  # everything the daemon ever sent
        self.final_metrics = parse(generate_latest(self.daemon.metrics.registry).decode())
        self.player.shutdown()
        self.consumer.shutdown()


class _Recording:
    """The configured estimator, each estimate it makes kept by its sample's time: what the
    daemon computed, also for speed frames whose answer the output's token bucket held."""

    def __init__(self, vehicle, settings) -> None:
        self.inner = make_estimator(vehicle, settings)
        self.made: dict[float, object] = {}

    def push(self, sample):
        est = self.inner.push(sample)
        if est is not None:
            self.made[sample.t_s] = est
        return est

    def __getattr__(self, name: str):
        return getattr(self.inner, name)


def test_daemon_estimates_equal_the_offline_pipeline(config):
    made: list[_Recording] = []

    def recording(vehicle, settings) -> _Recording:
        made.append(_Recording(vehicle, settings))
        return made[-1]

    async def scenario():
        async with Harness(config, "t-equal", estimator_factory=recording) as h:
            frames = drive_frames(config, 6.0, h.t0)
            await h.play(frames)
            await asyncio.sleep(0.1)
            scraped = scrape(h.daemon.metrics_url)
        return h, frames, scraped

    h, frames, scraped = asyncio.run(scenario())
    consumed, metrics = h.final, h.final_metrics
    expected = offline(config, frames)
    answered = [(est, rx_t) for est, rx_t, _ in h.outputs if rx_t is not None]
    (estimator,) = made
    # the daemon estimated every speed frame exactly as the offline pipeline did (by the
    # speed sample's own time: the decoder holds frames, gradientd.can.codec, so a sample
    # is used when a later frame, or on a quiet bus the wall clock, releases it; the
    # offline pipeline leaves the drive's last ones held, the daemon releases them once
    # the bus has been quiet for a whole hold)
    by_sample = offline(config, frames, by_sample=True)
    assert by_sample.keys() <= estimator.made.keys()
    t_last = max(f[0] for f in frames)
    released = sorted(set(estimator.made) - set(by_sample))
    assert all(t_last - t < 0.1 for t in released), [t - t_last for t in released]
    for t, ref in by_sample.items():
        est = estimator.made[t]
        assert (est.grade_deg, est.status, est.valid) == (ref.grade_deg, ref.status, ref.valid)
    valid = [est for est in expected.values() if est.valid]
    assert len(valid) > 100 and any(abs(e.grade_deg) > 0.05 for e in valid)
    # and sent those answers: speed frames get their own output frame at once (a few share
    # one when the virtual bus's reader thread hands over several at a time). How many of
    # them depends on the host's load (a player held up sends the rest in a burst, and the
    # token bucket withholds answers that come faster than the output period: > 100 of 300
    # on an idle host, 7-44 beside four CPU hogs), so it is not counted; each one is checked
    assert answered
    for est, rx_t in answered:
        ref = expected[rx_t]
        assert (est.grade_deg, est.status, est.valid) == (ref.grade_deg, ref.status, ref.valid)
    # What a consumer decodes from the bus is what the daemon sent, in order.
    out = config.can.db.get_message_by_name("GRADIENTD_OUTPUT")
    assert len(consumed) == len(h.outputs)
    for msg, (est, _, payload) in zip(consumed, h.outputs, strict=True):
        assert bytes(msg.data) == payload
        decoded = out.decode(bytes(msg.data), decode_choices=False)
        assert decoded["GradientStatus"] == int(est.status)
        assert decoded["RoadGradient"] == pytest.approx(
            est.grade_deg if est.valid else 0, abs=0.006
        )
    # Counters scraped over HTTP agree with what was played and seen.
    wheel = sum(1 for f in frames if f[1] == 0xB0)
    assert metrics[("gradientd_frames_received_total", (("message", "WHEEL_SPEEDS"),))] == wheel
    assert total(metrics, "gradientd_frames_received_total") == len(frames)
    assert metrics[("gradientd_frames_sent_total", ())] == len(consumed)
    assert total(metrics, "gradientd_estimates_total") == wheel
    assert metrics[("gradientd_rx_to_tx_latency_seconds_count", ())] == len(answered)
    assert metrics[("gradientd_ready", ())] == 1
    # the HTTP scrape during the run saw the same counters (all frames had been played)
    assert total(scraped, "gradientd_frames_received_total") == len(frames)


def test_no_input_gives_input_missing_frames_every_cycle(config):
    async def scenario():
        async with Harness(config, "t-missing") as h:
            await asyncio.sleep(0.5)
            return h.consumed()

    consumed = asyncio.run(scenario())
    period_wall = config.can.output_period_s / SPEED
    assert len(consumed) >= 0.5 / (2 * 1.5 * period_wall)
    out = config.can.db.get_message_by_name("GRADIENTD_OUTPUT")
    statuses = {out.decode(bytes(m.data), decode_choices=False)["GradientStatus"] for m in consumed}
    assert {int(s) for s in statuses} == {int(Status.INPUT_MISSING)}
    gaps = [b.timestamp - a.timestamp for a, b in itertools.pairwise(consumed)]
    assert max(gaps) < 3 * period_wall + 0.02  # 1.5 periods by design, plus scheduling


def test_a_stopped_signal_turns_stale_and_recovers(config):
    async def scenario():
        async with Harness(config, "t-stale") as h:
            frames = drive_frames(config, 7.0, h.t0, stop_engine_at=3.0)
            # the engine frames come back at 4.5 s
            back = [f for f in drive_frames(config, 7.0, h.t0) if f[1] == 0xA0]
            frames += [f for f in back if f[0] - h.t0 >= 4.5]
            frames.sort(key=lambda f: f[0])
            await h.play(frames)
            return h.t0, h.outputs

    t0, outputs = asyncio.run(scenario())
    # estimates answering speed frames (cycle frames use the clock, which at 5x runs
    # ahead of a lagging virtual bus, so they may see the speed stale as well)
    stale = [e for e, rx_t, _ in outputs if e.status is Status.INPUT_STALE and rx_t]
    assert stale, "the output never said INPUT_STALE"
    assert {e.stale_signal for e in stale} == {Signal.ENGINE_TORQUE}
    assert any(e.valid and e.t_s - t0 < 2.95 for e, _, _ in outputs)
    # invalid no later than the staleness timeout after the last frame: every estimate
    # answering a speed frame after it says so (under load the daemon answers a batch of
    # speed frames with one estimate, the newest, so the first one may come a cycle late)
    timeout = config.estimator.staleness_s[Signal.ENGINE_TORQUE]
    late = [e for e, rx_t, _ in outputs if rx_t and 3.0 + timeout < e.t_s - t0 < 4.5]
    assert late and all(e.status is Status.INPUT_STALE for e in late)
    # never valid while the torque is missing, and valid again on its own once it is back
    assert not any(e.valid for e, _, _ in outputs if 3.0 + timeout + 0.03 < e.t_s - t0 < 4.5)
    assert any(e.valid and e.t_s - t0 > 4.6 for e, _, _ in outputs)


def test_send_failures_are_counted_and_bounded(config):
    # A receiver whose queue holds one frame and never reads: once it holds one, every
    # send fails (python-can's virtual bus raises, as SocketCAN raises ENOBUFS).
    jam = can.Bus(interface="virtual", channel="t-jam", rx_queue_size=1)
    jam.send(can.Message(arbitration_id=0x7FF, is_extended_id=False))  # to the others
    jam_filler = can.Bus(interface="virtual", channel="t-jam")
    jam_filler.send(can.Message(arbitration_id=0x7FE, is_extended_id=False))  # fills jam
    jam_filler.shutdown()

    async def scenario():
        async with Harness(config, "t-jam") as h:
            await h.play(drive_frames(config, 3.0, h.t0))
            await asyncio.sleep(0.2)
            return scrape(h.daemon.metrics_url), h.daemon

    try:
        metrics, daemon = asyncio.run(scenario())
    finally:
        jam.shutdown()
    assert metrics[("gradientd_frames_sent_total", ())] == 0
    assert total(metrics, "gradientd_send_errors_total") > 30
    assert total(metrics, "gradientd_estimates_total") > 100  # the estimate kept running
    assert len(daemon._rxq) == 0  # nothing piled up


@pytest.mark.slow
def test_bus_loss_reconnects_and_counts(config):
    opened = []
    refuse_until = [0.0]

    def factory(cfg):
        if time.monotonic() < refuse_until[0]:
            raise OSError(errno.ENODEV, "No such device")
        bus = can.Bus(interface="virtual", channel="t-lost", receive_own_messages=False)
        opened.append(time.monotonic())
        return bus

    async def scenario():
        h = Harness(config, "t-lost", bus_factory=factory)
        async with h:
            await asyncio.sleep(0.2)
            refuse_until[0] = time.monotonic() + 0.6  # "the link is gone for 0.6 s"
            h.daemon.bus.shutdown()  # the bus dies under the daemon
            await asyncio.sleep(1.3)
            await h.play(drive_frames(config, 1.0, time.time()))
            await asyncio.sleep(0.2)
            return h, scrape(h.daemon.metrics_url)

    _h, metrics = asyncio.run(scenario())
    assert len(opened) == 2
    assert metrics[("gradientd_reconnects_total", ())] == 1
    assert metrics[("gradientd_bus_up", ())] == 1
    # reopened within one reconnect interval (+ slack) of the link's return
    assert opened[1] - refuse_until[0] < config.daemon.reconnect_interval_s + 0.2
    assert total(metrics, "gradientd_estimates_total") > 10  # and estimating again


class FakeSocketcanBus:
    """A python-can-like bus whose `socket` is one end of a real AF_UNIX datagram pair.

    The daemon reads it exactly as it reads a SocketcanBus: recvmsg on the raw socket with
    SO_TIMESTAMPNS / SO_RXQ_OVFL ancillary data.
    """

    class Socket(socket.socket):
        fail_errno: int | None = None  # recvmsg fails with this (e.g. ENETDOWN)
        send_errno: int | None = None  # send fails with this (e.g. ENOBUFS)

        def recvmsg(self, *args):
            if self.fail_errno is not None:
                raise OSError(self.fail_errno, os.strerror(self.fail_errno))
            return super().recvmsg(*args)

        def send(self, data, *args):
            if self.send_errno is not None:
                raise OSError(self.send_errno, os.strerror(self.send_errno))
            return super().send(data, *args)

    def __init__(self) -> None:
        a, b = socket.socketpair(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.socket = self.Socket(fileno=a.detach())
        self.socket.setsockopt(socket.SOL_SOCKET, 35, 1)  # SO_TIMESTAMPNS, as python-can does
        self.peer = b
        self.peer.setblocking(False)
        self.closed = False

    def fileno(self) -> int:
        return self.socket.fileno()

    async def inject(self, can_id: int, data: bytes) -> None:
        """Write one struct can_frame; wait (on the loop) while the socket queue is full."""
        frame = struct.pack("=IB3x8s", can_id, len(data), data)
        while True:
            try:
                self.peer.send(frame)
                return
            except BlockingIOError:
                await asyncio.sleep(0.001)

    def sent(self) -> list[tuple[int, bytes]]:
        """(can_id, payload) of the frames the daemon wrote on its raw socket so far."""
        out = []
        while True:
            try:
                frame = self.peer.recv(72)
            except BlockingIOError:
                return out
            can_id, length = struct.unpack_from("=IB", frame)
            out.append((can_id, frame[8 : 8 + length]))

    def send(self, msg, timeout=None) -> None:
        raise AssertionError("the daemon writes SocketCAN frames on the raw socket")

    def shutdown(self) -> None:
        self.closed = True
        self.socket.close()
        self.peer.close()


def _run_fake(config, script, **kw):
    buses: list[FakeSocketcanBus] = []

    def factory(cfg):
        bus = FakeSocketcanBus()
        buses.append(bus)
        return bus

    async def scenario():
        d = Daemon(
            config,
            overrides=Overrides(interface="fake", channel="fake0", metrics_port=0),
            bus_factory=factory,
            install_signal_handlers=False,
            **kw,
        )
        task = asyncio.create_task(d.run())
        await asyncio.sleep(0.05)
        try:
            result = await script(d, buses)
            return result, scrape(d.metrics_url)
        finally:
            d.stop()
            await asyncio.wait_for(task, 2.0)

    return asyncio.run(scenario())


async def _inject_drive(bus, frames):
    """Send frames at real speed (the kernel stamps them on arrival)."""
    m0 = time.monotonic()
    t0 = frames[0][0]
    for t, fid, data in frames:
        delay = m0 + (t - t0) - time.monotonic()
        if delay > 0.0005:
            await asyncio.sleep(delay)
        await bus.inject(fid, data)


@pytest.mark.slow
def test_raw_socket_path_decodes_with_kernel_timestamps(config):
    async def script(d, buses):
        frames = drive_frames(config, 1.5, 0.0)
        await _inject_drive(buses[0], frames)
        await asyncio.sleep(0.05)
        return d

    d, metrics = _run_fake(config, script)
    assert total(metrics, "gradientd_frames_received_total") == len(drive_frames(config, 1.5, 0))
    assert total(metrics, "gradientd_estimates_total") > 50
    # estimates are stamped with the kernel's receive times (wall clock)
    assert abs(d.last_output.t_s - time.time()) < 5.0
    assert metrics[("gradientd_rx_to_tx_latency_seconds_count", ())] > 50
    # sub-millisecond buckets exist and hold most of the latencies on an idle machine
    assert metrics[("gradientd_rx_to_tx_latency_seconds_bucket", (("le", "0.002"),))] > 0


def test_error_frames_are_counted_and_bus_off_reported(config):
    async def script(d, buses):
        bus = buses[0]
        await _inject_drive(bus, drive_frames(config, 0.5, 0.0))
        await bus.inject(CAN_ERR_FLAG | 0x004, bytes([0, 0x20, 0, 0, 0, 0, 0, 0]))  # tx passive
        await asyncio.sleep(0.02)
        state_passive = d._bus_state
        for _ in range(500):  # a bus-off storm
            await bus.inject(CAN_ERR_FLAG | 0x040, bytes(8))
        await asyncio.sleep(0.02)
        bus.sent()  # what went out before
        await asyncio.sleep(0.1)
        faulted = bus.sent()
        await bus.inject(CAN_ERR_FLAG | 0x100, bytes(8))  # restarted
        await asyncio.sleep(0.05)
        return state_passive, faulted, d._bus_state

    (passive, faulted, after), metrics = _run_fake(config, script)
    out = config.can.db.get_message_by_name("GRADIENTD_OUTPUT")
    assert passive == "error_passive"
    assert metrics[("gradientd_bus_errors_total", (("error_class", "bus_off"),))] == 500
    assert metrics[("gradientd_bus_errors_total", (("error_class", "controller"),))] == 1
    assert metrics[("gradientd_bus_errors_total", (("error_class", "restarted"),))] == 1
    assert faulted and all(can_id == 0x3A0 for can_id, _ in faulted)
    assert all(
        out.decode(data, decode_choices=False)["GradientStatus"] == int(Status.BUS_FAULT)
        for _, data in faulted
    )
    assert after == "error_active"
    # error frames are not data frames
    assert total(metrics, "gradientd_frames_received_total") == len(drive_frames(config, 0.5, 0))


def test_enobufs_on_send_is_counted_as_tx_queue_full(config):
    async def script(d, buses):
        buses[0].socket.send_errno = errno.ENOBUFS
        before = d.frames_out
        await _inject_drive(buses[0], drive_frames(config, 0.6, 0.0))
        return d.frames_out - before

    frames_out, metrics = _run_fake(config, script)
    assert frames_out == 0
    assert metrics[("gradientd_send_errors_total", (("reason", "tx_queue_full"),))] > 20
    assert metrics[("gradientd_reconnects_total", ())] == 0
    assert total(metrics, "gradientd_estimates_total") > 20


def test_network_down_on_receive_closes_and_reopens(config):
    async def script(d, buses):
        await _inject_drive(buses[0], drive_frames(config, 0.3, 0.0))
        buses[0].socket.fail_errno = errno.ENETDOWN
        await buses[0].inject(0x7FF, bytes(8))  # wakes the reader, which now fails
        t_fail = time.monotonic()
        late_s = 0.0  # how much later than asked this loop's own 10 ms sleeps woke up
        while len(buses) < 2 and time.monotonic() - t_fail < 10.0:
            t = time.monotonic()
            await asyncio.sleep(0.01)
            if (slept := time.monotonic() - t) > 0.02:
                late_s += slept - 0.01
        reopened_s = time.monotonic() - t_fail
        await _inject_drive(buses[1], drive_frames(config, 0.3, 0.0))
        return reopened_s, late_s, buses[0].closed

    (reopened_s, late_s, closed), metrics = _run_fake(config, script)
    assert closed
    # reopened after daemon.reconnect_interval_s (0.25 s), within 1 s of the loop's own
    # time: what a loaded host held up the same loop's sleeps meanwhile does not count
    assert reopened_s - late_s < 1.0
    assert metrics[("gradientd_reconnects_total", ())] == 1
    assert total(metrics, "gradientd_estimates_total") > 20


def test_pipeline_exceptions_are_counted_and_skipped(config):
    class Flaky:
        def __init__(self, vehicle, settings):
            self.inner = make_estimator(vehicle, settings)
            self.n = 0

        def push(self, sample):
            self.n += 1
            if self.n % 7 == 0:
                raise RuntimeError("boom")
            return self.inner.push(sample)

        def current(self, t_s):
            return self.inner.current(t_s)

    async def script(d, buses):
        await _inject_drive(buses[0], drive_frames(config, 0.6, 0.0))
        return None

    _, metrics = _run_fake(config, script, estimator_factory=Flaky)
    assert metrics[("gradientd_pipeline_errors_total", (("stage", "estimate"),))] > 10
    assert total(metrics, "gradientd_estimates_total") > 10


async def _reload_counted(url: str, result: str, timeout_s: float = 20.0) -> None:
    """Wait until the reload's result is counted (it runs on a worker thread: load the
    YAML and DBC), not a fixed time, so a loaded host does not fail the test."""
    key = ("gradientd_config_reloads_total", (("result", result),))
    deadline = time.monotonic() + timeout_s
    while scrape(url).get(key, 0) < 1:
        assert time.monotonic() < deadline, f"no {result} reload counted in {timeout_s} s"
        await asyncio.sleep(0.02)


def test_sighup_reload_refuses_a_bad_config_and_applies_a_good_one(config, tmp_path):
    path = write_config(tmp_path / "car.yaml")
    cfg = load_config(path)

    async def scenario():
        async with Harness(cfg, "t-reload") as h:
            d = h.daemon
            estimator = d.pipe.estimator
            path.write_text(path.read_text().replace("status_interval_s: 5", "status_intervl_s: 5"))
            d.reload()
            await _reload_counted(d.metrics_url, "refused")
            refused = (d.config.daemon.status_interval_s, d.pipe.estimator is estimator)
            write_config(path, daemon={"status_interval_s": 2})
            d.reload()
            await _reload_counted(d.metrics_url, "applied")
            applied = (d.config.daemon.status_interval_s, d.pipe.estimator is estimator)
            # the command-line overrides survive a reload
            channel = d.config.can.channel
            return refused, applied, channel, scrape(d.metrics_url)

    refused, applied, channel, metrics = asyncio.run(scenario())
    assert refused == (5.0, True)
    assert applied == (2.0, True)  # same vehicle: the estimator keeps its state
    assert channel == "t-reload"
    assert metrics[("gradientd_config_reloads_total", (("result", "refused"),))] == 1
    assert metrics[("gradientd_config_reloads_total", (("result", "applied"),))] == 1


def _notify_listener(path: str) -> socket.socket:
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(path)
    sock.settimeout(0.05)
    return sock


def _collect(sock: socket.socket, seconds: float) -> list[tuple[float, str]]:
    out = []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        with contextlib.suppress(TimeoutError):
            out.append((time.monotonic(), sock.recv(4096).decode()))
    return out


@pytest.mark.slow
def test_watchdog_pings_only_while_the_pipeline_makes_progress(config, tmp_path):
    """READY=1 once the bus is open, with STATUS "waiting for traffic" until the first
    frame is decoded (issue #14: `systemctl start` must not wait for the car); WATCHDOG=1
    every WatchdogSec/2 while the output cycle completes; none while every cycle fails."""
    stuck = threading.Event()

    class Stallable:
        def __init__(self, vehicle, settings):
            self.inner = make_estimator(vehicle, settings)

        def push(self, sample):
            return self.inner.push(sample)

        def current(self, t_s):
            if stuck.is_set():
                raise RuntimeError("estimator stuck")
            return self.inner.current(t_s)

    path = str(tmp_path / "notify")
    listener = _notify_listener(path)
    notifier = Notifier({"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "200000"})
    box = {}

    def serve():
        async def main():
            d = Daemon(
                config,
                overrides=Overrides(interface="virtual", channel="t-wd", metrics_port=0),
                notifier=notifier,
                estimator_factory=Stallable,
                install_signal_handlers=False,
            )
            box["daemon"] = d
            await d.run()

        asyncio.run(main())

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    player = can.Bus(interface="virtual", channel="t-wd")
    try:
        before_ready = _collect(listener, 0.5)
        frames = drive_frames(config, 0.2, 0.0)
        for _, fid, data in frames:
            player.send(can.Message(arbitration_id=fid, data=data, is_extended_id=False))
        healthy = _collect(listener, 0.6)
        stuck.set()
        stalled = _collect(listener, 0.8)
        stuck.clear()
        recovered = _collect(listener, 0.5)
    finally:
        box["daemon"].stop()
        thread.join(3.0)
        player.shutdown()
        listener.close()

    def pings(msgs):
        return [t for t, m in msgs if "WATCHDOG=1" in m]

    ready = [m for _, m in before_ready if "READY=1" in m]
    assert len(ready) == 1 and "STATUS=t-wd open, waiting for traffic" in ready[0]
    assert len(pings(before_ready)) >= 3  # waiting for traffic is not a stall
    assert any("STATUS=running on t-wd" in m for _, m in healthy)
    assert len(pings(healthy)) >= 4  # every 0.1 s
    # Stuck: the stall timeout is WatchdogSec (0.2 s); after it, no more pings.
    late = [t for t in pings(stalled) if t - stalled[0][0] > 0.35] if stalled else []
    assert not late
    assert len(pings(recovered)) >= 2
    assert not thread.is_alive()


def _cli(*args: str, env: dict | None = None, **kw) -> subprocess.Popen:
    # `gradientd run` has no default config but /etc/gradientd/gradientd.yaml: give the example
    e = dict(os.environ, PYTHONPATH=str(REPO), PYTHONUNBUFFERED="1", GRADIENTD_CONFIG=EXAMPLE)
    e.update(env or {})
    return subprocess.Popen(
        [sys.executable, "-m", "gradientd", *args],
        cwd=REPO,
        env=e,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        **kw,
    )


def _wait_for_line(proc: subprocess.Popen, needle: str, timeout_s: float = 20.0) -> str:
    end = time.monotonic() + timeout_s
    lines = []
    while time.monotonic() < end:
        line = proc.stderr.readline()
        if not line:
            if proc.poll() is not None:
                break
            continue
        lines.append(line)
        if needle in line:
            return line
    raise AssertionError(f"{needle!r} not seen; stderr:\n{''.join(lines)}")


# The yardstick of "within a second": a Python process with the daemon's imports that
# exits on the signal at once, signalled at the same moment (host load stretches both).
_REFERENCE = (
    "import signal, sys, time\n"
    "import gradientd.service.daemon\n"
    "for s in (signal.SIGTERM, signal.SIGINT):\n"
    "    signal.signal(s, lambda *a: sys.exit(0))\n"
    "print('bus reference open', file=sys.stderr, flush=True)\n"
    "time.sleep(60)\n"
)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_cli_signal_ends_within_a_second(sig):
    proc = _cli("run", "--interface", "virtual", "--channel", "t-sig", "--metrics-port", "0")
    e = dict(os.environ, PYTHONPATH=str(REPO))
    ref = subprocess.Popen([sys.executable, "-c", _REFERENCE], env=e, stderr=subprocess.PIPE,
                           text=True)  # fmt: skip
    try:
        _wait_for_line(proc, "bus t-sig open")
        _wait_for_line(ref, "bus reference open")
        t0 = time.monotonic()
        proc.send_signal(sig)
        ref.send_signal(sig)
        ended: dict[str, float] = {}
        while len(ended) < 2 and time.monotonic() - t0 < 5.0:
            for name, p in (("daemon", proc), ("reference", ref)):
                if name not in ended and p.poll() is not None:
                    ended[name] = time.monotonic() - t0
            time.sleep(0.005)
        rc = proc.wait(1)
    finally:
        for p in (proc, ref):
            if p.poll() is None:
                p.kill()
    print(f"{sig.name}: the daemon exited after {ended['daemon'] * 1e3:.0f} ms, a plain "
          f"Python with its imports after {ended['reference'] * 1e3:.0f} ms")  # fmt: skip
    assert rc == 0 and ref.returncode == 0
    # within a second of what exiting takes Python itself at that moment
    assert ended["daemon"] < 1.0 + ended["reference"]
    assert "Traceback" not in proc.stderr.read()


def test_cli_config_error_is_one_line_and_exit_78(tmp_path):
    path = write_config(tmp_path / "bad.yaml", daemon={"rx_queue_frame": 10})
    proc = _cli("run", "--config", str(path))
    _, err = proc.communicate(timeout=20)
    assert proc.returncode == 78
    lines = err.strip().splitlines()
    assert len(lines) == 1
    assert str(path) in lines[0] and "daemon.rx_queue_frame" in lines[0]


def _mdwe_supported() -> bool:
    probe = "import ctypes,sys; sys.exit(ctypes.CDLL(None, use_errno=True).prctl(65, 1, 0, 0, 0))"
    return subprocess.run([sys.executable, "-c", probe]).returncode == 0


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="Linux only")
def test_runs_without_writable_executable_memory():
    """MemoryDenyWriteExecute=yes in the unit: Python, numpy, cantools, python-can and the
    metrics server must work when W+X mappings are refused (the kernel's PR_SET_MDWE)."""
    if not _mdwe_supported():
        pytest.skip("kernel without PR_SET_MDWE (Linux < 6.3)")
    code = (
        "import ctypes, mmap, sys\n"
        "assert ctypes.CDLL(None, use_errno=True).prctl(65, 1, 0, 0, 0) == 0\n"
        "try:\n"
        "    mmap.mmap(-1, 4096, prot=7)\n"
        "    sys.exit('W+X mapping was allowed')\n"
        "except OSError:\n"
        "    pass\n"
        "from gradientd.commands.cli import main\n"
        "sys.exit(main(sys.argv[1:]))\n"
    )
    e = dict(os.environ, PYTHONPATH=str(REPO), GRADIENTD_CONFIG=EXAMPLE)
    proc = subprocess.Popen(
        [
            sys.executable,
            "-c",
            code,
            "run",
            "--interface",
            "virtual",
            "--channel",
            "t-mdwe",
            "--metrics-port",
            "0",
        ],
        cwd=REPO,
        env=e,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        line = _wait_for_line(proc, "metrics on ")
        url = line.split("metrics on ", 1)[1].strip()
        _wait_for_line(proc, "bus t-mdwe open")
        assert (
            "gradientd_frames_sent_total" in urllib.request.urlopen(url, timeout=5).read().decode()
        )
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(5) == 0
    finally:
        if proc.poll() is None:
            proc.kill()


@pytest.mark.slow
def test_demo_plays_a_drive_through_the_daemon_on_the_virtual_bus():
    proc = _cli("demo", "--bus", "virtual", "--duration-s", "25", "--speed", "10")
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    played = int(out.split("frames played ")[1].split()[0])
    received = int(out.split("daemon: ")[1].split()[0])
    # the daemon's kernel filters pass only the mapped messages: the simulated car also
    # sends messages the demo config does not map (e.g. the ESC accelerometer, GNSS)
    from gradientd.config import demo_config_path, load_config
    from gradientd.sim import build_drive

    drive = build_drive("a_road", 7, 25.0)  # the demo's default scenario and seed
    mapped = load_config(demo_config_path()).signals.messages
    assert played == sum(len(t) for t in drive.messages.values())
    assert received == sum(len(t) for n, t in drive.messages.items() if n in mapped) > 5000
    assert "http://127.0.0.1:" in out
    summary = out.split("gradient vs truth over ")[1]
    assert "MAE" in summary and "coverage" in summary
    assert "Traceback" not in err
