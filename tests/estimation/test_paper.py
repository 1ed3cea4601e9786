"""Tests for the front end and the paper's method (gradientd.estimation.frontend, .paper):
statuses, accuracy on model-consistent drives, batch twin, and hypothesis properties
(no NaN/inf out, never valid below the gate or in gear 7)."""

from __future__ import annotations

import dataclasses
import math
import os
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from est_synth import synth_drive, truth_at
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gradientd.config import parse_config
from gradientd.estimation import Estimator, estimate_batch, make_estimator
from gradientd.estimation.paper import PaperMethod, paper_estimator
from gradientd.model.driveline import DrivelineModel, DrivelineParams
from gradientd.model.params import METHODS, parse_estimator, parse_vehicle, register_method
from gradientd.samples import Estimate, Sample, Signal, Status
from gradientd.validate import ConfigError, parse_yaml

CONFIG = Path(__file__).resolve().parents[2] / "configs" / "jaguar-xkr.yaml"
EXAMPLES = int(os.environ.get("GRADIENTD_HYPOTHESIS_EXAMPLES", "30"))
BASIC = frozenset({Signal.VEHICLE_SPEED, Signal.ENGINE_TORQUE, Signal.GEAR, Signal.BRAKE_PRESSURE})

_root = parse_yaml(CONFIG.read_text(), CONFIG)
VEHICLE = parse_vehicle(_root.section("vehicle"))
SETTINGS = dataclasses.replace(
    parse_estimator(_root.section("estimator", None), VEHICLE), mapped_signals=BASIC
)


def stream(samples, vehicle=VEHICLE, s=SETTINGS) -> tuple[list[Estimate], Estimator]:
    est = paper_estimator(vehicle, s)
    return [e for x in samples if (e := est.push(x)) is not None], est


@pytest.fixture(scope="module")
def drive():
    return synth_drive(VEHICLE, duration_s=120.0, seed=11)


def test_accurate_on_model_consistent_drive(drive) -> None:
    out, _ = stream(drive.samples)
    t = np.array([e.t_s for e in out])
    g = np.array([e.grade_deg for e in out])
    valid = np.array([e.valid for e in out])
    truth = truth_at(drive.truth, t, "grade_deg")
    assert valid.mean() > 0.85
    err = g[valid] - truth[valid]
    assert np.abs(err).mean() < 0.1  # lag-limited (window 0.5 s on a +/-3 deg hill)
    assert np.abs(err).max() < 0.3
    # with the documented lag (window_s / 2) taken out, the error nearly vanishes
    lagged = truth_at(drive.truth, t - 0.24, "grade_deg")
    assert np.abs(g[valid] - lagged[valid]).mean() < 0.02
    assert not np.all(g[valid] == 0.0)
    assert all(e.grade_deg == 0.0 for e in out if not e.valid)


def test_batch_equals_streaming_on_drive(drive) -> None:
    out, est = stream(drive.samples)
    b = estimate_batch(drive.samples, VEHICLE, SETTINGS)
    assert len(b) == len(out)
    np.testing.assert_allclose(b.grade_deg, [e.grade_deg for e in out], rtol=0, atol=1e-9)
    np.testing.assert_array_equal(b.status, [int(e.status) for e in out])
    np.testing.assert_allclose(
        b.accel_measured_mps2, [e.accel_measured_mps2 for e in out], rtol=0, atol=1e-12
    )
    np.testing.assert_allclose(b.accel_flat_mps2, [e.accel_flat_mps2 for e in out], atol=1e-12)
    assert b.ignored == est.counts()


