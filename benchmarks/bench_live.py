"""Live: rx-to-tx latency and CPU share of the daemon on a loaded vcan bus.

A seeded simulated drive (default: 60 s of the A-road scenario, ~350 frames/s on the
mapped IDs) is played at real speed with `canplayer` onto vcan0 while `cangen` adds
unrelated traffic at --background-fps (default 4,000 frames/s: a loaded 500 kbit/s bus)
on an ID gradientd does not use (its burst size is tuned during a warm-up). Two runs:

  1. gradientd   `python -m gradientd run` as a user starts it (kernel filters on the
                 mapped IDs, metrics on 127.0.0.1), with a `candump` filtered to the speed,
                 output and echo IDs (the external latency) and the echo baseline: a
                 10-line Python raw socket answering every speed frame on 0x7F0
  2. candump     `candump -L -d vcan0` receiving every frame into a file (the CPU baseline)

Reported for the time canplayer runs: CPU share of one core of each process from
/proc/PID/stat (utime + stime); rx-to-tx latency p50/p99/max, from the daemon's
histogram (kernel rx timestamp of the speed frame -> its output frame sent) and
externally from candump's timestamps (speed frame in -> first output frame after it);
the kernel's drop count on the daemon's socket (SO_RXQ_OVFL, its metric) and on
candump's; mapped-ID frames played vs received by the daemon, per message.

On this project's machines the host kernel has no CAN: the measurement runs inside
user-mode-linux (scripts/vcan-run), one virtual CPU where a syscall costs ~25-35 us; on a
real kernel every figure here is lower. Targets (issue #7): p99 <= 2 ms, daemon < 10 %
of one core, no mapped frame dropped.

    .venv/bin/python benchmarks/bench_live.py [--duration 60] [--background-fps 4000]
    .venv/bin/python benchmarks/bench_live.py --fifo 10   # gradientd with SCHED_FIFO

(re-runs itself under scripts/vcan-run when this kernel has no vcan).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import re
import signal
import socket
import struct
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import OUT, REPO, drive_log, gradientd_command, machine, report

sys.path.insert(0, str(REPO / "tests" / "hil"))
import hilkit

SPEED_ID = 0x0B0  # WHEEL_SPEEDS in dbc/gradientd.dbc: the frame that makes an estimate
OUTPUT_ID = 0x3A0  # GRADIENTD_OUTPUT
ECHO_ID = 0x7F0  # the echo baseline's answers
BACKGROUND_ID = 0x555  # cangen's unrelated traffic
TARGET_P99_S = 0.002
TARGET_CPU = 0.10
CLK_TCK = os.sysconf("SC_CLK_TCK")


# ------------------------------------------------------------------ the echo baseline


def echo_main(channel: str) -> int:
    """Answer every speed frame with one frame: the least a Python rx-to-tx can cost."""
    s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
    s.setsockopt(socket.SOL_CAN_RAW, socket.CAN_RAW_FILTER, struct.pack("=II", SPEED_ID, 0x7FF))
    s.bind((channel,))
    answer = struct.pack("=IB3x8s", ECHO_ID, 8, bytes(8))
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
    while True:
        s.recv(16)
        s.send(answer)


def soak_main() -> int:
    """Spin at SCHED_IDLE (only when nothing else wants the CPU), counting; print the count
    and the seconds spun when SIGTERM comes: the CPU the rest of the machine left over."""
    os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
    stop = []
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    n, t0 = 0, time.monotonic()
    while not stop:
        for _ in range(10_000):
            pass
        n += 1
    print(n, time.monotonic() - t0, flush=True)
    return 0


class Soaker:
    """The idle-priority spinner of `soak_main` as a child process."""

    def __init__(self) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, __file__, "--soak-child"],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            text=True,
        )

    def rate(self) -> float:
        """Stop it; loops per second of wall time."""
        self.proc.send_signal(signal.SIGTERM)
        out, _ = self.proc.communicate(timeout=10)
        n, seconds = out.split()
        return int(n) / float(seconds)


def soaked_rate(seconds: float, log: Path | None, channel: str) -> float:
    """The soaker's loops/s while `log` plays (or for `seconds` when None)."""
    soak = Soaker()
    time.sleep(0.5)  # its start-up
    if log is None:
        time.sleep(seconds)
    else:
        player = hilkit.start_canplayer(log, channel)
        player.wait()
    return soak.rate()


