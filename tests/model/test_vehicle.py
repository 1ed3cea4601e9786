"""Tests for gradientd.model.vehicle: the flat-road models (1), (2), (3) and the converter."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from gradientd.model.params import GRAVITY_MPS2, TorqueConverter, parse_vehicle
from gradientd.model.vehicle import (
    FlatRoadModel,
    flat_road_accel_mps2,
    resistance_coefficients,
    road_load_n,
    speed_ratio,
    torque_multiplication,
    torque_multiplication_array,
    turbine_rpm_from_speed,
)
from gradientd.samples import Gear
from gradientd.validate import parse_yaml

CONFIG = Path(__file__).resolve().parents[2] / "configs" / "jaguar-xkr.yaml"


@pytest.fixture(scope="module")
def vehicle():
    return parse_vehicle(parse_yaml(CONFIG.read_text(), CONFIG).section("vehicle"))


def test_coastdown_road_load_is_a_plus_bv_plus_cv2(vehicle) -> None:
    c = resistance_coefficients(vehicle, "coastdown")
    assert road_load_n(20.0, c) == pytest.approx(207.2 + 2.1085 * 20 + 0.5809 * 400)
    assert road_load_n(-20.0, c) == road_load_n(20.0, c)  # opposes motion either way


def test_standard_model_from_derived_f_and_cw_matches_a_and_c(vehicle) -> None:
    # The config derives f = A/(m g) and cw = 2C/(rho A_front): model (1) must give back
    # the coastdown's constant and quadratic terms.
    c = resistance_coefficients(vehicle, "standard")
    assert c[0] == pytest.approx(vehicle.coastdown_a_n, rel=1e-3)
    assert c[1] == 0.0
    assert c[2] == pytest.approx(vehicle.coastdown_c_n_per_mps2, rel=1e-3)
    with pytest.raises(ValueError):
        resistance_coefficients(vehicle, "other")


def test_steady_cruise_gives_minus_eta(vehicle) -> None:
    c = resistance_coefficients(vehicle, "coastdown")
    v = 25.0
    ratio = vehicle.gear_ratio(5)
    te = road_load_n(v, c) * vehicle.tyre_radius_m / (ratio * vehicle.final_drive_ratio)
    a = flat_road_accel_mps2(te, 1.0, ratio, 0.0, v, vehicle.eta(5), vehicle, c)
    assert a == pytest.approx(-vehicle.eta(5), abs=1e-12)


def test_brake_pressure_decelerates_by_kb_over_m(vehicle) -> None:
    c = resistance_coefficients(vehicle, "coastdown")
    a0 = flat_road_accel_mps2(0.0, 1.0, 0.0, 0.0, 20.0, 0.0, vehicle, c)
    a1 = flat_road_accel_mps2(0.0, 1.0, 0.0, 10.0, 20.0, 0.0, vehicle, c)
    # the paper: 0.13 m/s^2 per bar on the XKR
    assert a0 - a1 == pytest.approx(10 * 0.13, rel=1e-9)


def test_scalar_and_array_forms_agree(vehicle) -> None:
    rng = np.random.default_rng(3)
    c = resistance_coefficients(vehicle, "coastdown")
    te, v, bp = rng.uniform(-100, 500, 50), rng.uniform(0, 60, 50), rng.uniform(0, 30, 50)
    arr = flat_road_accel_mps2(te, 1.2, 2.19, bp, v, 0.05, vehicle, c)
    one = [
        flat_road_accel_mps2(a, 1.2, 2.19, b, s, 0.05, vehicle, c)
        for a, s, b in zip(te, v, bp, strict=True)
    ]
    np.testing.assert_array_equal(arr, np.array(one))


def test_converter_chart_interpolation_and_lockup() -> None:
    conv = TorqueConverter((0.0, 0.5, 0.8), (2.0, 1.5, 1.1), 0.85)
    assert torque_multiplication(0.0, conv) == 2.0
    assert torque_multiplication(-0.3, conv) == 2.0  # held at the end
    assert torque_multiplication(0.25, conv) == pytest.approx(1.75)
    assert torque_multiplication(0.82, conv) == 1.1  # beyond the chart, below coupling
    assert torque_multiplication(0.85, conv) == 1.0
    assert torque_multiplication(1.3, conv) == 1.0  # overrun: no multiplication
    sr = np.linspace(-0.5, 1.5, 401)
    arr = torque_multiplication_array(sr, conv)
    np.testing.assert_allclose(
        arr, [torque_multiplication(x, conv) for x in sr], rtol=0, atol=1e-15
    )


def test_bundled_converter_is_monotone_decreasing(vehicle) -> None:
    sr = np.linspace(0, 1, 101)
    mu = torque_multiplication_array(sr, vehicle.converter)
    assert mu[0] == pytest.approx(2.0) and mu[-1] == 1.0
    assert np.all(np.diff(mu) <= 1e-12) and np.all(mu >= 1.0)


def test_speed_ratio_and_wheel_turbine_speed(vehicle) -> None:
    assert speed_ratio(1500.0, 2000.0) == 0.75
    assert speed_ratio(0.0, 0.0) == 1.0  # engine stopped: no converter model
    assert speed_ratio(100.0, math.nan) == 1.0
    rpm = turbine_rpm_from_speed(25.0, vehicle.gear_ratio(5), vehicle)
    expected = 25.0 / 0.335 * 0.83 * 3.06 * 60 / (2 * math.pi)
    assert rpm == pytest.approx(expected)


def test_flat_road_model_tables(vehicle) -> None:
    m = FlatRoadModel.build(vehicle, "coastdown")
    assert m.ratios[0] == 0.0 and m.ratios[1] == 3.59 and m.ratios[5] == 0.83
    assert m.ratios[Gear.REVERSE] == 3.16 and m.ratios[Gear.SHIFTING] == 0.0
    assert len(m.ratios) == 5 + 3  # [neutral, 1..5, shifting, reverse]
    assert m.etas[0] == 0.0 and m.etas[Gear.SHIFTING] == vehicle.eta(Gear.SHIFTING)
    assert m.etas[Gear.REVERSE] == vehicle.eta(Gear.REVERSE) and m.etas[4] == vehicle.eta(4)
    # neutral: only resistance and brake
    a = m.accel(300.0, 1.0, 0, 0.0, 20.0)
    assert a == pytest.approx(-road_load_n(20.0, m.coeffs) / vehicle.mass_kg)
    # a 1 % grade costs g*sin(theta); not in the flat model, so here only as a sanity scale
    assert GRAVITY_MPS2 * math.sin(math.atan(0.01)) == pytest.approx(0.098, abs=1e-3)
