"""Tests for gradientd.estimation.robust: the robust method (mass and force bias learned online)."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from est_synth import synth_drive, truth_at
from hypothesis import HealthCheck, given, settings
from test_paper import EXAMPLES, sample_sequences

from gradientd.estimation import Estimator, FrontRow, make_estimator
from gradientd.estimation.robust import (
    MassLearner,
    RobustMethod,
    RobustOptions,
    estimate_batch_robust,
    robust_estimator,
)
from gradientd.model.params import parse_estimator, parse_vehicle
from gradientd.samples import Estimate, Signal, Status
from gradientd.validate import ConfigError, parse_yaml

CONFIG = Path(__file__).resolve().parents[2] / "configs" / "jaguar-xkr.yaml"
BASIC = frozenset({Signal.VEHICLE_SPEED, Signal.ENGINE_TORQUE, Signal.GEAR, Signal.BRAKE_PRESSURE})
_root = parse_yaml(CONFIG.read_text(), CONFIG)
VEHICLE = parse_vehicle(_root.section("vehicle"))
PAPER = dataclasses.replace(
    parse_estimator(_root.section("estimator", None), VEHICLE), mapped_signals=BASIC
)
ROBUST = dataclasses.replace(PAPER, method="robust", options=RobustOptions())


def stream(samples, settings=ROBUST, vehicle=VEHICLE) -> tuple[list[Estimate], Estimator]:
    est = make_estimator(vehicle, settings)
    return [e for x in samples if (e := est.push(x)) is not None], est


def step_target(t: float) -> float:
    """A driver who changes speed in steps (throttle tip-ins and lift-offs: excitation)."""
    return 13.0 if int(t // 15.0) % 2 == 0 else 19.0


def gentle_road(s_m: float) -> float:
    return 2.0 * math.sin(2 * math.pi * s_m / 1500.0)


@pytest.fixture(scope="module")
def heavy_drive():
    """The real car is 300 kg heavier than the config says."""
    heavy = dataclasses.replace(VEHICLE, mass_kg=VEHICLE.mass_kg + 300.0)
    return synth_drive(
        heavy, duration_s=240.0, seed=5, target=step_target, grade_deg=gentle_road,
        torque_noise_nm=1.0,
    )  # fmt: skip


def _errors(out: list[Estimate], truth) -> np.ndarray:
    t = np.array([e.t_s for e in out])
    g = np.array([e.grade_deg for e in out])
    v = np.array([e.valid for e in out])
    return (g - truth_at(truth, t, "grade_deg"))[v]


# -- config -----------------------------------------------------------------------


def test_config_selects_robust_with_options() -> None:
    text = CONFIG.read_text().replace("method: mangan2007", "method: robust", 1)
    text = text.replace(
        "  warmup_s: 0.5\n", "  warmup_s: 0.5\n  robust:\n    mass_std_kg: 250\n", 1
    )
    root = parse_yaml(text, CONFIG)
    v = parse_vehicle(root.section("vehicle"))
    s = parse_estimator(root.section("estimator", None), v)
    assert s.method == "robust"
    assert isinstance(s.options, RobustOptions) and s.options.mass_std_kg == 250.0
    assert isinstance(make_estimator(v, s).method, RobustMethod)


def test_config_refuses_unknown_robust_key() -> None:
    text = CONFIG.read_text().replace("method: mangan2007", "method: robust", 1)
    text = text.replace("  warmup_s: 0.5\n", "  warmup_s: 0.5\n  robust:\n    mass_sdt_kg: 2\n", 1)
    root = parse_yaml(text, CONFIG)
    v = parse_vehicle(root.section("vehicle"))
    with pytest.raises(ConfigError, match=r"estimator\.robust\.mass_sdt_kg.*mass_std_kg"):
        parse_estimator(root.section("estimator", None), v)


def test_config_refuses_bad_robust_value() -> None:
    text = CONFIG.read_text().replace("method: mangan2007", "method: robust", 1)
    text = text.replace("  warmup_s: 0.5\n", "  warmup_s: 0.5\n  robust:\n    stop_s: -1\n", 1)
    root = parse_yaml(text, CONFIG)
    v = parse_vehicle(root.section("vehicle"))
    with pytest.raises(ConfigError, match=r"estimator\.robust\.stop_s"):
        parse_estimator(root.section("estimator", None), v)


# -- behaviour ----------------------------------------------------------------------


def test_equals_paper_when_nothing_is_learned() -> None:
    """m = m0, b = 0, no driveline calibration: exactly the paper's gradient."""
    d = synth_drive(VEHICLE, duration_s=60.0, seed=3)
    frozen = dataclasses.replace(ROBUST, options=RobustOptions(excitation_mps2=100.0))
    robust, est = stream(d.samples, frozen)
    paper, _ = stream(d.samples, PAPER)
    assert est.method.mass_kg == VEHICLE.mass_kg
    assert [e.status for e in robust] == [e.status for e in paper]
    np.testing.assert_allclose(
        [e.grade_deg for e in robust], [e.grade_deg for e in paper], rtol=0, atol=1e-9
    )
    assert all(e.mass_kg == VEHICLE.mass_kg for e in robust)


