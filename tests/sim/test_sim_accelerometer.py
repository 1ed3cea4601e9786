"""The ESC accelerometer: specific force with pitch, mounting, vibration, at its DBC rate."""

import dataclasses
import math

import numpy as np
import pytest

from gradientd.sim import SCENARIOS, build_drive
from gradientd.sim.accelerometer import specific_force

G = 9.80665


def _at(msg, tr, key, latency=0.006):
    """A truth array at the value times of a message's frames."""
    return np.interp(msg.t_s - latency, tr.t_s, key)


@pytest.fixture(scope="module")
def hills():
    return build_drive("hill_starts", 0, 200.0)


def test_it_reads_dv_dt_plus_g_sin_theta_plus_pitch_and_mounting(hills):
    esc, tr = hills.messages["ESC_DATA"], hills.truth
    f = esc.signals["LongitudinalAccel"]
    kinematic = _at(esc, tr, tr.accel_mps2) + G * np.sin(np.radians(_at(esc, tr, tr.grade_deg)))
    pitch = np.radians(_at(esc, tr, tr.extra["pitch_deg"]))
    err = f - kinematic
    # the error is the body pitch (about g per rad) plus the mounting and the bias
    slope, offset = np.polyfit(G * pitch, err, 1)
    assert 0.8 < slope < 1.2
    spec = SCENARIOS["hill_starts"].sensors
    expected = G * math.sin(math.radians(spec.accel_mount_deg)) + spec.accel_bias_mps2
    assert offset == pytest.approx(expected, abs=0.02)
    # what is left is vibration and noise: a few hundredths of a g
    resid = err - (slope * G * pitch + offset)
    assert 0.01 < resid.std() < 0.12


def test_standing_on_a_slope_it_gives_the_gradient(hills):
    esc, tr = hills.messages["ESC_DATA"], hills.truth
    v = _at(esc, tr, tr.speed_mps)
    rest = (v == 0.0) & (np.abs(_at(esc, tr, tr.accel_mps2)) < 1e-9)
    assert rest.sum() > 1000
    grade = _at(esc, tr, tr.grade_deg)[rest]
    assert np.abs(grade).max() > 5.0  # it stood on steep slopes
    seen = np.degrees(np.arcsin(esc.signals["LongitudinalAccel"][rest] / G))
    spec = SCENARIOS["hill_starts"].sensors
    offset = spec.accel_mount_deg + math.degrees(spec.accel_bias_mps2 / G)
    err = seen - offset - grade
    assert abs(np.median(err)) < 0.15
    assert np.percentile(np.abs(err), 90) < 0.5  # pitch settling after the stop, noise


def test_quantised_valid_and_at_its_rate(hills):
    esc = hills.messages["ESC_DATA"]
    f = esc.signals["LongitudinalAccel"]
    assert np.allclose(np.round(f / 0.01) * 0.01, f)
    assert np.all(esc.signals["LongAccelValid"] == 1.0)
    dt = np.diff(esc.t_s)
    assert abs(np.median(dt) - 0.020) < 0.001 and dt.std() > 1e-5
    assert len(esc) == pytest.approx(200.0 / 0.020, rel=0.01)


def test_vibration_grows_with_speed():
    d = build_drive("a_road", 1, 120.0)
    esc, tr = d.messages["ESC_DATA"], d.truth
    f = esc.signals["LongitudinalAccel"]
    v = _at(esc, tr, tr.speed_mps)
    hf = f - np.convolve(f, np.ones(15) / 15, mode="same")  # above about 3 Hz
    fast, slow = v > 18.0, (v > 0) & (v < 11.0)
    assert fast.sum() > 200 and slow.sum() > 200
    assert hf[fast].std() > 1.3 * hf[slow].std()


@pytest.mark.slow
def test_dropouts_and_invalid_windows_where_the_scenario_has_them():
    d = build_drive("a_road_dropouts", 0, 300.0)
    esc = d.messages["ESC_DATA"]
    assert len(esc) < 0.995 * 300.0 / 0.020  # frames lost
    invalid = esc.signals["LongAccelValid"] == 0.0
    assert 0 < invalid.sum() < 0.1 * len(esc)
    assert np.all(esc.signals["LongitudinalAccel"][invalid] == 0.0)  # substitute value
    clean = build_drive("a_road", 0, 300.0).messages["ESC_DATA"]
    assert np.all(clean.signals["LongAccelValid"] == 1.0) and len(clean) > len(esc)


def test_every_drive_carries_it_and_each_car_has_its_own_mounting():
    offsets = {}
    for car in ("xkr", "golf_dsg"):
        d = build_drive("heavy_300kg", 2, 60.0, car=car)
        esc, tr = d.messages["ESC_DATA"], d.truth
        kin = _at(esc, tr, tr.extra["specific_force_mps2"])
        offsets[car] = float(np.median(esc.signals["LongitudinalAccel"] - kin))
    # xkr 0.35 deg + 0.02 m/s^2, golf 0.45 deg + 0.04 m/s^2
    assert offsets["golf_dsg"] - offsets["xkr"] == pytest.approx(
        G * (math.sin(math.radians(0.45)) - math.sin(math.radians(0.35))) + 0.02, abs=0.012
    )
    for name in ("headwind_10mps", "torque_plus5", "mass_change"):
        assert "ESC_DATA" in build_drive(name, 0, 5.0).messages


def test_switching_it_off_leaves_every_other_message_as_it_was():
    on = build_drive("urban", 4, 30.0)
    sens = dataclasses.replace(SCENARIOS["urban"].sensors, accelerometer=False)
    off = build_drive("urban", 4, 30.0, sensors=sens)
    assert "ESC_DATA" not in off.messages
    for name, trace in off.messages.items():
        assert np.array_equal(trace.t_s, on.messages[name].t_s), name
        for sig, values in trace.signals.items():
            assert np.array_equal(values, on.messages[name].signals[sig]), (name, sig)


def test_true_specific_force_is_the_kinematic_relation_on_a_level_road():
    d = build_drive("cal_level_mixed", 0, 60.0)
    a = d.truth
    sf = a.extra["specific_force_mps2"]
    pitch = np.radians(a.extra["pitch_deg"])
    expect = a.accel_mps2 * np.cos(pitch) + G * np.sin(np.radians(a.grade_deg) + pitch)
    assert np.max(np.abs(sf - expect)) < 0.02  # the vertical-curve term only
    arrays = {
        "a_mps2": a.accel_mps2, "v_mps": a.speed_mps, "grade_rad": np.radians(a.grade_deg),
        "pitch_deg": a.extra["pitch_deg"],
    }  # fmt: skip
    assert np.allclose(specific_force(arrays, 0.01), sf, atol=0.02)
