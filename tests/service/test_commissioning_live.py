"""The daemon logs the mapping's findings once, after its first `commissioning_after_s` of
driving: the same lines `check-config --log` prints, from the frames it received (python-
can's virtual bus here; the checks themselves: tests/commissioning)."""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from pathlib import Path
from typing import Any

import can
import pytest

from gradientd.can.encode import write_config_log
from gradientd.can.logs import read_frames
from gradientd.commissioning.live import LiveCommissioning, live_commissioning
from gradientd.config import load_config, parse_config
from gradientd.service.clock import ScaledClock
from gradientd.service.daemon import Daemon
from gradientd.service.pipeline import Overrides
from gradientd.sim import build_drive
from tests.realcars import cars

pytestmark = pytest.mark.slow  # the fast loop (plain `pytest`) skips these

REPO = Path(__file__).resolve().parents[2]
SONATA = REPO / "configs" / "hyundai-sonata-lf-6at.yaml"
SPEED = 10.0  # playback, x real time
ENGINE_X2 = "  engine_speed: {message: EMS11, signal: N, scale: 2,"


@pytest.fixture(scope="module")
def bus_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("live") / "sonata.log"
    write_config_log(build_drive("country", 1, 60.0, car=cars.SONATA_6AT),
                     load_config(SONATA), path)  # fmt: skip
    return path


def _wrong_config(tmp: Path, after_s: float) -> Path:
    text = SONATA.read_text().replace("  engine_speed: {message: EMS11, signal: N,", ENGINE_X2)
    key = "  listen_only: true "
    text = text.replace(key, f"  commissioning_after_s: {after_s}\n{key}")
    path = tmp / "car.yaml"
    path.write_text(text)
    return path


def test_off_when_0_and_on_by_default(tmp_path: Path) -> None:
    assert live_commissioning(load_config(_wrong_config(tmp_path, 0))) is None
    default = live_commissioning(load_config(SONATA))
    assert default is not None and default.after_s == 120.0
    short = live_commissioning(load_config(_wrong_config(tmp_path, 1)))
    assert short is not None and short.after_s == 25.0  # what the physics checks need


def test_frames_are_kept_until_enough_driving_then_handed_over_once(tmp_path: Path) -> None:
    c = LiveCommissioning(load_config(_wrong_config(tmp_path, 5)), after_s=5.0, max_frames=50)
    c.after_s = 5.0  # (below what the physics checks need: the counting alone)
    keep = c.keep
    assert keep is not None
    for k in range(10):
        keep((k * 0.1, 0x386, False, bytes(8)))
    due = [c.moving(k * 0.1, 0.0 if k < 20 else 10.0) for k in range(100)]  # 2 s standing
    assert due.index(True) == 20 + 49  # 5 s of driving (0.1 s steps from k = 19) after standing
    assert len(c.take()) == 10 and c.started and c.keep is None and not c.moving(99.0, 10.0)
    c2 = LiveCommissioning(c.config, after_s=1e9, max_frames=3)
    for k in range(3):
        c2.frames.append((k, 1, False, b""))
    assert c2.moving(0.0, 0.0)  # full: checked with what there is


def test_run_logs_each_finding(tmp_path: Path, bus_log: Path, caplog: Any) -> None:
    config = load_config(_wrong_config(tmp_path, 20))
    c = LiveCommissioning(config, after_s=20.0)
    c.driven_s = 40.0
    frames = list(read_frames(bus_log))
    with caplog.at_level(logging.INFO, logger="gradientd"):
        lines = c.run(frames)
    assert lines[0].startswith("commissioning: 1 findings on the first 40 s of driving")
    assert lines[1].startswith("commissioning: rotation: engine_speed: ")
    assert "twice the speed" in lines[1] and "; fix: " in lines[1]
    warned = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert warned[:2] == lines[:2]


def test_the_daemon_logs_the_findings_after_its_first_drive(
    tmp_path: Path, bus_log: Path, caplog: Any
) -> None:
    config = parse_config(_wrong_config(tmp_path, 25).read_text(), tmp_path / "car.yaml")
    frames = [(t, fid, data) for t, fid, _, data in read_frames(bus_log)]
    t0 = time.time()
    shift = t0 - frames[0][0]
    clock = ScaledClock(t0, SPEED)

    async def scenario() -> None:
        daemon = Daemon(config, clock=clock, install_signal_handlers=False,
                        overrides=Overrides(interface="virtual", channel="t-commission",
                                            metrics_enabled=False))  # fmt: skip
        task = asyncio.create_task(daemon.run())
        player = can.Bus(interface="virtual", channel="t-commission", preserve_timestamps=True)
        await asyncio.sleep(0.05)
        m0 = time.monotonic()
        try:
            for t, fid, data in frames:
                delay = m0 + (t + shift - t0) / SPEED - time.monotonic()
                if delay > 0.0005:
                    await asyncio.sleep(delay)
                msg = can.Message(timestamp=t + shift, arbitration_id=fid, data=data,
                                  is_extended_id=False)  # fmt: skip
                with contextlib.suppress(can.CanOperationError):
                    player.send(msg, timeout=0)
            for _ in range(100):  # the check runs on the worker thread
                if any("commissioning: " in r.getMessage() for r in caplog.records):
                    break
                await asyncio.sleep(0.1)
        finally:
            daemon.stop()
            await asyncio.wait_for(task, 5.0)
            player.shutdown()

    with caplog.at_level(logging.INFO, logger="gradientd"):
        asyncio.run(scenario())
    lines = [r.getMessage() for r in caplog.records if r.getMessage().startswith("commissioning")]
    assert lines, "no commissioning line"
    assert lines[0].startswith("commissioning: 1 findings on the first 2")
    assert any(x.startswith("commissioning: rotation: engine_speed: ") and "twice the speed" in x
               for x in lines)  # fmt: skip


def test_the_kept_frames_are_compact_and_come_back_as_they_were() -> None:
    """The daemon keeps up to MAX_FRAMES for the one-shot check: flat arrays, not a tuple
    of Python objects per frame (the soak's RSS bound)."""
    from gradientd.commissioning.live import FrameBuffer

    buf = FrameBuffer()
    frames = [
        (k * 0.01, 0x1FFFFFFF if k % 3 == 0 else 0x386, k % 3 == 0, bytes([k % 256] * (k % 9)))
        for k in range(1000)
    ]
    for f in frames:
        buf.append(f)
    assert len(buf) == 1000 and buf.frames() == frames
    held = sum(a.itemsize * len(a) for a in (buf._t, buf._ids, buf._lens)) + len(buf._data)
    assert held < 30 * 1000  # ~22 bytes a classic frame
