"""Building blocks of the hardware-in-the-loop tests: real processes on a real vcan bus.

The daemon as a user starts it (`python -m gradientd run`), a minimal systemd notify
socket, candump capture, canplayer and cangen, and a /metrics scraper. Importable by the
HIL tests and by benchmarks (add tests/hil to sys.path); nothing here imports pytest.
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
import urllib.request
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

REPO = Path(__file__).resolve().parents[2]
PYTHON = sys.executable  # the venv's interpreter that runs the tests
CONFIG = REPO / "configs" / "jaguar-xkr.yaml"
DBC = REPO / "dbc" / "gradientd.dbc"
CAN_UTILS = ("candump", "canplayer", "cangen", "cansend")


# ------------------------------------------------------------------ the bus itself


def vcan_problem(channel: str = "vcan0") -> str | None:
    """Why a real SocketCAN vcan `channel` cannot be used here, or None if it can."""
    if not hasattr(socket, "AF_CAN"):
        return "this Python has no socket.AF_CAN"
    try:
        s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
    except OSError as exc:
        return f"the kernel has no CAN (AF_CAN socket: {exc.strerror}); run under scripts/vcan-run"
    try:
        s.bind((channel,))
    except OSError as exc:
        return f"cannot bind {channel} ({exc.strerror}); run under scripts/vcan-run"
    finally:
        s.close()
    operstate = Path(f"/sys/class/net/{channel}/operstate")
    if operstate.exists() and operstate.read_text().strip() == "down":
        return f"{channel} is down"
    return None


def missing_tools(names: Sequence[str] = CAN_UTILS) -> list[str]:
    return [n for n in names if shutil.which(n) is None]


def free_tcp_port(host: str = "127.0.0.1") -> int:
    """A port nobody listens on right now (the private UML network makes races unlikely)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def wait_until(predicate: Any, timeout_s: float, interval_s: float = 0.05, what: str = "") -> Any:
    """Poll predicate() until it returns something truthy; TimeoutError naming `what`."""
    deadline = time.monotonic() + timeout_s
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            raise TimeoutError(f"timed out after {timeout_s:.1f} s waiting for {what or predicate}")
        time.sleep(interval_s)


def gradientd_argv(*args: str) -> list[str]:
    """`python -m gradientd ARGS` from the venv running the tests, as a user starts it.

    $GRADIENTD_HIL_CMD (a space-separated prefix, e.g. to run it under a profiler)
    replaces `python -m gradientd`.
    """
    prefix = os.environ.get("GRADIENTD_HIL_CMD", "").split() or [PYTHON, "-m", "gradientd"]
    return [*prefix, *args]


def _gradientd_env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(REPO), env.get("PYTHONPATH")]))
    return env


def run_gradientd(*args: str, timeout_s: float = 300.0) -> subprocess.CompletedProcess[str]:
    """Run a gradientd subcommand to completion; RuntimeError with its output if it fails."""
    proc = subprocess.run(
        gradientd_argv(*args),
        cwd=REPO,
        env=_gradientd_env(),
        stdin=subprocess.DEVNULL,
        capture_output=True,
        text=True,
        timeout=timeout_s,
    )
    if proc.returncode != 0:
        raise RuntimeError(
            f"gradientd {' '.join(args)} exited {proc.returncode}:\n{proc.stdout}\n{proc.stderr}"
        )
    return proc


def simulate(
    out_dir: Path, scenario: str, duration_s: float, seed: int = 0, car: str = "xkr"
) -> tuple[Path, Path]:
    """`gradientd simulate`: (candump -L log, truth CSV) of a seeded scenario with a car."""
    out_dir = Path(out_dir).resolve()
    run_gradientd(
        "simulate", "--scenario", scenario, "--seed", str(seed), "--duration", str(duration_s),
        "--car", car, "--out", str(out_dir),
    )  # fmt: skip
    return out_dir / f"{scenario}.log", out_dir / f"{scenario}.truth.csv"


@dataclass(frozen=True)
class ReplayRow:
    t_s: float
    grade_deg: float
    valid: bool
    status: str


