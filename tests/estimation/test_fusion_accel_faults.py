"""The fusion method against an accelerometer that does not measure the car (issue #25).

The grade changes slowly with distance, so the fast part of what a sound accelerometer
reads is dv/dt's (gradientd.estimation.fusion_checks.AccelGainCheck): a sign flipped,
zero, scaled-to-nothing or garbage accelerometer with its valid flag set fails that
check, and one beyond any road car's range fails at once; the fusion method then gives
no gradient from it (no KINEMATIC or FUSED VALID row) and answers with the force balance.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gradientd.config import load_config
from gradientd.estimation import make_estimator
from gradientd.estimation.fusion import FORCE_BALANCE
from gradientd.estimation.fusion_checks import AccelGainCheck, FrozenCheck
from gradientd.estimation.fusion_options import FusionOptions
from gradientd.samples import Sample, Signal
from gradientd.sim import build_drive

CONFIG = Path(__file__).resolve().parents[2] / "configs" / "sim-xkr-fusion.yaml"
ONSET_S, END_S = 60.0, 200.0


def _check() -> AccelGainCheck:
    """The check with the defaults of estimator.fusion."""
    o = FusionOptions()
    return AccelGainCheck(
        o.gain_highpass_s,
        o.gain_time_constant_s,
        o.gain_min_excitation_mps2,
        o.gain_min,
        o.gain_max,
        o.gain_min_correlation,
        o.max_abs_fx_mps2,
        o.gain_hold_s,
    )


def _motion(seed: int, n: int = 3000, dt: float = 0.02) -> tuple[np.ndarray, np.ndarray]:
    """A car's acceleration: a random sum of slow swings of 0.5-2 m/s^2 (0.05-0.5 Hz)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * dt
    a = np.zeros(n)
    for _ in range(6):
        f, amp, ph = rng.uniform(0.05, 0.5), rng.uniform(0.3, 1.0), rng.uniform(0, 2 * np.pi)
        a += amp * np.sin(2 * np.pi * f * t + ph)
    return t, a


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), gain=st.floats(0.8, 1.2), noise=st.floats(0.0, 0.05))
def test_a_sound_accelerometer_passes(seed: int, gain: float, noise: float) -> None:
    t, a = _motion(seed)
    rng = np.random.default_rng(seed + 1)
    grade = 0.3 * np.sin(2 * np.pi * 0.01 * t)  # the road: slow
    check = _check()
    for ti, ai, gi in zip(t, a, grade, strict=True):
        check.step(float(ti), float(ai), float(gain * ai + gi + rng.normal(0.0, noise)))
    assert check.count == 0, (check.gain, check.corr)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), kind=st.sampled_from(["flip", "zero", "garbage", "tenth"]))
def test_an_accelerometer_that_does_not_follow_dv_dt_fails(seed: int, kind: str) -> None:
    t, a = _motion(seed)
    rng = np.random.default_rng(seed + 2)
    y = {
        "flip": -a,
        "zero": np.zeros_like(a),
        "garbage": rng.uniform(-5.0, 5.0, a.size),
        "tenth": 0.1 * a,
    }[kind]
    check = _check()
    for ti, ai, yi in zip(t, a, y, strict=True):
        check.step(float(ti), float(ai), float(yi))
    assert check.count >= 1 and check.holding(float(t[-1]))


def test_out_of_range_fails_at_once_and_holds_until_seen_right_again() -> None:
    check = _check()
    check.reading(10.0, 20.0)
    assert check.count == 1 and check.holding(10.0) and check.holding(20.0)  # sticky
    t, a = _motion(7)
    for ti, ai in zip(t + 20.0, a, strict=True):
        check.step(float(ti), float(ai), float(ai))  # sound again, with excitation
    assert not check.holding(float(t[-1] + 20.0))


