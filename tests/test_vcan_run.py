"""scripts/vcan-run: a command runs with vcan up and its exit status, output, cwd and env.

Each case boots user-mode-linux (about 2 s) where the host kernel has no vcan.
"""

from __future__ import annotations

import os
import shutil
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


def test_timeout_forwards_sigterm_and_returns_124(tmp_path: Path) -> None:
    proc = subprocess.run(
        [
            str(SCRIPT),
            "--timeout",
            "3",
            "--grace",
            "5",
            "sh",
            "-c",
            'trap "echo got-term; exit 9" TERM; echo started; while :; do sleep 0.1; done',
        ],
        cwd=tmp_path,
        stdin=subprocess.DEVNULL,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 124, proc.stderr
    assert proc.stdout.split() == ["started", "got-term"]
    assert "timeout after 3s" in proc.stderr


def test_usage_errors() -> None:
    proc = subprocess.run([str(SCRIPT)], capture_output=True, text=True, timeout=10)
    assert proc.returncode == 64
    assert "no command given" in proc.stderr
    proc = subprocess.run([str(SCRIPT), "--bogus", "true"], capture_output=True, text=True)
    assert proc.returncode == 64
    assert "unknown option --bogus" in proc.stderr
