"""Play a simulated drive onto a CAN bus through the daemon and show the gradient live.

No car and no CAN hardware needed: the simulator drives a car over a hilly road, its CAN
frames (encoded through the project's DBC, as `gradientd simulate` writes them) are
played onto a bus - vcan0 where the kernel has it, python-can's virtual bus otherwise -
and the daemon pipeline of `gradientd run` decodes them, estimates the gradient and sends
its output frame back on the bus. A consumer on the bus decodes those frames with
cantools and prints them against the simulator's true gradient, about once a second;
the daemon's Prometheus metrics are served meanwhile (the address is printed). It ends
with a summary: mean absolute error, RMSE, coverage, frame counts and latency.

On the virtual bus the drive can run faster than real time (--speed); frame timestamps
then follow the simulated time, so the estimator sees the drive as it really happened.
On vcan the kernel stamps frames with the wall clock, so it plays at real speed.
"""

from __future__ import annotations

import argparse
import asyncio
import math
import os
import socket
import sys
import tempfile
import time
import urllib.request
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can
import numpy as np

from gradientd.commands.exits import EX_DATAERR, NoInput, Unavailable, UsageError
from gradientd.config import Config, demo_config_path, load_config

VIRTUAL_SPEED = 6.0  # default playback speed on the virtual bus
YIELD_EVERY_FRAMES = 16  # frames the player sends at most, behind schedule, between turns
DEFAULT_SCENARIO = "a_road"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--scenario",
        default=None,
        metavar="NAME",
        help=f"simulated drive to play (default {DEFAULT_SCENARIO}: a fast hilly A-road; "
        "see `gradientd simulate --list`)",
    )
    parser.add_argument(
        "--duration-s",
        type=float,
        default=None,
        metavar="S",
        help="length of the simulated drive (default 120 s on the virtual bus, 45 s on vcan)",
    )
    parser.add_argument("--seed", type=int, default=7, help="simulator seed (default 7)")
    parser.add_argument(
        "--log",
        type=Path,
        metavar="FILE",
        help="play this candump/ASC/BLF log instead of a simulated drive (no truth to compare)",
    )
    parser.add_argument(
        "--bus",
        choices=("auto", "vcan", "virtual"),
        default="auto",
        help="auto (default): vcan0 if the kernel has it, else python-can's virtual bus",
    )
    parser.add_argument("--channel", default="vcan0", help="vcan channel (default vcan0)")
    parser.add_argument(
        "--speed",
        type=float,
        default=None,
        metavar="X",
        help=f"playback speed, x real time (virtual bus only; default {VIRTUAL_SPEED:g})",
    )
    parser.add_argument(
        "--plot",
        type=Path,
        metavar="PNG",
        help="also draw the gradient from the output frames against the truth into this PNG "
        "(needs matplotlib: pip install 'gradientd[plot]'; scripts/demo.sh installs it)",
    )
    parser.add_argument(
        "--config",
        metavar="FILE",
        help="gradientd config (default: the bundled config calibrated on the simulated XKR, "
        "gradientd:sim-xkr-calibrated.yaml; gradientd:NAME.yaml names a bundled config)",
    )
    parser.add_argument(
        "--metrics-port",
        type=int,
        default=0,
        metavar="N",
        help="port for the daemon's /metrics on 127.0.0.1 (default 0: any free port)",
    )


