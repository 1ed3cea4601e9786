"""The can: and signals: sections: validation against the DBC, units, gears, staleness."""

from __future__ import annotations

import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from gradientd.can.can_section import parse_can
from gradientd.samples import POSITION_SIGNALS, Gear, Sample, Signal
from gradientd.validate import ConfigError, load_yaml, parse_yaml

REPO = Path(__file__).resolve().parents[2]
DBC = REPO / "dbc" / "gradientd.dbc"
CONFIG = REPO / "configs" / "jaguar-xkr.yaml"
WHEELS = ("WheelSpeedFL", "WheelSpeedFR", "WheelSpeedRL", "WheelSpeedRR")

BASE = f"""\
can:
  dbc: {DBC}
  integrity: {{scheme: gradientd, messages: {{WHEEL_SPEEDS: unprotected}}}}
signals:
  vehicle_speed:
    message: WHEEL_SPEEDS
    signal: [WheelSpeedFL, WheelSpeedFR, WheelSpeedRL, WheelSpeedRR]
  engine_torque:
    message: ENGINE_DATA
    signal: EngineTorque
  gear:
    message: TRANSMISSION_DATA
    signal: GearPosition
    gears: paper
  brake_pressure:
    message: BRAKE_DATA
    signal: BrakePressure
"""


def parse(text: str, tmp_path: Path):
    path = tmp_path / "car.yaml"
    root = parse_yaml(text, path)
    return parse_can(root.section("can"), root.section("signals"), tmp_path)


def test_bundled_example_config_loads() -> None:
    root = load_yaml(CONFIG)
    can, smap = parse_can(root.section("can"), root.section("signals"), CONFIG.parent)
    assert can.channel == "can0" and can.interface == "socketcan"
    assert can.output_message == "GRADIENTD_OUTPUT" and can.output_period_s == 0.02
    assert smap.mapped == {
        Signal.VEHICLE_SPEED,
        Signal.ENGINE_TORQUE,
        Signal.ENGINE_SPEED,
        Signal.TURBINE_SPEED,
        Signal.GEAR,
        Signal.BRAKE_PRESSURE,
        Signal.INCLINOMETER,
        Signal.LONGITUDINAL_ACCEL,
        *POSITION_SIGNALS,  # GNSS (issue #16)
    }
    assert smap.receive_ids == {0xA0, 0xB0, 0xB8, 0xC0, 0xD0, 0xE0, 0xE8, 0xE9}
    # 5 cycles of 20 ms = 0.1 s; 5 x 10 ms = 0.05 s is raised to the 0.1 s floor
    assert smap.staleness_s[Signal.VEHICLE_SPEED] == pytest.approx(0.1)
    assert smap.staleness_s[Signal.ENGINE_TORQUE] == pytest.approx(0.1)
    filters = smap.receive_filters()
    assert {f["can_id"] for f in filters} == smap.receive_ids
    assert all(f["can_mask"] == 0x7FF and not f["extended"] for f in filters)


def test_wheel_speeds_are_averaged_and_converted_to_mps(tmp_path: Path) -> None:
    _, smap = parse(BASE, tmp_path)
    values = {
        "WheelSpeedFL": 36.0,
        "WheelSpeedFR": 36.0,
        "WheelSpeedRL": 72.0,
        "WheelSpeedRR": 72.0,
    }
    (sample,) = smap.samples_from_message("WHEEL_SPEEDS", 1.5, values)
    assert sample == Sample(
        1.5, Signal.VEHICLE_SPEED, pytest.approx(15.0), pytest.approx((10.0, 10.0, 20.0, 20.0))
    )


