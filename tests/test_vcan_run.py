"""scripts/vcan-run: a command runs with vcan up and its exit status, output, cwd and env.

Each case boots user-mode-linux (about 2 s) where the host kernel has no vcan.
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import time
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "vcan-run"


def _usable() -> str | None:
    try:
        socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW).close()
        return None  # native vcan may work
    except OSError:
        pass
    if shutil.which("linux.uml") is None:
        return "no vcan in this kernel and user-mode-linux not installed"
    return None


@pytest.fixture(autouse=True)
def _needs_vcan_run() -> None:
    problem = _usable()
    if problem:
        if os.environ.get("CI") or os.environ.get("GRADIENTD_REQUIRE_VCAN") == "1":
            pytest.fail(problem)
        pytest.skip(problem)


@pytest.mark.slow
def test_status_output_cwd_env_and_interfaces(tmp_path: Path) -> None:
    """From another directory, with no stdin: exit status, separate streams, cwd, env, vcan1."""
    env = {**os.environ, "VCANRUN_TEST_VALUE": "a b'c\"d$e"}
    t0 = time.monotonic()
    proc = subprocess.run(
        [
            str(SCRIPT),
            "--vcan",
            "2",
            "--",
            "sh",
            "-c",
            'pwd; echo "$VCANRUN_TEST_VALUE"; ip -o link show type vcan | wc -l; '
            "echo to-stderr >&2; exit 7",
        ],
        cwd=tmp_path,
        env=env,
        stdin=subprocess.DEVNULL,
        capture_output=True,
        text=True,
        timeout=60,
    )
    elapsed = time.monotonic() - t0
    assert proc.returncode == 7, proc.stderr
    lines = proc.stdout.splitlines()
    assert lines[0] == str(tmp_path)
    assert lines[1] == "a b'c\"d$e"
    assert lines[2].strip() == "2"  # vcan0 and vcan1
    assert proc.stderr.strip().splitlines()[-1] == "to-stderr"
    assert "to-stderr" not in proc.stdout
    print(f"vcan-run round trip {elapsed:.2f} s")


@pytest.mark.slow
def test_sigterm_is_forwarded_to_the_command(tmp_path: Path) -> None:
    """SIGTERM to vcan-run reaches the command inside (linux.uml setsid()s away from it)."""
    proc = subprocess.Popen(
        [
            str(SCRIPT),
            "sh",
            "-c",
            'trap "echo got-term; exit 9" TERM; echo started; while :; do sleep 0.1; done',
        ],
        cwd=tmp_path,
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert proc.stdout is not None
        assert proc.stdout.readline().strip() == "started"
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 9, err
    assert out.split() == ["got-term"]


@pytest.mark.slow
def test_timeout_stops_the_command_and_returns_124(tmp_path: Path) -> None:
    t0 = time.monotonic()
    proc = subprocess.run(
        [str(SCRIPT), "--timeout", "2", "--grace", "3", "sleep", "60"],
        cwd=tmp_path,
        stdin=subprocess.DEVNULL,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 124, proc.stderr
    assert "timeout after 2s" in proc.stderr
    assert time.monotonic() - t0 < 30


def test_usage_errors() -> None:
    proc = subprocess.run([str(SCRIPT)], capture_output=True, text=True, timeout=10)
    assert proc.returncode == 64
    assert "no command given" in proc.stderr
    proc = subprocess.run([str(SCRIPT), "--bogus", "true"], capture_output=True, text=True)
    assert proc.returncode == 64
    assert "unknown option --bogus" in proc.stderr
