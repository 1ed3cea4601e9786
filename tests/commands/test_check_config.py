"""`gradientd run` never starts without a config of its own; `gradientd check-config` says
what a config makes the daemon read and send."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from gradientd import config as config_mod
from gradientd.commands.cli import main

REPO = Path(__file__).resolve().parents[2]
EXAMPLE = REPO / "configs" / "jaguar-xkr.yaml"


@pytest.fixture
def no_system_config(monkeypatch, tmp_path: Path) -> Path:
    """/etc/gradientd/gradientd.yaml as a path that does not exist, no $GRADIENTD_CONFIG."""
    missing = tmp_path / "etc" / "gradientd" / "gradientd.yaml"
    monkeypatch.setattr(config_mod, "SYSTEM_CONFIG_PATH", missing)
    monkeypatch.delenv("GRADIENTD_CONFIG", raising=False)
    return missing


def test_run_without_a_config_exits_78_and_says_what_to_do(no_system_config, capsys) -> None:
    assert main(["run", "--interface", "virtual", "--no-metrics"]) == 78
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    line = err[0]
    assert line.startswith("gradientd: error: no config: ")
    assert str(no_system_config) in line
    assert "--config FILE" in line and "GRADIENTD_CONFIG" in line and "check-config" in line


def test_run_as_a_process_without_etc_config_exits_78() -> None:
    """The real command on this machine: no /etc/gradientd/gradientd.yaml (the Debian package
    test purges its own), no $GRADIENTD_CONFIG: one line, exit 78, within seconds."""
    if config_mod.SYSTEM_CONFIG_PATH.exists():
        pytest.skip(f"{config_mod.SYSTEM_CONFIG_PATH} exists on this machine")
    env = {k: v for k, v in os.environ.items() if k != "GRADIENTD_CONFIG"}
    env["PYTHONPATH"] = str(REPO)
    proc = subprocess.run(
        [sys.executable, "-m", "gradientd", "run"],
        capture_output=True, text=True, timeout=60, env=env, stdin=subprocess.DEVNULL,
    )  # fmt: skip
    assert proc.returncode == 78, proc.stderr
    assert (
        proc.stderr.count("\n") == 1 and "no config: /etc/gradientd/gradientd.yaml" in proc.stderr
    )


def test_the_daemon_config_comes_from_option_then_env_then_etc(
    no_system_config, monkeypatch, tmp_path: Path
) -> None:
    from gradientd.config import daemon_config_path

    no_system_config.parent.mkdir(parents=True)
    no_system_config.write_text("x: 1\n")
    assert daemon_config_path() == no_system_config
    monkeypatch.setenv("GRADIENTD_CONFIG", str(tmp_path / "env.yaml"))
    assert daemon_config_path() == tmp_path / "env.yaml"
    assert daemon_config_path(tmp_path / "opt.yaml") == tmp_path / "opt.yaml"
    assert daemon_config_path("gradientd:jaguar-xkr.yaml").read_bytes() == EXAMPLE.read_bytes()


def test_run_reads_gradientd_config_from_the_environment(
    no_system_config, monkeypatch, tmp_path: Path, capsys
) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text(EXAMPLE.read_text().replace("mass_kg: 1950.0", "mass_kg: heavy"))
    monkeypatch.setenv("GRADIENTD_CONFIG", str(bad))
    assert main(["run", "--interface", "virtual", "--no-metrics"]) == 78
    assert capsys.readouterr().err.startswith(f"gradientd: error: {bad}:")


def test_check_config_prints_what_is_read_and_sent(capsys) -> None:
    assert main(["check-config", str(EXAMPLE)]) == 0
    out = capsys.readouterr().out
    assert out.startswith(f"{EXAMPLE}: OK\n")
    # every mapped message with its ID, length, rate and integrity; each input it feeds
    assert "0x0A0 ENGINE_DATA: 8 bytes, every 10 ms, integrity" in out
    assert "counter EngineCounter" in out
    assert "0x0B0 WHEEL_SPEEDS: 8 bytes, every 20 ms" in out
    assert "vehicle_speed   <- mean(WheelSpeedFL, WheelSpeedFR, WheelSpeedRL, WheelSpeedRR)" in out
    assert "engine_torque   <- EngineTorque (as is; stale after" in out
    assert "0x3A0 GRADIENTD_OUTPUT: 8 bytes, after every estimate and at least every 20 ms" in out
    assert "socketcan can0; transmits the output frame" in out
    assert "metrics http://127.0.0.1:" in out


def test_check_config_prints_every_signal_form(capsys) -> None:
    """subtract, scale, valid signal, per-wheel speeds: what the decoder does to each input
    (the shipped Hyundai config uses them all)."""
    hyundai = REPO / "configs" / "hyundai-sonata-lf-6at.yaml"
    assert main(["check-config", str(hyundai)]) == 0
    out = capsys.readouterr().out
    assert "engine_torque   <- TQI_ACOR - TQFR (x 2.41, invalid when F_SUB_TQI is 1;" in out
    assert "brake_pressure  <- CYL_PRES (invalid when CYL_PRESS_DIAG is 1;" in out
    assert "(x 0.277778, per wheel; stale after" in out


def test_check_config_takes_bundled_and_default_configs(no_system_config, capsys) -> None:
    assert main(["check-config", "gradientd:opel-omega-2001.yaml", "-q"]) == 0
    assert capsys.readouterr().out.strip().endswith("opel-omega-2001.yaml: OK")
    assert main(["check-config"]) == 78
    assert "no config:" in capsys.readouterr().err


def test_check_config_refuses_a_bad_config_with_one_line_and_78(tmp_path: Path, capsys) -> None:
    bad = tmp_path / "car.yaml"
    text = EXAMPLE.read_text().replace("signal: EngineTorque", "signal: EngineTorq")
    bad.write_text(text)
    assert main(["check-config", str(bad)]) == 78
    captured = capsys.readouterr()
    assert captured.out == ""
    err = captured.err.strip().splitlines()
    line = text[: text.index("signal: EngineTorq")].count("\n") + 1
    assert len(err) == 1 and err[0].startswith(f"gradientd: error: {bad}:{line}:"), err


def test_check_config_says_when_a_config_is_listen_only(monkeypatch, capsys) -> None:
    from gradientd.commands import check_config

    monkeypatch.setattr(check_config, "listen_only", lambda config: True)
    assert main(["check-config", str(EXAMPLE)]) == 0
    out = capsys.readouterr().out
    assert "LISTEN-ONLY: never transmits" in out
    assert "sends   nothing (listen-only" in out


def test_an_example_config_works_wherever_it_is_copied(tmp_path: Path) -> None:
    """docs/map-your-car.md, "On the box" step 3, copies it to /etc/gradientd/: no relative path."""
    from gradientd.config import load_config

    for name in ("jaguar-xkr.yaml", "sim-xkr-calibrated.yaml", "opel-omega-2001.yaml"):
        copy = tmp_path / name
        copy.write_bytes((REPO / "configs" / name).read_bytes())
        assert load_config(copy).can.output_database.get_message_by_name("GRADIENTD_OUTPUT")


def test_a_first_mapping_is_checked_with_a_minimal_vehicle(tmp_path: Path, capsys) -> None:
    """A car being mapped has no vehicle data yet: check-config checks the can:/signals:
    mapping all the same and names every vehicle key still missing (exit 78: the daemon
    refuses such a config)."""
    text = EXAMPLE.read_text()
    start = text.index("\nvehicle:\n") + 1
    end = text.index("\nestimator:")
    car = tmp_path / "car.yaml"
    car.write_text(text[:start] + "vehicle:\n  transmission: automatic\n" + text[end:])
    assert main(["check-config", str(car)]) == 78
    out = capsys.readouterr().out.splitlines()
    assert out[0] == (
        f"{car}: the can: and signals: mapping is OK; the vehicle: section is not complete"
    )
    engine = "  0x0A0 ENGINE_DATA: 8 bytes, every 10 ms, integrity"
    assert any(line.startswith(engine) for line in out)
    assert out[-1].startswith("vehicle missing mass_kg, coastdown_a_n, ")
    assert "tyre_radius_m: `gradientd run` refuses the config" in out[-1]
    assert not any(line.startswith("estimator") for line in out)
    # a problem of the mapping itself is the usual one line on stderr
    car.write_text(car.read_text().replace("signal: EngineTorque", "signal: EngineTorq"))
    assert main(["check-config", str(car)]) == 78
    captured = capsys.readouterr()
    assert captured.out == "" and "EngineTorq" in captured.err and "did you mean" in captured.err
