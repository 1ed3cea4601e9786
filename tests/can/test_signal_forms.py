"""Real cars' signal forms (issue #12 item 3): one test per form, through the config parser
and the compiled extractor, each failing when the form is switched off.

Forms: a value scaled by another signal of the message (Hyundai EMS11.TQI_ACOR % x
TQ_STND N*m) or by a constant; a magnitude with a separate sign bit; multiplexed signals
(only frames whose multiplexer selects the page give a sample); a qualifier/validity
signal that makes the input NaN (invalid); speed from one signal or from several wheels
(Sample.values, value = their mean); brake_switch.
"""

from __future__ import annotations

import math
from pathlib import Path

import cantools
import pytest

from gradientd.can.can_section import parse_can
from gradientd.can.codec import FrameDecoder, _generic_extractor
from gradientd.samples import Signal
from gradientd.validate import ConfigError, parse_yaml

DBC = """VERSION ""
BO_ 790 EMS11: 8 EMS
 SG_ TQI_ACOR : 8|8@1+ (0.390625,0) [0|99.6094] "%" X
 SG_ N : 16|16@1+ (0.25,0) [0|16383.75] "rpm" X
 SG_ TQ_STND : 32|6@1+ (10,0) [0|630] "Nm" X
 SG_ TQ_QF : 38|1@1+ (1,0) [0|1] "" X
BO_ 902 WHL_SPD11: 8 ABS
 SG_ WHL_SPD_FL : 0|14@1+ (0.03125,0) [0|511.96875] "km/h" X
 SG_ WHL_SPD_FR : 16|14@1+ (0.03125,0) [0|511.96875] "km/h" X
 SG_ WHL_SPD_RL : 32|14@1+ (0.03125,0) [0|511.96875] "km/h" X
 SG_ WHL_SPD_RR : 48|14@1+ (0.03125,0) [0|511.96875] "km/h" X
BO_ 273 TCU11: 8 TCU
 SG_ G_SEL_DISP : 0|4@1+ (1,0) [0|15] "" X
 SG_ MUX : 8|2@1+ (1,0) [0|3] "" X
BO_ 529 BRAKE: 8 ABS
 SG_ PAGE M : 0|2@1+ (1,0) [0|3] "" X
 SG_ BRAKE_PRESSURE_ABS m0 : 8|12@1+ (0.1,0) [0|409.5] "bar" X
 SG_ PRESSURE_SIGN m0 : 20|1@1+ (1,0) [0|1] "" X
 SG_ BRAKE_LIGHT m1 : 8|1@1+ (1,0) [0|1] "" X
BO_ 544 ESP12: 8 ESC
 SG_ LONG_ACCEL : 0|11@1+ (0.01,-10.23) [-10.23|10.24] "m/s^2" X
 SG_ LONG_ACCEL_STAT : 11|1@1+ (1,0) [0|1] "" X
 SG_ VEH_SPEED : 16|16@1+ (0.01,0) [0|655.35] "km/h" X
"""

BASE = """\
can:
  dbc: car.dbc
  output_dbc: gradientd:gradientd.dbc
signals:
  vehicle_speed:
    message: WHL_SPD11
    signal: [WHL_SPD_FL, WHL_SPD_FR, WHL_SPD_RL, WHL_SPD_RR]
  engine_speed: {message: EMS11, signal: N}
  engine_torque:
    message: EMS11
    signal: TQI_ACOR
    scale_by: TQ_STND              # percent of the reference torque
  gear:
    message: TCU11
    signal: G_SEL_DISP
    gears: {1: 1, 2: 2, 3: 3}
  brake_pressure:
    message: BRAKE
    signal: BRAKE_PRESSURE_ABS
    sign_signal: PRESSURE_SIGN
"""


def parse(tmp_path: Path, text: str = BASE):
    (tmp_path / "car.dbc").write_text(DBC)
    root = parse_yaml(text, tmp_path / "car.yaml")
    return parse_can(root.section("can"), root.section("signals"), tmp_path)