def replay(log: Path, config: Path, out_csv: Path) -> list[ReplayRow]:
    """`gradientd replay LOG --config C --out CSV`, read back: one row per speed sample."""
    import csv

    log, config, out_csv = (Path(p).resolve() for p in (log, config, out_csv))
    run_gradientd("replay", str(log), "--config", str(config), "--out", str(out_csv))
    with open(out_csv, newline="") as f:
        return [
            ReplayRow(
                float(r["t_s"]),
                float(r["grade_deg"]),
                r["valid"].strip().lower() in ("1", "true"),
                r["status"],
            )
            for r in csv.DictReader(f)
        ]


def read_truth(path: Path) -> dict[str, Any]:
    """The simulator's truth CSV as numpy columns."""
    import numpy as np

    data = np.genfromtxt(path, delimiter=",", names=True)
    return {name: data[name] for name in data.dtype.names or ()}


# ------------------------------------------------------------------ systemd notify


class NotifySocket:
    """What systemd does for Type=notify: a datagram socket named by $NOTIFY_SOCKET.

    Abstract namespace (no path length or file system issues). A thread drains it as
    systemd would (an AF_UNIX datagram queue holds only ~10 messages; a full one makes the
    sender's sd_notify fail with EAGAIN); every datagram is kept, split into KEY=value
    assignments, with its receive time (time.monotonic()).
    """

    def __init__(self) -> None:
        name = f"gradientd-test-{os.getpid()}-{time.monotonic_ns()}"
        self.env_value = "@" + name
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.bind(b"\0" + name.encode())
        self.sock.settimeout(0.1)
        self.messages: list[tuple[float, dict[str, str]]] = []
        self._lock = threading.Lock()
        self._polled = 0
        self._closed = threading.Event()
        self._thread = threading.Thread(target=self._drain, name="notify-socket", daemon=True)
        self._thread.start()

    def _drain(self) -> None:
        while not self._closed.is_set():
            try:
                data = self.sock.recv(65536)
            except TimeoutError:
                continue
            except OSError:
                return
            fields: dict[str, str] = {}
            for line in data.decode("utf-8", "replace").splitlines():
                key, _, value = line.partition("=")
                fields[key] = value
            with self._lock:
                self.messages.append((time.monotonic(), fields))

    def poll(self) -> list[tuple[float, dict[str, str]]]:
        """The datagrams received since the previous poll() (the thread does the reading)."""
        with self._lock:
            new = self.messages[self._polled :]
            self._polled = len(self.messages)
        return new

    def snapshot(self) -> list[tuple[float, dict[str, str]]]:
        with self._lock:
            return list(self.messages)

    def wait_for(self, key: str, value: str | None = None, timeout_s: float = 20.0) -> float:
        """Block until a datagram carries key (=value); returns its receive time."""

        def seen() -> float | None:
            for t, fields in self.snapshot():
                if key in fields and (value is None or fields[key] == value):
                    return t
            return None

        return float(wait_until(seen, timeout_s, what=f"{key}={value or '*'} on NOTIFY_SOCKET"))

    def values(self, key: str) -> list[str]:
        return [f[key] for _, f in self.snapshot() if key in f]

    def times(self, key: str, value: str | None = None) -> list[float]:
        """Receive times of every datagram carrying key (=value), e.g. WATCHDOG=1 pings."""
        return [t for t, f in self.snapshot() if key in f and (value is None or f[key] == value)]

    def close(self) -> None:
        """Stop reading (what was received stays readable)."""
        if not self._closed.is_set():
            time.sleep(0.15)  # the last datagrams in
            self._closed.set()
            self._thread.join(1.0)
            self.sock.close()


# ------------------------------------------------------------------ config and daemon


