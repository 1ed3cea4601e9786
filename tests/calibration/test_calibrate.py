"""Tests for gradientd.calibration.paper (parameters are recovered from data generated with
them) and the config text it goes into (gradientd.calibration.config_text)."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest
from est_synth import synth_drive, truth_at

from gradientd.calibration.config_text import replace_vehicle_section, vehicle_yaml
from gradientd.calibration.paper import (
    eta_residuals,
    fit_brake,
    fit_coastdown,
    fit_eta,
    fit_eta_ga,
    previous_eta,
    series_from_samples,
    split_runs,
    update_vehicle,
)
from gradientd.estimation import front_end_batch
from gradientd.model.params import parse_estimator, parse_vehicle
from gradientd.samples import Gear, Signal
from gradientd.validate import parse_yaml

SHIFTING = int(Gear.SHIFTING)

CONFIG = Path(__file__).resolve().parents[2] / "configs" / "jaguar-xkr.yaml"
_root = parse_yaml(CONFIG.read_text(), CONFIG)
VEHICLE = parse_vehicle(_root.section("vehicle"))
SETTINGS = dataclasses.replace(
    parse_estimator(_root.section("estimator", None), VEHICLE),
    mapped_signals=frozenset(
        {Signal.VEHICLE_SPEED, Signal.ENGINE_TORQUE, Signal.GEAR, Signal.BRAKE_PRESSURE}
    ),
)
TRUE_ETA = (0.12, 0.09, 0.06, 0.045, 0.035)  # forward gears 1..5
TRUE_ETA_SHIFTING = 0.2
TRUE = {**dict(enumerate(TRUE_ETA, start=1)), SHIFTING: TRUE_ETA_SHIFTING}


def with_eta(vehicle, eta=TRUE_ETA, shifting=TRUE_ETA_SHIFTING, reverse=0.1):
    return dataclasses.replace(
        vehicle, eta_mps2=eta, eta_shifting_mps2=shifting, eta_reverse_mps2=reverse
    )


@pytest.fixture(scope="module")
def coastdowns():
    # two coastdowns in neutral on the level, from 38 and 30 m/s, quantised 0.01 km/h speed
    out = []
    for seed, v0, dur in ((1, 38.0, 200.0), (2, 30.0, 160.0)):
        d = synth_drive(
            VEHICLE,
            duration_s=dur,
            seed=seed,
            v0_mps=v0,
            neutral=True,
            grade_deg=lambda s: 0.0,
            dt_s=0.002,
        )
        out.append(series_from_samples(d.samples))
    return out


def test_coastdown_recovers_a_b_c(coastdowns) -> None:
    runs = []
    for s in coastdowns:
        runs += split_runs(s, (s.gear == 0) & (s.speed_mps > 3.0), min_duration_s=20.0)
    assert len(runs) == 2
    fit = fit_coastdown(runs, VEHICLE.mass_kg)
    assert fit.a_n == pytest.approx(207.2, rel=0.02)
    assert fit.b_n_per_mps == pytest.approx(2.1085, rel=0.02)
    assert fit.c_n_per_mps2 == pytest.approx(0.5809, rel=0.02)
    assert fit.r2 > 0.99 and fit.residual_rms_n < 20.0
    assert all(
        0 < e < 0.02 * abs(x) for e, x in zip(fit.stderr, (207.2, 2.1085, 0.5809), strict=True)
    )
    assert "R^2" in fit.format()


def test_coastdown_holds_a_negative_coefficient_at_zero() -> None:
    # a car whose losses fall with speed in its linear term (what noise does to a B near 0):
    # the free fit says B < 0, which params refuses; calibration holds it at 0 and refits
    car = dataclasses.replace(VEHICLE, coastdown_b_n_per_mps=-2.0)
    d = synth_drive(car, duration_s=200.0, seed=1, v0_mps=38.0, neutral=True,
                    grade_deg=lambda s: 0.0, dt_s=0.002)  # fmt: skip
    s = series_from_samples(d.samples)
    runs = split_runs(s, (s.gear == 0) & (s.speed_mps > 3.0), min_duration_s=20.0)
    fit = fit_coastdown(runs, VEHICLE.mass_kg)
    assert fit.held_at_zero == ("B",)
    assert fit.b_n_per_mps == 0.0 and fit.stderr[1] == 0.0
    assert fit.a_n > 0.0 and fit.c_n_per_mps2 > 0.0
    assert "B held at 0" in fit.format()


def test_coastdown_needs_data() -> None:
    with pytest.raises(ValueError, match="coastdown"):
        fit_coastdown([], 1950.0)


def test_brake_coefficient_recovered() -> None:
    def pressure(t: float) -> float:  # steps of 4, 8, 12 and 16 bar, released in between
        k = int(t // 4.0)
        return 0.0 if k % 2 == 0 else 4.0 * (1 + (k // 2) % 4)

    d = synth_drive(
        VEHICLE,
        duration_s=40.0,
        seed=3,
        v0_mps=36.0,
        neutral=True,
        brake_bar=pressure,
        grade_deg=lambda s: 0.0,
    )
    s = series_from_samples(d.samples)
    runs = split_runs(s, s.speed_mps > 2.0, min_duration_s=5.0)
    fit = fit_brake(runs, VEHICLE)
    assert fit.kb_n_per_bar == pytest.approx(253.5, rel=0.03)
    assert fit.decel_per_bar_mps2 == pytest.approx(0.13, rel=0.03)
    assert fit.r2 > 0.95
    # with a resistance that is 20 % off, the fit would be biased: the net-of-resistance
    # form matters
    wrong = dataclasses.replace(VEHICLE, coastdown_a_n=207.2 * 1.2)
    assert abs(fit_brake(runs, wrong).kb_n_per_bar - 253.5) > abs(fit.kb_n_per_bar - 253.5)


def test_brake_needs_pressure() -> None:
    d = synth_drive(VEHICLE, duration_s=10.0, seed=4, v0_mps=20.0, neutral=True)
    s = series_from_samples(d.samples)
    with pytest.raises(ValueError, match="brake pressure"):
        fit_brake(split_runs(s, s.speed_mps > 0), VEHICLE)


@pytest.fixture(scope="module")
def eta_data():
    vehicle = with_eta(VEHICLE)
    gear_sets = []
    for seed in (5, 6):
        d = synth_drive(
            vehicle,
            duration_s=240.0,
            seed=seed,
            v0_mps=8.0,
            target=lambda t: 16.0 + 9.0 * math.sin(2 * math.pi * t / 60.0),
            torque_noise_nm=3.0,
            shift_s=0.4,
            dt_s=0.002,
        )
        zero = with_eta(VEHICLE, (0.0,) * 5, 0.0, 0.0)
        window = 0.2
        s = dataclasses.replace(
            SETTINGS, filter=dataclasses.replace(SETTINGS.filter, window_s=window)
        )
        res = front_end_batch(d.samples, zero, s)
        ref = truth_at(d.truth, res.t_s - window / 2, "grade_deg")
        gear_sets.append(eta_residuals(res, ref, window_s=window))
    gear = np.concatenate([g for g, _ in gear_sets])
    resid = np.concatenate([r for _, r in gear_sets])
    return gear, resid


def test_exact_eta_recovers_truth_and_beats_ga(eta_data) -> None:
    gear, resid = eta_data
    exact = fit_eta(gear, resid, previous_eta(VEHICLE))
    seen = [g for g in TRUE if np.sum(gear == g) > 20]
    assert {2, 3, 4, 5, SHIFTING} <= set(seen)
    for g in seen:
        assert exact.eta_mps2[g] == pytest.approx(TRUE[g], abs=0.01), g
    assert exact.ame_mps2 < exact.ame_before_mps2
    ga = fit_eta_ga(gear, resid, previous_eta(VEHICLE), seed=1)
    assert exact.ame_mps2 < ga.ame_mps2  # the median is the exact minimiser
    assert ga.ame_mps2 < ga.ame_before_mps2  # the GA does get somewhere
    assert all(0.0 <= e <= 0.6 for e in ga.eta_mps2.values())
    assert "gear 3" in exact.format() and "shifting" in exact.format()
    assert "genetic" in ga.format()
    again = fit_eta_ga(gear, resid, previous_eta(VEHICLE), seed=1)
    assert again.eta_mps2 == ga.eta_mps2  # seeded


def test_vehicle_yaml_round_trips_and_replaces_section() -> None:
    v = update_vehicle(
        VEHICLE,
        eta=fit_eta(np.array([1, 1, 2]), np.array([0.1, 0.2, 0.05]), previous_eta(VEHICLE)),
    )
    text = replace_vehicle_section(CONFIG.read_text(), v, note="calibrated in a test")
    root = parse_yaml(text, "out.yaml")
    back = parse_vehicle(root.section("vehicle"))
    assert back.eta_mps2[0] == pytest.approx(0.15) and back.eta_mps2[1] == pytest.approx(0.05)
    assert back.mass_kg == VEHICLE.mass_kg and back.gear_ratios == VEHICLE.gear_ratios
    assert back.converter == VEHICLE.converter
    # the other sections are untouched
    assert text.split("\nestimator:", 1)[1] == CONFIG.read_text().split("\nestimator:", 1)[1]
    assert "calibrated in a test" in text
    alone = parse_yaml(vehicle_yaml(v), "v.yaml").section("vehicle")
    assert parse_vehicle(alone) == dataclasses.replace(
        back, rolling_resistance_f=back.rolling_resistance_f
    )


def test_update_vehicle_derives_f_and_cw_from_coastdown(coastdowns) -> None:
    s = coastdowns[0]
    fit = fit_coastdown(split_runs(s, s.speed_mps > 3.0, min_duration_s=20.0), 1950.0)
    v = update_vehicle(VEHICLE, coastdown=fit)
    assert v.coastdown_a_n == fit.a_n
    assert v.rolling_resistance_f == pytest.approx(fit.a_n / (1950.0 * 9.80665))
    assert v.drag_coefficient_cw == pytest.approx(2 * fit.c_n_per_mps2 / (1.202 * 2.2))


# -- gradientd calibrate -----------------------------------------------------------


def _write_samples(path: Path, samples) -> None:
    with path.open("w") as fh:
        fh.write("t_s,signal,value\n")
        for s in samples:
            fh.write(f"{s.t_s!r},{s.signal.value},{s.value!r}\n")


def _cli(*argv: str) -> int:
    from gradientd.commands.cli import main

    return main(list(argv))


def test_cli_fits_and_writes_config(tmp_path, capsys) -> None:
    truth_vehicle = dataclasses.replace(
        VEHICLE,
        coastdown_a_n=180.0,
        coastdown_b_n_per_mps=3.0,
        coastdown_c_n_per_mps2=0.55,
        brake_coefficient_n_per_bar=240.0,
        eta_mps2=TRUE_ETA,
        eta_shifting_mps2=TRUE_ETA_SHIFTING,
    )
    cd = synth_drive(
        truth_vehicle,
        duration_s=100.0,
        seed=7,
        v0_mps=33.0,
        neutral=True,
        dt_s=0.002,
        grade_deg=lambda s: 0.0,
    )
    br = synth_drive(
        truth_vehicle,
        duration_s=30.0,
        seed=8,
        v0_mps=30.0,
        neutral=True,
        dt_s=0.002,
        brake_bar=lambda t: 0.0 if int(t // 3) % 2 == 0 else 10.0,
        grade_deg=lambda s: 0.0,
    )
    dr = synth_drive(
        truth_vehicle,
        duration_s=90.0,
        seed=9,
        v0_mps=10.0,
        dt_s=0.002,
        target=lambda t: 17.0 + 8.0 * math.sin(2 * math.pi * t / 50.0),
        turbine=True,
    )
    for name, d in (("cd", cd), ("br", br), ("dr", dr)):
        _write_samples(tmp_path / f"{name}.csv", d.samples)
    ref = tmp_path / "ref.csv"
    with ref.open("w") as fh:
        fh.write("t_s,grade_deg\n")
        for t, g in zip(dr.truth.t_s[::10], dr.truth.grade_deg[::10], strict=True):
            fh.write(f"{t},{g}\n")
    out = tmp_path / "car.yaml"
    code = _cli(
        "calibrate", "--config", str(CONFIG),
        "--coastdown", str(tmp_path / "cd.csv"),
        "--braking", str(tmp_path / "br.csv"),
        "--drive", str(tmp_path / "dr.csv"), "--reference", str(ref),
        "--eta-method", "both", "--out", str(out),
    )  # fmt: skip
    captured = capsys.readouterr()
    text = captured.out
    assert code == 0, captured.err
    assert "coastdown: A =" in text and "kb =" in text and "exact AME" in text
    v = parse_vehicle(parse_yaml(out.read_text(), out).section("vehicle"))
    assert v.coastdown_a_n == pytest.approx(180.0, rel=0.02)
    assert v.coastdown_b_n_per_mps == pytest.approx(3.0, rel=0.02)
    assert v.coastdown_c_n_per_mps2 == pytest.approx(0.55, rel=0.02)
    assert v.brake_coefficient_n_per_bar == pytest.approx(240.0, rel=0.03)
    for g in (3, 4, 5):
        assert v.eta_mps2[g - 1] == pytest.approx(TRUE_ETA[g - 1], abs=0.01)
    assert "calibrated with gradientd calibrate" in out.read_text()


def test_cli_errors(tmp_path, capsys) -> None:
    assert _cli("calibrate", "--config", str(CONFIG)) == 64
    assert _cli("calibrate", "--config", str(CONFIG), "--coastdown", str(tmp_path / "x")) == 66
    empty = tmp_path / "e.csv"
    empty.write_text("t_s,signal,value\n")
    assert _cli("calibrate", "--config", str(CONFIG), "--coastdown", str(empty)) == 65
    err = capsys.readouterr().err
    assert "no coastdown run" in err and "no such file" in err


def test_cli_help_explains_every_flag(capsys) -> None:
    with pytest.raises(SystemExit):
        _cli("calibrate", "--help")
    text = capsys.readouterr().out
    flags = "--coastdown --braking --level --drive --reference --eta-method --ga-seed "
    for flag in (flags + "--window-s --min-speed --out --json").split():
        assert flag in text


def test_cli_eta_against_the_inclinometer_benchmark(tmp_path, capsys) -> None:
    truth_vehicle = with_eta(VEHICLE)
    common = dict(dt_s=0.002, inclinometer=True, turbine=True, vibration_deg=0.5)
    level = synth_drive(
        truth_vehicle,
        duration_s=60.0,
        seed=12,
        v0_mps=15.0,
        grade_deg=lambda s: 0.0,
        target=lambda t: 17.0 + 5.0 * math.sin(2 * math.pi * t / 15.0),
        **common,
    )
    hills = synth_drive(
        truth_vehicle, duration_s=90.0, seed=13, v0_mps=15.0,
        target=lambda t: 18.0 + 6.0 * math.sin(2 * math.pi * t / 45.0), **common,
    )  # fmt: skip
    _write_samples(tmp_path / "level.csv", level.samples)
    _write_samples(tmp_path / "hills.csv", hills.samples)
    code = _cli(
        "calibrate", "--config", str(CONFIG), "--level", str(tmp_path / "level.csv"),
        "--drive", str(tmp_path / "hills.csv"), "--json",
    )  # fmt: skip
    captured = capsys.readouterr()
    assert code == 0, captured.err
    report = json.loads(captured.out[: captured.out.index("\nvehicle:")])
    # the synthetic inclinometer pitches 0.3 deg per m/s^2: gain 1 + g * 0.3 deg
    assert report["benchmark"]["gain"] == pytest.approx(1.0513, abs=0.02)
    eta = report["eta_exact"]["eta_mps2"]
    per_gear = report["eta_exact"]["per_gear"]
    checked = [g for g in (3, 4, 5) if per_gear.get(str(g), {}).get("samples", 0) > 200]
    assert len(checked) >= 2
    for g in checked:  # the benchmark's own noise: 0.02 rather than the truth's 0.01
        assert eta[str(g)] == pytest.approx(TRUE_ETA[g - 1], abs=0.02), g


def test_replace_vehicle_section_keeps_other_modules_subsections() -> None:
    extra = (
        "  driveline:  # written by another module\n"
        "    engine_inertia_kgm2: 0.28\n"
        "    efficiency: {1: 0.95, 2: 0.91}\n"
    )
    text = CONFIG.read_text().replace("\nestimator:", extra + "\nestimator:", 1)
    out = replace_vehicle_section(text, VEHICLE, note="n")
    assert extra in out
    assert out.count("driveline:") == 1 and out.count("eta_mps2:") == 1