@pytest.mark.parametrize(
    "mapped",
    [
        BASIC | {Signal.ENGINE_SPEED},  # turbine speed from wheel speed and gear
        BASIC | {Signal.ENGINE_SPEED, Signal.TC_SLIP},
        BASIC | {Signal.ENGINE_SPEED, Signal.TURBINE_SPEED},
    ],
)
def test_converter_modes_batch_equals_streaming(mapped) -> None:
    d = synth_drive(VEHICLE, duration_s=30.0, seed=5, v0_mps=9.0)
    extra = []
    for x in d.samples:
        if x.signal is Signal.ENGINE_SPEED:
            extra.append(Sample(x.t_s, Signal.TC_SLIP, 0.3 * x.value))
            extra.append(Sample(x.t_s, Signal.TURBINE_SPEED, 0.7 * x.value))
    samples = sorted(d.samples + extra, key=lambda s: s.t_s)
    s = dataclasses.replace(SETTINGS, mapped_signals=frozenset(mapped))
    out, _ = stream(samples, s=s)
    b = estimate_batch(samples, VEHICLE, s)
    np.testing.assert_allclose(b.grade_deg, [e.grade_deg for e in out], rtol=0, atol=1e-9)
    np.testing.assert_array_equal(b.status, [int(e.status) for e in out])
    # with a 0.7 speed ratio the converter multiplies torque: a different flat prediction
    if Signal.TURBINE_SPEED in mapped:
        lock, _ = stream(samples)
        assert any(
            abs(x.accel_flat_mps2 - y.accel_flat_mps2) > 0.01
            for x, y in zip(out, lock, strict=True)
        )


def _hold(samples, t0, t1, signal):
    """Drop one signal between t0 and t1 (a dropout)."""
    return [x for x in samples if not (x.signal is signal and t0 <= x.t_s < t1)]


def test_statuses_on_drive(drive) -> None:
    out, _ = stream(drive.samples)
    counts = Counter(e.status for e in out)
    assert counts[Status.VALID] > 0 and counts[Status.SHIFT_IN_PROGRESS] > 0
    assert out[0].status in (Status.INPUT_MISSING, Status.WARMING_UP)
    # never valid while the gear signal says 7, nor within the hold-off after it
    gear_t = [(x.t_s, x.value) for x in drive.samples if x.signal is Signal.GEAR]
    sevens = np.array([t for t, g in gear_t if g == 7])
    for e in out:
        if e.valid:
            last = sevens[sevens <= e.t_s]
            assert not len(last) or e.t_s - last[-1] >= SETTINGS.shift_holdoff_s


def test_below_speed_gate_never_valid() -> None:
    d = synth_drive(VEHICLE, duration_s=40.0, seed=2, v0_mps=3.0, target=lambda t: 6.0)
    out, _ = stream(d.samples)
    slow = [e for e in out if e.speed_mps < 8.0]
    assert slow and not any(e.valid for e in slow)
    assert Counter(e.status for e in slow).most_common(1)[0][0] is Status.BELOW_SPEED_GATE


def test_missing_and_stale_inputs_name_the_signal(drive) -> None:
    no_brake = [x for x in drive.samples if x.signal is not Signal.BRAKE_PRESSURE]
    out, _ = stream(no_brake[:3000])
    assert out[-1].status is Status.INPUT_MISSING and out[-1].stale_signal is Signal.BRAKE_PRESSURE
    dropped = _hold(drive.samples, 50.0, 55.0, Signal.ENGINE_TORQUE)
    out, _ = stream(dropped)
    mid = [e for e in out if 51.0 < e.t_s < 55.0]
    assert mid and all(
        e.status is Status.INPUT_STALE and e.stale_signal is Signal.ENGINE_TORQUE for e in mid
    )
    # recovers on its own after warm-up
    after = [e for e in out if 57.0 < e.t_s < 60.0]
    assert any(e.valid for e in after)
    assert all(not e.valid for e in out if 55.0 <= e.t_s < 55.0 + SETTINGS.warmup_s)


