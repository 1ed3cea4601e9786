"""Task limits (issue #15 items 3 and 7): the daemon at systemd's TasksMax-like limit.

The daemon runs as an unprivileged uid (as under DynamicUser; see test_faults_security.py)
and, once it is up, its RLIMIT_NPROC is set (prlimit(2) from the test, as root) to the
number of tasks it has: the kernel then refuses every new thread of that uid (EAGAIN),
which a helper process of the same uid and limit shows (it cannot fork).

Promises: a SIGHUP reload is still applied (before, the failed thread start latched the
reload state: "unexpected error", and no reload was ever applied again, even after the
limit was lifted); and slow or idle connections to /metrics cannot starve the scrapes
(before, 14 slow connections made 9 of 10 scrapes fail and 335 "can't start new thread"
tracebacks went to the log).
"""

from __future__ import annotations

import contextlib
import os
import resource
import shutil
import signal
import socket
import subprocess
import tempfile
import time
import urllib.request
from collections.abc import Iterator
from pathlib import Path

import faultkit
import hilkit
import pytest
import yaml
from faultkit import DYNAMIC_UID, Car, OutputMonitor, UnprivilegedDaemon, needs_root_bind

from gradientd.samples import Status


def _threads(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("Threads:"):
            return int(line.split()[1])
    raise RuntimeError("no Threads: line")


def _uid_cannot_fork(limit: int) -> bool:
    """True if a process of DYNAMIC_UID under RLIMIT_NPROC=limit cannot fork."""

    def drop_limit() -> None:
        resource.setrlimit(resource.RLIMIT_NPROC, (limit, limit))

    argv = ["setpriv", f"--reuid={DYNAMIC_UID}", f"--regid={DYNAMIC_UID}", "--clear-groups"]
    proc = subprocess.run(
        [*argv, "--", "/bin/sh", "-c", "true & wait"],
        preexec_fn=drop_limit,
        capture_output=True,
        text=True,
        timeout=10,
    )
    return proc.returncode != 0


@contextlib.contextmanager
def unprivileged_daemon(vcan: str, metrics_port: int) -> Iterator[UnprivilegedDaemon]:
    if os.geteuid() != 0 or not (shutil.which("setpriv") and shutil.which("unshare")):
        missing = "needs root to drop privileges and set limits, and setpriv/unshare"
        (pytest.fail if faultkit.required() else pytest.skip)(missing)
    base = Path(os.environ.get("TMPDIR", tempfile.gettempdir()))
    work = Path(tempfile.mkdtemp(prefix="gradientd-limits-", dir=base))
    work.chmod(0o755)
    config = hilkit.write_config(work / "gradientd.yaml", channel=vcan, metrics_port=metrics_port)
    config.chmod(0o666)
    d = UnprivilegedDaemon(
        config=config,
        log_path=work / "gradientd.log",
        metrics_port=metrics_port,
        bind=needs_root_bind(),
        scratch=work,
    )
    try:
        yield d
    finally:
        d.stop()
        shutil.rmtree(work, ignore_errors=True)


@contextlib.contextmanager
def task_limit(pid: int) -> Iterator[int]:
    """RLIMIT_NPROC of `pid` = its task count while the block runs: no new thread."""
    n = _threads(pid)
    old = resource.prlimit(pid, resource.RLIMIT_NPROC)
    resource.prlimit(pid, resource.RLIMIT_NPROC, (n, n))
    try:
        yield n
    finally:
        resource.prlimit(pid, resource.RLIMIT_NPROC, old)


def _reloads(d: hilkit.Daemon, result: str) -> float:
    return hilkit.metric_sum(d.metrics(), "gradientd_config_reloads_total", result=result)


def test_reload_is_applied_at_the_task_limit_and_after_it(vcan, metrics_port):
    with unprivileged_daemon(vcan, metrics_port) as d, OutputMonitor(vcan) as mon, Car(vcan):
        d.start()
        d.wait_ready(60.0)
        mon.wait_status(Status.VALID, 0.0, 20.0, stable=5)
        assert d.proc is not None
        text = d.config.read_text()
        with task_limit(d.proc.pid) as n:
            saturated = _uid_cannot_fork(n)
            doc = yaml.safe_load(text)
            doc["daemon"]["status_interval_s"] = 2.0
            d.config.write_text(yaml.safe_dump(doc, sort_keys=False))
            d.signal(signal.SIGHUP)
            during = hilkit.wait_until(
                lambda: _reloads(d, "applied") >= 1, 5.0, 0.1, "reload applied at the limit"
            )
        # and after the limit is lifted, once more
        d.config.write_text(text)
        d.signal(signal.SIGHUP)
        after = hilkit.wait_until(
            lambda: _reloads(d, "applied") >= 2, 5.0, 0.1, "reload applied after the limit"
        )
        d.check_alive()
        log = d.log_text()
    print(
        f"task limit {n} (= its threads; a process of that uid cannot fork: {saturated}): "
        f"reload applied at the limit: {during}, after it: {after}"
    )
    assert saturated  # the limit is real: no thread can be started
    assert log.count("config reloaded") == 2
    assert faultkit.daemon_log_problems(log) == []


def test_slow_connections_at_the_task_limit_do_not_starve_scrapes(vcan, metrics_port):
    with unprivileged_daemon(vcan, metrics_port) as d, OutputMonitor(vcan) as mon, Car(vcan):
        d.start()
        d.wait_ready(60.0)
        mon.wait_status(Status.VALID, 0.0, 20.0, stable=5)
        assert d.proc is not None
        # the output rate of this machine before the attack, the yardstick of "not starved"
        # (a guest on a slow host publishes fewer than the 50 frames/s of the period)
        tb = time.monotonic()
        time.sleep(1.0)
        before_fps = len(mon.since(tb)) / (time.monotonic() - tb)
        slow: list[socket.socket] = []
        with task_limit(d.proc.pid) as n:
            saturated = _uid_cannot_fork(n)
            for _ in range(14):  # slowloris: a request that never ends
                s = socket.create_connection(("127.0.0.1", metrics_port), timeout=2)
                s.send(b"GET /metrics HTTP/1.1\r\nHost: x\r\n")
                slow.append(s)
            for _ in range(50):  # and idle connections that send nothing at all
                slow.append(socket.create_connection(("127.0.0.1", metrics_port), timeout=2))
            t0 = time.monotonic()
            ok, took = 0, []
            for _ in range(10):
                t = time.monotonic()
                try:
                    body = urllib.request.urlopen(d.url, timeout=3).read()
                    ok += b"gradientd_frames_sent_total" in body
                except OSError:
                    pass
                took.append(time.monotonic() - t)
            window = mon.since(t0)
            window_s = time.monotonic() - t0
            threads = _threads(d.proc.pid)
        for s in slow:
            s.close()
        d.check_alive()
        log = d.log_text()
    print(
        f"task limit {n} (fork refused: {saturated}), 14 slow + 50 idle connections: "
        f"{ok}/10 scrapes answered, slowest {max(took) * 1e3:.0f} ms; threads {threads}; "
        f"output frames meanwhile {len(window)} in {window_s:.2f} s "
        f"({len(window) / window_s:.1f}/s; before {before_fps:.1f}/s)"
    )
    assert saturated
    assert ok == 10
    assert threads == n  # the server started no thread for them
    # the pipeline was not starved: a quarter of the output rate it had before at least
    # (ten scrapes back to back share the guest's one CPU with it: 53 % of the rate before
    # in a guest at half speed; starved, it would publish nothing)
    assert before_fps > 10 and len(window) / window_s >= 0.25 * before_fps
    assert "can't start new thread" not in log
    assert faultkit.daemon_log_problems(log) == []
