"""Estimate.suspect (issue #25): the input a failed check no longer trusts, named.

On a clean drive no input is named by any method; a brake pressure stuck on through hard
driving names the brake on every method, on every row it is held suspect (fusion's VALID
rows from the accelerometer and the wheels included); an accelerometer pinned at +20
m/s^2 with its valid flag set names the accelerometer, and fusion's VALID rows then come
from the force balance alone.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from gradientd.config import load_config
from gradientd.estimation import front_end_batch, make_estimator
from gradientd.estimation.fusion import FORCE_BALANCE
from gradientd.estimation.suspects import SUSPECT_BY_REASON
from gradientd.samples import Estimate, Sample, Signal, Status
from gradientd.sim import build_drive

FUSION = Path(__file__).resolve().parents[2] / "configs" / "sim-xkr-fusion.yaml"
METHODS = ("mangan2007", "robust", "fusion")


@pytest.fixture(scope="module")
def drive():
    config = load_config(FUSION)
    drive = build_drive("a_road", 0, 120.0)
    return config, drive, config.signals.samples_from_drive(drive)


def _run(config, method: str, samples: list[Sample]) -> list[Estimate]:
    settings = config.estimator
    if method != settings.method:
        settings = dataclasses.replace(settings, method=method)
    est = make_estimator(config.vehicle, settings)
    return [e for e in (est.push(s) for s in samples) if e is not None]


def _set(samples: list[Sample], signal: Signal, t0: float, t1: float, value: float):
    return [
        Sample(s.t_s, s.signal, value) if s.signal is signal and t0 <= s.t_s < t1 else s
        for s in samples
    ]


@pytest.mark.parametrize("method", METHODS)
def test_a_clean_drive_names_no_input(drive, method) -> None:
    config, _, samples = drive
    out = _run(config, method, samples)
    assert sum(e.valid for e in out) > 1000
    assert [e for e in out if e.suspect is not None] == []


@pytest.mark.parametrize("method", METHODS)
def test_a_brake_stuck_on_names_the_brake(drive, method) -> None:
    config, _, samples = drive
    # 15 bar from 20 s to the end: the a_road drive drives hard (over 0.2 of the
    # engine's envelope) for the check's half second well before then
    out = _run(config, method, _set(samples, Signal.BRAKE_PRESSURE, 20.0, 1e9, 15.0))
    named = [e for e in out if e.suspect is Signal.BRAKE_PRESSURE]
    assert len(named) > 1000
    # every row of the check is named (fusion's own rows carry no front-end reason)
    assert all(e.suspect is Signal.BRAKE_PRESSURE for e in out if e.reason == "brake_with_drive")
    t_trip = named[0].t_s
    after = [e for e in out if e.t_s >= t_trip]
    # from the first trip on, no row names another input, and no row is VALID from the
    # force balance (which the brake feeds)
    assert {e.suspect for e in after} <= {Signal.BRAKE_PRESSURE, None}
    assert not any(e.valid and e.source == FORCE_BALANCE for e in after)
    if method == "fusion":
        # the accelerometer and the wheels still give the gradient, the brake named
        kinematic = [e for e in after if e.valid]
        assert kinematic and all(e.suspect is Signal.BRAKE_PRESSURE for e in kinematic)


def test_an_accelerometer_pinned_at_20_names_the_accelerometer(drive) -> None:
    config, drive_data, samples = drive
    onset = 30.0
    out = _run(config, "fusion", _set(samples, Signal.LONGITUDINAL_ACCEL, onset, 1e9, 20.0))
    after = [e for e in out if e.t_s >= onset + 1.0]
    assert after and all(e.suspect is Signal.LONGITUDINAL_ACCEL for e in after)
    valid = [e for e in after if e.valid]
    assert len(valid) > 1000  # the force balance goes on ...
    assert all(e.source == FORCE_BALANCE for e in valid)  # ... alone
    t = np.array([e.t_s for e in valid])
    truth = np.interp(t, drive_data.truth.t_s, drive_data.truth.grade_deg)
    errors = np.abs(np.array([e.grade_deg for e in valid]) - truth)
    print(f"force balance alone: MAE {errors.mean():.3f} deg, max {errors.max():.2f}")
    assert errors.mean() < 0.5 and np.mean(errors > 1.0) < 0.01


def test_the_named_checks_name_one_input_each() -> None:
    """Only checks that point at one input name it (estimation/suspects.py)."""
    assert set(SUSPECT_BY_REASON) == {
        "wheel_speeds", "engine_speed", "turbine_speed", "torque_envelope", "brake_with_drive"
    }  # fmt: skip


def test_streaming_and_batch_name_alike(drive) -> None:
    """The paper method's rows are the front end's: its batch twin names row by row what
    streaming names, across a stale brake (the latch kept) and its release."""
    config, _, samples = drive
    faulty = _set(samples, Signal.BRAKE_PRESSURE, 20.0, 70.0, 15.0)
    # the brake message lost for 2 s while held suspect: INPUT_STALE rows, latch kept
    faulty = [s for s in faulty if not (s.signal is Signal.BRAKE_PRESSURE and 40.0 <= s.t_s < 42.0)]
    stream = _run(config, "mangan2007", faulty)
    fb = front_end_batch(faulty, config.vehicle, config.estimator)
    assert len(fb.suspect) == len(stream)
    assert tuple(e.suspect for e in stream) == fb.suspect
    named = [e for e in stream if e.suspect is not None]
    assert named and any(e.status is Status.INPUT_STALE for e in named)
    assert any(e.suspect is None for e in stream if e.t_s > 72.0)  # released: trusted again
