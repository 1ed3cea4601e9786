"""Tests for gradientd.estimation.benchmark: the inclinometer benchmark with acceleration
correction."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from est_synth import synth_drive, truth_at

from gradientd.estimation.benchmark import (
    BenchmarkParams,
    GradientBenchmark,
    benchmark_batch,
    calibrate_benchmark,
)
from gradientd.model.params import GRAVITY_MPS2, parse_vehicle
from gradientd.samples import Sample, Signal
from gradientd.validate import parse_yaml

CONFIG = Path(__file__).resolve().parents[2] / "configs" / "jaguar-xkr.yaml"
VEHICLE = parse_vehicle(parse_yaml(CONFIG.read_text(), CONFIG).section("vehicle"))
PITCH = 0.3  # deg of body pitch per m/s^2 in the synthetic drive


def _grade(s_m: float) -> float:
    return 0.0 if s_m < 900.0 else 3.0 * math.sin(2 * math.pi * (s_m - 900.0) / 700.0)


@pytest.fixture(scope="module")
def drive():
    # level first (about 60 s) with lively speed changes, then hills
    return synth_drive(
        VEHICLE,
        duration_s=150.0,
        seed=21,
        grade_deg=_grade,
        target=lambda t: 15.0 + 4.0 * math.sin(2 * math.pi * t / 12.0),
        inclinometer=True,
        pitch_deg_per_mps2=PITCH,
        vibration_deg=0.8,
    )


def stream(samples, params):
    b = GradientBenchmark(params)
    out = []
    for s in samples:
        g = b.push(s)
        if s.signal is Signal.VEHICLE_SPEED:
            out.append((s.t_s, g))
    return out


def test_raw_inclinometer_is_dominated_by_acceleration(drive) -> None:
    raw = np.array([s.value for s in drive.samples if s.signal is Signal.INCLINOMETER])
    t = np.array([s.t_s for s in drive.samples if s.signal is Signal.INCLINOMETER])
    err = raw - truth_at(drive.truth, t, "grade_deg")
    assert np.abs(err).max() > 5.0  # accelerations of ~2 m/s^2 read as ~12 deg


def test_calibration_finds_gain_and_zero_and_corrects(drive) -> None:
    res = benchmark_batch(drive.samples, BenchmarkParams())
    level = res.t_s < 55.0
    p = calibrate_benchmark(res, level)
    expected_gain = 1.0 + GRAVITY_MPS2 * math.radians(PITCH)
    assert p.gain == pytest.approx(expected_gain, abs=0.01)
    assert abs(p.zero_deg) < 0.05
    res = benchmark_batch(drive.samples, p)
    hills = res.ok & (res.t_s > 70.0)
    # lag of the 1 s window: compare with the truth half a window earlier
    truth = truth_at(drive.truth, res.t_s - 0.5, "grade_deg")
    err = res.grade_deg[hills] - truth[hills]
    assert np.abs(err).mean() < 0.15  # the paper's benchmark: 0.15 deg on steady runs
    uncorrected = benchmark_batch(drive.samples, BenchmarkParams(gain=0.0))
    err0 = uncorrected.grade_deg[hills] - truth[hills]
    assert np.abs(err0).mean() > 5 * np.abs(err).mean()


def test_streaming_equals_batch(drive) -> None:
    p = BenchmarkParams(gain=1.05, zero_deg=0.1)
    samples = list(drive.samples[:30000])
    # a gap in the inclinometer and some garbage
    samples = [s for s in samples if not (s.signal is Signal.INCLINOMETER and 20 < s.t_s < 21)]
    samples.insert(100, Sample(math.nan, Signal.INCLINOMETER, 1.0))
    samples.insert(200, Sample(0.0, Signal.INCLINOMETER, 1.0))  # out of order
    samples.insert(300, Sample(3.0, Signal.INCLINOMETER, 120.0))  # out of range
    out = stream(samples, p)
    res = benchmark_batch(samples, p)
    assert len(out) == len(res.t_s)
    for (t, g), t2, g2, ok in zip(out, res.t_s, res.grade_deg, res.ok, strict=True):
        assert t == t2 and (g is not None) == ok
        if ok:
            assert g == pytest.approx(g2, abs=1e-9)
    gap = (res.t_s > 20.6) & (res.t_s < 21.0)
    assert gap.any() and not res.ok[gap].any()


def test_calibration_needs_level_rows(drive) -> None:
    res = benchmark_batch(drive.samples[:2000])
    with pytest.raises(ValueError, match="level"):
        calibrate_benchmark(res, np.zeros(len(res.t_s), bool))
