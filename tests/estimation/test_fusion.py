"""Tests for gradientd.estimation.fusion: the force balance fused with the ESC accelerometer."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from accel_synth import accel_samples, merged, wheel_threshold
from est_synth import SynthDrive, synth_drive, truth_at
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_paper import EXAMPLES, sample_sequences
from test_robust import ROBUST, VEHICLE, gentle_road, step_target, stream

from gradientd.estimation import estimate_batch, make_estimator
from gradientd.estimation.fusion import (
    FORCE_BALANCE,
    FUSED,
    KINEMATIC,
    FusionMethod,
    FusionOptions,
    parse_fusion,
)
from gradientd.model.driveline import MIN_SPEED_FOR_POWER_LOSS_MPS
from gradientd.model.params import parse_estimator
from gradientd.model.vehicle import gear_ratio_table
from gradientd.samples import Sample, Signal, Status
from gradientd.validate import ConfigError, parse_yaml

OFFSET = 0.06  # the synthetic accelerometer's offset (mounting angle + bias), m/s^2
DELAY = 0.03  # and its delay behind the wheel speeds, s
# calibrated as `gradientd calibrate` or the kept state would give them
FUSION = dataclasses.replace(
    ROBUST,
    method="fusion",
    options=FusionOptions(
        accel_offset_mps2=OFFSET, accel_offset_std_mps2=0.01, accel_delay_s=DELAY,
        accel_delay_std_s=0.01,
    ),
)  # fmt: skip
# the real car: 300 kg heavier and 250 N more resistance (wind, a wet road) than configured
LOADED = dataclasses.replace(
    VEHICLE, mass_kg=VEHICLE.mass_kg + 300.0, coastdown_a_n=VEHICLE.coastdown_a_n + 250.0
)


def errors(est, truth):
    t = np.array([e.t_s for e in est])
    g = np.array([e.grade_deg for e in est])
    valid = np.array([e.valid for e in est])
    return t, g - truth_at(truth, t, "grade_deg"), valid


@pytest.fixture(scope="module")
def loaded_drive():
    return synth_drive(
        LOADED, duration_s=240.0, seed=5, target=step_target, grade_deg=gentle_road,
        torque_noise_nm=1.0,
    )  # fmt: skip


@pytest.fixture(scope="module")
def loaded_accel(loaded_drive):
    return accel_samples(loaded_drive, seed=5, offset_mps2=OFFSET, delay_s=DELAY)


@pytest.mark.slow
def test_accelerometer_makes_load_and_resistance_observable(loaded_drive, loaded_accel) -> None:
    """Heavier car and more resistance than configured: the force balance alone reads
    them as gradient (robust: ~0.7 deg); with the accelerometer the gradient is right
    and the mass is learned."""
    fused, _ = stream(merged(loaded_drive.samples, loaded_accel), FUSION)
    _, err, valid = errors(fused, loaded_drive.truth)
    assert np.mean(np.abs(err[valid])) < 0.1
    assert abs(fused[-1].mass_kg / LOADED.mass_kg - 1.0) < 0.03
    robust, _ = stream(loaded_drive.samples, ROBUST)
    _, err_r, valid_r = errors(robust, loaded_drive.truth)
    assert np.mean(np.abs(err_r[valid_r])) > 0.4  # what the accelerometer fixes


def test_without_accelerometer_it_is_the_robust_method(loaded_drive) -> None:
    """No accelerometer at all: the fusion method's estimates are the robust method's."""
    fused, _ = stream(loaded_drive.samples, FUSION)
    robust, _ = stream(loaded_drive.samples, ROBUST)
    assert len(fused) == len(robust)
    for f, r in zip(fused, robust, strict=True):
        assert (f.grade_deg, f.valid, f.status, f.mass_kg) == (
            r.grade_deg,
            r.valid,
            r.status,
            r.mass_kg,
        )
        assert f.source == FORCE_BALANCE


@pytest.mark.slow
def test_sources_and_fallback_when_the_accelerometer_stops(loaded_drive) -> None:
    """It stops sending at 150 s: within its staleness the estimate says FORCE_BALANCE,
    stays valid where the force balance is (with the mass learned meanwhile)."""
    acc = accel_samples(loaded_drive, seed=5, offset_mps2=OFFSET, delay_s=DELAY, until_s=150.0)
    est, _ = stream(merged(loaded_drive.samples, acc), FUSION)
    stale = FUSION.staleness(Signal.LONGITUDINAL_ACCEL)
    before = [e for e in est if 60.0 < e.t_s < 150.0 and e.valid]
    after = [e for e in est if e.t_s > 150.0 + stale + 0.05]
    assert {e.source for e in before} <= {FUSED, KINEMATIC}
    assert FUSED in {e.source for e in before}
    assert all(e.source == FORCE_BALANCE for e in after)
    assert np.mean([e.valid for e in after]) > 0.85
    # the mass learned with the accelerometer carries the force balance on
    _, err, valid = errors(after, loaded_drive.truth)
    assert np.mean(np.abs(err[valid])) < 0.4
    assert abs(after[-1].mass_kg / LOADED.mass_kg - 1.0) < 0.05


def test_invalid_accelerometer_samples_fall_back(loaded_drive, loaded_accel) -> None:
    """LongAccelValid = 0 arrives as NaN samples (the codec's "input invalid"): the
    estimate falls back to the force balance, and fuses again once valid samples return."""
    acc = [Sample(s.t_s, s.signal, math.nan) if 100.0 <= s.t_s < 110.0 else s for s in loaded_accel]
    est, _ = stream(merged(loaded_drive.samples, acc), FUSION)
    stale = FUSION.staleness(Signal.LONGITUDINAL_ACCEL)
    during = [e for e in est if 100.0 + stale + 0.05 < e.t_s < 110.0]
    assert during and all(e.source == FORCE_BALANCE for e in during)
    assert any(e.source == FUSED for e in est if 112.0 < e.t_s < 120.0)


def stop_on_slope(t: float) -> float:
    """Drive, brake (about 1.5 m/s^2) to a halt on the slope, stand, drive off again."""
    if t < 30.0 or t > 60.0:
        return 10.0
    return max(-1.0, 10.0 - 1.5 * (t - 30.0))  # below 0: held by the brakes


def slope(s_m: float) -> float:
    return 4.0 if s_m > 150.0 else 0.5


@pytest.fixture(scope="module")
def hill_hold():
    d = synth_drive(VEHICLE, duration_s=90.0, seed=3, v0_mps=10.0, target=stop_on_slope,
                    grade_deg=slope)  # fmt: skip
    samples = merged(
        wheel_threshold(d.samples), accel_samples(d, seed=3, offset_mps2=OFFSET, delay_s=DELAY)
    )
    return d, samples


def test_grade_at_standstill_and_low_speed(hill_hold) -> None:
    """Standing on a 4 deg slope (the paper's method has nothing below 8 m/s): valid,
    VALID, kinematic, within 0.3 deg; and through the start (wheel speeds read 0 below
    1.2 km/h) no valid estimate is off by a degree."""
    d, samples = hill_hold
    est, _ = stream(samples, FUSION)
    t, err, valid = errors(est, d.truth)
    v = truth_at(d.truth, t, "speed_mps")
    rest = (v == 0.0) & (t > 35.0)
    assert rest.sum() > 500
    assert valid[rest].mean() > 0.9
    assert np.mean(np.abs(err[rest & valid])) < 0.3
    assert all(est[i].status == Status.VALID and est[i].source == KINEMATIC
               for i in np.flatnonzero(rest & valid))  # fmt: skip
    slow = valid & (v < 8.0)
    assert np.max(np.abs(err[slow])) < 1.0
    # without the accelerometer nothing is valid there
    no_acc, _ = stream([s for s in samples if s.signal is not Signal.LONGITUDINAL_ACCEL], FUSION)
    assert not any(e.valid for e in no_acc if e.speed_mps < 8.0)


def test_standstill_needs_the_rest_checks(hill_hold) -> None:
    """The start moves the car while the wheel sensors still read 0: without the steady-
    reading check and the settle time the start reads as a gradient of several degrees."""
    d, samples = hill_hold
    lax = dataclasses.replace(
        FUSION, options=dataclasses.replace(FUSION.options, rest_settle_s=0.0,
                                            rest_tolerance_mps2=2.0),
    )  # fmt: skip
    est, _ = stream(samples, lax)
    t, err, valid = errors(est, d.truth)
    assert np.max(np.abs(err[valid & (truth_at(d.truth, t, "speed_mps") < 8.0)])) > 1.0


def test_reported_sigma_is_honest(loaded_drive, loaded_accel) -> None:
    """Share of errors within the one-sigma the estimate reports: neither a fig leaf
    nor a boast (0.68 for Gaussian errors)."""
    est, _ = stream(merged(loaded_drive.samples, loaded_accel), FUSION)
    _, err, valid = errors(est, loaded_drive.truth)
    sd = np.array([e.grade_std_deg for e in est])[valid]
    assert np.all(sd > 0.0)
    share = np.mean(np.abs(err[valid]) <= sd)
    assert 0.5 < share < 0.995
    assert np.mean(np.abs(err[valid]) <= 2 * sd) > 0.9


def test_batch_twin_equals_streaming(loaded_drive, loaded_accel) -> None:
    samples = merged(loaded_drive.samples[:60000], loaded_accel[:6000])
    est, _ = stream(samples, FUSION)
    batch = estimate_batch(samples, VEHICLE, FUSION)
    assert len(batch) == len(est)
    np.testing.assert_allclose(batch.grade_deg, [e.grade_deg for e in est], atol=1e-9)
    np.testing.assert_array_equal(batch.valid, [e.valid for e in est])
    np.testing.assert_array_equal(batch.source, [e.source for e in est])


def _with_accel(samples: list[Sample], draw_values) -> list[Sample]:
    out = []
    for s in samples:
        out.append(s)
        if s.signal is Signal.VEHICLE_SPEED:
            out.append(Sample(s.t_s, Signal.LONGITUDINAL_ACCEL, draw_values.pop()))
    return out


@pytest.mark.slow
@settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(sample_sequences(), st.lists(
    st.floats(-12.0, 12.0) | st.sampled_from([math.nan, math.inf, 0.0, 60.0]),
    min_size=200, max_size=200))  # fmt: skip
def test_property_no_nan_out_and_batch_equals_streaming(samples, values) -> None:
    samples = _with_accel(samples, list(values))
    est, _ = stream(samples, FUSION)
    for e in est:
        assert math.isfinite(e.grade_deg) and math.isfinite(e.grade_std_deg)
        assert e.valid == (e.status == Status.VALID)
        assert e.valid or e.grade_deg == 0.0
        assert e.source in (FORCE_BALANCE, FUSED, KINEMATIC)
    batch = estimate_batch(samples, VEHICLE, FUSION)
    assert len(batch) == len(est)
    np.testing.assert_allclose(batch.grade_deg, [e.grade_deg for e in est], atol=1e-9)
    np.testing.assert_array_equal(batch.valid, [e.valid for e in est])


def test_learned_state_round_trip(loaded_drive, loaded_accel) -> None:
    """What it learned comes back in a fresh method; reset_load drops mass and bias only."""
    _, front = stream(merged(loaded_drive.samples, loaded_accel), FUSION)
    values = front.method.learned()
    assert abs(values["mass_ratio"] * VEHICLE.mass_kg / LOADED.mass_kg - 1.0) < 0.03
    assert abs(values["accel_offset_mps2"] - OFFSET) < 0.02
    fresh = FusionMethod(VEHICLE, FUSION)
    fresh.restore(values)
    again = fresh.learned()
    for key in ("mass_ratio", "accel_offset_mps2", "pitch_deg_per_mps2", "bias_mps2"):
        assert again[key] == pytest.approx(values[key], rel=1e-9, abs=1e-12)
    reset = FusionMethod(VEHICLE, FUSION)
    reset.restore(values, reset_load=True)
    r = reset.learned()
    assert r["mass_ratio"] == 1.0 and r["bias_mps2"] == 0.0
    assert r["accel_offset_mps2"] == pytest.approx(values["accel_offset_mps2"])


def test_options_are_validated() -> None:
    def parse(text: str):
        root = parse_yaml(f"estimator:\n  method: fusion\n  fusion:\n{text}", "x.yaml")
        return parse_estimator(root.section("estimator"), VEHICLE)

    assert parse("    accel_offset_mps2: 0.05\n").options.accel_offset_mps2 == 0.05
    assert parse("    fallback: {mass_std_kg: 100}\n").options.fallback.mass_std_kg == 100
    for bad in ("    accel_offset_std_mps2: 0\n", "    pitch_freq_hz: -1\n",
                "    nonsense: 1\n", "    fallback: {nonsense: 1}\n"):  # fmt: skip
        with pytest.raises(ConfigError):
            parse(bad)
    assert isinstance(parse_fusion, object)


def test_make_estimator_by_name() -> None:
    est = make_estimator(VEHICLE, FUSION)
    assert isinstance(est.method, FusionMethod)


@pytest.mark.slow
def test_an_accelerometer_frozen_without_a_flag_is_caught(loaded_drive, loaded_accel) -> None:
    """From 120 s it repeats one value (a hung ESC, nothing flagged): within frozen_s it
    is not used and the force balance carries on; without the checks (this one, and the
    gain check, which sees a frozen reading too: gain 0) it is read as gradient."""
    frozen = next(s.value for s in loaded_accel if s.t_s >= 120.0)
    acc = [Sample(s.t_s, s.signal, frozen) if s.t_s >= 120.0 else s for s in loaded_accel]
    samples = merged(loaded_drive.samples, acc)
    est, _ = stream(samples, FUSION)
    late = [e for e in est if e.t_s > 121.5 and e.valid]
    assert all(e.source == FORCE_BALANCE for e in late)
    _, err, valid = errors(late, loaded_drive.truth)
    assert np.mean(np.abs(err[valid])) < 0.3
    no_checks = dataclasses.replace(FUSION.options, frozen_s=1e6, gain_min_excitation_mps2=100.0)
    est_off, _ = stream(samples, dataclasses.replace(FUSION, options=no_checks))
    _, err_off, valid_off = errors([e for e in est_off if e.t_s > 121.5], loaded_drive.truth)
    assert np.mean(np.abs(err_off[valid_off])) > 0.5


@pytest.mark.slow
def test_an_accelerometer_off_by_a_lot_without_a_flag_is_caught(loaded_drive, loaded_accel):
    """From 120 s it reads 1 m/s^2 high (a fault the sender does not flag): the two
    gradients disagree by far more than their sigmas. Two witnesses do not say which one
    lies: invalid, until the disagreement has stayed the same for disagreement_isolate_s
    while the driving force varied, which only an offset of the accelerometer does; then
    the force balance carries on. No row in between is a wrong VALID."""
    acc = [Sample(s.t_s, s.signal, s.value + 1.0) if s.t_s >= 120.0 else s for s in loaded_accel]
    samples = merged(loaded_drive.samples, acc)
    est, front = stream(samples, FUSION)
    assert front.method.disagreements >= 1
    held = [e for e in est if e.reason == "accel_force_balance"]
    assert held and all(not e.valid for e in held)
    after = [e for e in est if e.t_s >= held[0].t_s]
    _, err, valid = errors(after, loaded_drive.truth)
    assert not np.any(valid & (np.abs(err) > 1.0)), "no wrong VALID once it disagrees"
    isolate_s = FUSION.options.disagreement_isolate_s
    late = [e for e in after if e.valid and e.t_s > 125.0 + isolate_s]
    assert len(late) > 0.5 * sum(e.t_s > 125.0 + isolate_s for e in after)
    assert all(e.source == FORCE_BALANCE for e in late)
    _, err_l, _ = errors(late, loaded_drive.truth)
    assert np.mean(np.abs(err_l)) < 0.3
    off = dataclasses.replace(FUSION, options=dataclasses.replace(
        FUSION.options, max_disagreement_mps2=100.0))  # fmt: skip
    est_off, _ = stream(samples, off)
    _, err_off, valid_off = errors([e for e in est_off if e.t_s > 125.0], loaded_drive.truth)
    assert np.mean(np.abs(err_off[valid_off])) > 1.0


@pytest.mark.slow
def test_a_flipped_torque_against_a_sound_accelerometer_is_never_valid(loaded_drive, loaded_accel):
    """From 120 s the engine torque's sign is flipped: the force balance disagrees with
    an accelerometer that passes its own checks. Before issue #25's change the
    accelerometer was set aside and the force balance, with the flipped torque, was
    published VALID; now neither is believed while they disagree (the disagreement moves
    with the torque: no offset explains it)."""
    torque = Signal.ENGINE_TORQUE
    flipped = [
        Sample(s.t_s, s.signal, -s.value) if s.signal is torque and s.t_s >= 120.0 else s
        for s in loaded_drive.samples
    ]
    est, front = stream(merged(flipped, loaded_accel), FUSION)
    assert front.method.disagreements >= 1
    held = [e for e in est if e.reason == "accel_force_balance"]
    assert held and held[0].t_s < 125.0, "found within seconds of the torque's first pull"
    after = [e for e in est if e.t_s >= held[0].t_s]
    _, err, valid = errors(after, loaded_drive.truth)
    wrong = valid & (np.abs(err) > 1.0)
    assert not wrong.any(), f"{wrong.sum()} wrong VALID of {len(after)} once found"
    assert len(held) > 0.5 * len(after)  # (main at c2b5f57: 3,959 wrong VALID here)


def crests_and_sags(s_m: float) -> float:
    """+4 deg and -4 deg stretches joined by parabolic vertical curves (the gradient
    linear in distance through each: 8 deg over 60 m, ~2 deg/s at 15 m/s)."""
    u = s_m % 400.0
    if u < 140.0:
        return 4.0
    if u < 200.0:
        return 4.0 - 8.0 * (u - 140.0) / 60.0
    if u < 340.0:
        return -4.0
    return -4.0 + 8.0 * (u - 340.0) / 60.0


@pytest.mark.slow
def test_trend_takes_the_lag_out_over_crests_and_sags() -> None:
    """Through a vertical curve the lag-matched window reads the gradient of ~0.3 s ago
    (window / 2 + the sensor's delay): ~0.6 deg behind at 2 deg/s. Carried forward along
    its trend, the error there falls to a fifth; on the even stretches nothing changes."""
    d = synth_drive(VEHICLE, duration_s=150.0, seed=4, v0_mps=15.0, target=lambda t: 15.0,
                    grade_deg=crests_and_sags)  # fmt: skip
    samples = merged(d.samples, accel_samples(d, seed=4, offset_mps2=OFFSET, delay_s=DELAY))
    on = dataclasses.replace(FUSION, options=dataclasses.replace(FUSION.options, trend_window_s=1))
    off = dataclasses.replace(FUSION, options=dataclasses.replace(FUSION.options, trend_window_s=0))
    res = {}
    for label, settings_ in (("trend", on), ("off", off)):
        est, _ = stream(samples, settings_)
        t, err, valid = errors(est, d.truth)
        dist = np.cumsum(d.truth.speed_mps * np.gradient(d.truth.t_s))
        s_m = np.interp(t, d.truth.t_s, dist)  # distance along the road at each estimate
        u = s_m % 400.0
        curve = valid & (t > 40.0) & (((u > 150.0) & (u < 195.0)) | ((u > 350.0) & (u < 395.0)))
        even = valid & (t > 40.0) & (((u > 30.0) & (u < 130.0)) | ((u > 230.0) & (u < 330.0)))
        res[label] = (np.mean(np.abs(err[curve])), np.mean(np.abs(err[even])))
    assert res["off"][0] > 0.4  # the lag's error: rate x lag
    assert res["trend"][0] < 0.3 * res["off"][0]  # measured: 0.09 vs 0.51 deg
    assert res["trend"][1] < res["off"][1] + 0.02


@pytest.mark.slow
def test_lead_deg_is_what_the_trend_added() -> None:
    """Estimate.lead_deg: grade_deg - lead_deg is exactly the output without the trend's
    lead (the filter never sees its own output), so a map can take the lag-matched
    estimate and place it where the car was the filter's lag ago."""
    d = synth_drive(VEHICLE, duration_s=90.0, seed=5, v0_mps=15.0, target=lambda t: 15.0,
                    grade_deg=crests_and_sags)  # fmt: skip
    samples = merged(d.samples, accel_samples(d, seed=5, offset_mps2=OFFSET, delay_s=DELAY))
    with_trend = dataclasses.replace(
        FUSION, options=dataclasses.replace(FUSION.options, trend_window_s=1)
    )
    off = dataclasses.replace(FUSION, options=dataclasses.replace(FUSION.options, trend_window_s=0))
    on, _ = stream(samples, with_trend)
    plain, _ = stream(samples, off)
    assert len(on) == len(plain)
    lead = np.array([e.lead_deg for e in on])
    assert np.all([e.lead_deg == 0.0 for e in plain])
    assert np.count_nonzero(lead) > 0.2 * len(on)  # through every crest and sag
    lagged = np.array([e.grade_deg - e.lead_deg for e in on])
    assert np.array([e.valid for e in on]).tolist() == [e.valid for e in plain]
    np.testing.assert_allclose(lagged, [e.grade_deg for e in plain], rtol=0, atol=1e-9)


def ticks(samples: list[Sample], settings, period_s: float = 0.02):
    """The daemon's output path: every sample pushed, and on each period tick of the
    output grid `current(t)` (gradientd.service.output's cycle timer); yields (latest
    estimate pushed, the frame's estimate at the tick)."""
    est = make_estimator(VEHICLE, settings)
    last = None
    t_next = samples[0].t_s
    for x in samples:
        while x.t_s >= t_next:
            if last is not None:
                yield last, est.current(t_next)
            t_next += period_s
        e = est.push(x)
        if e is not None:
            last = e


@pytest.mark.slow
def test_every_period_tick_says_what_made_the_gradient() -> None:
    """GradientSource and lead_deg on every output frame (issue #27): `current(t)` on the
    period ticks between speed rows keeps the latest estimate's source and lead, through
    FUSED, KINEMATIC (shifts) and FORCE_BALANCE (the accelerometer gone), and says so
    with the lead the trend added over the crests and sags."""
    d = synth_drive(VEHICLE, duration_s=120.0, seed=5, v0_mps=15.0, target=step_target,
                    grade_deg=crests_and_sags)  # fmt: skip
    acc = accel_samples(d, seed=5, offset_mps2=OFFSET, delay_s=DELAY, until_s=80.0)
    samples = merged(d.samples, acc)
    seen: set[int] = set()
    n = leads = 0
    for last, now in ticks(samples, FUSION):
        if now.status is not last.status:  # gone stale between rows: invalid, grade 0
            assert not now.valid and now.grade_deg == 0.0
            continue
        n += 1
        same = (now.grade_deg, now.valid, now.grade_std_deg, now.mass_kg)
        assert same == (last.grade_deg, last.valid, last.grade_std_deg, last.mass_kg)
        assert now.source == last.source and now.lead_deg == last.lead_deg
        if now.valid:
            seen.add(now.source)
            leads += now.lead_deg != 0.0
    assert n > 5000
    assert seen == {FUSED, KINEMATIC, FORCE_BALANCE}
    assert leads > 500  # the trend's lead is on the frames too, not only on the rows


@pytest.mark.slow
def test_a_model_error_under_a_steady_force_is_not_taken_as_mass() -> None:
    """Throttle steps for 2 min (the mass is learned), then a steady cruise while the torque
    signal reads 8 N*m high (an engine map poor at light load). Under a steady force
    th * phi is one more constant: without excitation the force balance teaches the bias
    (and the accessory power, a constant at a steady speed), not the mass, and the bias may
    drift fast enough to follow such a change. Without any of these (mass_excitation_mps2 0,
    the bias drifting at 0.003 m/s^2 per sqrt(s), no accessory-power state), the same error
    moves the mass about six times as far (0.56 vs 0.09 %; in the simulator's long_mixed
    drive, at a smaller phi and for longer, 2083 -> 2574 kg). The accessory power alone
    keeps it to 0.16 %."""
    drive = synth_drive(
        LOADED, duration_s=300.0, seed=3, grade_deg=gentle_road, torque_noise_nm=1.0,
        target=lambda t: step_target(t) if t < 120.0 else 16.0,
    )  # fmt: skip
    samples = [
        dataclasses.replace(s, value=s.value + 8.0)
        if s.signal is Signal.ENGINE_TORQUE and s.t_s >= 150.0
        else s
        for s in drive.samples
    ]
    accel = accel_samples(drive, seed=3, offset_mps2=OFFSET, delay_s=DELAY)
    unprotected = {
        "mass_excitation_mps2": 0.0,
        "bias_drift_mps2_per_sqrt_s": 0.003,
        "accessory_power_std_w": 1e-3,
        "accessory_power_drift_w_per_sqrt_s": 0.0,
    }
    moved = {}
    for name, change in (("default", {}), ("unprotected", unprotected)):
        opts = dataclasses.replace(FUSION.options, **change)
        fused, _ = stream(merged(samples, accel), dataclasses.replace(FUSION, options=opts))
        t = np.array([e.t_s for e in fused])
        m = np.array([e.mass_kg for e in fused])
        m_learned = m[np.searchsorted(t, 150.0)]
        assert abs(m_learned / LOADED.mass_kg - 1.0) < 0.03
        moved[name] = float(np.max(np.abs(m[t >= 150.0] / m_learned - 1.0)))
    assert moved["default"] < 0.003
    assert moved["unprotected"] > 3.0 * moved["default"]


def _mass_sd_added_by_a_stop(stand_s: float, settings=FUSION) -> tuple[float, float]:
    """(sqrt of what a stop adds to the mass's variance, kg at the configured mass; the
    time the car had stood when it was read, s) for a stop of about stand_s: the variance
    at the stop's end less that of the same drive with nothing re-opened (the updates at
    rest shrink what the mass shares with the gradient and the biases, in both alike)."""
    halt_s = 30.0 + 10.0 / 1.5  # braking at 1.5 m/s^2 from 10 m/s
    read_s = halt_s + stand_s - 0.5

    def target(t: float) -> float:
        if t < 30.0 or t > halt_s + stand_s:
            return 10.0
        return max(-1.0, 10.0 - 1.5 * (t - 30.0))

    d = synth_drive(VEHICLE, duration_s=halt_s + stand_s + 1.0, seed=4, v0_mps=10.0,
                    target=target)  # fmt: skip
    samples = merged(d.samples, accel_samples(d, seed=4, offset_mps2=OFFSET, delay_s=DELAY))
    shut = dataclasses.replace(settings.options, mass_change_std_kg=0.0)
    closed = _mass_var_at(samples, read_s, dataclasses.replace(settings, options=shut))
    opened = _mass_var_at(samples, read_s, settings)
    t = d.truth.t_s
    still = (np.abs(d.truth.speed_mps[1:]) < 0.3) & (t[1:] <= read_s)
    standing_s = float(np.sum(np.diff(t)[still]))
    return math.sqrt(max(opened - closed, 0.0)), standing_s


def _mass_var_at(samples: list[Sample], read_s: float, settings) -> float:
    """The fusion filter's mass variance at read_s, kg^2 at the configured mass."""
    est = make_estimator(VEHICLE, settings)
    for s in samples:
        est.push(s)
        if s.t_s >= read_s:
            # in the filter's state th = m0 / m, where the stop's variance is added
            kept = est.method.learned()
            th = 1.0 / kept["mass_ratio"]
            return kept["mass_var_kg2"] * th**4
    raise AssertionError(f"the drive ends before {read_s} s")


@pytest.mark.slow
def test_a_stop_reopens_the_mass_by_its_length() -> None:
    """People may get in at a stop, but not at every red light: the mass's variance grows
    with the time standing beyond stop_s, to mass_change_std_kg^2 after
    mass_change_full_s more (re-opened in full at every light, each launch's driveline
    error went into the mass again: 5-9 % on the simulator's town drives)."""
    opt = FUSION.options
    assert (opt.stop_s, opt.mass_change_full_s, opt.mass_change_std_kg) == (3.0, 60.0, 150.0)
    short, standing_s = _mass_sd_added_by_a_stop(12.0)
    assert 6.0 < standing_s < 12.0
    expected = 150.0 * math.sqrt((standing_s - 3.0) / 60.0)  # 40-60 kg
    assert 0.97 * expected < short < 1.03 * expected
    long, standing_s = _mass_sd_added_by_a_stop(90.0)
    assert standing_s > 63.0
    assert 0.97 * 150.0 < long < 1.03 * 150.0
    # mass_change_full_s 0: all of it once the car has stood stop_s
    at_once = dataclasses.replace(opt, mass_change_full_s=0.0)
    short, _ = _mass_sd_added_by_a_stop(12.0, dataclasses.replace(FUSION, options=at_once))
    assert 0.97 * 150.0 < short < 1.03 * 150.0


def _stop_and_go_with_accessory(
    d: SynthDrive, power_w: float, options: FusionOptions
) -> tuple[float, float]:
    """(worst mass error after 2 min, share; the learned accessory power at the end, W) on
    the stop-and-go drive d of the loaded car whose torque signal leaves out an accessory
    drawing power_w from the engine (it reads P / w_e high: a force P / v too much at the
    wheels)."""
    tr = d.truth
    ratios = gear_ratio_table(VEHICLE)
    k = VEHICLE.final_drive_ratio / VEHICLE.tyre_radius_m

    def reads_high(s: Sample) -> Sample:
        i = min(int(np.searchsorted(tr.t_s, s.t_s)), len(tr.t_s) - 1)
        g = int(tr.gear[i])
        if s.signal is not Signal.ENGINE_TORQUE or not 1 <= g <= VEHICLE.forward_gears:
            return s
        w_e = max(abs(float(tr.speed_mps[i])), MIN_SPEED_FOR_POWER_LOSS_MPS) * ratios[g] * k
        return dataclasses.replace(s, value=s.value + power_w / w_e)

    samples = merged([reads_high(s) for s in d.samples],
                     accel_samples(d, seed=6, offset_mps2=OFFSET, delay_s=DELAY))  # fmt: skip
    est = make_estimator(VEHICLE, dataclasses.replace(FUSION, options=options))
    worst = 0.0
    for s in samples:
        e = est.push(s)
        if e is not None and e.t_s >= 120.0:
            worst = max(worst, abs(e.mass_kg / LOADED.mass_kg - 1.0))
    return worst, est.method.accessory_power_w


@pytest.mark.slow
def test_an_accessory_the_torque_leaves_out_is_learned_as_power_not_mass() -> None:
    """A 3 kW accessory (an A/C compressor, a heated screen) the torque signal leaves out
    is a force P / v: large at the launches that teach the mass, small at cruise. The
    accessory-power state takes part of it (its prior one-sigma is 1500 W; the constant
    and speed-proportional biases share the rest) and the mass misses by a quarter less
    than without the state. Without the accessory the state still learns ~1 kW here: it
    is the bias's 1/v part, whatever its cause."""
    off = dataclasses.replace(
        FUSION.options, accessory_power_std_w=1e-3, accessory_power_drift_w_per_sqrt_s=0.0
    )
    # launches to 16 m/s, 12 s stops
    d = synth_drive(LOADED, duration_s=300.0, seed=6, grade_deg=gentle_road,
                    torque_noise_nm=1.0, v0_mps=0.0,
                    target=lambda t: 16.0 if t % 45.0 < 33.0 else 0.0)  # fmt: skip
    mass_err, learned = _stop_and_go_with_accessory(d, 3000.0, FUSION.options)
    mass_err_off, _ = _stop_and_go_with_accessory(d, 3000.0, off)
    _, learned_none = _stop_and_go_with_accessory(d, 0.0, FUSION.options)
    assert mass_err < 0.02
    assert mass_err_off > 1.25 * mass_err
    assert learned > learned_none + 400.0
