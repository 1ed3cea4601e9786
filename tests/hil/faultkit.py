"""Fault injection for the HIL fault tests: a synthetic car, an output monitor, CPU/RSS probes.

`Car` sends every mapped input message of dbc/gradientd.dbc at its DBC cycle time on a
raw AF_CAN socket (counters and checksums filled as a real ECU does), from a thread, and
can stop a message, add extra (faulty) frames next to the good ones, or be joined by a
spoofing sender. `OutputMonitor` reads gradientd's output frame off the bus with receive
times, so a test can say *when* the status changed. `cpu_seconds`/`rss_bytes` read /proc.
Nothing here imports pytest; the soak script uses it too.

Timing promises are measured against what host load took from the daemon in the same
run, so that a loaded host cannot fail them and a daemon stuck on its own still does:
- the car's thread wakes every 5 ms and keeps its wake times: where it woke late, the
  guest as a whole was held up (a loaded host deschedules the user-mode-linux guest, and
  everything in it stops at once): `Car.stalled_s`;
- the monitor reads, with each output frame, how long the daemon's loop (its main
  thread) has waited runnable for the guest's one CPU (/proc/PID/schedstat): a guest too
  slow for its load (the car and the daemon sharing a CPU a loaded host gives little of)
  makes the loop wait there, a loop blocked on its own (a lock, a file, a sleep) does not.
An output gap is the daemon's own (`output_gaps`, `own_gap`) beyond the larger of the two
at the time; `wait_exit` does the same for a shutdown.
"""

from __future__ import annotations

import bisect
import contextlib
import itertools
import math
import os
import socket
import stat
import struct
import subprocess
import sys
import threading
import time
from collections import Counter, deque
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Self

import hilkit

CAN_ERR_FLAG = 0x20000000
OUTPUT_ID = 0x3A0
_FRAME = struct.Struct("=IB3x8s")  # struct can_frame
# message -> cycle time (s), as GenMsgCycleTime in dbc/gradientd.dbc
CYCLES_S = {
    "ENGINE_DATA": 0.01,
    "WHEEL_SPEEDS": 0.02,
    "TRANSMISSION_DATA": 0.02,
    "BRAKE_DATA": 0.02,
    "INCLINOMETER": 0.01,
}
CAR_TICK_S = 0.005  # the car thread's period
# a wake-up later than this after the one before is a stall of the guest (a healthy
# guest's sleeps overshoot by 0.1-5 ms)
STALL_AFTER_S = 0.02
# wake times kept: 10 minutes of 5 ms ticks (the longest test runs for 3)
TICKS_KEPT = 120_000
# SO_PRIORITY of the car's socket: TC_PRIO_INTERACTIVE, band 0 of a prio qdisc, so a test
# can jam the daemon's band (priority 0) without jamming the car.
CAR_PRIORITY = 6
# Which logical signals stop when a message stops (configs/jaguar-xkr.yaml).
MESSAGE_SIGNALS = {
    "ENGINE_DATA": ("engine_torque", "engine_speed"),
    "WHEEL_SPEEDS": ("vehicle_speed",),
    "TRANSMISSION_DATA": ("gear", "turbine_speed"),
    "BRAKE_DATA": ("brake_pressure",),
    "INCLINOMETER": ("inclinometer",),
}


def load_db() -> Any:
    from gradientd.can.dbc import load_dbc

    return load_dbc(hilkit.DBC)


def cruise_values(t: float) -> dict[str, dict[str, float]]:
    """72-80 km/h in 4th gear on a level road, engine torque that moves with the speed."""
    kph = 72.0 + 8.0 * math.sin(0.6 * t)
    # gearbox input speed of 4th gear (ratio 1.00, final drive 3.06, r 0.335 m): the
    # cross-signal plausibility holds it against the wheels
    turbine = kph / 3.6 / 0.335 * 60.0 / (2.0 * math.pi) * 3.06
    return {
        "ENGINE_DATA": {
            "EngineTorque": 160 + 60 * math.sin(0.6 * t + 0.5),
            "EngineSpeed": round(turbine + 10.0),
        },
        "WHEEL_SPEEDS": {f"WheelSpeed{w}": kph for w in ("FL", "FR", "RL", "RR")},
        "TRANSMISSION_DATA": {"GearPosition": 4, "TurbineSpeed": round(turbine * 4) / 4},
        "BRAKE_DATA": {"BrakePressure": 0.0},
        "INCLINOMETER": {"InclinationAngle": 0.0, "InclinometerValid": 1},
    }