@pytest.mark.slow
def test_learns_a_heavier_car_and_beats_the_paper(heavy_drive) -> None:
    robust, est = stream(heavy_drive.samples)
    paper, _ = stream(heavy_drive.samples, PAPER)
    true_mass = VEHICLE.mass_kg + 300.0
    assert abs(est.method.mass_kg - true_mass) / true_mass < 0.05
    mae_robust = float(np.mean(np.abs(_errors(robust, heavy_drive.truth))))
    mae_paper = float(np.mean(np.abs(_errors(paper, heavy_drive.truth))))
    assert mae_robust < 0.6 * mae_paper
    # the quality figure is filled: positive, finite, shrinking as the mass is learned
    stds = [e.grade_std_deg for e in robust if e.valid]
    assert all(math.isfinite(x) and x > 0 for x in stds)
    assert np.median(stds[-500:]) < np.median(stds[:200])


def test_holds_mass_without_excitation() -> None:
    """Steady cruise on a constant grade carries no information about the mass."""
    d = synth_drive(
        VEHICLE,
        duration_s=60.0,
        seed=4,
        v0_mps=22.0,
        target=lambda t: 22.0,
        grade_deg=lambda s: 1.5,
    )
    _, est = stream(d.samples)
    assert est.method.mass_kg == VEHICLE.mass_kg
    assert est.method.learner.updates == 0


def test_mass_learner_reopens_at_a_stop_and_holds_otherwise() -> None:
    lrn = MassLearner(2000.0, RobustOptions(mass_std_kg=300.0), 0.5, 0.02)
    lrn.p_m = 20.0**2
    lrn.reopen()
    assert lrn.p_m == 300.0**2
    before = lrn.m
    for k in range(100):  # no excitation: constant acceleration and force
        lrn.step(k * 0.02, 0.3, 1200.0, 0.0, True)
    assert lrn.m == before and lrn.updates == 0


def _learner_series(lrn: MassLearner, rows) -> None:
    """Feed (t, accel, force, extra_kg, slip_rpm, shift_age_s) rows; may_learn always True."""
    for t, a, f, dm, slip, age in rows:
        lrn.step(t, a, f, dm, True, slip, age)


def test_mass_learner_does_not_learn_from_a_gear_change() -> None:
    # A consistent car (m = 2000 kg) that shifts 2 -> 3 at 3 s: the acceleration and the
    # force step together, each gear with its own rotating mass dM. Every sample
    # satisfies F - dM a = m a exactly, but high-passing F and a apart would read the
    # step through the new gear's dM, and the shift's transient (here: a wrong force for
    # 0.3 s after it) lives in the differentiator's window.
    m = 2000.0
    rows = []
    for k in range(300):
        t = k * 0.02
        gear_dm, a = (160.0, 1.2) if t < 3.0 else (70.0, 0.7)
        f = (m + gear_dm) * a + (400.0 if 3.0 <= t < 3.3 else 0.0)
        rows.append((t, a, f, gear_dm, 0.0, math.inf if t < 3.0 else t - 3.0))
    lrn = MassLearner(1800.0, RobustOptions(mass_std_kg=300.0), 0.5, 0.02)
    _learner_series(lrn, rows)
    assert lrn.updates == 0 and lrn.m == 1800.0


