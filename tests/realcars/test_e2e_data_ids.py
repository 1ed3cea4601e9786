"""scripts/e2e-data-ids.py reads an E2E profile 2 message's data IDs off a log: here a
simulated Golf whose Motor_11 is protected with data IDs the script is not told."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from gradientd.can.encode import write_config_log
from gradientd.config import load_config
from gradientd.sim import build_drive

from .helpers import CONFIGS, ROOT

pytestmark = pytest.mark.slow  # the fast loop (plain `pytest`) skips these

SECRET = [0x11, 0x22, 0x33, 0x44, 0x55, 0x66, 0x77, 0x88, 0x99, 0xAA, 0xBB, 0xCC, 0xDD,
          0xEE, 0xF0, 0x0F]  # fmt: skip


def _script(log: Path, config: Path, message: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "e2e-data-ids.py"), str(log),
         "--config", str(config), "--message", message],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip


def test_data_ids_are_read_off_a_log(tmp_path: Path) -> None:
    text = (CONFIGS / "vw-golf-mk7-dsg.yaml").read_text()
    ids = ", ".join(f"0x{i:02X}" for i in SECRET)
    secret = tmp_path / "secret.yaml"
    secret.write_text(text.replace("Motor_11: unprotected", f"Motor_11: {{data_ids: [{ids}]}}"))
    log = tmp_path / "golf.log"
    write_config_log(build_drive("country", 1, 30.0, car="golf_dsg"), load_config(secret), log)
    shipped = CONFIGS / "vw-golf-mk7-dsg.yaml"
    got = _script(log, shipped, "Motor_11")
    assert got.returncode == 0, got.stderr
    assert f"Motor_11: {{data_ids: [{ids}]}}" in got.stdout
    # a message whose checksum is not profile 2 with fixed IDs (here: not filled at all)
    plain = tmp_path / "plain.log"
    write_config_log(build_drive("country", 1, 30.0, car="golf_dsg"), load_config(shipped), plain)
    bad = _script(plain, shipped, "Motor_11")
    assert bad.returncode == 1 and "frames disagree" in bad.stderr