def raw_socket(
    channel: str, filters: list[tuple[int, int]] | None = None, priority: int = 0
) -> socket.socket:
    """A raw CAN socket on `channel` with kernel filters (None: all) and SO_PRIORITY."""
    s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
    if priority:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_PRIORITY, priority)
    if filters is not None:
        packed = b"".join(struct.pack("=II", i, m) for i, m in filters)
        s.setsockopt(socket.SOL_CAN_RAW, socket.CAN_RAW_FILTER, packed)
    s.bind((channel,))
    return s


def frame(can_id: int, data: bytes) -> bytes:
    return _FRAME.pack(can_id, len(data), bytes(data).ljust(8, b"\0"))


class _SocketThread:
    """A raw CAN socket served by one daemon thread; stop() joins it and closes the socket."""

    sock: socket.socket
    _stop: threading.Event
    _thread: threading.Thread | None

    def start(self) -> Self:
        raise NotImplementedError

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(5)
        with contextlib.suppress(OSError):
            self.sock.close()

    def __enter__(self) -> Self:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


class Car(_SocketThread):
    """The mapped inputs at their DBC rates from one thread; see the module docstring."""

    def __init__(
        self,
        channel: str = "vcan0",
        values: Callable[[float], dict[str, dict[str, float]]] = cruise_values,
        messages: tuple[str, ...] = tuple(CYCLES_S),
    ) -> None:
        from gradientd.can.codec import MessagePacker

        db = load_db()
        self.channel = channel
        self.values = values
        self.packers = {n: MessagePacker(db.get_message_by_name(n)) for n in messages}
        self.enabled = dict.fromkeys(messages, True)
        self.counters = dict.fromkeys(messages, 0)
        self.sent: Counter[str] = Counter()
        self.send_errors = 0
        # name -> list of callables(counter, t) -> (can_id, payload) sent right after the
        # next good frame of that message (consumed one per good frame)
        self._extras: dict[str, list[Callable[[int, float], tuple[int, bytes]] | None]] = {}
        self._spoofs: dict[str, dict[str, float]] = {}
        self.spoof_counters: dict[str, int] = {}
        self._follow: set[str] = set()  # spoofed messages whose counters follow the real ones
        self.spoofed: Counter[str] = Counter()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.t0 = 0.0
        self._reopened = 0.0
        self.wakes: deque[float] = deque(maxlen=TICKS_KEPT)  # time.monotonic() of each tick

    def stalled_s(self, t0: float, t1: float, longest: bool = False) -> float:
        """Time within [t0, t1] (time.monotonic()) that the car's thread lost to stalls:
        the parts of its gaps between wake-ups longer than STALL_AFTER_S that overlap the
        interval, summed (or only the longest with `longest`). The car keeps waking up
        every 5 ms while the daemon is stuck on its own, so a daemon's stall is not
        excused by it; a stalled guest stops both."""
        wakes = list(self.wakes)
        i = max(0, bisect.bisect_right(wakes, t0) - 1)
        j = min(len(wakes), bisect.bisect_left(wakes, t1) + 1)
        lost = []
        for a, b in itertools.pairwise(wakes[i:j]):
            if b - a > STALL_AFTER_S:
                lost.append(max(0.0, min(b, t1) - max(a, t0)))
        if wakes and t1 - wakes[-1] > STALL_AFTER_S and self._thread and self._thread.is_alive():
            lost.append(t1 - max(wakes[-1], t0))  # asleep past its last wake-up until t1 (now)
        if not lost:
            return 0.0
        return max(lost) if longest else sum(lost)

    def start(self) -> Car:
        self.sock = raw_socket(self.channel, [], CAR_PRIORITY)  # sends only
        self.t0 = time.time()
        self._thread = threading.Thread(target=self._main, name="car", daemon=True)
        self._thread.start()
        return self

    def add_extra(
        self,
        name: str,
        make: Callable[[int, float], tuple[int, bytes]],
        n: int,
        every: int = 1,
    ) -> None:
        """After n of the next good frames of `name` (every `every`-th), send make(counter, t)."""
        with self._lock:
            self._extras.setdefault(name, []).extend(([make] + [None] * (every - 1)) * n)

    def extras_pending(self) -> int:
        with self._lock:
            return sum(len(v) for v in self._extras.values())

    def pack(self, name: str, t: float, counter: int, **override: float) -> bytes:
        values = {**self.values(t)[name], **override}
        return self.packers[name].pack(values, counter)

    def _send(self, can_id: int, data: bytes) -> None:
        try:
            self.sock.send(frame(can_id, data))
        except OSError:
            # link down (ENETDOWN) or gone (ENODEV: a re-added vcan has a new ifindex, so
            # rebind, at most every 50 ms)
            self.send_errors += 1
            now = time.monotonic()
            if now - self._reopened > 0.05:
                self._reopened = now
                with contextlib.suppress(OSError):
                    new = raw_socket(self.channel, [], CAR_PRIORITY)
                    self.sock.close()
                    self.sock = new

    def spoof(self, name: str, overrides: dict[str, float] | None, *, follow: bool = False) -> None:
        """A second sender of `name` at twice its rate (every half cycle, interleaved with
        the real frames: R S S R S S ...), own rolling counter (from 7), valid checksums,
        forged values; None stops it. `follow`: its counters continue the real sender's
        (the real counter + 1, + 2 after each real frame), as a spoofer that reads the bus
        sends them. Sent from this thread so UML's scheduling cannot reorder it."""
        with self._lock:
            if overrides is None:
                self._spoofs.pop(name, None)
                self._follow.discard(name)
            else:
                self._spoofs[name] = dict(overrides)
                if follow:  # from the first frame: the real sender's next counter
                    self._follow.add(name)
                    self.spoof_counters[name] = self.counters[name]

    def _main(self) -> None:
        tick = CAR_TICK_S
        k = 0
        m0 = time.monotonic()
        while not self._stop.is_set():
            self.wakes.append(time.monotonic())
            for name, packer in self.packers.items():
                every = round(CYCLES_S[name] / tick)
                if k % every or not self.enabled[name]:
                    continue
                # values of the instant each frame is sent, as the kernel stamps it on
                # arrival: with one time per tick, a thread descheduled mid-tick (a loaded
                # UML guest) sent the rest of the tick late with values of its start, and
                # after a restart of the estimator's window that 2-point step reads as
                # ~9 m/s^2 (one OUTSIDE_ENVELOPE estimate), an input no real ECU makes
                t = time.monotonic() - m0
                counter = self.counters[name]
                data = packer.pack(self.values(t)[name], counter)
                self.counters[name] = (counter + 1) & 0xF
                if name in self._follow:
                    self.spoof_counters[name] = (counter + 1) & 0xF
                self._send(packer.frame_id, data)
                self.sent[name] += 1
                with self._lock:
                    queue = self._extras.get(name)
                    make = queue.pop(0) if queue else None
                if make is not None:
                    self._send(*make(counter, t))
            with self._lock:
                spoofs = list(self._spoofs.items())
            for name, overrides in spoofs:
                packer = self.packers[name]
                if k % max(1, round(CYCLES_S[name] / tick / 2)):
                    continue
                t = time.monotonic() - m0
                counter = self.spoof_counters.get(name, 7)
                data = packer.pack({**self.values(t)[name], **overrides}, counter)
                self.spoof_counters[name] = (counter + 1) & 0xF
                self._send(packer.frame_id, data)
                self.spoofed[name] += 1
            k += 1
            delay = m0 + k * tick - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            elif delay < -2 * tick:  # behind (a stalled VM): skip ahead instead of bursting
                k = int((time.monotonic() - m0) / tick) + 1