def test_current_rechecks_staleness(drive) -> None:
    est = paper_estimator(VEHICLE, SETTINGS)
    assert est.current(0.0).status is Status.INPUT_MISSING
    last = None
    for x in drive.samples:
        if x.t_s > 30.0:
            break
        last = est.push(x) or last
    assert last is not None
    now = est.current(last.t_s + 0.01)
    assert now.t_s == last.t_s + 0.01 and now.grade_deg == last.grade_deg
    late = est.current(last.t_s + 5.0)
    assert late.status is Status.INPUT_STALE and not late.valid and late.grade_deg == 0.0
    assert late.stale_signal is Signal.VEHICLE_SPEED
    assert est.current(math.nan).t_s == last.t_s


def test_reverse_neutral_and_hard_braking() -> None:
    base = [
        Sample(t * 0.01, sig, val)
        for t in range(0, 300)
        for sig, val in (
            (Signal.ENGINE_TORQUE, 100.0),
            (Signal.BRAKE_PRESSURE, 0.0 if t < 200 else 40.0),
            (Signal.GEAR, 0.0 if t < 100 else (6.0 if t < 150 else 3.0)),
        )
    ]
    speed = [Sample(t * 0.02 + 0.005, Signal.VEHICLE_SPEED, 20.0 - 0.001 * t) for t in range(150)]
    out, _ = stream(sorted(base + speed, key=lambda s: s.t_s))
    by_t = {round(e.t_s, 3): e.status for e in out}
    assert by_t[0.505] is Status.REVERSE_OR_NEUTRAL  # neutral
    assert by_t[1.205] is Status.REVERSE_OR_NEUTRAL  # reverse
    assert by_t[2.505] is Status.OUTSIDE_ENVELOPE  # 40 bar: hard braking


def test_ignored_samples_are_counted_not_raised() -> None:
    est = paper_estimator(VEHICLE, SETTINGS)
    bad = [
        Sample(1.0, Signal.VEHICLE_SPEED, math.nan),
        Sample(math.inf, Signal.VEHICLE_SPEED, 10.0),
        Sample(2.0, Signal.GEAR, 9.0),  # unknown gear code
        Sample(2.0, Signal.GEAR, 2.5),
        Sample(2.0, Signal.VEHICLE_SPEED, 1e9),
        Sample(3.0, Signal.ENGINE_TORQUE, 10.0),
        Sample(2.5, Signal.ENGINE_TORQUE, 10.0),  # time going backwards
        Sample(3.0, "not a signal", 1.0),  # type: ignore[arg-type]
        Sample(3.0, Signal.ENGINE_TORQUE, "x"),  # type: ignore[arg-type]
    ]
    first = est.push(bad[0])  # a NaN speed: the sender says invalid, and so does the output
    assert first is not None and first.status is Status.INPUT_INVALID and not first.valid
    assert first.stale_signal is Signal.VEHICLE_SPEED
    assert all(est.push(x) is None for x in bad[1:])
    assert est.counts() == {
        "nonfinite": 1, "invalid": 1, "implausible": 3, "out_of_order": 1, "unknown": 2
    }  # fmt: skip
    assert est.ignored_samples == 8


def test_make_estimator_dispatches_on_method() -> None:
    assert isinstance(make_estimator(VEHICLE, SETTINGS).method, PaperMethod)
    register_method("test_alias", "gradientd.estimation.paper:paper_estimator")
    try:
        s = dataclasses.replace(SETTINGS, method="test_alias")
        assert isinstance(make_estimator(VEHICLE, s).method, PaperMethod)
    finally:
        del METHODS["test_alias"]
    with pytest.raises(ValueError, match="unknown estimator method"):
        make_estimator(VEHICLE, dataclasses.replace(SETTINGS, method="nope"))


def test_reset_forgets_state(drive) -> None:
    out, est = stream(drive.samples[:20000])
    est.reset()
    assert est.current(100.0).status is Status.INPUT_MISSING
    again = [e for x in drive.samples[:20000] if (e := est.push(x)) is not None]
    assert [e.grade_deg for e in again] == [e.grade_deg for e in out]