def write_config(
    path: Path,
    channel: str = "vcan0",
    metrics_port: int = 0,
    base: Path = CONFIG,
    overrides: dict[str, dict[str, Any]] | None = None,
) -> Path:
    """The bundled example config, pointed at `channel`, metrics on 127.0.0.1:metrics_port.

    A relative DBC path is made absolute, since the copy lives elsewhere (`gradientd:` and
    `opendbc:` references work anywhere). `overrides` maps section -> {key: value}
    (e.g. {"daemon": {"rx_queue_frames": 64}}).
    """
    import yaml

    doc = yaml.safe_load(base.read_text()) or {}
    can = dict(doc.get("can") or {})
    dbc = str(can.get("dbc", DBC))
    if not dbc.startswith(("gradientd:", "opendbc:")) and not Path(dbc).is_absolute():
        dbc = str((base.parent / dbc).resolve())
    can.update(dbc=dbc, interface="socketcan", channel=channel)
    doc["can"] = can
    doc["metrics"] = {**(doc.get("metrics") or {}), "address": "127.0.0.1", "port": metrics_port}
    for section, values in (overrides or {}).items():
        doc[section] = {**(doc.get(section) or {}), **values}
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


@dataclass
class Daemon:
    """`python -m gradientd run --config FILE` as a user starts it, under a notify socket."""

    config: Path
    log_path: Path
    metrics_port: int
    extra_args: Sequence[str] = ()
    env: dict[str, str] = field(default_factory=dict)
    watchdog_usec: int | None = None
    proc: subprocess.Popen[bytes] | None = None
    notify: NotifySocket | None = None
    _log: IO[bytes] | None = None

    @property
    def argv(self) -> list[str]:
        config = str(Path(self.config).resolve())
        return gradientd_argv("run", "--config", config, *self.extra_args)

    def start(self) -> Daemon:
        self.notify = NotifySocket()
        env = _gradientd_env()
        env["NOTIFY_SOCKET"] = self.notify.env_value
        env["PYTHONUNBUFFERED"] = "1"
        env.pop("WATCHDOG_PID", None)
        env.pop("WATCHDOG_USEC", None)
        if self.watchdog_usec is not None:
            env["WATCHDOG_USEC"] = str(self.watchdog_usec)
        env.update(self.env)
        self._log = open(self.log_path, "wb")  # noqa: SIM115 - closed in stop()
        self.proc = subprocess.Popen(
            self.argv,
            cwd=REPO,
            env=env,
            stdin=subprocess.DEVNULL,
            stdout=self._log,
            stderr=subprocess.STDOUT,
        )
        return self

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.metrics_port}/metrics"

    def log_text(self) -> str:
        try:
            return self.log_path.read_text(errors="replace")
        except FileNotFoundError:
            return ""

    def check_alive(self) -> None:
        assert self.proc is not None
        rc = self.proc.poll()
        if rc is not None:
            raise RuntimeError(f"gradientd exited with {rc}; its log:\n{self.log_text()[-4000:]}")

    def wait_metrics(self, timeout_s: float = 60.0) -> str:
        """Wait until /metrics answers (the process is up and its HTTP server bound)."""

        def up() -> str | None:
            self.check_alive()
            try:
                return scrape_text(self.url, timeout_s=2.0)
            except OSError:
                return None

        return str(wait_until(up, timeout_s, interval_s=0.1, what=f"{self.url} to answer"))

    def wait_ready(self, timeout_s: float = 60.0) -> float:
        """Wait for READY=1 (bus open and the first frame decoded)."""
        assert self.notify is not None
        deadline = time.monotonic() + timeout_s
        while True:
            self.check_alive()
            try:
                return self.notify.wait_for("READY", "1", timeout_s=0.2)
            except TimeoutError:
                if time.monotonic() > deadline:
                    raise TimeoutError(
                        f"no READY=1 within {timeout_s} s; log:\n{self.log_text()[-4000:]}"
                    ) from None

    def metrics(self) -> dict[tuple[str, frozenset[tuple[str, str]]], float]:
        return parse_metrics(scrape_text(self.url))

    def signal(self, sig: int) -> None:
        assert self.proc is not None
        self.proc.send_signal(sig)

    def stop(self, timeout_s: float = 5.0) -> int:
        """SIGTERM and wait; SIGKILL after timeout_s. Returns the exit status."""
        if self.proc is None:
            return 0
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        if self._log is not None:
            self._log.close()
            self._log = None
        if self.notify is not None:
            self.notify.close()
        return int(self.proc.returncode)


# ------------------------------------------------------------------ metrics