def test_named_units_and_explicit_scale(tmp_path: Path) -> None:
    text = (
        BASE.replace("    signal: BrakePressure\n", "    signal: BrakePressure\n    unit: kPa\n")
        + """\
  engine_speed:
    message: ENGINE_DATA
    signal: EngineSpeed
    scale: 2.0
    offset: -1.0
"""
    )
    _, smap = parse(text, tmp_path)
    samples = smap.samples_from_message("BRAKE_DATA", 0.0, {"BrakePressure": 250.0})
    assert samples[0].value == pytest.approx(2.5)
    samples = smap.samples_from_message(
        "ENGINE_DATA", 0.0, {"EngineTorque": 100.0, "EngineSpeed": 1000.0}
    )
    assert [(s.signal, s.value) for s in samples] == [
        (Signal.ENGINE_TORQUE, 100.0),
        (Signal.ENGINE_SPEED, 1999.0),
    ]


def test_gear_codes_by_value_table_name_and_ignore(tmp_path: Path) -> None:
    text = BASE.replace(
        "    gears: paper\n",
        "    gears: {GEAR_3: 3, 4: 4, SHIFT_IN_PROGRESS: shifting, REVERSE: reverse,"
        " NEUTRAL_PARK: park, INVALID: ignore}\n",
    )
    _, smap = parse(text, tmp_path)
    sources = smap.messages["TRANSMISSION_DATA"].sources
    gear = next(s for s in sources if s.signal is Signal.GEAR)
    assert gear.gear_codes == {3: 3, 4: 4, 7: Gear.SHIFTING, 6: Gear.REVERSE, 0: Gear.NEUTRAL}
    assert smap.samples_from_message("TRANSMISSION_DATA", 0, {"GearPosition": 3})[0].value == 3
    assert smap.samples_from_message("TRANSMISSION_DATA", 0, {"GearPosition": 15}) == []
    assert smap.samples_from_message("TRANSMISSION_DATA", 0, {"GearPosition": 1}) == []


def test_paper_preset_and_missing_gears(tmp_path: Path) -> None:
    _, smap = parse(BASE, tmp_path)
    paper = {0: 0, 1: 1, 2: 2, 3: 3, 4: 4, 5: 5, 6: Gear.REVERSE, 7: Gear.SHIFTING}
    for code, gear in paper.items():
        (s,) = smap.samples_from_message("TRANSMISSION_DATA", 0, {"GearPosition": code})
        assert s.value == gear
    assert smap.samples_from_message("TRANSMISSION_DATA", 0, {"GearPosition": 15}) == []
    with pytest.raises(ConfigError, match=r"signals\.gear\.gears: the gear needs.*gears: paper"):
        parse(BASE.replace("    gears: paper\n", ""), tmp_path)
    with pytest.raises(ConfigError, match=r"signals\.gear\.gears: unknown preset 'papr'"):
        parse(BASE.replace("gears: paper", "gears: papr"), tmp_path)


def test_gears_up_to_16_and_paper_codes_refused_for_named_values(tmp_path: Path) -> None:
    text = BASE.replace("    gears: paper\n", "    gears: {1: 1, 2: 9, 3: 16, 5: drive}\n")
    _, smap = parse(text, tmp_path)
    gear = next(s for s in smap.messages["TRANSMISSION_DATA"].sources if s.signal is Signal.GEAR)
    assert gear.gear_codes == {1: 1, 2: 9, 3: 16, 5: 1}
    with pytest.raises(ConfigError, match=r"gears\.3: expected a forward gear 1\.\.16"):
        parse(BASE.replace("    gears: paper\n", "    gears: {3: 17}\n"), tmp_path)
    # the paper's habit REVERSE: 6 now means forward gear 6: refused, with what to write
    with pytest.raises(ConfigError, match=r"gears\.REVERSE: REVERSE mapped to forward gear 6"):
        parse(BASE.replace("    gears: paper\n", "    gears: {REVERSE: 6}\n"), tmp_path)
    with pytest.raises(ConfigError, match=r"gears\.7: SHIFT_IN_PROGRESS mapped to forward"):
        parse(BASE.replace("    gears: paper\n", "    gears: {7: 7}\n"), tmp_path)