# -- hypothesis -------------------------------------------------------------------

_SIGNALS = list(Signal)
_values = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(-5.0, 400.0),
    st.integers(-3, 16).map(float),
    st.sampled_from([0.0, 7.0, 5.0, 8.0, 1e308, -1e308, -0.0]),
)
_dts = st.one_of(
    st.sampled_from([0.02] * 12 + [0.0, 0.001, 0.01, 0.03, 0.3, 2.0, -0.5]),
    st.floats(-1.0, 5.0),
)


@st.composite
def sample_sequences(draw):
    """A plausible drive (so estimates can be valid) with arbitrary samples mixed in."""
    n = draw(st.integers(0, 200))
    t = draw(st.one_of(st.floats(-10.0, 1e9), st.just(0.0)))
    speed = draw(st.sampled_from([20.0, 8.5, 0.0, 40.0]) | st.floats(0.0, 40.0))
    gear = draw(st.sampled_from([3, 4, 5, 0, 7, 1, 2]))
    torque = draw(st.floats(-50, 400))
    garbage = draw(st.integers(0, 19))  # how often arbitrary samples are mixed in
    out = []
    for _ in range(n):
        # kind 0 (hypothesis's favourite) is a normal step; 19 an arbitrary sample, 18 a
        # gear change, 17 a step without a time advance
        kind = draw(st.integers(0, 19))
        kind = 0 if kind == 19 and draw(st.integers(0, 19)) > garbage else kind
        if kind < 17:
            t = t + (0.02 if draw(st.integers(0, 9)) < 8 else draw(_dts))
        if kind == 19:  # anything at all, at any time
            t_any = draw(
                st.sampled_from([t] * 8 + [math.nan, math.inf, -math.inf, t - 1.0, t + 0.5])
                | st.floats(allow_nan=True, allow_infinity=True)
            )
            out.append(Sample(t_any, draw(st.sampled_from(_SIGNALS)), draw(_values)))
            continue
        if kind == 18:
            gear = draw(st.integers(0, 8))
            out.append(Sample(t, Signal.GEAR, float(gear)))
            continue
        speed = max(0.0, speed + draw(st.floats(-0.05, 0.05)))
        torque += draw(st.floats(-10.0, 10.0))
        brake = draw(st.sampled_from([0.0] * 8 + [5.0, 30.0]))
        for sig, val in (
            (Signal.ENGINE_TORQUE, torque),
            (Signal.BRAKE_PRESSURE, brake),
            (Signal.GEAR, float(gear)),
            (Signal.ENGINE_SPEED, 1500.0 + 40.0 * speed),
            (Signal.TC_SLIP, 5.0 * torque),
            (Signal.VEHICLE_SPEED, speed),
        ):
            out.append(Sample(t, sig, val))
    return out


def _check_stream(samples, s, vehicle=VEHICLE) -> list[Estimate]:
    est = paper_estimator(vehicle, s)
    out = []
    last_gear = None
    for x in samples:
        before = est.ignored_samples
        e = est.push(x)
        accepted = est.ignored_samples == before
        if accepted and x.signal is Signal.GEAR:
            last_gear = x.value
        if e is None:
            continue
        out.append(e)
        for f in (e.t_s, e.grade_deg, e.speed_mps, e.accel_measured_mps2, e.accel_flat_mps2):
            assert math.isfinite(f)
        if e.valid:
            assert e.speed_mps >= s.speed_gate_mps
            assert last_gear is not None and 1 <= last_gear <= 5
            assert abs(e.grade_deg) <= s.envelope.max_abs_grade_deg
        else:
            assert e.grade_deg == 0.0
        c = est.current(e.t_s + 0.05)
        assert math.isfinite(c.grade_deg) and (c.valid or c.grade_deg == 0.0)
    return out


@settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(sample_sequences())
def test_property_no_nan_out_never_valid_below_gate_or_shifting(samples) -> None:
    _check_stream(samples, SETTINGS)


