"""The scenario registry: every scenario runs, and the knobs of issue #6 do what they say."""

import numpy as np
import pytest

from gradientd.sim import CALIBRATION, EVALUATION, SCENARIOS, Variant, build_drive


def test_registry_has_the_papers_drives_and_calibration_drives():
    for name in ("urban", "motorway", "a_road", "country", "hilly_urban", "dual_carriageway_acc"):
        assert name in EVALUATION
    assert {"cal_coastdown", "cal_braking"} <= set(CALIBRATION)
    assert sum(1 for s in SCENARIOS.values() if s.kind == "calibration") >= 5
    for v in ("heavy_300kg", "headwind_10mps", "torque_plus5", "torque_minus5",
              "rolling_plus30", "mass_change"):  # fmt: skip
        assert SCENARIOS[v].kind == "robustness"
    with pytest.raises(KeyError):
        build_drive("no_such_scenario")


@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_every_scenario_runs_briefly(name):
    d = build_drive(name, seed=2, duration_s=8.0)
    assert d.name == name and 7.9 < d.duration_s <= 8.0
    assert {"ENGINE_DATA", "WHEEL_SPEEDS", "TRANSMISSION_DATA", "BRAKE_DATA"} <= set(d.messages)
    assert np.all(np.isfinite(d.truth.speed_mps))


def test_heavier_car_and_torque_bias():
    base = build_drive("a_road", 1, 30.0)
    heavy = build_drive("a_road", 1, 30.0, Variant(mass_offset_kg=300.0))
    assert heavy.truth.mass_kg[0] == base.truth.mass_kg[0] + 300.0
    biased = build_drive("a_road", 1, 30.0, Variant(torque_bias=0.05))

    def gain(d):
        eng = d.messages["ENGINE_DATA"]
        # the ECU's view of its own torque (before accessories), at the value time
        ecu_side = np.interp(eng.t_s - 0.004, d.truth.t_s, d.truth.extra["ecu_side_torque_nm"])
        big = ecu_side > 80
        assert big.sum() > 100
        return np.median(eng.signals["EngineTorque"][big] / ecu_side[big])

    assert 1.0 < gain(base) < 1.06  # a healthy ECU reads a few per cent high
    assert gain(biased) / gain(base) == pytest.approx(1.05, abs=0.01)


def test_headwind_and_rolling_resistance():
    calm = build_drive("motorway", 1, 20.0)
    windy = build_drive("motorway", 1, 20.0, Variant(headwind_mps=10.0))
    assert np.mean(windy.truth.wind_mps) - np.mean(calm.truth.wind_mps) == pytest.approx(10.0)
    wet = build_drive("cal_coastdown", 1, 100.0, Variant(rolling_factor=1.3))
    dry = build_drive("cal_coastdown", 1, 100.0)
    # same driver script; the wet road needs more pedal to reach the same speed
    assert np.mean(wet.truth.extra["pedal"]) > np.mean(dry.truth.extra["pedal"])


def test_mass_change_happens_at_a_stop():
    d = build_drive("mass_change", 0, 400.0)
    m, v = d.truth.mass_kg, d.truth.speed_mps
    steps = np.flatnonzero(np.diff(m) != 0)
    assert steps.size == 1
    assert m[-1] - m[0] == pytest.approx(300.0)
    assert abs(v[steps[0]]) < 0.05
    assert 0.2 * d.duration_s < d.truth.t_s[steps[0]] < 0.8 * d.duration_s


@pytest.fixture(scope="module")
def a_road():
    return build_drive("a_road", 0)


def test_a_road_matches_the_papers_description(a_road):
    tr = a_road.truth
    assert tr.grade_deg.min() < -1.8 and tr.grade_deg.max() > 3.8
    fast = tr.speed_mps[tr.speed_mps > 1]
    assert np.percentile(fast, 95) > 19.0 and np.percentile(fast, 20) < 12.0
    assert tr.accel_mps2.min() < -3.5  # a sharp stop
    shifts = np.sum(np.diff((tr.gear == 7).astype(int)) == 1)
    assert shifts >= 8


def test_dual_carriageway_on_acc_is_fifth_gear_without_brakes():
    tr = build_drive("dual_carriageway_acc", 0, 150.0).truth
    cruise = tr.t_s > 0
    assert np.mean(tr.gear[cruise] == 5) > 0.98  # the paper: the entire run in 5th
    assert tr.brake_force_n[cruise].max() == 0.0


def test_variants_drive_the_same_road_as_their_base_scenario():
    base = build_drive("a_road", 2, 20.0)
    windy = build_drive("headwind_10mps", 2, 20.0)
    s = np.linspace(10.0, 150.0, 50)  # the same road: same gradient at the same place
    g_base = np.interp(s, base.truth.distance_m, base.truth.grade_deg)
    g_windy = np.interp(s, windy.truth.distance_m, windy.truth.grade_deg)
    assert np.max(np.abs(g_base - g_windy)) < 1e-3
    assert windy.params["headwind_mps"] == 10.0