# ------------------------------------------------------------------ measuring


def proc_stat(pid: int) -> tuple[int, int, int]:
    """(utime + stime in clock ticks, minor faults, major faults) of a process."""
    stat = Path(f"/proc/{pid}/stat").read_text()
    fields = stat[stat.rindex(")") + 2 :].split()  # fields[0] is field 3 of proc(5)
    return int(fields[11]) + int(fields[12]), int(fields[7]), int(fields[9])


def cpu_total() -> tuple[int, int]:
    """(busy, all) jiffies of the whole machine from /proc/stat."""
    values = [int(x) for x in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]]
    idle = values[3] + (values[4] if len(values) > 4 else 0)
    return sum(values) - idle, sum(values)


def quantile(sorted_values: list[float], q: float) -> float:
    if not sorted_values:
        return float("nan")
    k = min(len(sorted_values) - 1, max(0, round(q * (len(sorted_values) - 1))))
    return sorted_values[k]


def histogram_quantile(buckets: list[tuple[float, float]], q: float) -> float:
    """Prometheus' histogram_quantile: linear within the bucket holding the q-th value."""
    buckets = sorted(buckets)
    total = buckets[-1][1] if buckets else 0.0
    if total <= 0:
        return float("nan")
    rank = q * total
    prev_le, prev_count = 0.0, 0.0
    for le, count in buckets:
        if count >= rank:
            if le == float("inf"):
                return prev_le
            if count == prev_count:
                return le
            return prev_le + (le - prev_le) * (rank - prev_count) / (count - prev_count)
        prev_le, prev_count = le, count
    return prev_le


def read_capture(path: Path) -> tuple[list[tuple[float, int]], int]:
    """(t_s, can_id) of every frame of a candump -L capture, and candump's drop count."""
    frames = []
    dropped = 0
    with open(path, errors="replace") as f:
        for line in f:
            if line.startswith("("):
                ts, _chan, frame = line.split()[:3]
                frames.append((float(ts[1:-1]), int(frame.partition("#")[0], 16)))
            elif "DROPCOUNT" in line:
                m = re.search(r"total drops (\d+)", line) or re.search(r"dropped (\d+)", line)
                if m:
                    dropped = max(dropped, int(m.group(1)))
    return frames, dropped


def answer_latencies(frames: list[tuple[float, int]], answer_id: int) -> tuple[list[float], int]:
    """Speed frame -> first `answer_id` frame after it (before the next speed frame)."""
    out: list[float] = []
    missed = 0
    t_in = None
    answered = True
    for t, can_id in frames:
        if can_id == SPEED_ID:
            if not answered:
                missed += 1
            t_in, answered = t, False
        elif can_id == answer_id and not answered and t_in is not None:
            out.append(t - t_in)
            answered = True
    return sorted(out), missed


@dataclass
class Proc:
    name: str
    pid: int
    at0: tuple[int, int, int] = (0, 0, 0)
    at1: tuple[int, int, int] = (0, 0, 0)

    def start(self) -> None:
        self.at0 = self.at1 = proc_stat(self.pid)

    def stop(self) -> None:
        with contextlib.suppress(OSError):
            self.at1 = proc_stat(self.pid)

    def share(self, wall_s: float) -> float:
        return (self.at1[0] - self.at0[0]) / CLK_TCK / wall_s