@pytest.mark.slow
@settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(sample_sequences(), st.sampled_from(["coastdown", "standard"]), st.booleans())
def test_property_streaming_equals_batch(samples, model, converter) -> None:
    mapped = BASIC | ({Signal.ENGINE_SPEED, Signal.TC_SLIP} if converter else set())
    s = dataclasses.replace(SETTINGS, model=model, mapped_signals=frozenset(mapped))
    out = _check_stream(samples, s)
    b = estimate_batch(samples, VEHICLE, s)
    assert len(b) == len(out)
    np.testing.assert_allclose(b.grade_deg, [e.grade_deg for e in out], rtol=0, atol=1e-9)
    np.testing.assert_array_equal(b.valid, [e.valid for e in out])
    np.testing.assert_array_equal(b.status, [int(e.status) for e in out])
    for arr in (b.grade_deg, b.accel_measured_mps2, b.accel_flat_mps2):
        assert np.all(np.isfinite(arr))


# -- the driveline model (issue #6): eq. (2) + gradientd.model.driveline ------------------

DRIVELINE = DrivelineParams(
    engine_inertia_kgm2=0.27,
    turbine_inertia_kgm2=0.05,
    wheel_inertia_kgm2=3.1,
    efficiency=(0.95, 0.91, 0.90, 0.93, 0.87),
    loss_n=(70.0, 60.0, 50.0, 40.0, 30.0),
    loss_n_per_mps=1.5,
    accessory_power_w=2000.0,
    calibrated=True,
)


@pytest.mark.slow
@settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(sample_sequences(), st.booleans(), st.booleans())
def test_property_driveline_streaming_equals_batch(samples, converter, calibrated) -> None:
    vehicle = dataclasses.replace(
        VEHICLE, driveline=dataclasses.replace(DRIVELINE, calibrated=calibrated)
    )
    mapped = BASIC | ({Signal.ENGINE_SPEED, Signal.TC_SLIP} if converter else set())
    s = dataclasses.replace(SETTINGS, model="driveline", mapped_signals=frozenset(mapped))
    out = _check_stream(samples, s, vehicle)
    b = estimate_batch(samples, vehicle, s)
    assert len(b) == len(out)
    np.testing.assert_allclose(b.grade_deg, [e.grade_deg for e in out], rtol=0, atol=1e-9)
    np.testing.assert_allclose(b.accel_flat_mps2, [e.accel_flat_mps2 for e in out], atol=1e-9)
    np.testing.assert_array_equal(b.valid, [e.valid for e in out])
    np.testing.assert_array_equal(b.status, [int(e.status) for e in out])
    for arr in (b.grade_deg, b.accel_measured_mps2, b.accel_flat_mps2):
        assert np.all(np.isfinite(arr))


def test_driveline_model_with_default_driveline_is_the_coastdown_model(drive) -> None:
    vehicle = dataclasses.replace(VEHICLE, driveline=DrivelineParams())
    s = dataclasses.replace(SETTINGS, model="driveline")
    out, _ = stream(drive.samples, vehicle, s)
    ref, _ = stream(drive.samples)
    assert [e.grade_deg for e in out] == [e.grade_deg for e in ref]
    assert [e.accel_flat_mps2 for e in out] == [e.accel_flat_mps2 for e in ref]
    b = estimate_batch(drive.samples, vehicle, s)
    np.testing.assert_allclose(b.grade_deg, [e.grade_deg for e in ref], rtol=0, atol=1e-9)


def _steady(gear: int, torque: float, speed: float, n: int = 200) -> list[Sample]:
    out = []
    for i in range(n):
        t = 0.02 * i
        out += [
            Sample(t, Signal.ENGINE_TORQUE, torque),
            Sample(t, Signal.BRAKE_PRESSURE, 0.0),
            Sample(t, Signal.GEAR, float(gear)),
            Sample(t, Signal.VEHICLE_SPEED, speed),
        ]
    return out