_SAMPLE = re.compile(r"^([a-zA-Z_:][a-zA-Z0-9_:]*)(\{[^}]*\})?\s+(\S+)")
_LABEL = re.compile(r'([a-zA-Z_][a-zA-Z0-9_]*)="((?:[^"\\]|\\.)*)"')


def scrape_text(url: str, timeout_s: float = 5.0) -> str:
    with urllib.request.urlopen(url, timeout=timeout_s) as resp:
        return resp.read().decode()


def parse_metrics(text: str) -> dict[tuple[str, frozenset[tuple[str, str]]], float]:
    """Prometheus text format -> {(name, labels): value}."""
    out: dict[tuple[str, frozenset[tuple[str, str]]], float] = {}
    for line in text.splitlines():
        if not line or line.startswith("#"):
            continue
        m = _SAMPLE.match(line)
        if not m:
            continue
        labels = frozenset(_LABEL.findall(m.group(2) or ""))
        out[(m.group(1), labels)] = float(m.group(3))
    return out


def metric_sum(
    samples: dict[tuple[str, frozenset[tuple[str, str]]], float], name: str, **labels: str
) -> float:
    """Sum of every sample of `name` whose labels include `labels`."""
    want = set(labels.items())
    return sum(v for (n, ls), v in samples.items() if n == name and want <= ls)


# ------------------------------------------------------------------ prometheus server


@dataclass
class PrometheusServer:
    """A real Prometheus (Debian package `prometheus`) scraping `targets` every second."""

    workdir: Path
    targets: Sequence[str]
    port: int = 0
    scrape_interval_s: float = 1.0
    proc: subprocess.Popen[bytes] | None = None

    def start(self) -> PrometheusServer:
        exe = shutil.which("prometheus")
        if exe is None:
            raise FileNotFoundError("prometheus not installed (apt-get install prometheus)")
        self.port = self.port or free_tcp_port()
        self.workdir.mkdir(parents=True, exist_ok=True)
        interval = f"{int(self.scrape_interval_s * 1000)}ms"
        targets = ", ".join(f"'{t}'" for t in self.targets)
        config = self.workdir / "prometheus.yml"
        config.write_text(
            "global:\n"
            f"  scrape_interval: {interval}\n"
            f"  evaluation_interval: {interval}\n"
            "scrape_configs:\n"
            "  - job_name: gradientd\n"
            f"    scrape_interval: {interval}\n"
            f"    scrape_timeout: {interval}\n"
            "    static_configs:\n"
            f"      - targets: [{targets}]\n"
        )
        self._log = open(self.workdir / "prometheus.log", "wb")  # noqa: SIM115
        self.proc = subprocess.Popen(
            [
                exe,
                f"--config.file={config}",
                f"--storage.tsdb.path={self.workdir / 'tsdb'}",
                f"--web.listen-address=127.0.0.1:{self.port}",
                "--log.level=warn",
            ],
            stdin=subprocess.DEVNULL,
            stdout=self._log,
            stderr=subprocess.STDOUT,
        )
        return self

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def query(self, promql: str) -> list[dict[str, Any]]:
        """Instant query through /api/v1/query; the `result` vector."""
        import json
        import urllib.parse

        q = urllib.parse.urlencode({"query": promql})
        with urllib.request.urlopen(f"{self.url}/api/v1/query?{q}", timeout=5) as resp:
            body = json.load(resp)
        if body.get("status") != "success":
            raise RuntimeError(f"prometheus query {promql!r} failed: {body}")
        return list(body["data"]["result"])

    def wait_for_series(self, promql: str, timeout_s: float = 30.0) -> list[dict[str, Any]]:
        def got() -> list[dict[str, Any]] | None:
            assert self.proc is not None
            if self.proc.poll() is not None:
                raise RuntimeError(
                    f"prometheus exited {self.proc.returncode}: "
                    f"{(self.workdir / 'prometheus.log').read_text(errors='replace')[-2000:]}"
                )
            try:
                return self.query(promql) or None
            except OSError:
                return None

        return list(wait_until(got, timeout_s, interval_s=0.2, what=f"prometheus: {promql}"))

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        if getattr(self, "_log", None) is not None:
            self._log.close()