class Background:
    """cangen on BACKGROUND_ID at about `target_fps`, its burst size tuned while running.

    cangen sleeps -g ms after each burst of -c frames; inside UML a sleep overshoots, more
    so on a busy guest, so the burst is adjusted from the measured rate (tx_packets of
    the interface minus the other traffic) during a warm-up.
    """

    def __init__(self, channel: str, target_fps: float, gap_ms: float = 1.0) -> None:
        self.channel, self.target_fps, self.gap_ms = channel, target_fps, gap_ms
        self.burst = max(1, round(target_fps * (gap_ms + 0.4) / 1000.0))
        self.proc: subprocess.Popen[bytes] | None = None

    def start(self) -> None:
        argv = ["cangen", self.channel, "-g", str(self.gap_ms), "-c", str(self.burst)]
        argv += ["-I", f"{BACKGROUND_ID:03X}", "-L", "8", "-D", "r", "-i"]
        self.proc = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stderr=subprocess.DEVNULL)

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()

    def tune(self, seconds: float, other_fps: float) -> float:
        """Measure for `seconds`, restart with a burst scaled to the target; the rate seen."""
        n0, t0 = hilkit.tx_packets(self.channel), time.monotonic()
        time.sleep(seconds)
        n1, t1 = hilkit.tx_packets(self.channel), time.monotonic()
        rate = max((n1 - n0) / (t1 - t0) - other_fps, 1.0)
        # damped: on a busy host one window can be far off either way
        factor = min(2.0, max(0.5, (self.target_fps / rate) ** 0.5))
        burst = max(1, round(self.burst * factor))
        if abs(rate - self.target_fps) > 0.03 * self.target_fps and burst != self.burst:
            self.stop()
            self.burst = burst
            self.start()
        return rate


def warmup_log(log: Path, out: Path, seconds: float) -> Path:
    """The first `seconds` of a candump -L log."""
    with open(log) as f, open(out, "w") as g:
        t0 = None
        for line in f:
            if not line.startswith("("):
                continue
            t = float(line[1 : line.index(")")])
            t0 = t if t0 is None else t0
            if t - t0 > seconds:
                break
            g.write(line)
    return out


# ------------------------------------------------------------------ the run


def _window(procs: list[Proc], log: Path, channel: str) -> tuple[float, float, float, float]:
    """Play `log` at real speed, measuring `procs` meanwhile; (wall_s, machine busy share,
    t0, t1 on the wall clock the frame timestamps use)."""
    for p in procs:
        p.start()
    busy0, all0 = cpu_total()
    t_wall0, t0 = time.time(), time.monotonic()
    player = hilkit.start_canplayer(log, channel)
    player_proc = Proc("canplayer", player.pid)
    player_proc.start()
    while player.poll() is None:
        time.sleep(0.05)
        player_proc.stop()
    wall = time.monotonic() - t0
    for p in procs:
        p.stop()
    busy1, all1 = cpu_total()
    if player.returncode != 0:
        raise RuntimeError(f"canplayer exited {player.returncode}")
    procs.append(player_proc)
    return wall, (busy1 - busy0) / max(all1 - all0, 1), t_wall0, time.time()


@dataclass
class Phase:
    """What one measured play of the drive gave."""

    procs: list[Proc]
    wall_s: float
    busy: float
    background_fps: float