def vcan_problem(channel: str) -> str | None:
    """None if this kernel has AF_CAN and `channel` exists and is up, else what is missing
    and how to get it, in one line."""
    from gradientd.service.bus import link_state

    try:
        s = socket.socket(socket.PF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
    except (OSError, AttributeError) as exc:
        why = getattr(exc, "strerror", None) or "no AF_CAN in this Python"
        return (
            f"this kernel has no SocketCAN ({why}): use --bus virtual, or run the demo in "
            "user-mode-linux, which has vcan: scripts/vcan-run -- .venv/bin/gradientd demo"
        )
    s.close()
    state = link_state(channel)
    if state is None or state:
        return None
    if Path("/sys/class/net", channel).exists():
        return f"{channel} is down: sudo ip link set up {channel}"
    return (
        f"there is no {channel}: sudo modprobe vcan && sudo ip link add dev {channel} type "
        f"vcan && sudo ip link set up {channel} (or install systemd/80-vcan0.netdev and "
        "80-vcan0.network for systemd-networkd), or use --bus virtual"
    )


@dataclass
class _Outputs:
    """What the consumer on the bus saw: the daemon's output frames, decoded."""

    t_sim: list[float] = field(default_factory=list)
    grade_deg: list[float] = field(default_factory=list)
    status: list[int] = field(default_factory=list)


def _make_drive(name: str | None, seed: int, duration_s: float) -> Any:
    from gradientd.sim.scenarios import SCENARIOS, build_drive

    name = name or DEFAULT_SCENARIO
    assert name in SCENARIOS, name  # checked by run() before any work
    return build_drive(name, seed=seed, duration_s=duration_s)


def _frames(config: Config, drive: Any, log: Path | None) -> list[tuple[float, int, bool, bytes]]:
    """The frames a canplayer would play: the drive written as a candump log, read back."""
    from gradientd.can.logs import read_frames, write_drive_log

    if log is not None:
        return list(read_frames(log))
    with tempfile.TemporaryDirectory(prefix="gradientd-demo-") as tmp:
        path = Path(tmp) / "drive.log"
        write_drive_log(drive, config.can.db, path)
        return list(read_frames(path))


def run(args: argparse.Namespace) -> int:
    from gradientd.commands._checks import config_path, require_matplotlib, scenario_names

    # Every argument is checked before the drive is simulated (which takes seconds).
    if args.scenario is not None:
        if args.log is not None:
            raise UsageError("give --scenario or --log, not both")
        names = scenario_names([args.scenario])
        if names != [args.scenario]:
            raise UsageError(f"--scenario takes one scenario name, not the kind {args.scenario!r}")
    if args.duration_s is not None and not 1.0 <= args.duration_s <= 3600.0:
        raise UsageError(f"--duration-s must be 1-3600 s, got {args.duration_s:g}")
    if args.log is not None and not args.log.is_file():
        raise NoInput(f"{args.log}: no such log file")
    if args.plot is not None:
        require_matplotlib()
    problem = vcan_problem(args.channel) if args.bus != "virtual" else "not asked for"
    if args.bus == "vcan" and problem is not None:
        raise Unavailable(problem)
    use_vcan = args.bus == "vcan" or (args.bus == "auto" and problem is None)
    if use_vcan and args.speed not in (None, 1.0):
        raise UsageError(
            "on vcan the kernel stamps frames with the wall clock, so the drive plays at "
            "real speed (--speed 1); use --bus virtual to play it faster"
        )
    speed = 1.0 if use_vcan else float(args.speed or VIRTUAL_SPEED)
    if not 0.1 <= speed <= 50.0:
        raise UsageError(f"--speed must be between 0.1 and 50, got {speed:g}")
    config = load_config(config_path(args.config, demo_config_path()))
    if args.bus == "auto" and not use_vcan:
        print(f"({args.channel} not available: {problem}; using python-can's virtual bus)")
    duration = args.duration_s or (45.0 if use_vcan else 120.0)
    drive = None
    if args.log is None:
        name = args.scenario or DEFAULT_SCENARIO
        print(
            f"simulating {duration:.0f} s of driving on {name} (seed {args.seed}) and "
            "encoding it through the DBC ...",
            flush=True,
        )
        drive = _make_drive(name, args.seed, duration)
    frames = _frames(config, drive, args.log)
    if not frames:
        print("gradientd demo: nothing to play", file=sys.stderr)
        return EX_DATAERR
    if not use_vcan:
        # The virtual bus has no file descriptor: the daemon reads it on a thread, and the
        # default 5 ms GIL switch interval would add up to that to every hand-over.
        sys.setswitchinterval(0.0005)
    return asyncio.run(_demo(config, drive, frames, use_vcan, args.channel, speed, args))


async def _demo(
    config: Config,
    drive: Any,
    frames: list[tuple[float, int, bool, bytes]],
    use_vcan: bool,
    channel: str,
    speed: float,
    args: argparse.Namespace,
) -> int:
    from gradientd.service.clock import Clock, ScaledClock
    from gradientd.service.daemon import Daemon
    from gradientd.service.pipeline import Overrides

    if use_vcan:
        interface = "socketcan"
    else:
        interface, channel = "virtual", f"gradientd-demo-{os.getpid()}"
    lead_s = 0.5  # let the daemon open the bus before the first frame
    t_first = frames[0][0]
    # Playback: frame k is due at wall m0 + (t_k - t_first) / speed, stamped T0 + (t_k - t_first).
    t0_wall = time.time() + lead_s
    clock = Clock() if use_vcan else ScaledClock(t0_wall - lead_s * speed, speed)
    daemon = Daemon(
        config,
        overrides=Overrides(
            interface=interface,
            channel=channel,
            metrics_address="127.0.0.1",
            metrics_port=args.metrics_port,
            metrics_enabled=True,
        ),
        clock=clock,
        bus_factory=None if use_vcan else _virtual_bus,
        install_signal_handlers=False,
    )
    player = can.Bus(interface=interface, channel=channel, preserve_timestamps=True)
    out_id = config.can.db.get_message_by_name(config.can.output_message).frame_id
    # A consumer of the output frame: on vcan a socket of its own with a kernel filter. On
    # the virtual bus the player itself: it hears every other bus on the channel, and the
    # daemon is the only one that sends. (A bus more would cost python-can a deep copy of
    # every frame played, on the loop the daemon shares; and software filters would not
    # do, as recv(0) gives up at the first frame that does not match.)
    if use_vcan:
        filters = [{"can_id": out_id, "can_mask": 0x7FF, "extended": False}]
        consumer = can.Bus(interface=interface, channel=channel, can_filters=filters)
    else:
        consumer = player
    task = asyncio.create_task(daemon.run())
    try:
        await asyncio.sleep(0.05)
        if task.done():
            return await task
        where = "vcan " + channel if use_vcan else "python-can's virtual bus"
        print(f"playing {len(frames)} frames onto {where} at {speed:g}x real time")
        url = daemon.metrics_url
        print(f"daemon metrics: {url} (try: curl -s {url} | grep ^gradientd_gradient)")
        print(f"{'t_s':>7} {'speed':>6} {'gear':>4} {'truth':>8} {'gradientd':>9}  status")
        outputs = _Outputs()
        played, send_errors = await _play(
            frames, player, consumer, config, outputs, drive, t0_wall, t_first, speed, use_vcan
        )
        await _settle(daemon)
        _consume(consumer, config, outputs, t0_wall - t_first)
        metrics_text = _scrape(daemon.metrics_url)
    finally:
        daemon.stop()
        await task
        player.shutdown()
        if consumer is not player:
            consumer.shutdown()
    _summary(drive, outputs, played, send_errors, metrics_text, use_vcan)
    if args.plot is not None and drive is not None:
        _plot(drive, outputs, args.plot)
        print(f"plot: {args.plot}")
    return 0


def _virtual_bus(config: Config) -> can.BusABC:
    """The daemon's bus on the virtual interface: the frames it sends keep the timestamps
    it gives them (simulated time), as the kernel would stamp them on vcan."""
    return can.Bus(
        interface="virtual",
        channel=config.can.channel,
        can_filters=config.signals.receive_filters(),
        preserve_timestamps=True,
    )


async def _play(
    frames: list[tuple[float, int, bool, bytes]],
    player: can.BusABC,
    consumer: can.BusABC,
    config: Config,
    outputs: _Outputs,
    drive: Any,
    t0_wall: float,
    t_first: float,
    speed: float,
    use_vcan: bool,
) -> tuple[int, int]:
    m0 = time.monotonic() + (t0_wall - time.time())
    next_print = m0 + 1.0
    played = errors = 0
    offset = t0_wall - t_first  # sim time -> stamped time
    unyielded = 0
    for t_s, frame_id, is_ext, data in frames:
        due = m0 + (t_s - t_first) / speed
        delay = due - time.monotonic()
        if delay > 0.0005:
            await asyncio.sleep(delay)
            unyielded = 0
        elif unyielded >= YIELD_EVERY_FRAMES:
            # Behind schedule the player would never sleep, and the daemon, on the same
            # event loop, would never drain what its reader thread queued (frames dropped
            # at the queue's bound, a lag that only grows): give the loop a turn.
            await asyncio.sleep(0)
            unyielded = 0
        unyielded += 1
        msg = can.Message(
            timestamp=t_s + offset, arbitration_id=frame_id, is_extended_id=is_ext, data=data
        )
        try:
            player.send(msg, timeout=0.0 if not use_vcan else 0.01)
            played += 1
        except can.CanError:
            errors += 1
        if time.monotonic() >= next_print:
            next_print += 1.0
            _consume(consumer, config, outputs, offset)
            _print_line(outputs, drive)
    return played, errors


async def _settle(daemon: Any, quiet_s: float = 0.3, deadline_s: float = 15.0) -> None:
    """Wait until the daemon has taken every frame played (its count of frames in stays
    the same for `quiet_s`), so that the summary counts what it did, not what it had yet
    to read; at most `deadline_s`."""
    end = time.monotonic() + deadline_s
    seen = -1
    while time.monotonic() < end:
        if daemon.frames_in == seen:
            return
        seen = daemon.frames_in
        await asyncio.sleep(quiet_s)


def _consume(consumer: can.BusABC, config: Config, outputs: _Outputs, offset: float) -> None:
    db = config.can.db
    name = config.can.output_message
    message = db.get_message_by_name(name)
    while True:
        msg = consumer.recv(0.0)
        if msg is None:
            return
        if msg.arbitration_id != message.frame_id:
            continue
        # a plain signal -> number mapping with decode_choices=False (cantools types it wider)
        values: Any = message.decode(bytes(msg.data), decode_choices=False)
        outputs.t_sim.append(msg.timestamp - offset)
        outputs.grade_deg.append(float(values["RoadGradient"]))
        outputs.status.append(int(values["GradientStatus"]))


def _truth_at(drive: Any, t: float) -> tuple[float, float, int]:
    tr = drive.truth
    grade = float(np.interp(t, tr.t_s, tr.grade_deg))
    speed = float(np.interp(t, tr.t_s, tr.speed_mps))
    i = int(np.clip(np.searchsorted(tr.t_s, t), 0, len(tr.t_s) - 1))
    return grade, speed, int(tr.gear[i])


def _print_line(outputs: _Outputs, drive: Any) -> None:
    from gradientd.samples import Status

    if not outputs.t_sim:
        print(f"{'':>7} (no output frame yet)", flush=True)
        return
    t = outputs.t_sim[-1]
    status = Status(outputs.status[-1]) if outputs.status[-1] in Status._value2member_map_ else None
    shown = f"{outputs.grade_deg[-1]:+8.2f}" if status is Status.VALID else f"{'-':>9}"
    name = status.name if status is not None else str(outputs.status[-1])
    if drive is not None:
        truth, v, gear = _truth_at(drive, t)
        print(f"{t:7.1f} {v:6.1f} {gear:4d} {truth:+8.2f} {shown:>9}  {name}", flush=True)
    else:
        print(f"{t:7.1f} {'':6} {'':4} {'':8} {shown:>9}  {name}", flush=True)


def _scrape(url: str | None) -> str:
    if url is None:
        return ""
    try:
        with urllib.request.urlopen(url, timeout=5) as r:
            return r.read().decode()
    except OSError:
        return ""


def _metric(text: str, name: str) -> float:
    total = 0.0
    for line in text.splitlines():
        if line.startswith(name) and (line[len(name)] in " {"):
            total += float(line.rsplit(" ", 1)[1])
    return total


def _latency_quantile(text: str, q: float) -> str:
    """The histogram bucket holding quantile q of the rx-to-tx latency, as '<= X ms'."""
    name = "gradientd_rx_to_tx_latency_seconds_bucket"
    buckets = []
    for line in text.splitlines():
        if line.startswith(name + '{le="'):
            label = line.split('"')[1]
            bound = math.inf if label == "+Inf" else float(label)
            buckets.append((bound, float(line.split()[-1])))
    if not buckets or max(c for _, c in buckets) == 0:
        return "n/a"
    buckets.sort()
    for le, count in buckets:
        if count >= q * buckets[-1][1]:
            return f"<= {le * 1e3:g} ms" if math.isfinite(le) else "> 500 ms"
    return "n/a"


def _summary(
    drive: Any,
    outputs: _Outputs,
    played: int,
    send_errors: int,
    metrics_text: str,
    use_vcan: bool,
) -> None:
    from gradientd.samples import Status

    print()
    print(f"frames played {played} ({send_errors} send errors)")
    if metrics_text:
        received = _metric(metrics_text, "gradientd_frames_received_total")
        sent = _metric(metrics_text, "gradientd_frames_sent_total")
        rejected = _metric(metrics_text, "gradientd_frames_rejected_total")
        dropped = _metric(metrics_text, "gradientd_queue_dropped_frames_total")
        print(
            f"daemon: {received:.0f} frames received, {rejected:.0f} rejected, "
            f"{dropped:.0f} dropped at its full queue, {sent:.0f} sent"
        )
        if dropped:
            print("  (this machine could not keep up: try a lower --speed)")
        print(
            f"rx-to-tx latency: median {_latency_quantile(metrics_text, 0.5)}, "
            f"p99 {_latency_quantile(metrics_text, 0.99)}"
            + ("" if use_vcan else " (virtual bus: the player's scheduling lag counts too)")
        )
    if drive is None or not outputs.t_sim:
        return
    t = np.asarray(outputs.t_sim)
    est = np.asarray(outputs.grade_deg)
    valid = np.asarray(outputs.status) == int(Status.VALID)
    inside = (t >= drive.truth.t_s[0]) & (t <= drive.truth.t_s[-1])
    truth = np.interp(t, drive.truth.t_s, drive.truth.grade_deg)
    speed = np.interp(t, drive.truth.t_s, drive.truth.speed_mps)
    ok = valid & inside
    moving = inside & (speed >= 8.0)
    coverage = 100.0 * np.sum(ok & moving) / max(1, np.sum(moving))
    if not ok.any():
        print("no valid estimate during the drive")
        return
    err = est[ok] - truth[ok]
    print(
        f"gradient vs truth over {ok.sum()} valid output frames: "
        f"MAE {np.mean(np.abs(err)):.2f} deg, RMSE {np.sqrt(np.mean(err**2)):.2f} deg, "
        f"max {np.max(np.abs(err)):.2f} deg, within +/-1 deg "
        f"{100 * np.mean(np.abs(err) <= 1.0):.1f} %; coverage at >= 8 m/s "
        f"{coverage:.1f} %"
    )


def _plot(drive: Any, outputs: _Outputs, path: Path) -> None:
    """The gradient from the daemon's output frames (VALID ones; gaps where it said invalid)
    against the simulator's truth, and the speed underneath (matplotlib Agg)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from gradientd.samples import Status

    t = np.asarray(outputs.t_sim, dtype=float)
    est = np.where(np.asarray(outputs.status) == int(Status.VALID), outputs.grade_deg, np.nan)
    fig, (ax1, ax2) = plt.subplots(
        2, 1, sharex=True, figsize=(10, 5.5), gridspec_kw={"height_ratios": [2, 1]}
    )
    ax1.plot(drive.truth.t_s, drive.truth.grade_deg, lw=1.2, color="tab:orange", label="truth")
    ax1.plot(t, est, lw=0.9, color="tab:blue", label="gradientd (output frames, VALID)")
    ax1.set_ylabel("gradient (deg)")
    ax1.grid(True, alpha=0.3)
    ax1.legend(loc="upper right")
    ax1.set_title("gradientd demo: live output vs simulated truth")
    ax2.plot(drive.truth.t_s, drive.truth.speed_mps, lw=0.9, color="tab:green")
    ax2.set_ylabel("speed (m/s)")
    ax2.set_xlabel("time (s)")
    ax2.grid(True, alpha=0.3)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