@dataclass(frozen=True, slots=True)
class Output:
    mono_s: float  # receive time, time.monotonic()
    grade_deg: float
    status: int
    counter: int
    loop_waited_s: float | None = None  # the watched daemon's run-queue wait so far


class OutputMonitor(_SocketThread):
    """Reads gradientd's output frames (0x3A0) with their receive times, in a thread."""

    def __init__(self, channel: str = "vcan0") -> None:
        self.channel = channel
        self.outputs: list[Output] = []
        self.pid: int | None = None  # the daemon whose loop's run-queue wait is read
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> OutputMonitor:
        self.sock = raw_socket(self.channel, [(OUTPUT_ID, 0x7FF | 0x40000000 | 0x80000000)])
        self.sock.settimeout(0.1)
        self._thread = threading.Thread(target=self._main, name="monitor", daemon=True)
        self._thread.start()
        return self

    def _main(self) -> None:
        while not self._stop.is_set():
            try:
                raw = self.sock.recv(16)
            except TimeoutError:
                continue
            except OSError:  # the interface went away: wait for it
                time.sleep(0.05)
                with contextlib.suppress(OSError):
                    self.sock.close()
                    self.sock = raw_socket(
                        self.channel, [(OUTPUT_ID, 0x7FF | 0x40000000 | 0x80000000)]
                    )
                    self.sock.settimeout(0.1)
                continue
            _cid, _n, data = _FRAME.unpack(raw)
            grade = int.from_bytes(data[0:2], "little", signed=True) * 0.01
            t = time.monotonic()
            waited = runqueue_wait_s(self.pid) if self.pid is not None else None
            self.outputs.append(Output(t, grade, data[2] & 0x0F, data[6] >> 4, waited))

    def since(self, mono_s: float) -> list[Output]:
        return [o for o in list(self.outputs) if o.mono_s >= mono_s]

    def wait_status(self, status: int, after_s: float, timeout_s: float, stable: int = 1) -> Output:
        """The first output at/after `after_s` starting `stable` consecutive ones with status."""

        def found() -> Output | None:
            run: list[Output] = []
            for o in self.since(after_s):
                run = [*run, o] if o.status == status else []
                if len(run) >= stable:
                    return run[0]
            return None

        return hilkit.wait_until(found, timeout_s, 0.02, what=f"output status {status}")