@pytest.mark.parametrize("calibrated", [True, False])
@pytest.mark.parametrize(("gear", "torque"), [(2, 300.0), (4, -40.0)])
def test_driveline_flat_prediction_is_the_driveline_formula(gear, torque, calibrated) -> None:
    p = dataclasses.replace(DRIVELINE, calibrated=calibrated)
    vehicle = dataclasses.replace(VEHICLE, driveline=p)
    s = dataclasses.replace(SETTINGS, model="driveline")
    v = 15.0
    out, _ = stream(_steady(gear, torque, v), vehicle, s)
    # by hand from gradientd.model.driveline's definitions (lock-up: mu = 1)
    k = VEHICLE.gear_ratio(gear) * VEHICLE.final_drive_ratio
    r = VEHICLE.tyre_radius_m
    ideal = torque * k / r
    eff = p.efficiency[gear - 1]
    wheel = (eff * ideal if ideal >= 0 else ideal / eff) - p.loss_n[gear - 1]
    wheel -= p.loss_n_per_mps * v + p.accessory_power_w / v
    road = VEHICLE.coastdown_a_n + VEHICLE.coastdown_b_n_per_mps * v
    road += VEHICLE.coastdown_c_n_per_mps2 * v * v
    m_eq = VEHICLE.mass_kg + p.wheel_inertia_kgm2 / r**2
    m_eq += eff * (p.engine_inertia_kgm2 + p.turbine_inertia_kgm2) * (k / r) ** 2
    expected = (wheel - road) / m_eq - (0.0 if calibrated else VEHICLE.eta(gear))
    assert out[-1].valid
    assert out[-1].accel_flat_mps2 == pytest.approx(expected, abs=1e-9)
    # the rotating inertia is what makes it differ from the coastdown model
    assert DrivelineModel.build(vehicle).extra_mass_kg(gear, True) == pytest.approx(
        m_eq - VEHICLE.mass_kg
    )
    paper, _ = stream(_steady(gear, torque, v))
    assert abs(paper[-1].accel_flat_mps2 - expected) > 1e-3


def _config_text(estimator: str, driveline: bool) -> str:
    text = CONFIG.read_text()
    if driveline:
        text = text.replace(
            "\nestimator:", "\n  driveline:\n    wheel_inertia_kgm2: 3.0\nestimator:", 1
        )
    return text.replace("\nestimator:\n", "\nestimator:\n" + estimator, 1)


def test_driveline_model_needs_vehicle_driveline() -> None:
    text = _config_text("  model: driveline\n", driveline=False)
    text = text.replace("\n  model: coastdown", "\n  # model", 1)
    with pytest.raises(ConfigError, match=r"estimator\.model.*vehicle\.driveline"):
        parse_config(text, CONFIG)
    ok = _config_text("  model: driveline\n", driveline=True)
    ok = ok.replace("\n  model: coastdown", "\n  # model", 1)
    cfg = parse_config(ok, CONFIG)
    assert cfg.estimator.model == "driveline"
    assert cfg.vehicle.driveline.wheel_inertia_kgm2 == 3.0


def test_driveline_model_is_refused_for_the_robust_method() -> None:
    text = _config_text("  model: driveline\n", driveline=True)
    text = text.replace("\n  model: coastdown", "\n  # model", 1)
    text = text.replace("method: mangan2007", "method: robust", 1)
    with pytest.raises(ConfigError, match=r"estimator\.model.*mangan2007"):
        parse_config(text, CONFIG)


def test_bundled_driveline_paper_config_loads() -> None:
    path = CONFIG.parent / "sim-xkr-driveline-paper.yaml"
    cfg = parse_config(path.read_text(), path)
    assert cfg.estimator.method == "mangan2007" and cfg.estimator.model == "driveline"
    assert cfg.vehicle.driveline is not None and cfg.vehicle.driveline.calibrated
