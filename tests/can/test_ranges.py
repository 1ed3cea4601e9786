"""can.ranges: a DBC signal's range replaced by the config's (or no range check), checked
at load, used by the decoder: a frame out of the DBC's range is dropped unless the config
widens it, and one inside the DBC's but outside a narrower config range is dropped."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
import yaml

from gradientd.can.codec import FrameDecoder
from gradientd.config import ConfigError, parse_config

REPO = Path(__file__).resolve().parents[2]
XKR = REPO / "configs" / "jaguar-xkr.yaml"


def _text(ranges: str | None, dbc: str | None = None) -> str:
    """The example config with BRAKE_DATA declared unprotected (its frames are made by
    hand here: no checksum to fill), `can.ranges` and the DBC as given."""
    data = yaml.safe_load(XKR.read_text())
    can = data["can"]
    can["integrity"]["messages"]["BRAKE_DATA"] = "unprotected"
    if ranges is not None:
        can["ranges"] = yaml.safe_load(ranges)
    if dbc is not None:
        can["dbc"] = dbc
    return yaml.safe_dump(data, sort_keys=False)


def _config(ranges: str | None) -> Any:
    return parse_config(_text(ranges), XKR)


def _brake_frame(decoder: FrameDecoder, pressure_raw: int, t_s: float) -> list:
    """A BRAKE_DATA frame (declared unprotected above) with a raw pressure."""
    data = (pressure_raw & 0xFFF).to_bytes(4, "little")
    return decoder.decode(0xD0, data, t_s)


def test_parsed_against_the_dbc() -> None:
    c = _config("{BRAKE_DATA.BrakePressure: [0, 100], WHEEL_SPEEDS.WheelSpeedFL: none}")
    assert c.can.ranges == {
        ("BRAKE_DATA", "BrakePressure"): (0.0, 100.0),
        ("WHEEL_SPEEDS", "WheelSpeedFL"): None,
    }


@pytest.mark.parametrize(
    ("ranges", "words"),
    [
        ("{BRAKE_DATA.Nope: none}", "signal 'Nope' is not in message BRAKE_DATA"),
        ("{NOPE.BrakePressure: none}", "expected MESSAGE.SIGNAL of the DBC"),
        ("{BRAKE_DATA: none}", "expected MESSAGE.SIGNAL of the DBC"),
        ("{BRAKE_DATA.BrakePressure: [5]}", "expected none or [min, max]"),
        ("{BRAKE_DATA.BrakePressure: [5, 1]}", "expected none or [min, max]"),
        ("{BRAKE_DATA.BrakePressure: off}", "expected none or [min, max]"),
    ],
)
def test_bad_entries_are_one_line_errors_naming_the_key(ranges: str, words: str) -> None:
    with pytest.raises(ConfigError) as err:
        _config(ranges)
    text = str(err.value)
    assert words in text and "can.ranges" in text and "\n" not in text


def test_the_decoder_uses_the_config_range() -> None:
    plain = _config(None)
    narrow = _config("{BRAKE_DATA.BrakePressure: [0, 100]}")
    for config, raw, used in (
        (plain, 2000, True),  # 200 bar: inside the DBC's [0|409.5]
        (narrow, 2000, False),  # ... outside the config's [0, 100]: dropped
        (narrow, 500, True),
    ):
        decoder = FrameDecoder(config.can.db, config.signals, can_settings=config.can)
        samples = _brake_frame(decoder, raw, 1.0)
        assert bool(samples) is used, (raw, config.can.ranges)
        if not used:
            assert decoder.rejects[("BRAKE_DATA", "out_of_range")] == 1


def test_none_takes_a_placeholder_range_out(tmp_path: Path) -> None:
    """A DBC whose BrakePressure says [0|1] (a placeholder): every real frame is dropped,
    unless the config says `none` for it (and only it: the others keep their checks)."""
    dbc = (REPO / "dbc" / "gradientd.dbc").read_text()
    placeholder = dbc.replace('(0.1,0) [0|409.5] "bar"', '(0.1,0) [0|1] "bar"')
    assert placeholder != dbc
    (tmp_path / "car.dbc").write_text(placeholder)
    for ranges, used in ((None, False), ("{BRAKE_DATA.BrakePressure: none}", True)):
        config = parse_config(_text(ranges, "car.dbc"), tmp_path / "car.yaml")
        decoder = FrameDecoder(config.can.db, config.signals, can_settings=config.can)
        assert bool(_brake_frame(decoder, 200, 1.0)) is used  # 20 bar
        plan = next(p for p in decoder._plans.values() if p.name == "BRAKE_DATA")
        checked = [(c.range_min, c.range_max) != (c.field_min, c.field_max) for c in plan.codecs]
        assert checked == [not used]  # BrakePressure: the only signal this input reads
