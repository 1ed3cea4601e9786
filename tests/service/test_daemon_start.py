"""Starting without a bus (issue #14 item 1): the log names the reason and the fix.

This machine's kernel has no CAN, which is the case tested here: `gradientd run` on
SocketCAN must say that the kernel lacks CAN (errno 97, EAFNOSUPPORT) and what to load,
keep retrying (a module may be loaded later), not send READY=1, and stop on SIGTERM.
The missing-interface case (ENODEV) runs on vcan: tests/hil/test_faults_lifecycle.py.
"""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
CONFIG = REPO / "configs" / "jaguar-xkr.yaml"


def _kernel_has_can() -> bool:
    try:
        socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW).close()
    except (OSError, AttributeError):
        return False
    return True


@pytest.mark.skipif(_kernel_has_can(), reason="this kernel has CAN: nothing to explain")
def test_a_kernel_without_can_is_explained_with_the_fix(tmp_path: Path) -> None:
    notify = tmp_path / "notify"
    listener = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    listener.bind(str(notify))
    listener.settimeout(0.05)
    env = dict(os.environ, PYTHONPATH=str(REPO), NOTIFY_SOCKET=str(notify))
    proc = subprocess.Popen(
        [sys.executable, "-m", "gradientd", "run", "--config", str(CONFIG), "--metrics-port", "0"],
        stderr=subprocess.PIPE,
        stdout=subprocess.DEVNULL,
        stdin=subprocess.DEVNULL,
        text=True,
        env=env,
    )
    lines, notes = [], []
    try:
        end = time.monotonic() + 30
        while time.monotonic() < end:
            line = proc.stderr.readline()
            lines.append(line)
            if "cannot open" in line or not line:
                break
        t = time.monotonic() + 0.5
        while time.monotonic() < t:
            with contextlib.suppress(TimeoutError):
                notes.append(listener.recv(4096).decode())
        proc.send_signal(signal.SIGTERM)
        rc = proc.wait(10)
    finally:
        if proc.poll() is None:
            proc.kill()
        listener.close()
    line = lines[-1]
    print(line.strip())
    assert "cannot open socketcan can0" in line
    assert "(EAFNOSUPPORT)" in line and "modprobe can-raw" in line
    assert not any("READY=1" in n for n in notes)  # no bus: not ready
    assert any("STATUS=waiting for can0" in n for n in notes)
    assert rc == 0
