"""Tests for gradientd.model.params: the vehicle and estimator sections of the config."""

from __future__ import annotations

from pathlib import Path

import pytest

from gradientd.model.params import (
    METHODS,
    EstimatorSettings,
    VehicleParams,
    parse_estimator,
    parse_vehicle,
    register_method,
)
from gradientd.samples import Gear
from gradientd.validate import ConfigError, parse_yaml

CONFIG = Path(__file__).resolve().parents[2] / "configs" / "jaguar-xkr.yaml"

VEHICLE = """\
vehicle:
  mass_kg: 1950.0
  coastdown_a_n: 207.2
  coastdown_b_n_per_mps: 2.1085
  coastdown_c_n_per_mps2: 0.5809
  rolling_resistance_f: 0.0108
  drag_coefficient_cw: 0.44
  frontal_area_m2: 2.2
  air_density_kg_per_m3: 1.202
  brake_coefficient_n_per_bar: 253.5
  gear_ratios: {1: 3.59, 2: 2.19, 3: 1.41, 4: 1.00, 5: 0.83, reverse: 3.16}
  final_drive_ratio: 3.06
  tyre_radius_m: 0.335
  torque_converter:
    speed_ratio: [0.0, 0.5, 0.87]
    torque_ratio: [2.0, 1.5, 1.0]
    coupling_speed_ratio: 0.87
  eta_mps2: {1: 0.1, 2: 0.07, 3: 0.05, 4: 0.04, 5: 0.04, reverse: 0.1, shifting: 0.05}
"""


def vehicle_from(text: str) -> VehicleParams:
    return parse_vehicle(parse_yaml(text, "x.yaml").section("vehicle"))


def estimator_from(text: str) -> EstimatorSettings:
    root = parse_yaml(VEHICLE + text, "x.yaml")
    vehicle = parse_vehicle(root.section("vehicle"))
    return parse_estimator(root.section("estimator", None), vehicle)


def test_parses_paper_values() -> None:
    v = vehicle_from(VEHICLE)
    assert v.mass_kg == 1950.0
    assert v.coastdown_a_n == 207.2
    assert v.gear_ratios == (3.59, 2.19, 1.41, 1.0, 0.83)
    assert v.reverse_ratio == 3.16
    assert v.gear_ratio(3) == 1.41 and v.gear_ratio(Gear.REVERSE) == 3.16
    assert v.gear_ratio(Gear.SHIFTING) == 0.0 and v.gear_ratio(6) == 0.0
    assert v.eta(1) == 0.1 and v.eta(Gear.SHIFTING) == 0.05 and v.eta(0) == 0.0
    assert v.eta(Gear.REVERSE) == 0.1 and v.transmission == "automatic"
    assert v.converter.speed_ratio == (0.0, 0.5, 0.87)


def test_bundled_config_sections_parse() -> None:
    root = parse_yaml(CONFIG.read_text(), CONFIG)
    v = parse_vehicle(root.section("vehicle"))
    s = parse_estimator(root.section("estimator", None), v)
    assert v.brake_coefficient_n_per_bar == 253.5
    assert s.method == "mangan2007" and s.model == "coastdown" and s.speed_gate_mps == 8.0


def test_negative_mass_names_key() -> None:
    with pytest.raises(ConfigError) as exc:
        vehicle_from(VEHICLE.replace("mass_kg: 1950.0", "mass_kg: -5"))
    msg = str(exc.value)
    assert "vehicle.mass_kg" in msg and "x.yaml:2" in msg and "\n" not in msg


def test_missing_gear_ratio_names_key() -> None:
    with pytest.raises(ConfigError) as exc:
        vehicle_from(VEHICLE.replace("3: 1.41, ", ""))
    assert "vehicle.gear_ratios.3" in str(exc.value)
    assert "missing" in str(exc.value)


def test_missing_reverse_ratio_names_key() -> None:
    with pytest.raises(ConfigError, match=r"vehicle\.gear_ratios\.reverse"):
        vehicle_from(VEHICLE.replace(", reverse: 3.16", ""))


def test_non_monotonic_converter_table_names_key() -> None:
    with pytest.raises(ConfigError) as exc:
        vehicle_from(VEHICLE.replace("[0.0, 0.5, 0.87]", "[0.0, 0.6, 0.5]"))
    msg = str(exc.value)
    assert "vehicle.torque_converter.speed_ratio" in msg and "increasing" in msg
    assert "x.yaml:15" in msg


def test_converter_multiplication_below_one_refused() -> None:
    with pytest.raises(ConfigError, match=r"torque_converter\.torque_ratio.*within 1\.\.5"):
        vehicle_from(VEHICLE.replace("[2.0, 1.5, 1.0]", "[2.0, 1.5, 0.9]"))


def test_converter_table_lengths_must_match() -> None:
    with pytest.raises(ConfigError, match=r"torque_converter\.torque_ratio"):
        vehicle_from(VEHICLE.replace("[2.0, 1.5, 1.0]", "[2.0, 1.0]"))


def test_unknown_vehicle_key_refused_with_suggestion() -> None:
    with pytest.raises(ConfigError) as exc:
        vehicle_from(VEHICLE + "  mass_kgs: 3\n")
    msg = str(exc.value)
    assert "vehicle.mass_kgs" in msg and "unknown key" in msg and "mass_kg" in msg