def db() -> cantools.database.Database:
    return cantools.database.load_string(DBC, "dbc", strict=True)


def encode(name: str, **values: float) -> tuple[int, bytes]:
    message = db().get_message_by_name(name)
    full = {s.name: 0 for s in message.signals} | values
    return message.frame_id, message.encode(full, strict=False)


def decode(tmp_path: Path, name: str, text: str = BASE, **values: float):
    can, smap = parse(tmp_path, text)
    decoder = FrameDecoder(can.db, smap, can_settings=can)
    frame_id, payload = encode(name, **values)
    samples = decoder.decode(frame_id, payload, 1.0)
    plan = decoder._plans[frame_id]
    generic = _generic_extractor(plan.codecs, plan.sources)(payload, 1.0)
    assert [(s.signal, s.values) for s in samples] == [(s.signal, s.values) for s in generic]
    for a, b in zip(samples, generic, strict=True):
        assert (math.isnan(a.value) and math.isnan(b.value)) or a.value == pytest.approx(b.value)
    return {s.signal: s for s in samples}


def test_torque_as_a_percentage_of_a_reference_torque(tmp_path: Path) -> None:
    out = decode(tmp_path, "EMS11", TQI_ACOR=50.0, N=2000.0, TQ_STND=300.0)
    assert out[Signal.ENGINE_TORQUE].value == pytest.approx(150.0, abs=0.3)  # 50 % of 300
    assert out[Signal.ENGINE_SPEED].value == 2000.0
    # a constant scale instead
    text = BASE.replace(
        "    scale_by: TQ_STND              # percent of the reference torque\n", "    scale: 3.0\n"
    )
    out = decode(tmp_path, "EMS11", text, TQI_ACOR=50.0, TQ_STND=300.0)
    assert out[Signal.ENGINE_TORQUE].value == pytest.approx(150.0, abs=0.6)


def test_a_separate_sign_bit(tmp_path: Path) -> None:
    plus = decode(tmp_path, "BRAKE", PAGE=0, BRAKE_PRESSURE_ABS=12.5, PRESSURE_SIGN=0)
    minus = decode(tmp_path, "BRAKE", PAGE=0, BRAKE_PRESSURE_ABS=12.5, PRESSURE_SIGN=1)
    assert plus[Signal.BRAKE_PRESSURE].value == pytest.approx(12.5)
    assert minus[Signal.BRAKE_PRESSURE].value == pytest.approx(-12.5)
    text = BASE.replace(
        "    sign_signal: PRESSURE_SIGN\n",
        "    sign_signal: PRESSURE_SIGN\n    negative_values: [0]\n",
    )
    flipped = decode(tmp_path, "BRAKE", text, PAGE=0, BRAKE_PRESSURE_ABS=12.5, PRESSURE_SIGN=0)
    assert flipped[Signal.BRAKE_PRESSURE].value == pytest.approx(-12.5)


def test_multiplexed_signals_only_from_their_page(tmp_path: Path) -> None:
    text = BASE.replace(
        "  brake_pressure:",
        "  brake_switch: {message: BRAKE, signal: BRAKE_LIGHT}\n  brake_pressure:",
    )
    page0 = decode(tmp_path, "BRAKE", text, PAGE=0, BRAKE_PRESSURE_ABS=3.0)
    page1 = decode(tmp_path, "BRAKE", text, PAGE=1, BRAKE_LIGHT=1)
    assert set(page0) == {Signal.BRAKE_PRESSURE}
    assert page0[Signal.BRAKE_PRESSURE].value == pytest.approx(3.0)
    assert set(page1) == {Signal.BRAKE_SWITCH}  # page 1's bits are not a pressure
    assert page1[Signal.BRAKE_SWITCH].value == 1.0
    message = db().get_message_by_name("BRAKE")
    can, smap = parse(tmp_path, text)
    decoder = FrameDecoder(can.db, smap, can_settings=can)
    assert decoder.decode(message.frame_id, bytes([2, 0xFF, 0x0F, 0, 0, 0, 0, 0]), 1.0) == []