@pytest.mark.parametrize("flip", [False, True])
def test_rows_left_out_are_skipped_over_not_a_restart(flip: bool) -> None:
    """A launch shifts every second or two: with 0.8 s of every 1.5 s left out (each a
    gap()), the check still settles, passes a sound accelerometer and fails a flipped
    one (a restart at each gap would need 2 x gain_highpass_s in one gear: never here)."""
    t, a = _motion(11)
    check = _check()
    for ti, ai in zip(t, a, strict=True):
        if float(ti) % 1.5 < 0.8:
            check.gap()
        else:
            check.step(float(ti), float(ai), float(-ai if flip else ai))
    assert check.gain == check.gain  # evaluated
    assert (check.count >= 1) is flip, (check.gain, check.corr)


def test_a_reading_frozen_while_moving_stays_unused_through_a_stop() -> None:
    """Frozen while moving (frozen_s), then a stop (at rest a sound reading may hold
    still): the same value is still not a reading after the stop, until it changes."""
    check = FrozenCheck(1.0, 1.0)
    fresh = [check.fresh(t, 0.5, True, 10.0) for t in np.arange(0.0, 1.5, 0.02)]
    assert fresh[0] and not fresh[-1]
    assert not any(check.fresh(t, 0.5, True, 0.0) for t in np.arange(1.5, 5.0, 0.02))
    assert not check.fresh(5.0, 0.5, True, 10.0)
    assert check.fresh(5.02, 0.51, True, 10.0)


@pytest.fixture(scope="module")
def drive():
    config = load_config(CONFIG)
    d = build_drive("a_road", 0, END_S)
    return config, config.signals.samples_from_drive(d), d.truth


def _accel(samples, f) -> list[Sample]:
    out = []
    for s in samples:
        if s.signal is Signal.LONGITUDINAL_ACCEL and s.t_s >= ONSET_S:
            value = f(s.value)
            s = Sample(s.t_s, s.signal, value, tuple(value for _ in s.values))
        out.append(s)
    return out


@pytest.mark.parametrize(
    "fault, by",
    [
        pytest.param(lambda x: -x, "gain", id="sign_flip"),
        pytest.param(lambda x: 0.0, "frozen", id="zero"),
        pytest.param(lambda x: 20.0, "range", id="pinned_20"),
    ],
)
def test_no_gradient_from_a_wrong_accelerometer(drive, fault, by) -> None:
    """From its detection on (the gain check's, which needs dv/dt excited; a constant
    reading is frozen after frozen_s), no gradient from the accelerometer, and the force
    balance's VALID rows are the road's."""
    config, samples, truth = drive
    est = make_estimator(config.vehicle, config.estimator)
    rows = [e for e in (est.push(s) for s in _accel(samples, fault)) if e is not None]
    check = est.method.accel_gain_check  # type: ignore[attr-defined]
    frozen_s = config.estimator.options.frozen_s  # type: ignore[union-attr]
    if by == "frozen":
        assert check.count == 0  # never fresh again: the kinematic side has no input
        detected = ONSET_S + frozen_s
    else:
        assert check.count == 1 and check.t_episode >= ONSET_S
        detected = check.t_episode
        if by == "range":
            assert check.t_episode < ONSET_S + 0.1  # at its first reading
    after = [e for e in rows if e.t_s > detected + 0.1]
    assert after and all(e.source == FORCE_BALANCE for e in after if e.valid)
    off = [
        e
        for e in after
        if e.valid and abs(e.grade_deg - float(np.interp(e.t_s, truth.t_s, truth.grade_deg))) > 1.0
    ]
    assert len(off) <= 0.02 * len(after), (detected, len(off))


def test_a_clean_drive_never_fails(drive) -> None:
    config, samples, _ = drive
    est = make_estimator(config.vehicle, config.estimator)
    for s in samples:
        est.push(s)
    assert est.method.accel_gain_check.count == 0  # type: ignore[attr-defined]
    assert math.isfinite(est.method.accel_gain_check.gain)  # type: ignore[attr-defined]
