"""The numbers of the README and the docs pages come from scripts/readme-numbers.py and
still match what their sources measure now (test counts, the demo, the unit's exposure, the
paper method's scores on the evaluation suite)."""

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
                    "systemd_exposure", "eval_a_road_mae_deg"}, keys  # fmt: skip
    accuracy = rn.markers((REPO / "docs" / "accuracy.md").read_text())
    assert "table_evaluate" in accuracy, accuracy


def test_a_stale_number_is_found() -> None:
    rn = _module()
    text = "x <!--n:unit_tests-->300<!--/n--> y <!--n:demo_mae_deg-->0.24<!--/n-->"
    assert rn.stale(text, {"unit_tests": "300", "demo_mae_deg": "0.25"}) == []
    assert rn.stale(text, {"unit_tests": "301", "demo_mae_deg": "0.30"}) == [
        "README.md:1: unit_tests says 300, measured 301",
        "README.md:1: demo_mae_deg says 0.24, measured 0.30",
    ]


def test_a_stale_table_is_found_and_its_cells_are_keyed() -> None:
    rn = _module()
    table = "| scenario | MAE deg | within 0.5 deg % |\n|---|---|---|\n| a_road | 0.28 | 84.3 |"
    text = f"# page\n<!--table:evaluate-->\n\n{table}\n\n<!--/table-->\n"
    assert rn.markers(text) == {"table_evaluate"}
    assert rn.stale(text, {"table_evaluate": table}, "docs/x.md") == []
    assert rn.stale(text, {"table_evaluate": table.replace("0.28", "0.29")}, "docs/x.md") == [
        "docs/x.md:2: the evaluate table differs from its source"
    ]
    assert rn._slug("within 0.5 deg %") == "within_05_deg_pct"
    assert rn._slug("flat accel MAE m/s^2") == "flat_accel_mae_mps2"


@pytest.mark.slow
def test_the_readme_numbers_match_their_sources() -> None:
    # On an overloaded host the demo (6x real time on threads) degrades for real: its figures
    # are then left out, and the script says so; CI's machine runs this test alone.
    proc = subprocess.run([sys.executable, str(SCRIPT), "--check", "--unless-loaded"], cwd=REPO,
                          capture_output=True, text=True, timeout=900, check=False)  # fmt: skip
    assert proc.returncode == 0, proc.stdout + proc.stderr
    print(proc.stdout)
