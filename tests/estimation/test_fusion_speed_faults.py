"""The fusion method's kinematic side under a wrong wheel speed (issue #25).

The kinematic gradient is the accelerometer less dv/dt of the wheel speed: a speed read in
the wrong unit, frozen or saturated makes it wrong while the accelerometer is right. The
front end sees such a speed against the engine through the gear's ratio; where it says
so (IMPLAUSIBLE_INPUT, reason wheel_speeds or gear_ratio) the fusion method
gives no VALID estimate either, and never one of a gradient beyond the front end's
envelope (estimator.envelope.max_abs_grade_deg).
"""

from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gradientd.config import load_config
from gradientd.estimation import front_end_batch, make_estimator
from gradientd.samples import Sample, Signal
from gradientd.sim import build_drive

CONFIG = Path(__file__).resolve().parents[2] / "configs" / "sim-xkr-fusion.yaml"
SPEED_REASONS = {"wheel_speeds", "gear_ratio"}


@pytest.fixture(scope="module")
def base():
    config = load_config(CONFIG)
    return config, config.signals.samples_from_drive(build_drive("a_road", 0, 120.0))


def _speed(samples, t0: float, t1: float, scale: float, frozen: bool) -> list[Sample]:
    """The vehicle speed from t0 to t1 times `scale`, or held at its value at t0."""
    out, held = [], None
    for s in samples:
        if s.signal is Signal.VEHICLE_SPEED and t0 <= s.t_s < t1:
            held = s.value if held is None else held
            value = held if frozen else s.value * scale
            s = Sample(s.t_s, s.signal, value, tuple(value for _ in s.values))
        out.append(s)
    return out


def _run(config, samples):
    est = make_estimator(config.vehicle, config.estimator)
    stream = [e for e in (est.push(s) for s in samples) if e is not None]
    front = front_end_batch(samples, config.vehicle, config.estimator)
    assert len(stream) == len(front.reason)
    return stream, front


def test_a_speed_in_the_wrong_unit_gives_no_valid_where_the_front_end_doubts_it(base) -> None:
    config, samples = base
    stream, front = _run(config, _speed(samples, 40.0, 80.0, 1.609, False))  # km/h as mph
    doubted = [i for i, r in enumerate(front.reason) if r in SPEED_REASONS]
    assert doubted, "the front end never doubted a speed 1.6x too high"
    assert not any(stream[i].valid for i in doubted)


@pytest.mark.slow  # 12 drives through the fusion method: the full run (scripts/test.sh)
@settings(max_examples=12, deadline=None)
@given(
    start=st.floats(10.0, 90.0),
    length=st.floats(1.0, 30.0),
    scale=st.sampled_from([0.278, 0.621, 1.609, 3.6]),
    frozen=st.booleans(),
)
def test_no_valid_estimate_beyond_the_envelope_or_where_the_speed_is_doubted(
    base, start, length, scale, frozen
) -> None:
    config, samples = base
    stream, front = _run(config, _speed(samples, start, start + length, scale, frozen))
    max_deg = config.estimator.envelope.max_abs_grade_deg
    for e, reason in zip(stream, front.reason, strict=True):
        if e.valid:
            assert abs(e.grade_deg) <= max_deg, e
            assert reason not in SPEED_REASONS, (e, reason)