def run_live(args: argparse.Namespace) -> int:
    channel = "vcan0"
    problem = hilkit.vcan_problem(channel)
    if problem:
        print(f"bench_live: {problem}", file=sys.stderr)
        return 69
    missing = hilkit.missing_tools(("candump", "canplayer", "cangen"))
    if missing:
        print(f"bench_live: can-utils missing: {', '.join(missing)}", file=sys.stderr)
        return 69
    log = Path(args.log)
    played_frames, _ = read_capture(log)
    played: dict[int, int] = {}
    for _, can_id in played_frames:
        played[can_id] = played.get(can_id, 0) + 1
    where = os.environ.get("VCAN_RUN", "native")
    print(f"# bench_live: {machine()}")
    if where == "uml":
        print(
            "# inside user-mode-linux (scripts/vcan-run): one virtual CPU, a syscall ~25 us; "
            "a real kernel is faster"
        )
    work = Path(tempfile.mkdtemp(prefix="bench-live-"))
    cmd = args.gradientd_cmd.split() if args.gradientd_cmd else gradientd_command()
    if args.probe:  # the daemon's callbacks timed from inside (benchmarks/live_probe.py)
        if cmd[-2:] != ["-m", "gradientd"]:
            print("bench_live: --probe needs a command ending in -m gradientd", file=sys.stderr)
            return 64
        cmd = [*cmd[:-2], str(REPO / "benchmarks" / "live_probe.py")]
        os.environ["GRADIENTD_PROBE_OUT"] = str(Path(args.probe).resolve())
    if args.profile:  # cProfile writes its file when the daemon exits on SIGTERM
        script = cmd[1:] if cmd[1] != "-m" else [str(REPO / "benchmarks" / "_gradientd.py")]
        cmd = [sys.executable, "-m", "cProfile", "-o", str(Path(args.profile).resolve()), *script]
    chrt = ["chrt", "-f", str(args.fifo)] if args.fifo else []
    if args.fifo:  # as systemd's CPUSchedulingPolicy=fifo CPUSchedulingPriority=N would
        cmd = [*chrt, *cmd]
        print(f"# gradientd and the echo baseline run with SCHED_FIFO priority {args.fifo}")
    os.environ["GRADIENTD_HIL_CMD"] = " ".join(cmd)
    port = hilkit.free_tcp_port()
    config = hilkit.write_config(work / "gradientd.yaml", channel=channel, metrics_port=port)
    daemon = hilkit.Daemon(config=config, log_path=work / "gradientd.log", metrics_port=port)
    echo = None
    background = Background(channel, args.background_fps)
    drive_fps = len(played_frames) / max(played_frames[-1][0] - played_frames[0][0], 1.0)
    lat_capture = work / "latency.log"
    all_capture = work / "all.log"
    soak: dict[str, float] = {}
    try:
        if args.cpu_soak:  # the spinner alone: what a whole core gives it
            soak["alone"] = soaked_rate(3.0, None, channel)
        daemon.start()
        daemon.wait_metrics(60.0)
        background.start()
        ids = [SPEED_ID, OUTPUT_ID, ECHO_ID]
        with hilkit.candump(lat_capture, channel, [f"{i:03X}:7FF" for i in ids], 8 << 20):
            lat_candump = _pid_of("candump")
            if not args.no_echo:
                echo = subprocess.Popen(
                    [*chrt, sys.executable, __file__, "--echo-child", channel],
                    stdin=subprocess.DEVNULL,
                )
                time.sleep(1.0 if where == "uml" else 0.3)  # python start-up
            # warm-up: the start of the drive plays while cangen's burst is tuned
            warm = hilkit.start_canplayer(warmup_log(log, work / "warmup.log", args.warmup))
            rates = []
            while warm.poll() is None:
                rates.append(background.tune(1.5, drive_fps + 100.0))
            time.sleep(0.5)
            print(
                f"# cangen -g {background.gap_ms:g} -c {background.burst} on "
                f"0x{BACKGROUND_ID:03X}; warm-up rates {', '.join(f'{r:,.0f}' for r in rates)}"
                " frames/s",
                flush=True,
            )
            assert daemon.proc is not None and background.proc is not None
            procs = [Proc("gradientd", daemon.proc.pid)]
            if echo is not None:
                procs.append(Proc("echo baseline", echo.pid))
            procs += [
                Proc("cangen", background.proc.pid),
                Proc("candump (latency IDs)", lat_candump),
            ]
            metrics0 = daemon.metrics()
            tx0 = hilkit.tx_packets(channel)
            wall, busy, t_a, t_b = _window(procs, log, channel)
            tx1 = hilkit.tx_packets(channel)
            time.sleep(0.5)  # the last frames through
            daemon.check_alive()
            metrics1 = daemon.metrics()
            if echo is not None:
                echo.terminate()
                echo.wait(5)
                echo = None
        if args.cpu_soak:  # the same traffic with and without the daemon, spinner below all
            part = warmup_log(log, work / "soak.log", args.cpu_soak)
            soak["daemon"] = soaked_rate(0.0, part, channel)
        rc = daemon.stop()
        if args.cpu_soak:
            soak["no daemon"] = soaked_rate(0.0, part, channel)
        metrics = {k: v - metrics0.get(k, 0.0) for k, v in metrics1.items()}
        lat_frames, _ = read_capture(lat_capture)
        lat_frames = [f for f in lat_frames if t_a <= f[0] <= t_b + 0.5]
        others = len(played_frames) + hilkit.metric_sum(metrics, "gradientd_frames_sent_total")
        others += sum(1 for _, i in lat_frames if i == ECHO_ID)
        phase1 = Phase(procs, wall, busy, (tx1 - tx0 - others) / wall)

        # the baseline: candump receiving the same traffic (every frame, to a file)
        with hilkit.candump(all_capture, channel):
            dump = Proc("candump (all frames)", _pid_of("candump"))
            procs2 = [dump, Proc("cangen", background.proc.pid)]
            wall2, busy2, t_a2, t_b2 = _window(procs2, log, channel)
        all_frames, candump_dropped = read_capture(all_capture)
        in_window = [f for f in all_frames if t_a2 <= f[0] <= t_b2]
        bg2 = sum(1 for _, i in in_window if i == BACKGROUND_ID)
        phase2 = Phase(procs2, wall2, busy2, bg2 / wall2)
        captured = {}
        for _, can_id in in_window:
            captured[can_id] = captured.get(can_id, 0) + 1
    finally:
        background.stop()
        if echo is not None:
            echo.terminate()
            echo.wait(5)
        daemon.stop()
    rc = analyse(
        where, log, played, metrics, lat_frames, phase1, phase2, captured, candump_dropped, rc
    )
    if args.probe:
        probe_report(Path(args.probe), t_a, t_b)
    if soak:
        share = (soak["no daemon"] - soak["daemon"]) / soak["alone"]
        report(
            [
                (
                    "CPU by idle spinner",
                    f"gradientd {100 * share:.1f} % of one core: a SCHED_IDLE spinner got "
                    f"{soak['daemon'] / soak['alone']:.1%} of the core with gradientd running, "
                    f"{soak['no daemon'] / soak['alone']:.1%} without, over {args.cpu_soak:g} s "
                    "of the same drive and background traffic (not tick-sampled; includes the "
                    "kernel's work for gradientd's sockets)",
                )
            ]
        )
        verdict = "PASS" if share < TARGET_CPU else "FAIL"
        print(f"target daemon < {TARGET_CPU:.0%} of one core, by the spinner: {verdict}")
    return rc