def test_mass_learner_learns_only_with_the_converter_locked() -> None:
    # A tip-out in one gear (force and acceleration fall together): informative when the
    # converter is locked, ignored while it slips 200 rpm (the engine's own inertia).
    m = 2000.0

    def rows(slip_rpm: float):
        out = []
        for k in range(250):
            t = k * 0.02
            a = 1.0 if t < 2.0 else max(0.0, 1.0 - (t - 2.0))  # 1 m/s^2 falling to 0 in 1 s
            out.append((t, a, (m + 70.0) * a + 900.0, 70.0, slip_rpm, math.inf))
        return out

    locked = MassLearner(1800.0, RobustOptions(mass_std_kg=300.0), 0.5, 0.02)
    _learner_series(locked, rows(5.0))
    slipping = MassLearner(1800.0, RobustOptions(mass_std_kg=300.0), 0.5, 0.02)
    _learner_series(slipping, rows(200.0))
    assert locked.updates > 0 and abs(locked.m - m) < 50.0  # most of the 200 kg in one event
    assert slipping.updates == 0 and slipping.m == 1800.0


def _row(t: float, v: float, brake: float, gear: int, status: Status, am=0.0, af=0.0) -> FrontRow:
    row = FrontRow()
    row.t_s, row.speed_mps, row.brake_bar, row.gear, row.model_gear = t, v, brake, gear, gear
    row.status, row.accel_measured_mps2, row.accel_flat_mps2 = status, am, af
    return row


def test_stop_reopens_mass_in_the_estimator() -> None:
    method = RobustMethod(VEHICLE, ROBUST)
    method.learner.p_m = 10.0
    for k in range(200):  # 4 s standing still
        method.step(_row(k * 0.02, 0.0, 20.0, 1, Status.BELOW_SPEED_GATE))
    assert method.learner.p_m == ROBUST.options.mass_std_kg**2


@pytest.mark.slow
def test_bias_learning_is_off_by_default_and_learns_a_constant_force_when_on() -> None:
    # a constant extra resistance of 150 N the config does not know: raise A in the truth
    stronger = dataclasses.replace(VEHICLE, coastdown_a_n=VEHICLE.coastdown_a_n + 150.0)
    d = synth_drive(stronger, duration_s=150.0, seed=6, grade_deg=lambda s: 0.0)
    _, est = stream(d.samples)
    assert est.method.bias_n == 0.0
    on = dataclasses.replace(ROBUST, options=RobustOptions(bias_time_constant_s=30.0))
    out, est = stream(d.samples, on)
    assert 100.0 < est.method.bias_n < 200.0
    late = [e for e in out if e.valid and e.t_s > 110.0]
    assert abs(np.mean([e.grade_deg for e in late])) < 0.15


def test_never_valid_below_gate_or_shifting_and_mass_always_reported(heavy_drive) -> None:
    out, _ = stream(heavy_drive.samples)
    for e in out:
        if e.valid:
            assert e.speed_mps >= ROBUST.speed_gate_mps
        else:
            assert e.grade_deg == 0.0
        assert e.mass_kg > 0.0


def test_batch_equals_streaming(heavy_drive) -> None:
    out, _ = stream(heavy_drive.samples)
    b = estimate_batch_robust(heavy_drive.samples, VEHICLE, ROBUST)
    assert len(b) == len(out)
    np.testing.assert_array_equal(b.valid, [e.valid for e in out])
    np.testing.assert_allclose(b.grade_deg, [e.grade_deg for e in out], rtol=0, atol=1e-9)
    np.testing.assert_allclose(b.mass_kg, [e.mass_kg for e in out], rtol=0, atol=1e-6)
    np.testing.assert_allclose(b.grade_std_deg, [e.grade_std_deg for e in out], atol=1e-9)


# -- hypothesis -------------------------------------------------------------------


