"""`gradientd simulate --config`: a simulated drive written through a real car's config
(its opendbc DBC, signal forms, counters and checksums) replays strictly with it."""

from __future__ import annotations

from pathlib import Path

import pytest

from gradientd.commands.cli import main
from gradientd.commands.exits import EX_CONFIG, EX_USAGE


@pytest.mark.slow
def test_simulate_through_a_real_cars_config_replays_strictly(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "drives"
    cfg = "gradientd:vw-golf-mk7-dsg.yaml"
    args = ["simulate", "--scenario", "country", "--car", "golf_dsg", "--duration", "30"]
    assert main([*args, "--config", cfg, "--out", str(out)]) == 0
    log = out / "country.log"
    text = log.read_text()
    assert " 0FD#" in text and " 0B0#" not in text  # ESP_21 of the MQB, not WHEEL_SPEEDS
    capsys.readouterr()
    assert main(["replay", "--config", cfg, "--summary", "--out", str(tmp_path / "e.csv"),
                 str(log)]) == 0  # fmt: skip
    summary = capsys.readouterr().err
    assert "frames rejected: 0" in summary and "ESP_21: vw_mqb+counter" in summary
    assert "(valid: 0," not in summary
    # the own DBC's log is refused by the Golf's config: nothing on its IDs
    assert main([*args, "--out", str(tmp_path / "own")]) == 0
    capsys.readouterr()
    main(["replay", "--config", cfg, "--summary", "--out", str(tmp_path / "o.csv"),
          str(tmp_path / "own" / "country.log")])  # fmt: skip
    assert "estimates: 0 " in capsys.readouterr().err


def test_simulate_config_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    base = ["simulate", "--scenario", "country", "--duration", "5", "--out", str(tmp_path)]
    assert main([*base, "--config", "gradientd:vw-golf-mk7-dsg.yaml", "--dbc", "x.dbc"]) == (
        EX_USAGE
    )
    assert "give --dbc or --config, not both" in capsys.readouterr().err
    assert main([*base, "--config", str(tmp_path / "none.yaml")]) == EX_CONFIG