def _pid_of(name: str) -> int:
    """The newest process called `name` (candump started by hilkit.candump)."""
    best = 0
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            with contextlib.suppress(OSError):
                if (entry / "comm").read_text().strip() == name:
                    best = max(best, int(entry.name))
    return best


MAPPED = {0x0A0: "ENGINE_DATA", 0x0B0: "WHEEL_SPEEDS", 0x0C0: "TRANSMISSION_DATA",
          0x0D0: "BRAKE_DATA", 0x0E0: "INCLINOMETER"}  # fmt: skip


def analyse(
    where: str,
    log: Path,
    played: dict[int, int],
    m: dict,
    lat_frames: list[tuple[float, int]],
    phase1: Phase,
    phase2: Phase,
    captured: dict[int, int],
    candump_dropped: int,
    rc: int,
) -> int:
    n_played = sum(played.values())
    received = {
        name: hilkit.metric_sum(m, "gradientd_frames_received_total", message=name)
        for name in MAPPED.values()
    }
    n_received = sum(received.values())
    kernel_drops = hilkit.metric_sum(m, "gradientd_kernel_dropped_frames_total")
    queue_drops = hilkit.metric_sum(m, "gradientd_queue_dropped_frames_total")
    buckets = [
        (float(dict(ls)["le"]), v)
        for (n, ls), v in m.items()
        if n == "gradientd_rx_to_tx_latency_seconds_bucket"
    ]
    h_count = hilkit.metric_sum(m, "gradientd_rx_to_tx_latency_seconds_count")
    h_sum = hilkit.metric_sum(m, "gradientd_rx_to_tx_latency_seconds_sum")
    ext, ext_missed = answer_latencies(lat_frames, OUTPUT_ID)
    echo_lat, echo_missed = answer_latencies(lat_frames, ECHO_ID)

    def lat(values: list[float]) -> str:
        if not values:
            return "none measured"
        return (
            f"p50 {quantile(values, 0.5) * 1e3:.3f} ms, p99 {quantile(values, 0.99) * 1e3:.3f} ms,"
            f" max {values[-1] * 1e3:.3f} ms ({len(values):,} frames)"
        )

    def cpu_rows(phase: Phase, title: str) -> list[tuple[str, str]]:
        rows = [
            (
                title,
                f"{n_played:,} mapped-ID frames in {phase.wall_s:.1f} s + background "
                f"{phase.background_fps:,.0f} frames/s; machine {100 * phase.busy:.0f} % busy",
            )
        ]
        for p in phase.procs:
            rows.append((f"  CPU {p.name}", f"{100 * p.share(phase.wall_s):5.1f} % of one core"))
        return rows

    h50, h99 = histogram_quantile(buckets, 0.5), histogram_quantile(buckets, 0.99)
    rows = [("drive", f"{log.name}: {n_played:,} frames on the mapped IDs")]
    rows += cpu_rows(phase1, "run 1: gradientd")
    rows += [
        (
            "  latency (daemon metric)",
            f"p50 {h50 * 1e3:.3f} ms, p99 {h99 * 1e3:.3f} ms (histogram, interpolated), "
            f"mean {h_sum / max(h_count, 1) * 1e3:.3f} ms ({h_count:,.0f} frames)",
        ),
        ("  latency (candump)", f"{lat(ext)}; speed frames unanswered: {ext_missed}"),
    ]
    if echo_lat or echo_missed:
        rows.append(("  latency echo baseline", f"{lat(echo_lat)}; unanswered: {echo_missed}"))
    rows.append(
        (
            "  mapped frames",
            f"played {n_played:,}, received by gradientd {n_received:,.0f} "
            + " ".join(
                f"{name}={received[name]:,.0f}/{played.get(i, 0):,}" for i, name in MAPPED.items()
            ),
        )
    )
    rows.append(
        (
            "  drops",
            f"kernel, gradientd socket (SO_RXQ_OVFL): {kernel_drops:,.0f}; gradientd queue: "
            f"{queue_drops:,.0f}; daemon exit {rc} after SIGTERM",
        )
    )
    rows += cpu_rows(phase2, "run 2: candump baseline")
    n_dump = sum(captured.values())
    n_mapped = sum(captured.get(i, 0) for i in MAPPED)
    rows.append(
        (
            "  frames",
            f"candump received {n_dump:,} ({n_dump / phase2.wall_s:,.0f}/s), of them mapped "
            f"{n_mapped:,}; kernel drops on "
            f"candump's socket {candump_dropped:,}",
        )
    )
    report(rows)
    daemon_cpu = phase1.procs[0].share(phase1.wall_s)
    dump_cpu = phase2.procs[0].share(phase2.wall_s)
    p99 = max(h99, quantile(ext, 0.99) if ext else 0.0)
    lost = n_played - n_received
    print(
        f"target p99 <= {TARGET_P99_S * 1e3:g} ms: {'PASS' if p99 <= TARGET_P99_S else 'FAIL'} "
        f"({p99 * 1e3:.3f} ms, the larger of metric and candump)"
    )
    print(
        f"target daemon < {TARGET_CPU:.0%} of one core: "
        f"{'PASS' if daemon_cpu < TARGET_CPU else 'FAIL'} ({100 * daemon_cpu:.1f} %; candump "
        f"receiving the same traffic {100 * dump_cpu:.1f} %, ratio "
        f"{daemon_cpu / max(dump_cpu, 1e-9):.2f})"
    )
    print(
        f"target no mapped frame dropped: {'PASS' if lost == 0 and kernel_drops == 0 else 'FAIL'}"
        f" (played - received = {lost:,.0f}, kernel drops {kernel_drops:,.0f})"
    )
    if where == "uml":
        print("(measured inside user-mode-linux; a real kernel is faster)")
    return 0


