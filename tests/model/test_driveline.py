"""Tests for gradientd.model.driveline: equivalent mass per gear, load/speed losses, config."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from gradientd.model.driveline import (
    MIN_SPEED_FOR_POWER_LOSS_MPS,
    DrivelineModel,
    DrivelineParams,
    equivalent_mass_kg,
    wheel_force_n,
)
from gradientd.model.params import parse_vehicle
from gradientd.validate import ConfigError, parse_yaml

CONFIG = Path(__file__).resolve().parents[2] / "configs" / "jaguar-xkr.yaml"
VEHICLE = parse_vehicle(parse_yaml(CONFIG.read_text(), CONFIG).section("vehicle"))
P = DrivelineParams(
    engine_inertia_kgm2=0.21,
    turbine_inertia_kgm2=0.085,
    wheel_inertia_kgm2=4.6,
    efficiency=(0.93, 0.94, 0.95, 0.96, 0.94),
    loss_n=(30.0, 25.0, 20.0, 15.0, 10.0),
    loss_n_per_mps=1.5,
    accessory_power_w=1200.0,
    calibrated=True,
)


def with_driveline(block: str):
    text = CONFIG.read_text().replace("\nestimator:", block + "\nestimator:", 1)
    return parse_vehicle(parse_yaml(text, CONFIG).section("vehicle"))


def test_equivalent_mass_formula_and_low_gears_dominate() -> None:
    r = VEHICLE.tyre_radius_m
    k = VEHICLE.gear_ratio(1) * VEHICLE.final_drive_ratio
    expected = 1950.0 + 4.6 / r**2 + 0.93 * (0.21 + 0.085) * (k / r) ** 2
    assert equivalent_mass_kg(1950.0, k, r, 0.93, P) == pytest.approx(expected, rel=1e-12)
    model = DrivelineModel.build(VEHICLE, P)
    extra = [model.extra_mass_kg(g, True) for g in range(1, 6)]
    assert extra == sorted(extra, reverse=True)  # more inertia the lower the gear
    assert extra[0] / 1950.0 > 0.10  # first gear: over 10 % of the car
    assert extra[4] / 1950.0 < 0.04
    # slipping converter: the engine is not tied to the wheels
    assert model.extra_mass_kg(1, False) < model.extra_mass_kg(1, True)
    # the paper's model: no rotating inertia at all
    assert DrivelineModel.build(VEHICLE).extra_mass_kg(1, True) == 0.0


def test_losses_depend_on_torque_direction_speed_and_power() -> None:
    model = DrivelineModel.build(VEHICLE, P)
    v = 20.0
    drive = model.wheel_force(1000.0, v, 3)
    assert drive == pytest.approx(0.95 * 1000.0 - 20.0 - 1.5 * v - 1200.0 / v)
    overrun = model.wheel_force(-500.0, v, 3)
    assert overrun == pytest.approx(-500.0 / 0.95 - 20.0 - 1.5 * v - 1200.0 / v)
    slow = model.wheel_force(0.0, 0.5, 3)  # constant-power loss capped at low speed
    assert slow == pytest.approx(-20.0 - 1.5 * 0.5 - 1200.0 / MIN_SPEED_FOR_POWER_LOSS_MPS)
    assert model.wheel_force(0.0, 10.0, 0) == 0.0 - 0.0 - 1.5 * 10.0  # neutral: no accessories


def test_array_and_scalar_forms_agree() -> None:
    rng = np.random.default_rng(0)
    ideal = rng.uniform(-2000, 6000, 200)
    v = rng.uniform(0.0, 40.0, 200)
    model = DrivelineModel.build(VEHICLE, P)
    arr = wheel_force_n(ideal, v, model.efficiency[4], model.loss_n[4], P)
    scal = [model.wheel_force(float(f), float(s), 4) for f, s in zip(ideal, v, strict=True)]
    np.testing.assert_allclose(arr, scal, rtol=1e-12)


def test_defaults_are_the_papers_model() -> None:
    assert VEHICLE.driveline is None
    model = DrivelineModel.build(VEHICLE)
    assert model.wheel_force(1234.0, 20.0, 3) == 1234.0
    assert not model.params.calibrated


def test_config_section_parses() -> None:
    v = with_driveline(
        "  driveline:\n    engine_inertia_kgm2: 0.2\n    wheel_inertia_kgm2: 4.5\n"
        "    efficiency: {1: 0.93, 2: 0.94, 3: 0.95, 4: 0.96, 5: 0.94}\n"
        "    accessory_power_w: 900\n    calibrated: true\n"
    )
    assert v.driveline.engine_inertia_kgm2 == 0.2
    assert v.driveline.efficiency == (0.93, 0.94, 0.95, 0.96, 0.94)
    assert v.driveline.loss_n == () and v.driveline.calibrated  # not given: the paper's 0
    assert DrivelineModel.build(v).loss_n == (0.0,) * 8
    assert dataclasses.replace(v, driveline=None) == VEHICLE


@pytest.mark.parametrize(
    ("block", "key"),
    [
        ("    efficiency: {1: 1.2}\n", r"vehicle\.driveline\.efficiency\.1"),
        ("    wheel_inertia_kgm2: -1\n", r"vehicle\.driveline\.wheel_inertia_kgm2"),
        ("    wheel_inertia: 4\n", r"vehicle\.driveline\.wheel_inertia.*wheel_inertia_kgm2"),
        ("    efficiency: {1: 0.9, 6: 0.9}\n", r"vehicle\.driveline\.efficiency\.6"),
    ],
)
def test_bad_driveline_is_refused_naming_the_key(block: str, key: str) -> None:
    with pytest.raises(ConfigError, match=key):
        with_driveline("  driveline:\n" + block)


def test_array_form_in_neutral_matches_scalar() -> None:
    model = DrivelineModel.build(VEHICLE, P)
    v = np.array([0.5, 10.0, 25.0])
    geared = np.array([model.ratio[g] != 0.0 for g in (0, 3, 0)])
    eff = np.array([model.efficiency[g] for g in (0, 3, 0)])
    loss = np.array([model.loss_n[g] for g in (0, 3, 0)])
    arr = wheel_force_n(np.array([0.0, 800.0, -50.0]), v, eff, loss, P, geared)
    scal = [
        model.wheel_force(f, s, g)
        for f, s, g in ((0.0, 0.5, 0), (800.0, 10.0, 3), (-50.0, 25.0, 0))
    ]
    np.testing.assert_allclose(arr, scal, rtol=1e-12)
