"""The numbers of the README's set-up sections come from scripts/readme-numbers.py and
still match what their sources measure now (test counts, the demo, the unit's exposure)."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SCRIPT = REPO / "scripts" / "readme-numbers.py"


def _module():
    spec = importlib.util.spec_from_file_location("readme_numbers", SCRIPT)
    assert spec and spec.loader
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_every_number_is_marked_and_measured() -> None:
    rn = _module()
    keys = {m.group(1) for m in rn.MARKER.finditer((REPO / "README.md").read_text())}
    assert keys >= {"unit_tests", "hil_tests", "demo_mae_deg", "demo_within_1deg_pct",
                    "systemd_exposure"}, keys  # fmt: skip


def test_a_stale_number_is_found() -> None:
    rn = _module()
    text = "x <!--n:unit_tests-->300<!--/n--> y <!--n:demo_mae_deg-->0.24<!--/n-->"
    assert rn.stale(text, {"unit_tests": "300", "demo_mae_deg": "0.25"}) == []
    assert rn.stale(text, {"unit_tests": "301", "demo_mae_deg": "0.30"}) == [
        "README.md:1: unit_tests says 300, measured 301",
        "README.md:1: demo_mae_deg says 0.24, measured 0.30",
    ]


@pytest.mark.slow
def test_the_readme_numbers_match_their_sources() -> None:
    # On an overloaded host the demo (6x real time on threads) degrades for real: its figures
    # are then left out, and the script says so; CI's machine runs this test alone.
    proc = subprocess.run([sys.executable, str(SCRIPT), "--check", "--unless-loaded"], cwd=REPO,
                          capture_output=True, text=True, timeout=900, check=False)  # fmt: skip
    assert proc.returncode == 0, proc.stdout + proc.stderr
    print(proc.stdout)