def probe_report(path: Path, t_a: float, t_b: float) -> None:
    """What benchmarks/live_probe.py recorded inside the daemon during run 1's window."""
    import json

    data = json.loads(path.read_text())
    calls = [c for c in data["calls"] if t_a <= c[1] <= t_b]
    pauses = [g for g in data["gc"] if t_a <= g[0] <= t_b]
    if not calls:
        print("probe: no callbacks recorded in the window")
        return
    wall = t_b - t_a
    rows: list[tuple[str, str]] = []
    for name in sorted({c[0] for c in calls}):
        mine = [c for c in calls if c[0] == name]
        d = sorted(c[2] for c in mine)
        rows.append(
            (
                f"probe {name}",
                f"{len(mine):,} calls, {sum(d) / wall:.1%} of the wall time; per call p50 "
                f"{quantile(d, 0.5) * 1e3:.3f} ms, p99 {quantile(d, 0.99) * 1e3:.3f} ms, max "
                f"{d[-1] * 1e3:.3f} ms; {sum(c[4] for c in mine) / len(mine):.1f} frames each",
            )
        )
    for label, sel in (("<= 1 ms", lambda c: c[2] <= 1e-3), ("> 1 ms", lambda c: c[2] > 1e-3)):
        part = [c for c in calls if sel(c)]
        if part:
            n = len(part)
            rows.append(
                (
                    f"  callbacks {label}",
                    f"{n:,}: mean {sum(c[2] for c in part) / n * 1e3:.3f} ms = reading "
                    f"{sum(c[3] for c in part) / n * 1e3:.3f} + the rest "
                    f"{sum(c[2] - c[3] for c in part) / n * 1e3:.3f} ms; "
                    f"{sum(c[4] for c in part) / n:.1f} frames; with a GC pause in them: "
                    f"{sum(1 for c in part if c[5])}",
                )
            )
    for gen in (0, 1, 2):
        d = sorted(g[2] for g in pauses if g[1] == gen)
        if d:
            rows.append(
                (
                    f"  GC generation {gen}",
                    f"{len(d)} pauses, median {quantile(d, 0.5) * 1e3:.3f} ms, max "
                    f"{d[-1] * 1e3:.3f} ms",
                )
            )
    report(rows)


