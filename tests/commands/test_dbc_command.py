"""`gradientd dbc`: a DBC's messages and signals as gradientd loads them (docs/map-your-car.md
step 1, where `cantools dump` stops on a DBC that gradientd loads)."""

from __future__ import annotations

import importlib.util

import pytest

from gradientd.commands.cli import main

pytestmark = pytest.mark.skipif(
    importlib.util.find_spec("opendbc") is None, reason="opendbc is not installed"
)


def test_a_generated_dbc_is_listed_with_its_parts(capsys) -> None:
    assert main(["dbc", "opendbc:toyota_nodsu_pt_generated.dbc"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("toyota_nodsu_pt.dbc + _toyota_2017.dbc + _toyota_adas_standard.dbc: ")
    assert "0x0B4 SPEED: 8 bytes, no cycle time; checksum CHECKSUM (named checksum)" in out


def test_signals_of_a_message_and_what_cantools_alone_refuses(capsys) -> None:
    assert main(["dbc", "opendbc:vw_mqb.dbc", "-m", "ESP_21"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[1].startswith("0x0FD ESP_21: 8 bytes")
    assert "counter COUNTER (named counter); checksum CHECKSUM (named checksum)" in out[1]
    speed = next(line for line in out if line.startswith("    ESP_v_Signal:"))
    assert "16 bits Intel unsigned, x 0.01 +0" in speed
    # chrysler_cusw.dbc: cantools refuses the whole file (a 29-bit ID without its flag)
    assert main(["dbc", "opendbc:chrysler_cusw.dbc", "--skipped"]) == 0
    out = capsys.readouterr().out
    assert "0x062CC033 BSM_LEFT" in out


def test_an_unknown_message_or_dbc_is_an_argument_error(capsys) -> None:
    assert main(["dbc", "opendbc:vw_mqb.dbc", "-m", "ESP_2"]) == 64
    err = capsys.readouterr().err
    assert "no message 'ESP_2' in the DBC (did you mean ESP_21" in err
    assert main(["dbc", "opendbc:vw_mqbb.dbc"]) == 64
    assert "opendbc has no vw_mqbb.dbc (did you mean vw_mqb.dbc" in capsys.readouterr().err