@settings(
    max_examples=max(10, EXAMPLES // 2), deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
@given(sample_sequences())
def test_property_no_nan_out_never_valid_below_gate_or_shifting(samples) -> None:
    s = dataclasses.replace(ROBUST, mapped_signals=BASIC | {Signal.ENGINE_SPEED, Signal.TC_SLIP})
    est = robust_estimator(VEHICLE, s)
    last_gear = None
    for x in samples:
        before = est.ignored_samples
        e = est.push(x)
        if est.ignored_samples == before and x.signal is Signal.GEAR:
            last_gear = x.value
        if e is None:
            continue
        for f in (e.t_s, e.grade_deg, e.speed_mps, e.grade_std_deg, e.mass_kg):
            assert math.isfinite(f)
        assert e.mass_kg > 0.0 and e.grade_std_deg >= 0.0
        if e.valid:
            assert e.speed_mps >= s.speed_gate_mps
            assert last_gear is not None and 1 <= last_gear <= 5
            assert abs(e.grade_deg) <= s.envelope.max_abs_grade_deg
        else:
            assert e.grade_deg == 0.0
        c = est.current(e.t_s + 0.05)
        assert math.isfinite(c.grade_deg) and math.isfinite(c.mass_kg)
    b = estimate_batch_robust(samples, VEHICLE, s)
    assert np.all(np.isfinite(b.grade_deg)) and np.all(np.isfinite(b.mass_kg))


def test_fast_brake_pressure_change_invalidates_for_one_window() -> None:
    # The held pressure is not in step with the force at the wheels: while it moves faster than
    # max_brake_rate_bar_per_s the lag-matched window holds a force not yet applied.
    def run(rate_bar_per_s: float) -> list[Estimate]:
        method = RobustMethod(VEHICLE, ROBUST)
        out = []
        for k in range(150):
            t = k * 0.02
            brake = max(0.0, (t - 1.0) * rate_bar_per_s) if t < 1.5 else 0.5 * rate_bar_per_s
            out.append(method.step(_row(t, 20.0, brake, 4, Status.VALID, -0.5, -0.5)))
        return out

    fast = run(100.0)  # 0 -> 50 bar in 0.5 s
    bad = [e.t_s for e in fast if e.status == Status.OUTSIDE_ENVELOPE]
    assert bad and min(bad) == pytest.approx(1.02) and max(bad) < 1.5 + 0.5 + 1e-9
    assert all(e.valid for e in fast if e.t_s < 1.0 or e.t_s >= 2.0)
    slow = run(10.0)  # 0 -> 5 bar in 0.5 s: a gentle brake
    assert all(e.status != Status.OUTSIDE_ENVELOPE for e in slow)


def test_a_burst_of_frames_is_not_a_fast_brake() -> None:
    # Frames that come in bursts (a descheduled reader, an adapter's batches) put rows a
    # fraction of a millisecond apart: the pressure's noise between two of them is no rate
    # (judged over at least RATE_BASE_S). Before, 0.2 bar in 0.5 ms read as 400 bar/s and
    # gated the drive out (tests/hil/test_live_drive.py, golf_dsg: 11-18 % of the rows).
    method = RobustMethod(VEHICLE, ROBUST)
    out = []
    for k in range(150):
        t = (k // 2) * 0.04 + (0.0005 if k % 2 else 0.0)  # pairs 0.5 ms apart, 39.5 between
        brake = 3.0 + (0.1 if k % 2 else -0.1)  # a light brake held, its sensor's noise
        out.append(method.step(_row(t, 20.0, brake, 4, Status.VALID, -0.5, -0.5)))
    assert all(e.status != Status.OUTSIDE_ENVELOPE for e in out)


# -- learned state (gradientd.service.state keeps it across restarts) -------------------------

BIAS_ON = dataclasses.replace(ROBUST, options=RobustOptions(bias_time_constant_s=30.0))
SPLIT_S = 150.0  # the restart


@pytest.fixture(scope="module")
def loaded_level_drive():
    """300 kg more than the config says and 150 N of resistance it does not know (a roof
    box), on the level: what the robust method learns with bias learning on."""
    loaded = dataclasses.replace(
        VEHICLE, mass_kg=VEHICLE.mass_kg + 300.0, coastdown_a_n=VEHICLE.coastdown_a_n + 150.0
    )
    return synth_drive(
        loaded, duration_s=240.0, seed=5, target=step_target, grade_deg=lambda s: 0.0,
        torque_noise_nm=1.0,
    )  # fmt: skip


def _after_restart(est: Estimator, samples) -> dict[float, Estimate]:
    return {e.t_s: e for s in samples if s.t_s >= SPLIT_S and (e := est.push(s)) is not None}


@pytest.mark.slow
def test_learned_state_round_trip(loaded_level_drive) -> None:
    """learned() gives mass, its variance and the bias as plain numbers; restored into a
    fresh estimator (its front end starts empty, as after a restart) it goes on as the one
    that learned them; without them it starts from the config's empty car."""
    d = loaded_level_drive
    first = [s for s in d.samples if s.t_s < SPLIT_S]
    before = make_estimator(VEHICLE, BIAS_ON)
    for s in first:
        before.push(s)
    values = before.method.learned()
    assert set(values) == {"mass_ratio", "mass_var_kg2", "bias_mps2", "standing_s"}
    assert all(isinstance(x, float) for x in values.values())
    true_mass = VEHICLE.mass_kg + 300.0
    assert abs(values["mass_ratio"] * VEHICLE.mass_kg / true_mass - 1.0) < 0.05
    assert abs(values["bias_mps2"] * VEHICLE.mass_kg - 150.0) < 50.0
    restored = make_estimator(VEHICLE, BIAS_ON)
    restored.method.restore(values)
    again = restored.method.learned()
    for key in ("mass_ratio", "mass_var_kg2", "bias_mps2"):
        assert again[key] == pytest.approx(values[key], rel=1e-12)
    fresh = make_estimator(VEHICLE, BIAS_ON)
    cont, rest, new = (_after_restart(e, d.samples) for e in (before, restored, fresh))
    both = [t for t in rest if rest[t].valid and cont[t].valid]
    assert len(both) > 3000
    # the restored estimator's first valid estimate carries the learned mass ...
    first_valid = rest[min(t for t in rest if rest[t].valid)]
    assert first_valid.mass_kg == pytest.approx(values["mass_ratio"] * VEHICLE.mass_kg)
    # ... and its gradient is the continuing one's (the learners' running means restart)
    assert max(abs(rest[t].grade_deg - cont[t].grade_deg) for t in both) < 0.01
    early = [t for t in both if t < SPLIT_S + 30.0 and new[t].valid]
    err_rest = np.mean([abs(rest[t].grade_deg) for t in early])  # the road is level
    err_new = np.mean([abs(new[t].grade_deg) for t in early])
    assert err_rest < 0.05 and err_new > 5 * err_rest


def test_reset_load_reopens_mass_and_bias(loaded_level_drive) -> None:
    """After a long stop the load and the wind may have changed: everything this method
    learns goes back to its prior, and it then runs as an estimator never restored."""
    first = [s for s in loaded_level_drive.samples if s.t_s < SPLIT_S]
    before = make_estimator(VEHICLE, BIAS_ON)
    for s in first:
        before.push(s)
    values = before.method.learned()
    reset = make_estimator(VEHICLE, BIAS_ON)
    reset.method.restore(values, reset_load=True)
    prior = make_estimator(VEHICLE, BIAS_ON)
    assert reset.method.learned() == prior.method.learned()
    assert reset.method.learner.p_m == BIAS_ON.options.mass_std_kg**2
    a = _after_restart(reset, loaded_level_drive.samples)
    b = _after_restart(prior, loaded_level_drive.samples)
    assert [(e.grade_deg, e.mass_kg) for e in a.values()] == [
        (e.grade_deg, e.mass_kg) for e in b.values()
    ]


def test_restore_keeps_within_the_learner_and_a_stop_across_the_restart() -> None:
    method = RobustMethod(VEHICLE, ROBUST)
    method.restore({"mass_ratio": 1.95, "mass_var_kg2": 0.0, "bias_mps2": 0.2})
    assert method.mass_kg == pytest.approx(1.8 * VEHICLE.mass_kg)  # the learner's bound
    assert method.learner.p_m == 1.0  # its floor
    assert method.bias_n == 0.0  # bias learning is off in this config: b stays 0
    # standing 2 s when saved: 1 s more after the restart makes the 3 s stop that re-opens
    method = RobustMethod(VEHICLE, ROBUST)
    method.restore({"mass_ratio": 1.1, "mass_var_kg2": 10.0, "standing_s": 2.0})
    for k in range(60):  # 1.2 s standing still
        method.step(_row(k * 0.02, 0.0, 20.0, 1, Status.BELOW_SPEED_GATE))
    assert method.learner.p_m == ROBUST.options.mass_std_kg**2
    assert method.learned()["standing_s"] == pytest.approx(2.0 + 59 * 0.02)