def test_a_qualifier_makes_the_input_nan(tmp_path: Path) -> None:
    text = BASE.replace(
        "    scale_by: TQ_STND              # percent of the reference torque\n",
        "    scale_by: TQ_STND\n    valid_signal: TQ_QF\n    valid_values: [0]\n",
    )
    good = decode(tmp_path, "EMS11", text, TQI_ACOR=50.0, TQ_STND=300.0, TQ_QF=0)
    bad = decode(tmp_path, "EMS11", text, TQI_ACOR=50.0, TQ_STND=300.0, TQ_QF=1)
    assert good[Signal.ENGINE_TORQUE].value == pytest.approx(150.0, abs=0.3)
    assert math.isnan(bad[Signal.ENGINE_TORQUE].value)  # the sender says: invalid now
    assert bad[Signal.ENGINE_SPEED].value == 0.0  # other inputs of the frame are unaffected
    text2 = text.replace("valid_values: [0]", "invalid_values: [1]")
    assert math.isnan(
        decode(tmp_path, "EMS11", text2, TQI_ACOR=50.0, TQ_STND=300.0, TQ_QF=1)[
            Signal.ENGINE_TORQUE
        ].value
    )
    with pytest.raises(ConfigError, match="valid_values or invalid_values"):
        parse(tmp_path, text.replace("    valid_values: [0]\n", ""))


def test_speed_from_several_wheels_carries_each_wheel(tmp_path: Path) -> None:
    out = decode(
        tmp_path, "WHL_SPD11", WHL_SPD_FL=36.0, WHL_SPD_FR=36.0, WHL_SPD_RL=72.0, WHL_SPD_RR=72.0
    )
    speed = out[Signal.VEHICLE_SPEED]
    assert speed.values == pytest.approx((10.0, 10.0, 20.0, 20.0))
    assert speed.value == pytest.approx(15.0)


def test_speed_from_one_vehicle_speed_signal(tmp_path: Path) -> None:
    text = BASE.replace(
        "    message: WHL_SPD11\n    signal: [WHL_SPD_FL, WHL_SPD_FR, WHL_SPD_RL, WHL_SPD_RR]\n",
        "    message: ESP12\n    signal: VEH_SPEED\n",
    )
    out = decode(tmp_path, "ESP12", text, VEH_SPEED=90.0)
    assert out[Signal.VEHICLE_SPEED].value == pytest.approx(25.0)
    assert out[Signal.VEHICLE_SPEED].values == ()


def test_brake_switch_instead_of_pressure(tmp_path: Path) -> None:
    text = BASE.replace(
        "  brake_pressure:\n    message: BRAKE\n    signal: BRAKE_PRESSURE_ABS\n"
        "    sign_signal: PRESSURE_SIGN\n",
        "  brake_switch: {message: BRAKE, signal: BRAKE_LIGHT}\n",
    )
    assert decode(tmp_path, "BRAKE", text, PAGE=1, BRAKE_LIGHT=1)[Signal.BRAKE_SWITCH].value == 1.0
    assert decode(tmp_path, "BRAKE", text, PAGE=1, BRAKE_LIGHT=0)[Signal.BRAKE_SWITCH].value == 0.0


def test_forms_are_refused_where_they_do_not_fit(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"scale_by.*not in message EMS11"):
        parse(tmp_path, BASE.replace("scale_by: TQ_STND", "scale_by: TQ_STD"))
    with pytest.raises(ConfigError, match="gears: applies"):
        parse(
            tmp_path,
            BASE.replace(
                "    sign_signal: PRESSURE_SIGN\n",
                "    sign_signal: PRESSURE_SIGN\n    gears: {1: 1}\n",
            ),
        )
