"""Issue #27's scenarios: a loaded car that pitches the body, a rough road, kickdowns."""

import math

import numpy as np
import pytest

from gradientd.sim import SCENARIOS, build_drive
from gradientd.sim.road import GRID_M, ISO_8608_G0, roughness_profile
from gradientd.sim.types import G


@pytest.fixture(scope="module")
def country():
    return build_drive("country", 1, 120.0)


def _accel_minus_ideal(d):
    """The accelerometer less the true specific force without pitch (m/s^2, smoothed)."""
    esc = d.messages["ESC_DATA"]
    t = esc.t_s
    return t, esc.signals["LongitudinalAccel"] - np.interp(
        t, d.truth.t_s, d.truth.accel_mps2 + G * np.sin(np.radians(d.truth.grade_deg))
    )


@pytest.mark.slow  # a whole drive
def test_the_load_pitches_the_body_and_moves_the_accelerometers_offset(country):
    """+300 kg and +0.25 deg of static pitch on the same road, driver and sensors: the
    mass, the recorded pitch and the accelerometer's reading all move by what they say."""
    loaded = build_drive("loaded_300kg", 1, 120.0)
    assert SCENARIOS["loaded_300kg"].kind == "robustness"
    assert loaded.truth.mass_kg[0] == country.truth.mass_kg[0] + 300.0
    assert loaded.params["load_pitch_deg"] == 0.25
    s = np.linspace(20.0, 200.0, 40)  # the same road
    g0 = np.interp(s, country.truth.distance_m, country.truth.grade_deg)
    g1 = np.interp(s, loaded.truth.distance_m, loaded.truth.grade_deg)
    assert np.max(np.abs(g0 - g1)) < 1e-3
    standing = np.abs(loaded.truth.speed_mps) < 1e-6
    assert standing.any()
    p = loaded.truth.extra["pitch_deg"][standing]
    assert np.median(p) == pytest.approx(0.25, abs=0.01)  # at rest: the load's pitch alone
    _, d0 = _accel_minus_ideal(country)
    _, d1 = _accel_minus_ideal(loaded)
    shift = float(np.mean(d1) - np.mean(d0))
    assert shift == pytest.approx(G * math.sin(math.radians(0.25)), abs=0.006)  # 0.043


def test_roughness_profile_has_the_iso_8608_spectrum():
    """A class C section: the displacement's spectrum G_d(n) ~ G_d(n0) (n0 / n)^2 between
    the corner (10 m) and the grid's Nyquist (2 m^-1), zero outside sections."""
    rng = np.random.default_rng(3)
    g0 = ISO_8608_G0["C"]
    z, sev = roughness_profile(rng, 20000.0, [(1000.0, 18000.0, g0)])
    assert np.all(z[: int(990 / GRID_M)] == 0.0) and np.all(sev[: int(990 / GRID_M)] == 0.0)
    assert np.max(sev) == pytest.approx(1.0)
    seg = z[int(2000 / GRID_M) : int(18000 / GRID_M)]
    n_f = np.fft.rfftfreq(seg.size, GRID_M)
    psd = 2.0 * GRID_M / seg.size * np.abs(np.fft.rfft(seg * np.hanning(seg.size))) ** 2 / 0.375
    band = (n_f > 0.3) & (n_f < 1.0)
    fit = np.median(psd[band] * (n_f[band] / 0.1) ** 2)
    assert fit == pytest.approx(g0, rel=0.35)


@pytest.mark.slow  # a whole drive
def test_a_rough_road_pitches_the_body_and_shakes_wheels_and_accelerometer(country):
    """Same road, driver and sensors as the country drive, with broken stretches: there
    the body pitches (tenths of a degree), the wheel speeds ripple and the accelerometer
    shakes harder; elsewhere every message is as it was, and the truth's gradient is the
    road's own (the unevenness is not gradient)."""
    rough = build_drive("rough_road", 1, 120.0)
    assert SCENARIOS["rough_road"].kind == "robustness"
    np.testing.assert_array_equal(rough.truth.grade_deg, country.truth.grade_deg)
    np.testing.assert_array_equal(rough.truth.speed_mps, country.truth.speed_mps)
    dp = rough.truth.extra["pitch_deg"] - country.truth.extra["pitch_deg"]
    on = np.abs(dp) > 1e-9
    assert 0.1 < on.mean() < 0.7  # the broken stretches only
    assert 0.05 < np.std(dp[on]) < 0.6
    w0 = country.messages["WHEEL_SPEEDS"].signals["WheelSpeedRL"]
    w1 = rough.messages["WHEEL_SPEEDS"].signals["WheelSpeedRL"]
    np.testing.assert_array_equal(
        country.messages["WHEEL_SPEEDS"].t_s, rough.messages["WHEEL_SPEEDS"].t_s
    )
    assert 0.0 < np.mean(w0 != w1) < 0.9
    assert np.std(w1 - w0) > 0.02  # km/h of ripple
    t, a0 = _accel_minus_ideal(country)
    _, a1 = _accel_minus_ideal(rough)
    t_on = np.interp(t, rough.truth.t_s, on.astype(float)) > 0.5
    assert np.std(a1[t_on]) > 1.5 * np.std(a0[t_on])
    for name in ("ENGINE_DATA", "TRANSMISSION_DATA", "BRAKE_DATA"):
        for sig, x in country.messages[name].signals.items():
            np.testing.assert_array_equal(x, rough.messages[name].signals[sig])


@pytest.mark.slow  # a whole drive
def test_kickdowns_drop_gears_at_full_throttle_with_the_lockup_open():
    d = build_drive("kickdown", 0, 150.0)
    x = d.truth.extra
    g, ped, lu = x["gear_code"], x["pedal"], x["lockup"]
    fwd = np.where(g > 0, g, np.nan)
    idx = np.maximum.accumulate(np.where(np.isfinite(fwd), np.arange(fwd.size), 0))
    held = fwd[idx]
    down = np.flatnonzero(np.diff(held) < 0)
    kicks = [i for i in down if ped[max(0, i - 100) : i + 1].max() >= 0.9]
    assert len(kicks) >= 4
    for i in kicks:
        assert d.truth.speed_mps[i] > 20.0
        assert lu[i] == 0  # the converter unlocked, slipping
    before = [held[i] for i in kicks]
    assert max(before) == 5
