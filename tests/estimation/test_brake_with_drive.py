"""The brake_with_drive check (issue #25): a brake pressure while the engine drives hard.

A pressure stuck on while the car drives is tripped once the brake and the drive have
coincided for brake_drive_min_s, and the brake is then not believed until it reads
released; a change of pedals (a short overlap) is not; the streaming front end and its
batch twin decide it row by row alike.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gradientd.config import load_config
from gradientd.estimation import front_end_batch, make_estimator
from gradientd.samples import Sample, Signal, Status
from gradientd.sim import build_drive

CONFIG = Path(__file__).resolve().parents[2] / "configs" / "sim-xkr-calibrated.yaml"
BWD = "brake_with_drive"


@pytest.fixture(scope="module")
def base():
    config = load_config(CONFIG)
    samples = config.signals.samples_from_drive(build_drive("a_road", 0, 120.0))
    return config, samples


def _brake(samples, t0: float, t1: float, bar: float) -> list[Sample]:
    """The brake pressure reads `bar` from t0 to t1, whatever the car does."""
    return [
        Sample(s.t_s, s.signal, bar)
        if s.signal is Signal.BRAKE_PRESSURE and t0 <= s.t_s < t1
        else s
        for s in samples
    ]


def _stream(config, samples):
    est = make_estimator(config.vehicle, config.estimator)
    out = [e for e in (est.push(s) for s in samples) if e is not None]
    return out


def _high_load_stretch(config, samples, seconds: float) -> float:
    """The start of the first `seconds` long stretch above 0.3 of the engine's envelope."""
    fb = front_end_batch(samples, config.vehicle, config.estimator)
    assert fb.torque_nm is not None
    engine = config.vehicle.engine
    assert engine is not None
    hard = (fb.torque_nm > 0.3 * engine.max_torque_nm) & (fb.speed_mps >= 10.0)
    t = fb.t_s
    start = None
    for i in range(t.size):
        if hard[i]:
            start = t[i] if start is None else start
            if t[i] - start >= seconds:
                return float(start)
        else:
            start = None
    pytest.skip("no stretch of hard driving in this drive")


def test_clean_drive_never_trips(base) -> None:
    config, samples = base
    fb = front_end_batch(samples, config.vehicle, config.estimator)
    assert BWD not in fb.reason


def test_a_pressure_stuck_on_trips_and_holds_until_released(base) -> None:
    config, samples = base
    t_hard = _high_load_stretch(config, samples, 1.0)
    stuck_from, stuck_to = t_hard - 5.0, t_hard + 40.0
    faulty = _brake(samples, stuck_from, stuck_to, 15.0)
    fb = front_end_batch(faulty, config.vehicle, config.estimator)
    reasons = np.array(fb.reason, dtype=object)
    tripped = np.flatnonzero(reasons == BWD)
    assert tripped.size, "a brake stuck at 15 bar through hard driving is not caught"
    t_trip = fb.t_s[tripped[0]]
    min_s = config.estimator.plausibility.brake_drive_min_s
    # not before the pressure has coincided with the drive for min_s; at the latest
    # min_s into the hard stretch
    assert stuck_from + min_s - 0.05 <= t_trip <= t_hard + min_s + 0.5
    # from the trip to the end of the fault: no VALID row (the pressure never reads released)
    during = (fb.t_s >= t_trip) & (fb.t_s < stuck_to)
    assert not np.any(fb.valid[during])
    assert np.all(fb.status[during & (reasons == BWD)] == int(Status.IMPLAUSIBLE_INPUT))
    # released (the real pressure again, mostly 0): believed again
    after = fb.t_s >= stuck_to + 2.0
    assert np.any(fb.valid[after])
    assert not np.any(reasons[after] == BWD)


def test_a_change_of_pedals_does_not_trip(base) -> None:
    config, samples = base
    t_hard = _high_load_stretch(config, samples, 1.0)
    min_s = config.estimator.plausibility.brake_drive_min_s
    short = _brake(samples, t_hard, t_hard + 0.6 * min_s, 10.0)
    fb = front_end_batch(short, config.vehicle, config.estimator)
    assert BWD not in fb.reason


@pytest.mark.slow  # 15 drives through both front ends: the full run (scripts/test.sh)
@settings(max_examples=15, deadline=None)
@given(
    start=st.floats(0.0, 100.0),
    length=st.floats(0.0, 8.0),
    bar=st.sampled_from([0.0, 1.5, 2.5, 6.0, 15.0]),
)
def test_streaming_and_batch_decide_alike(base, start, length, bar) -> None:
    config, samples = base
    faulty = _brake(samples, start, start + length, bar)
    stream = _stream(config, faulty)
    fb = front_end_batch(faulty, config.vehicle, config.estimator)
    assert len(stream) == len(fb.reason)
    assert [e.reason for e in stream] == list(fb.reason)
    assert [int(e.status) for e in stream] == fb.status.tolist()
