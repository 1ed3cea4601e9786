"""`gradientd check-config CONFIG --log RECORDING [--write-config OUT]`: exit codes, one-line
errors, and what it prints and writes (the checks themselves: tests/commissioning)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from gradientd.commands.cli import main

pytestmark = pytest.mark.slow  # the fast loop (plain `pytest`) skips these

REPO = Path(__file__).resolve().parents[2]
SONATA = REPO / "configs" / "hyundai-sonata-lf-6at.yaml"


@pytest.fixture(scope="module")
def log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from gradientd.can.encode import write_config_log
    from gradientd.config import load_config
    from gradientd.sim import build_drive
    from tests.realcars import cars

    path = tmp_path_factory.mktemp("log") / "sonata.log"
    write_config_log(build_drive("country", 1, 40.0, car=cars.SONATA_6AT),
                     load_config(SONATA), path)  # fmt: skip
    return path


def _err_line(capsys: Any) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    return err[0]


def test_a_missing_log_exits_66_with_one_line(tmp_path: Path, capsys: Any) -> None:
    missing = tmp_path / "nope.log"
    assert main(["check-config", str(SONATA), "--log", str(missing)]) == 66
    assert _err_line(capsys) == f"gradientd check-config: error: {missing}: no such log file"


def test_a_directory_as_log_exits_66(tmp_path: Path, capsys: Any) -> None:
    assert main(["check-config", str(SONATA), "--log", str(tmp_path)]) == 66
    assert "not a regular file" in _err_line(capsys)


def test_write_config_needs_a_log(tmp_path: Path, capsys: Any) -> None:
    assert main(["check-config", str(SONATA), "--write-config", str(tmp_path / "x")]) == 64
    assert "--write-config needs --log" in _err_line(capsys)


def test_log_with_several_configs_is_a_usage_error(tmp_path: Path, capsys: Any) -> None:
    """--log checks one config against its car's recording; several configs are checked
    without one (one verdict line each), never a log against each."""
    jaguar = REPO / "configs" / "jaguar-xkr.yaml"
    log = tmp_path / "drive.log"
    log.write_text("(1.000000) can0 0B0#0000000000000000\n")
    assert main(["check-config", str(SONATA), str(jaguar), "--log", str(log)]) == 64
    out, err = capsys.readouterr()
    assert out == ""  # refused before any config is read
    (line,) = err.strip().splitlines()
    assert line.startswith("gradientd check-config: error: --log checks one config")
    assert "2 configs given" in line


def test_write_config_never_overwrites_the_config(tmp_path: Path, log: Path,
                                                  capsys: Any) -> None:  # fmt: skip
    config = tmp_path / "car.yaml"
    config.write_text(SONATA.read_text())
    assert main(["check-config", str(config), "--log", str(log),
                 "--write-config", str(config)]) == 64  # fmt: skip
    assert "is the config itself" in _err_line(capsys)
    assert config.read_text() == SONATA.read_text()


def test_a_log_of_another_car_exits_65_with_one_line(tmp_path: Path, capsys: Any) -> None:
    other = tmp_path / "other.log"
    other.write_text("(1.000000) can0 7FE#0011223344556677\n" * 3)
    assert main(["check-config", str(SONATA), "--log", str(other)]) == 65
    assert "no frame of any message of the DBC (3 frames read)" in _err_line(capsys)


def test_the_right_config_exits_0_and_writes_nothing(tmp_path: Path, log: Path,
                                                     capsys: Any) -> None:  # fmt: skip
    out = tmp_path / "fixed.yaml"
    assert main(["check-config", str(SONATA), "--log", str(log), "--write-config", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "findings: 0 (the mapping fits)" in printed
    assert f"nothing to correct: {out} not written" in printed and not out.exists()
    # the summary: each mapped message with its measured cycle time and protection
    assert "0x386 WHL_SPD11: " in printed and "hyundai checksum holds on 100 %" in printed


def test_a_fault_exits_65_and_the_corrected_config_is_written(
    tmp_path: Path, log: Path, capsys: Any
) -> None:
    wrong = tmp_path / "car.yaml"
    key = "  engine_speed: {message: EMS11, signal: N,"
    wrong.write_text(SONATA.read_text().replace(key, key + " scale: 2,"))
    out = tmp_path / "fixed.yaml"
    assert main(["check-config", str(wrong), "--log", str(log), "--write-config", str(out)]) == 65
    printed = capsys.readouterr().out
    line = next(x for x in printed.splitlines() if x.startswith("  rotation: engine_speed: "))
    assert "twice the speed" in line and "; fix: " in line
    assert f"wrote {out}: 2 changes (listed at its top)" in printed
    text = out.read_text()
    assert text.startswith("# Corrected by `gradientd check-config --write-config` from sonata.log")
    body = text.split("# (every other line as it was)\n", 1)[1]
    changed = [a for a, b in zip(body.splitlines(), SONATA.read_text().splitlines(), strict=True)
               if a != b]  # fmt: skip
    assert changed == ["  engine_speed: {message: EMS11, signal: N, timeout_s: 0.1, unit: rpm}"]


def test_as_a_process(log: Path) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "gradientd", "check-config", str(SONATA), "--log", str(log), "-q"],
        capture_output=True, text=True, timeout=120, cwd=REPO,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.splitlines()[:2] == [f"{SONATA}: OK", "findings: 0 (the mapping fits)"]
