"""systemd/gradientd.service: `systemd-analyze verify` accepts it, exposure score <= 2.0.

Runs scripts/check-systemd.sh (the daemon's own check) and also reads the score itself,
so the number is printed by the test (pytest -s or -rA) and asserted here.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
UNIT = REPO / "systemd" / "gradientd.service"
MAX_EXPOSURE = 2.0


@pytest.fixture(autouse=True)
def _systemd_analyze() -> None:
    if shutil.which("systemd-analyze") is None:
        if os.environ.get("CI"):
            pytest.fail("systemd-analyze missing (apt-get install systemd)")
        pytest.skip("systemd-analyze missing (apt-get install systemd)")


def test_check_systemd_script_passes() -> None:
    proc = subprocess.run(
        ["bash", str(REPO / "scripts" / "check-systemd.sh")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    print(proc.stdout)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "verify systemd/gradientd.service: OK" in proc.stdout


def test_security_exposure_at_most_2() -> None:
    proc = subprocess.run(
        ["systemd-analyze", "security", "--offline=true", "--no-pager", str(UNIT)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    m = re.search(r"Overall exposure level for \S+: ([0-9.]+)", proc.stdout + proc.stderr)
    assert m, proc.stdout + proc.stderr
    score = float(m.group(1))
    print(f"systemd-analyze security --offline=true exposure: {score}")
    assert score <= MAX_EXPOSURE


def test_unit_is_type_notify_with_watchdog_and_config_exit_status() -> None:
    """The unit keeps the contract the daemon and the HIL tests rely on."""
    text = UNIT.read_text()
    settings = dict(
        line.split("=", 1) for line in text.splitlines() if "=" in line and line[0] != "#"
    )
    assert settings["Type"] == "notify"
    assert "WatchdogSec" in settings
    assert settings["Restart"] == "on-failure"
    assert "78" in settings["RestartPreventExitStatus"].split()
    assert "AF_CAN" in settings["RestrictAddressFamilies"].split()
    assert "PrivateNetwork" not in settings or settings["PrivateNetwork"] == "no"


def test_unit_documentation_is_gradientds_own() -> None:
    """Documentation= names gradientd's man page (the package installs it) and the project's
    docs, not systemd's own pages."""
    docs = [
        line.split("=", 1)[1].split()
        for line in UNIT.read_text().splitlines()
        if line.startswith("Documentation=")
    ]
    assert docs == [["man:gradientd(1)", "https://github.com/gradientd/gradientd#readme"]]