# ------------------------------------------------------------------ can-utils


@contextlib.contextmanager
def candump(
    path: Path, channel: str = "vcan0", filters: Sequence[str] = (), rcvbuf: int = 0
) -> Iterator[Path]:
    """candump -L of `channel` (with can-utils filters like '3A0:7FF') into path, while open.

    -d counts kernel drops (SO_RXQ_OVFL): candump prints DROPCOUNT lines into the log.
    """
    spec = ",".join([channel, *filters])
    argv = ["candump", "-L", "-d", spec]
    if rcvbuf:
        argv[1:1] = ["-r", str(rcvbuf)]
    with open(path, "wb") as out:
        proc = subprocess.Popen(argv, stdout=out, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL)
        try:
            time.sleep(0.2)  # let it bind before traffic starts
            if proc.poll() is not None:
                raise RuntimeError(f"candump exited: {proc.stderr.read().decode()}")  # type: ignore[union-attr]
            yield path
        finally:
            time.sleep(0.1)  # let the last frames in
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(5)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def log_interface(log: Path) -> str:
    """The interface name recorded in a candump -L log (first frame line)."""
    with open(log) as f:
        for line in f:
            parts = line.split()
            if len(parts) >= 3 and line.startswith("("):
                return parts[1]
    raise ValueError(f"{log}: no frame lines")


def canplayer(
    log: Path, channel: str = "vcan0", timeout_s: float | None = None
) -> subprocess.CompletedProcess[bytes]:
    """Play a candump -L log onto channel at the recorded speed (blocks until done)."""
    argv = ["canplayer", "-I", str(log), f"{channel}={log_interface(log)}"]
    return subprocess.run(argv, capture_output=True, timeout=timeout_s, check=True)


def start_canplayer(log: Path, channel: str = "vcan0") -> subprocess.Popen[bytes]:
    argv = ["canplayer", "-I", str(log), f"{channel}={log_interface(log)}"]
    return subprocess.Popen(argv, stdin=subprocess.DEVNULL, stderr=subprocess.PIPE)


def tx_packets(channel: str = "vcan0") -> int:
    """Frames sent on the interface so far (kernel counter), to measure offered load."""
    return int(Path(f"/sys/class/net/{channel}/statistics/tx_packets").read_text())


@contextlib.contextmanager
def cangen(
    channel: str = "vcan0",
    can_id: str = "555",
    gap_ms: float = 1.0,
    burst: int = 1,
    dlc: int = 8,
    data: str = "r",
) -> Iterator[subprocess.Popen[bytes]]:
    """Traffic on one fixed ID while the block runs (-i: ignore ENOBUFS); `data` is a fixed
    payload in hex, or "r" for random bytes. gap_ms=0 floods: as fast as the kernel takes.

    cangen sleeps gap_ms after each burst of `burst` frames; inside UML a sleep overshoots
    by ~0.3-0.5 ms, so high rates need bursts (measure the real rate with tx_packets()).
    """
    argv = ["cangen", channel, "-g", str(gap_ms), "-c", str(burst), "-I", can_id]
    argv += ["-L", str(dlc), "-D", data, "-i"]
    proc = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        yield proc
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


# ------------------------------------------------------------------ candump logs


@dataclass(frozen=True, slots=True)
class LoggedFrame:
    t_s: float
    channel: str
    can_id: int
    data: bytes


def read_candump(path: Path) -> tuple[list[LoggedFrame], int]:
    """Frames of a candump -L log and the kernel drop count candump -d reported."""
    frames = []
    dropped = 0
    with open(path, errors="replace") as f:
        for line in f:
            if line.startswith("("):
                ts, chan, frame = line.split()[:3]
                ident, _, payload = frame.partition("#")
                payload = payload.lstrip("#")  # CAN FD: ID##flags
                frames.append(
                    LoggedFrame(float(ts[1:-1]), chan, int(ident, 16), bytes.fromhex(payload))
                )
            elif "DROPCOUNT" in line:
                # "DROPCOUNT: dropped N CAN frames on 'vcan0' socket (total drops T)"
                m = re.search(r"total drops (\d+)", line) or re.search(r"dropped (\d+)", line)
                if m:
                    dropped = max(dropped, int(m.group(1)))
    return frames, dropped