def output_gaps(outputs: Iterable[Output], car: Car) -> list[tuple[float, float]]:
    """(gap, what load took of it) between consecutive output frames, in seconds: the
    larger of the car's longest stall within it and the time the daemon's loop waited
    runnable for the CPU meanwhile (when the monitor watches its pid). Gap minus that is
    how long the daemon itself held its output back."""
    out = []
    for a, b in itertools.pairwise(list(outputs)):
        taken = car.stalled_s(a.mono_s, b.mono_s, longest=True)
        if a.loop_waited_s is not None and b.loop_waited_s is not None:
            taken = max(taken, b.loop_waited_s - a.loop_waited_s)
        out.append((b.mono_s - a.mono_s, taken))
    return out


def own_gap(gaps: list[tuple[float, float]]) -> tuple[float, float, float]:
    """(largest gap beyond what load took of it, that gap, what load took) of
    `output_gaps`."""
    gap, taken = max(gaps, key=lambda g: g[0] - g[1])
    return gap - taken, gap, taken


def load_taken_s(
    car: Car, t0: float, t1: float, waited0: float | None, waited1: float | None
) -> float:
    """What load took of [t0, t1]: the larger of the car's stalls within it and the
    daemon loop's run-queue wait between two readings (runqueue_wait_s) at t0 and t1."""
    waited = waited1 - waited0 if waited0 is not None and waited1 is not None else 0.0
    return max(car.stalled_s(t0, t1), waited)


