"""Tests for gradientd.calibration.driveline: the fit recovers a known driveline."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from est_synth import synth_drive

from gradientd.calibration.driveline import (
    EFF_STD_WARN,
    DrivelineRows,
    driveline_rows,
    driveline_yaml,
    fit_driveline,
    insert_driveline,
)
from gradientd.config import parse_config
from gradientd.model.driveline import DrivelineParams, equivalent_mass_kg, wheel_force_n
from gradientd.model.params import parse_estimator, parse_vehicle
from gradientd.samples import Signal
from gradientd.validate import parse_yaml

CONFIG = Path(__file__).resolve().parents[2] / "configs" / "jaguar-xkr.yaml"
_root = parse_yaml(CONFIG.read_text(), CONFIG)
VEHICLE = parse_vehicle(_root.section("vehicle"))
TRUE = DrivelineParams(
    engine_inertia_kgm2=0.28,
    wheel_inertia_kgm2=4.6,
    efficiency=(0.93, 0.94, 0.945, 0.96, 0.94),
    loss_n=(40.0,) * 5,
    accessory_power_w=1000.0,
    calibrated=True,
)


def synthetic_rows(n: int = 20000, seed: int = 0, noise_n: float = 30.0) -> DrivelineRows:
    """Rows on a level road generated with TRUE: the force the ECU would have to report."""
    rng = np.random.default_rng(seed)
    gear = rng.integers(1, 6, n)
    v = rng.uniform(8.0, 35.0, n)
    a = rng.normal(0.0, 0.6, n)
    m = VEHICLE.mass_kg
    ratio = np.array([VEHICLE.gear_ratio(int(g)) * VEHICLE.final_drive_ratio for g in gear])
    eff = np.array(TRUE.efficiency)[gear - 1]
    meq = equivalent_mass_kg(m, ratio, VEHICLE.tyre_radius_m, eff, TRUE, True)
    road = VEHICLE.coastdown_a_n + VEHICLE.coastdown_b_n_per_mps * v
    road = road + VEHICLE.coastdown_c_n_per_mps2 * v * v
    need = meq * a + road  # the wheels must deliver this
    # invert wheel_force_n for F_ideal (drive rows: need + losses = eff F_ideal)
    loss = 40.0 + TRUE.accessory_power_w / v
    ideal = np.where(need + loss >= 0, (need + loss) / eff, (need + loss) * eff)
    assert np.allclose(wheel_force_n(ideal, v, eff, 40.0, TRUE), need)
    ideal = ideal + rng.normal(0.0, noise_n, n)
    zeros = np.zeros(n)
    return DrivelineRows(v, a, ideal, zeros, gear, zeros)


def test_fit_recovers_a_known_driveline() -> None:
    fit = fit_driveline(synthetic_rows(), VEHICLE)
    p = fit.params
    assert p.calibrated
    np.testing.assert_allclose(p.efficiency, TRUE.efficiency, atol=0.01)
    assert p.wheel_inertia_kgm2 == pytest.approx(TRUE.wheel_inertia_kgm2, rel=0.15)
    assert p.engine_inertia_kgm2 == pytest.approx(TRUE.engine_inertia_kgm2, rel=0.1)
    assert p.accessory_power_w == pytest.approx(TRUE.accessory_power_w, rel=0.2)
    assert fit.accel_mae_after_mps2 < 0.5 * fit.accel_mae_before_mps2
    assert fit.notes == ()


def test_fit_separates_an_engine_torque_offset_from_the_efficiencies() -> None:
    # The ECU's torque includes 20 Nm the engine does not deliver (friction, accessories):
    # at the wheels a loss of 20 i_g i_d / r, larger in low gears. The fit must find it
    # as a torque offset, not as efficiencies a few per cent too low.
    rows = synthetic_rows(seed=3)
    k_wheel = np.array([VEHICLE.gear_ratio(int(g)) for g in rows.gear])
    k_wheel = k_wheel * VEHICLE.final_drive_ratio / VEHICLE.tyre_radius_m
    offset_nm = 20.0
    rows = dataclasses.replace(rows, ideal_force_n=rows.ideal_force_n + offset_nm * k_wheel)
    p = fit_driveline(rows, VEHICLE).params
    np.testing.assert_allclose(p.efficiency, TRUE.efficiency, atol=0.015)
    k = [VEHICLE.gear_ratio(g) * VEHICLE.final_drive_ratio / VEHICLE.tyre_radius_m
         for g in range(1, 6)]  # fmt: skip
    # loss_g = constant + offset k_g (the offset seen through each gear's efficiency)
    slope = np.polyfit(k, p.loss_n, 1)[0]
    assert slope == pytest.approx(offset_nm * np.mean(TRUE.efficiency), rel=0.15)


def test_gear_without_data_keeps_the_prior_and_says_so() -> None:
    rows = synthetic_rows(8000)
    keep = rows.gear != 1
    rows = DrivelineRows(*(x[keep] for x in rows.__dict__.values()))
    fit = fit_driveline(rows, VEHICLE)
    assert any("gear 1" in note for note in fit.notes)
    assert fit.params.efficiency[0] == 0.95


def test_rows_from_a_drive_are_the_estimators_valid_rows() -> None:
    d = synth_drive(VEHICLE, duration_s=40.0, seed=2, grade_deg=lambda s: 0.0)
    settings = parse_estimator(_root.section("estimator", None), VEHICLE)
    settings = dataclasses.replace(
        settings,
        mapped_signals=frozenset(
            {Signal.VEHICLE_SPEED, Signal.ENGINE_TORQUE, Signal.GEAR, Signal.BRAKE_PRESSURE}
        ),
    )
    rows = driveline_rows(d.samples, VEHICLE, settings)
    assert len(rows) > 1000
    assert set(np.unique(rows.gear)) <= {1, 2, 3, 4, 5}
    # the synthetic car is the paper's model: F_ideal - eta m - road = m a on the level
    eta = np.array([VEHICLE.eta(int(g)) for g in rows.gear])
    road = VEHICLE.coastdown_a_n + VEHICLE.coastdown_b_n_per_mps * rows.speed_mps
    road = road + VEHICLE.coastdown_c_n_per_mps2 * rows.speed_mps**2
    road = road + rows.brake_bar * VEHICLE.brake_coefficient_n_per_bar
    resid = (rows.ideal_force_n - road) / VEHICLE.mass_kg - eta - rows.accel_mps2
    assert np.mean(np.abs(resid)) < 0.02
    assert np.all(rows.grade_ref_rad == 0.0)


def test_yaml_block_round_trips_into_a_config() -> None:
    block = driveline_yaml(TRUE)
    text = insert_driveline(CONFIG.read_text(), block)
    cfg = parse_config(text, CONFIG)
    p = cfg.vehicle.driveline
    assert p.calibrated and p.engine_inertia_kgm2 == pytest.approx(0.28)
    assert p.efficiency == pytest.approx(TRUE.efficiency)
    # inserting again replaces the block instead of adding a second one
    again = insert_driveline(text, driveline_yaml(DrivelineParams(calibrated=True)))
    assert again.count("  driveline:") == 1
    assert parse_config(again, CONFIG).vehicle.driveline.engine_inertia_kgm2 == 0.0


def test_fit_reports_each_gears_efficiency_one_sigma() -> None:
    # with every gear driven over a wide range of force the posterior one-sigma is small,
    # and the truth lies within it (the noise model is conservative: rows grouped by 25)
    fit = fit_driveline(synthetic_rows(), VEHICLE)
    assert sorted(fit.efficiency_std) == [1, 2, 3, 4, 5]
    for g, sd in fit.efficiency_std.items():
        assert 0.0 < sd <= EFF_STD_WARN
        assert abs(fit.params.efficiency[g - 1] - TRUE.efficiency[g - 1]) <= 3.0 * sd
    assert "one-sigma of the fitted {1: 0.0" in fit.format()
    assert fit.as_dict()["efficiency_std"] == {str(g): s for g, s in fit.efficiency_std.items()}


def test_a_gear_seen_in_a_narrow_force_range_is_warned_about() -> None:
    # 5th gear only cruising fast (little spread of the driveline force): its efficiency
    # cannot be told from the loss, and the mass learned in it would read that error
    rows = synthetic_rows()
    keep = (rows.gear != 5) | ((rows.speed_mps > 25.0) & (np.abs(rows.accel_mps2) < 0.3))
    rows = DrivelineRows(*(getattr(rows, f.name)[keep] for f in dataclasses.fields(rows)))
    fit = fit_driveline(rows, VEHICLE)
    assert fit.efficiency_std[5] > EFF_STD_WARN
    assert all(fit.efficiency_std[g] <= EFF_STD_WARN for g in (1, 2, 3, 4))
    (note,) = fit.notes
    assert note.startswith("gear 5: efficiency ")
    assert f"+/- {fit.efficiency_std[5]:.3f}" in note
    assert "N at the wheels" in note and "the mass learned in this gear" in note