def test_non_finite_values_give_a_nan_sample(tmp_path: Path) -> None:
    _, smap = parse(BASE, tmp_path)
    (s,) = smap.samples_from_message("ENGINE_DATA", 0, {"EngineTorque": math.nan})
    assert math.isnan(s.value)  # the sender's "invalid" (seams.md: NaN = INPUT_INVALID)
    assert smap.samples_from_message("ENGINE_DATA", 0, {}) == []
    assert smap.samples_from_message("NOT_MAPPED", 0, {"x": 1.0}) == []


@pytest.mark.parametrize(
    ("old", "new", "expected"),
    [
        ("message: ENGINE_DATA", "message: ENGINE_DAT", "ENGINE_DATA"),
        ("signal: EngineTorque", "signal: EngineTorq", "EngineTorque"),
        ("signal: [WheelSpeedFL,", "signal: [WheelSpedFL,", "WheelSpeedFL"),
        ("  engine_torque:", "  engine_torq:", "engine_torque"),
    ],
)
def test_unknown_names_are_refused_with_close_matches(
    tmp_path: Path, old: str, new: str, expected: str
) -> None:
    with pytest.raises(ConfigError) as info:
        parse(BASE.replace(old, new), tmp_path)
    text = str(info.value)
    assert text.startswith(f"{tmp_path / 'car.yaml'}:")
    assert f"did you mean {expected}" in text
    assert "\n" not in text


def test_error_names_line_and_key(tmp_path: Path) -> None:
    with pytest.raises(ConfigError) as info:
        parse(BASE.replace("signal: EngineTorque", "signal: Nope"), tmp_path)
    assert info.value.line == 10
    assert info.value.key == "signals.engine_torque.signal"


def test_missing_dbc_is_a_config_error(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"DBC file not found: missing\.dbc") as info:
        parse(BASE.replace(str(DBC), "missing.dbc"), tmp_path)
    assert info.value.key == "can.dbc" and info.value.line == 2


def test_dbc_failing_strict_load_names_the_dbc_and_its_line(tmp_path: Path) -> None:
    bad = DBC.read_text().replace(
        "SG_ EngineSpeed : 16|16@1+", "SG_ EngineSpeed : 8|16@1+"
    )  # overlaps EngineTorque
    (tmp_path / "bad.dbc").write_text(bad)
    with pytest.raises(ConfigError) as info:
        parse(BASE.replace(str(DBC), "bad.dbc"), tmp_path)
    assert info.value.file == str(tmp_path / "bad.dbc")
    assert info.value.line == bad.splitlines().index("BO_ 160 ENGINE_DATA: 8 ECM") + 1
    text = str(info.value)
    assert "message ENGINE_DATA cannot be used" in text and "overlapping" in text
    assert "signals.engine_torque.message" in text and "\n" not in text


def test_dbc_syntax_error_gives_cantools_line(tmp_path: Path) -> None:
    bad = DBC.read_text().replace("[0|655.35]", "[0|655.35", 1)
    (tmp_path / "bad.dbc").write_text(bad)
    with pytest.raises(ConfigError) as info:
        parse(BASE.replace(str(DBC), "bad.dbc"), tmp_path)
    assert info.value.line == next(
        i + 1 for i, line in enumerate(bad.splitlines()) if "[0|655.35 " in line
    )


def test_unknown_can_key_and_unconvertible_unit(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"can.chanel: unknown key \(did you mean channel"):
        parse(BASE.replace("can:\n", "can:\n  chanel: can1\n"), tmp_path)
    text = BASE + "  inclinometer:\n    message: INCLINOMETER\n    signal: InclinationAngle\n"
    text += "    unit: furlong\n"
    with pytest.raises(ConfigError, match="'furlong' cannot be converted for inclinometer"):
        parse(text, tmp_path)