def count_ids(frames: Sequence[LoggedFrame]) -> dict[int, int]:
    counts: dict[int, int] = {}
    for fr in frames:
        counts[fr.can_id] = counts.get(fr.can_id, 0) + 1
    return counts


# ------------------------------------------------------------------ a drive played live


@dataclass
class LiveRun:
    """What one live drive on the bus produced."""

    capture: list[LoggedFrame]  # candump of the mapped inputs and the output, in bus order
    capture_dropped: int  # frames the kernel dropped on candump's own socket
    metrics_before: dict[tuple[str, frozenset[tuple[str, str]]], float]  # scraped at t_scrape_a
    t_scrape_a: float  # wall clock just before the final scrape (same clock as the capture)
    t_scrape_b: float  # ... and just after it
    play_s: float  # how long canplayer ran
    background_frames: int  # frames cangen put on the bus while the drive played
    exit_status: int  # the daemon's, after SIGTERM
    stop_s: float  # SIGTERM to exit


def play_drive(
    daemon: Daemon,
    log: Path,
    capture_path: Path,
    capture_ids: Sequence[int],
    channel: str = "vcan0",
    background: dict[str, Any] | Sequence[dict[str, Any]] | None = None,
) -> LiveRun:
    """Play `log` onto the bus at real speed while `daemon` runs and candump captures.

    candump starts first, then the daemon (unless it runs already), so every frame it
    sends is captured. `background` (cangen keyword arguments, or a list of them for
    several cangen processes) adds unrelated traffic while the drive plays. The daemon
    is scraped once the drive is over, then stopped with SIGTERM.
    """
    filters = [f"{i:03X}:7FF" for i in capture_ids]
    with candump(capture_path, channel, filters, rcvbuf=8 << 20):
        if daemon.proc is None:
            daemon.start()
        daemon.wait_metrics(timeout_s=60)
        specs = [background] if isinstance(background, dict) else list(background or [])
        with contextlib.ExitStack() as bg:
            for spec in specs:
                bg.enter_context(cangen(channel, **spec))
            tx0 = tx_packets(channel)
            w0 = time.time()
            t0 = time.monotonic()
            player = start_canplayer(log, channel)
            _, err = player.communicate()
            play_s = time.monotonic() - t0
            tx1 = tx_packets(channel)
            w1 = time.time()
        if player.returncode != 0:
            raise RuntimeError(f"canplayer exited {player.returncode}: {err.decode()}")
        time.sleep(0.3)  # the last frames through the daemon
        daemon.check_alive()
        t_a = time.time()
        metrics = daemon.metrics()
        t_b = time.time()
    t_stop = time.monotonic()
    rc = daemon.stop()
    stop_s = time.monotonic() - t_stop
    frames, dropped = read_candump(capture_path)
    played = count_ids(read_candump(log)[0])
    n_played = sum(played.values())
    # tx_packets counts every sender on the bus: the drive, the daemon's output, cangen
    out_ids = set(capture_ids) - set(played)
    n_out = sum(1 for f in frames if f.can_id in out_ids and w0 <= f.t_s <= w1)
    return LiveRun(
        capture=frames,
        capture_dropped=dropped,
        metrics_before=metrics,
        t_scrape_a=t_a,
        t_scrape_b=t_b,
        play_s=play_s,
        background_frames=max(0, (tx1 - tx0) - n_played - n_out),
        exit_status=rc,
        stop_s=stop_s,
    )


def decode_outputs(
    frames: Sequence[LoggedFrame], output_id: int, dbc: Path = DBC
) -> list[tuple[int, float, int]]:
    """(index in `frames`, RoadGradient, GradientStatus) of each output frame, via cantools."""
    import cantools

    db = cantools.database.load_file(str(dbc))
    msg = db.get_message_by_frame_id(output_id)
    out = []
    for i, fr in enumerate(frames):
        if fr.can_id == output_id:
            sig = msg.decode(fr.data, decode_choices=False)
            out.append((i, float(sig["RoadGradient"]), int(sig["GradientStatus"])))
    return out