def test_unknown_nested_key_refused() -> None:
    with pytest.raises(ConfigError, match=r"vehicle\.eta_mps2\.8: gear 8 does not exist"):
        vehicle_from(VEHICLE.replace("shifting: 0.05}", "shifting: 0.05, 8: 0.1}"))
    with pytest.raises(ConfigError, match=r"vehicle\.eta_mps2\.revers: expected a forward"):
        vehicle_from(VEHICLE.replace("shifting: 0.05}", "shifting: 0.05, revers: 0.1}"))
    with pytest.raises(ConfigError, match=r"vehicle\.torque_converter\.speed_ratios"):
        text = VEHICLE.replace("    coupling_speed", "    speed_ratios: [1]\n    coupling_speed")
        vehicle_from(text)


def test_estimator_defaults() -> None:
    s = estimator_from("")
    assert s.method == "mangan2007"
    assert s.model == "coastdown"
    assert s.speed_gate_mps == 8.0
    assert s.filter.window_s > 0
    assert s.staleness(next(iter(s.staleness_s))) > 0


def test_estimator_unknown_key_and_bad_choice() -> None:
    with pytest.raises(ConfigError, match=r"estimator\.speed_gate: unknown key"):
        estimator_from("estimator:\n  speed_gate: 3\n")
    with pytest.raises(ConfigError, match=r"estimator\.model: expected one of coastdown"):
        estimator_from("estimator:\n  model: fancy\n")
    with pytest.raises(ConfigError, match=r"estimator\.filter\.window_s"):
        estimator_from("estimator:\n  filter: {window_s: -1}\n")


def test_register_method_extends_choices() -> None:
    register_method("unit_test_method", "gradientd.model.params:EstimatorSettings")
    try:
        s = estimator_from("estimator:\n  method: unit_test_method\n")
        assert s.method == "unit_test_method"
    finally:
        del METHODS["unit_test_method"]
    with pytest.raises(ConfigError, match=r"estimator\.method"):
        estimator_from("estimator:\n  method: unit_test_method\n")


@pytest.mark.parametrize(
    ("old", "new", "key"),
    [
        ("mass_kg: 1950.0", "mass_kg: 1e308", "vehicle.mass_kg"),
        ("mass_kg: 1950.0", "mass_kg: 5", "vehicle.mass_kg"),
        ("tyre_radius_m: 0.335", "tyre_radius_m: 0.01", "vehicle.tyre_radius_m"),
        ("final_drive_ratio: 3.06", "final_drive_ratio: 300", "vehicle.final_drive_ratio"),
        ("1: 3.59,", "1: 1e9,", "vehicle.gear_ratios.1"),
        ("reverse: 3.16", "reverse: 0.001", "vehicle.gear_ratios.reverse"),
        ("coastdown_a_n: 207.2", "coastdown_a_n: 1e12", "vehicle.coastdown_a_n"),
        ("coastdown_c_n_per_mps2: 0.5809", "coastdown_c_n_per_mps2: 1e6",
         "vehicle.coastdown_c_n_per_mps2"),
        ("brake_coefficient_n_per_bar: 253.5", "brake_coefficient_n_per_bar: 1e9",
         "vehicle.brake_coefficient_n_per_bar"),
        ("torque_ratio: [2.0, 1.5, 1.0]", "torque_ratio: [50.0, 1.5, 1.0]",
         "vehicle.torque_converter.torque_ratio"),
        ("coupling_speed_ratio: 0.87", "coupling_speed_ratio: 0.01",
         "vehicle.torque_converter.coupling_speed_ratio"),
        ("1: 0.1, 2:", "1: 5.0, 2:", "vehicle.eta_mps2.1"),
        ("air_density_kg_per_m3: 1.202", "air_density_kg_per_m3: 0.001",
         "vehicle.air_density_kg_per_m3"),
    ],
)  # fmt: skip
def test_physical_ranges_refused_naming_the_key(old, new, key) -> None:
    assert old in VEHICLE
    with pytest.raises(ConfigError) as exc:
        vehicle_from(VEHICLE.replace(old, new, 1))
    msg = str(exc.value)
    assert f"{key}:" in msg and "\n" not in msg


@pytest.mark.parametrize(
    ("text", "key"),
    [
        ("estimator:\n  filter:\n    window_s: 1e-300\n", "estimator.filter.window_s"),
        ("estimator:\n  envelope:\n    max_brake_bar: 1e308\n", "estimator.envelope.max_brake_bar"),
        ("estimator:\n  shift_holdoff_s: 1e308\n", "estimator.shift_holdoff_s"),
        ("estimator:\n  warmup_s: 1e308\n", "estimator.warmup_s"),
        ("estimator:\n  envelope:\n    holdoff_s: 1e308\n", "estimator.envelope.holdoff_s"),
        (
            "estimator:\n  plausibility:\n    checks: [gear_ratios]\n",
            "estimator.plausibility.checks",
        ),
    ],
)
def test_estimator_timing_ranges_refused(text, key) -> None:
    with pytest.raises(ConfigError, match=rf"{key}:"):
        estimator_from(text)


def test_engine_envelope_and_plausibility_section_parse() -> None:
    v = vehicle_from(VEHICLE + "  engine: {max_torque_nm: 540, max_power_kw: 298, max_rpm: 6250}\n")
    assert v.engine is not None and v.engine.max_torque_nm == 540.0
    with pytest.raises(ConfigError, match=r"vehicle\.engine\.max_rpm"):
        vehicle_from(VEHICLE + "  engine: {max_torque_nm: 540, max_power_kw: 298, max_rpm: 1e9}\n")
    s = estimator_from("estimator:\n  plausibility:\n    checks: [gear_ratio]\n")
    assert s.plausibility.checks == {"gear_ratio"}
    assert estimator_from("").plausibility.checks >= {"wheel_speeds", "torque_envelope"}