def test_list_only_for_vehicle_speed_and_speed_required(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="only vehicle_speed may average"):
        parse(BASE.replace("signal: EngineTorque", "signal: [EngineTorque, EngineSpeed]"), tmp_path)
    no_speed = BASE.replace("  vehicle_speed:\n    message: WHEEL_SPEEDS\n", "  x_speed:\n")
    with pytest.raises(ConfigError):
        parse(no_speed, tmp_path)


def test_staleness_from_cycle_time_and_override(tmp_path: Path) -> None:
    text = BASE.replace("can:\n", "can:\n  staleness_cycles: 10\n  staleness_min_s: 0.05\n")
    gear = "    signal: GearPosition\n"
    text = text.replace(gear, gear + "    timeout_s: 0.5\n")
    _, smap = parse(text, tmp_path)
    assert smap.staleness_s[Signal.VEHICLE_SPEED] == pytest.approx(0.2)  # 10 x 20 ms
    assert smap.staleness_s[Signal.ENGINE_TORQUE] == pytest.approx(0.1)  # 10 x 10 ms
    assert smap.staleness_s[Signal.GEAR] == 0.5


def test_samples_from_drive_is_time_ordered(tmp_path: Path) -> None:
    _, smap = parse(BASE, tmp_path)
    trace = SimpleNamespace
    drive = SimpleNamespace(
        messages={
            "ENGINE_DATA": trace(
                name="ENGINE_DATA",
                t_s=np.array([0.0, 0.01, 0.02]),
                signals={"EngineTorque": np.array([10.0, 20.0, 30.0])},
            ),
            "WHEEL_SPEEDS": trace(
                name="WHEEL_SPEEDS",
                t_s=np.array([0.005, 0.02]),
                signals={n: np.array([36.0, 72.0]) for n in WHEELS},
            ),
        }
    )
    samples = smap.samples_from_drive(drive)
    assert [(s.t_s, s.signal, s.value) for s in samples] == [
        (0.0, Signal.ENGINE_TORQUE, 10.0),
        (0.005, Signal.VEHICLE_SPEED, pytest.approx(10.0)),
        (0.01, Signal.ENGINE_TORQUE, 20.0),
        (0.02, Signal.ENGINE_TORQUE, 30.0),
        (0.02, Signal.VEHICLE_SPEED, pytest.approx(20.0)),
    ]


def test_single_speed_signal_and_tc_slip(tmp_path: Path) -> None:
    text = BASE.replace(
        "    signal: [WheelSpeedFL, WheelSpeedFR, WheelSpeedRL, WheelSpeedRR]\n",
        "    signal: WheelSpeedRL\n    unit: kph\n",
    )
    text += "  tc_slip:\n    message: TRANSMISSION_DATA\n    signal: TcSlip\n"
    _, smap = parse(text, tmp_path)
    (speed,) = smap.samples_from_message("WHEEL_SPEEDS", 0.0, {"WheelSpeedRL": 90.0})
    assert speed.value == pytest.approx(25.0)
    samples = smap.samples_from_message(
        "TRANSMISSION_DATA", 0.0, {"GearPosition": 2, "TcSlip": -120.5}
    )
    assert {s.signal: s.value for s in samples} == {Signal.TC_SLIP: -120.5, Signal.GEAR: 2.0}
    both = text + "  turbine_speed:\n    message: TRANSMISSION_DATA\n    signal: TurbineSpeed\n"
    with pytest.raises(ConfigError, match="either turbine_speed or tc_slip"):
        parse(both, tmp_path)


def test_input_shaft_speed_is_the_turbine_speed_input(tmp_path: Path) -> None:
    shaft = "  input_shaft_speed:\n    message: TRANSMISSION_DATA\n    signal: TurbineSpeed\n"
    _, smap = parse(BASE + shaft, tmp_path)
    assert Signal.TURBINE_SPEED in smap.mapped
    both = shaft.replace("input_shaft_speed", "turbine_speed")
    with pytest.raises(ConfigError, match=r"signals\.input_shaft_speed: .*map only one"):
        parse(BASE + shaft + both, tmp_path)