def loop_waited_s(outputs: list[Output], t0: float, t1: float) -> float | None:
    """The daemon loop's run-queue wait over [t0, t1] by the monitor's readings: from the
    last output frame at or before t0 to the first at or after t1 (None without both)."""
    before = [o.loop_waited_s for o in outputs if o.mono_s <= t0 and o.loop_waited_s is not None]
    after = [o.loop_waited_s for o in outputs if o.mono_s >= t1 and o.loop_waited_s is not None]
    return after[0] - before[-1] if before and after else None


def runqueue_wait_s(pid: int) -> float | None:
    """How long the main thread of `pid` has waited runnable for a CPU, seconds
    (/proc/PID/schedstat, field 2: in user-mode-linux the guest's own run queue, counted
    in 10 ms ticks); None once the process is gone."""
    try:
        return int(Path(f"/proc/{pid}/schedstat").read_text().split()[1]) / 1e9
    except (OSError, IndexError, ValueError):
        return None


def wait_exit(proc: subprocess.Popen[Any], car: Car, timeout_s: float) -> tuple[int, float, float]:
    """(exit status, seconds from now until it exited, what load took of them: the larger
    of the car's stalls and the daemon loop's run-queue wait, read every 10 ms until it
    was gone). subprocess.TimeoutExpired after timeout_s."""
    t0 = time.monotonic()
    first = last = runqueue_wait_s(proc.pid)
    while (rc := proc.poll()) is None:
        if time.monotonic() - t0 > timeout_s:
            raise subprocess.TimeoutExpired(proc.args, timeout_s)
        now = runqueue_wait_s(proc.pid)
        last = now if now is not None else last
        time.sleep(0.01)
    took = time.monotonic() - t0
    waited = (last - first) if first is not None and last is not None else 0.0
    return rc, took, max(car.stalled_s(t0, t0 + took), waited)


# ------------------------------------------------------------------ /proc probes

CLK_TCK = os.sysconf("SC_CLK_TCK")
PAGE = os.sysconf("SC_PAGE_SIZE")


