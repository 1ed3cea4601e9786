"""A batch is a good citizen (issue #28): real `gradientd batch` processes, really killed.

- Ended by SIGKILL, SIGTERM, SIGINT or SIGHUP mid-run: 2 s later no process of the batch
  is alive (its forkserver, workers and resource tracker were seen while it ran; also
  nothing left in its session) and nothing more is written into --out; a stop signal
  gives one line and 128 + the signal, and the same command again finishes the run.
- Its forkserver killed mid-drive: the drives in flight are run again, every drive ok,
  exit 0, no traceback.
- A second batch on the same --out: refused with one line naming the first (exit 75);
  the first's drives all ok, none marked as interrupted.
- Dask: a scheduler that does not answer is one line within --connect-timeout (exit 69);
  a LocalCluster batch killed leaves nothing either.
- --out that cannot be made: one line, exit 73.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest
from fleetkit import CONFIG

from gradientd.fleet.records import read_record
from gradientd.fleet.worker import record_path

pytestmark = pytest.mark.slow  # the fast loop (plain `pytest`) skips these

COPIES = 14  # drives of the 90 s log: a run of several seconds on two workers
GONE_S = 2.0  # nothing of the batch may be alive this long after it ended


@pytest.fixture(scope="module")
def many(source_logs, tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("many")
    data = source_logs["k1"].read_bytes()
    for i in range(COPIES):
        (root / f"d{i:02d}.log").write_bytes(data)
    return root


def _sigint_default() -> None:
    """In the child before exec: Ctrl-C's default. A background job of a non-interactive
    shell (`.ci/run &`) inherits SIGINT ignored, as POSIX says, and Python then leaves it
    ignored: the batch would run to its end, exit 0, on the test's SIGINT."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def start(inputs: Path, out: Path, *extra: str) -> subprocess.Popen[str]:
    argv = [sys.executable, "-m", "gradientd", "batch", str(inputs), "--out", str(out),
            "--config", str(CONFIG), "--jobs", "2", "--quiet", *extra]  # fmt: skip
    return subprocess.Popen(argv, stderr=subprocess.PIPE, text=True, start_new_session=True,
                            preexec_fn=_sigint_default)  # fmt: skip


def wait_for(what, timeout_s: float = 120.0, label: str = "") -> None:
    deadline = time.monotonic() + timeout_s
    while not what():
        assert time.monotonic() < deadline, f"timed out waiting for {label}"
        time.sleep(0.02)


def records(out: Path) -> list[Path]:
    return sorted((out / "drives").glob("*.json")) if (out / "drives").is_dir() else []


def mid_run(out: Path) -> bool:
    """A drive done and another in flight (its temporary Parquet file is there)."""
    drives = out / "drives"
    return bool(records(out)) and bool(list(drives.glob(".*.tmp")))


def family(proc: subprocess.Popen[str]) -> list[psutil.Process]:
    return psutil.Process(proc.pid).children(recursive=True)


def survivors(seen: list[psutil.Process], session: int) -> list[str]:
    """Processes of the batch still alive: seen as its children, or in its session."""
    out = []
    for p in seen:
        try:
            if p.is_running() and p.status() != psutil.STATUS_ZOMBIE:
                out.append(f"{p.pid} {' '.join(p.cmdline())[:80]}")
        except psutil.NoSuchProcess:
            continue
    for p in psutil.process_iter(["pid"]):
        try:
            if os.getsid(p.pid) == session and p.status() != psutil.STATUS_ZOMBIE:
                out.append(f"{p.pid} (session) {' '.join(p.cmdline())[:80]}")
        except (ProcessLookupError, psutil.Error, PermissionError):
            continue
    return sorted(set(out))


def end_and_check(proc: subprocess.Popen[str], seen: list[psutil.Process], out: Path):
    """Wait for the batch to end; GONE_S later nothing of it is alive, and --out stays
    as it is (no straggler writes a drive into it)."""
    try:
        # (its children hold its stderr open: this returns when the last of them is gone)
        err = proc.communicate(timeout=60)[1]
        time.sleep(GONE_S)
        left = survivors(seen, proc.pid)
        files = sorted(p.name for p in (out / "drives").iterdir())
        time.sleep(1.0)
        later = sorted(p.name for p in (out / "drives").iterdir())
    finally:
        for p in [*seen, psutil.Process(proc.pid) if proc.poll() is None else None]:
            if p is not None and p.is_running():  # a failing test leaves none behind either
                p.kill()
    assert left == [], left
    assert later == files  # nothing wrote into --out after the batch ended
    return proc.returncode, err


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM, signal.SIGINT, signal.SIGHUP])
def test_a_batch_ended_by_a_signal_leaves_no_process(many, tmp_path, sig) -> None:
    out = tmp_path / "out"
    proc = start(many, out)
    wait_for(lambda: mid_run(out), label="a drive done and one in flight")
    seen = family(proc)
    kinds = " ".join(" ".join(p.cmdline()) for p in seen)
    assert "forkserver" in kinds and "resource_tracker" in kinds and len(seen) >= 4, kinds
    t0 = time.monotonic()
    os.kill(proc.pid, sig)
    code, err = end_and_check(proc, seen, out)
    print(f"{sig.name}: exit {code} after {time.monotonic() - t0 - GONE_S - 1:.2f} s; {err!r}")
    if sig == signal.SIGKILL:
        assert code == -signal.SIGKILL
        return
    assert code == 128 + sig
    lines = err.strip().splitlines()
    assert len(lines) == 1 and f"stopped by {sig.name}" in lines[0], err
    done = len(records(out))
    assert done < COPIES
    # resumable: the same command again does the rest, and skips what was done
    again = start(many, out)
    code, err = end_and_check(again, family(again), out)
    assert code == 0, err
    assert all(read_record(record_path(out, f"d{i:02d}")).state == "ok" for i in range(COPIES))