# ------------------------------------------------------------------ entry


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--scenario", default="a_road", help="simulated drive (a_road)")
    p.add_argument("--duration", type=float, default=60.0, help="drive seconds played (60)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--background-fps", type=float, default=4000.0, help="cangen frames/s")
    p.add_argument("--warmup", type=float, default=8.0, help="warm-up seconds (8)")
    p.add_argument("--no-echo", action="store_true", help="no echo baseline process")
    p.add_argument("--log", help="play this candump -L log instead of simulating one")
    p.add_argument("--mem", default="384M", help="UML memory (vcan-run --mem)")
    p.add_argument(
        "--gradientd-cmd",
        metavar="CMD",
        help="command prefix that starts gradientd (default: python -m gradientd), e.g. to "
        "measure a modified copy",
    )
    p.add_argument(
        "--fifo",
        type=int,
        default=0,
        metavar="PRIO",
        help="run gradientd with SCHED_FIFO at this priority (chrt -f), as a real-time "
        "deployment would (systemd CPUSchedulingPolicy=fifo); default: normal scheduling",
    )
    p.add_argument("--profile", metavar="FILE", help="run the daemon under cProfile into FILE")
    p.add_argument(
        "--probe",
        metavar="FILE",
        help="run the daemon under benchmarks/live_probe.py (its receive callbacks and GC "
        "pauses timed from inside, JSON into FILE) and print a summary",
    )
    p.add_argument(
        "--cpu-soak",
        type=float,
        default=0.0,
        metavar="SECONDS",
        help="also measure gradientd's CPU share without tick sampling: the first SECONDS "
        "of the drive played twice, with and without gradientd, under an idle-priority "
        "spinner whose lost loops are gradientd's CPU (UML's /proc figures are sampled at "
        "10 ms ticks and swing between runs)",
    )
    p.add_argument("--echo-child", metavar="CHANNEL", help=argparse.SUPPRESS)
    p.add_argument("--soak-child", action="store_true", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.echo_child:
        return echo_main(args.echo_child)
    if args.soak_child:
        return soak_main()
    if args.log is None:
        path, _ = drive_log(args.scenario, args.duration, args.seed, 0.0, OUT)
        args.log = str(path)
    if hilkit.vcan_problem("vcan0") is None:
        return run_live(args)
    if os.environ.get("VCAN_RUN"):
        print("bench_live: no vcan0 even under vcan-run", file=sys.stderr)
        return 69
    # no CAN in this kernel: run again inside user-mode-linux with vcan0 up
    argv2 = [str(REPO / "scripts" / "vcan-run"), "--mem", args.mem]
    argv2 += ["--timeout", str(int(args.duration + 300)), "--", sys.executable, __file__]
    argv2 += [a for a in (argv if argv is not None else sys.argv[1:])]
    if "--log" not in argv2:
        argv2 += ["--log", args.log]
    load0 = Path("/proc/loadavg").read_text().split()[:3]
    rc = subprocess.call(argv2, cwd=REPO)
    load1 = Path("/proc/loadavg").read_text().split()[:3]
    print(
        f"# host load average (1/5/15 min) before {' '.join(load0)}, after {' '.join(load1)} "
        f"on {os.cpu_count()} CPUs: other work on the host slows the UML guest"
    )
    return rc


if __name__ == "__main__":
    sys.exit(main())