def cpu_seconds(pid: int) -> float:
    """utime + stime of a process, seconds (/proc/PID/stat fields 14 and 15)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


def rss_bytes(pid: int) -> int:
    return int(Path(f"/proc/{pid}/statm").read_text().split()[1]) * PAGE


@contextlib.contextmanager
def cpu_share(pid: int) -> Iterator[dict[str, float]]:
    """Measures the share of one core `pid` used inside the block: out['share']."""
    out: dict[str, float] = {}
    c0, w0 = cpu_seconds(pid), time.monotonic()
    yield out
    c1, w1 = cpu_seconds(pid), time.monotonic()
    out["cpu_s"] = c1 - c0
    out["wall_s"] = w1 - w0
    out["share"] = (c1 - c0) / max(w1 - w0, 1e-9)


# ------------------------------------------------------------------ system tools


def sh(*argv: str, check: bool = True) -> subprocess.CompletedProcess[str]:
    """Run a system tool (ip, tc, modprobe, cansend) and return its result."""
    return subprocess.run(argv, capture_output=True, text=True, check=check, timeout=30)


def modprobe(module: str) -> bool:
    """Load a kernel module; inside vcan-run's UML from the package's module folder."""
    uml_dir = Path("/run/vcan-run/mod")
    argv = ["modprobe", *(["-d", str(uml_dir)] if uml_dir.is_dir() else []), module]
    return sh(*argv, check=False).returncode == 0


def error_frame(class_bits: int, data: bytes = b"\0" * 8) -> bytes:
    """A CAN error frame (CAN_ERR_FLAG | class) as a controller driver would report it."""
    return frame(CAN_ERR_FLAG | class_bits, data)


def required() -> bool:
    """True where a missing prerequisite must fail, not skip (CI; see conftest.py)."""
    ci = os.environ.get("CI", "").strip().lower() not in ("", "0", "false", "no")
    return ci or os.environ.get("GRADIENTD_REQUIRE_VCAN", "") == "1"


def daemon_log_problems(text: str) -> list[str]:
    """Lines that must never appear in a daemon log: tracebacks and internal errors."""
    bad = ("Traceback", "internal error", "unexpected error")
    return [line for line in text.splitlines() if any(b in line for b in bad)]


# ------------------------------------------------------------------ an unprivileged daemon

# The daemon as systemd's DynamicUser runs it (tests/hil/test_faults_security.py): a uid
# in systemd's DynamicUser range 61184-65519, no passwd entry, no capability.
DYNAMIC_UID = 61234


def needs_root_bind() -> Path | None:
    """The /root/... prefix of the interpreter if /root is closed to other users."""
    exe = Path(sys.executable).resolve()
    root = Path("/root")
    if root in exe.parents and not os.stat(root).st_mode & stat.S_IXOTH:
        return root / exe.relative_to(root).parts[0]  # e.g. /root/.pyenv
    return None


@dataclass
class UnprivilegedDaemon(hilkit.Daemon):
    uid: int = DYNAMIC_UID
    bind: Path | None = None
    scratch: Path = field(default_factory=lambda: Path("/run"))

    @property
    def argv(self) -> list[str]:
        drop = [
            "setpriv",
            f"--reuid={self.uid}",
            f"--regid={self.uid}",
            "--clear-groups",
            "--no-new-privs",
            "--inh-caps=-all",
            "--bounding-set=-all",
            "--",
            *super().argv,
        ]
        if self.bind is None:
            return drop
        keep = self.scratch / "interp"
        script = " && ".join(
            [
                f"mkdir -p {keep}",
                f"mount --bind {self.bind} {keep}",
                "mount -t tmpfs -o mode=0755 tmpfs /root",
                f"mkdir -p {self.bind}",
                f"mount --bind {keep} {self.bind}",
                'exec "$@"',
            ]
        )
        return ["unshare", "--mount", "--propagation", "private", "sh", "-c", script, "sh", *drop]


# ------------------------------------------------------------------ a faulty estimator

FAULT_FILE_ENV = "GRADIENTD_TEST_FAULT_FILE"
TEST_METHOD = "test-faulty"


class FaultyEstimator:
    """The paper's estimator, until the file named by $GRADIENTD_TEST_FAULT_FILE says
    `hang` (push blocks: a hung pipeline), `raise` (push raises every time) or
    `hang_init` (building one blocks: a SIGHUP reload that never finishes).

    Registered as estimator method `test-faulty` only by this module's `__main__` (the
    test's launcher), never by gradientd itself: production code carries no test hook.
    """

    def __init__(self, vehicle: Any, settings: Any) -> None:
        from gradientd.estimation.paper import paper_estimator

        self._inner = paper_estimator(vehicle, settings)
        self._flag = Path(os.environ[FAULT_FILE_ENV])
        if self._mode() == "hang_init":
            time.sleep(3600.0)

    def _mode(self) -> str:
        try:
            return self._flag.read_text().strip()
        except OSError:
            return ""

    def push(self, sample: Any) -> Any:
        mode = self._mode()
        if mode == "hang":
            time.sleep(3600.0)
        elif mode == "raise":
            raise RuntimeError("injected estimator fault")
        return self._inner.push(sample)

    def current(self, t_s: float) -> Any:
        return self._inner.current(t_s)

    def counts(self) -> dict[str, int]:
        return self._inner.counts()


def launcher_argv(config: Path, *extra: str) -> list[str]:
    """`gradientd run` through this module, with the test-only estimator method registered."""
    return [hilkit.PYTHON, str(Path(__file__).resolve()), "run", "--config", str(config), *extra]


if __name__ == "__main__":  # the daemon as `gradientd run`, plus the test-only method
    import sys

    from gradientd.commands.cli import main
    from gradientd.model.params import register_method

    register_method(TEST_METHOD, "faultkit:FaultyEstimator")
    sys.exit(main(sys.argv[1:]))