def test_a_killed_forkserver_is_drives_run_again_not_a_traceback(many, tmp_path) -> None:
    out = tmp_path / "out"
    proc = start(many, out, "--progress")
    wait_for(lambda: mid_run(out), label="mid-run")
    seen = family(proc)
    server = next(p for p in seen if "forkserver" in " ".join(p.cmdline()) and p.ppid() == proc.pid)
    server.kill()
    code, err = end_and_check(proc, seen, out)
    assert code == 0 and "Traceback" not in err, err
    recs = [read_record(record_path(out, f"d{i:02d}")) for i in range(COPIES)]
    assert all(r.state == "ok" for r in recs)
    assert any(r.attempts >= 2 for r in recs)  # those in flight were run again


def test_a_second_batch_on_the_same_out_is_refused(many, tmp_path) -> None:
    out = tmp_path / "out"
    first = start(many, out)
    wait_for(lambda: mid_run(out), label="mid-run")
    second = start(many, out)
    err2 = second.communicate(timeout=60)[1]
    assert second.returncode == 75, err2
    lines = err2.strip().splitlines()
    assert len(lines) == 1 and f"pid {first.pid} on" in lines[0]
    assert "in use by another gradientd batch" in lines[0]
    code, err = end_and_check(first, family(first), out)
    assert code == 0, err
    for i in range(COPIES):
        rec = read_record(record_path(out, f"d{i:02d}"))
        assert rec.state == "ok" and rec.attempts == 1 and not rec.issues, rec


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


# The yardstick of "within the timeout": a Python process that imports what the batch
# imports to get as far as connecting (gradientd's command and distributed) and exits,
# started at the same moment (host load stretches both alike).
_REFERENCE = "import gradientd.commands.batch, gradientd.fleet.engines, distributed, dask.config\n"


def test_an_unreachable_dask_scheduler_is_one_line_within_the_timeout(many, tmp_path) -> None:
    address = f"tcp://127.0.0.1:{_free_port()}"
    t0 = time.monotonic()
    proc = start(many, tmp_path / "out", "--scheduler", address, "--connect-timeout", "2")
    ref = subprocess.Popen([sys.executable, "-c", _REFERENCE], start_new_session=True)
    ref.wait(timeout=120)
    ref_s = time.monotonic() - t0
    err = proc.communicate(timeout=60)[1]
    elapsed = time.monotonic() - t0
    lines = err.strip().splitlines()
    print(f"{elapsed:.2f} s (importing the same took {ref_s:.2f} s at the same moment): {err!r}")
    assert proc.returncode == 69 and ref.returncode == 0
    assert len(lines) == 1 and f"cannot reach a Dask scheduler at {address} within 2 s" in err
    # the timeout, beyond what the imports took at that moment (and 3 s to spare: reading
    # the drives and planning, the two imports sharing two cores)
    assert elapsed < ref_s + 2.0 + 3.0


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM])
def test_a_dask_local_cluster_batch_ended_leaves_no_process(many, tmp_path, sig) -> None:
    out = tmp_path / "out"
    proc = start(many, out, "--scheduler")
    wait_for(lambda: mid_run(out), label="mid-run")
    seen = family(proc)
    assert len(seen) >= 2
    os.kill(proc.pid, sig)
    code, err = end_and_check(proc, seen, out)
    assert code == (-sig if sig == signal.SIGKILL else 128 + sig), err


def test_an_out_that_cannot_be_made_is_one_line(many, tmp_path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    proc = start(many, blocker / "out")
    err = proc.communicate(timeout=60)[1]
    assert proc.returncode == 73
    lines = err.strip().splitlines()
    assert len(lines) == 1 and str(blocker / "out") in lines[0], err
