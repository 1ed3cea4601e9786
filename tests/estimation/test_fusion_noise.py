"""Tests for gradientd.estimation.fusion_noise: the kinematic side's noise from the road."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gradientd.estimation.fusion_noise import RoadNoise

DT = 0.02


def _run(diff: np.ndarray, model_var: float, tau: float = 3.0) -> list[float]:
    rn = RoadNoise(tau)
    out = []
    for k, d in enumerate(diff):
        rn.step(k * DT, float(d), model_var)
        out.append(rn.excess)
    return out


def test_a_smooth_road_within_its_model_adds_nothing() -> None:
    rng = np.random.default_rng(0)
    out = _run(0.3 + rng.normal(0.0, 0.02, 3000), model_var=0.03**2)  # a steady offset
    assert max(out[500:]) == 0.0


def test_a_rough_road_adds_what_its_shaking_exceeds_the_model_by() -> None:
    """s_k - s_f swinging +/-0.4 m/s^2 at 1.5 Hz (the body pitching over a broken
    surface): the excess is its variance (0.08) less the model's, within the running
    estimate's own scatter; it decays once the force balance is gone."""
    t = np.arange(6000) * DT
    out = _run(0.4 * np.sin(2.0 * math.pi * 1.5 * t), model_var=0.01)
    assert np.mean(out[1000:]) == pytest.approx(0.08 - 0.01, rel=0.15)
    rn = RoadNoise(3.0)
    for k in range(1000):
        rn.step(k * DT, 0.4 * math.sin(2.0 * math.pi * 1.5 * k * DT), 0.01)
    before = rn.excess
    rn.idle(1000 * DT + 3.0)
    assert rn.excess == pytest.approx(before * math.exp(-1.0), rel=0.02)


def test_the_smoother_passes_the_estimate_through_without_excess() -> None:
    rn = RoadNoise(3.0)
    assert rn.smooth(0.0, 0.1, 0.5, 1.0, 1e-4, 0.5) == 0.1
    assert rn.smooth(DT, 0.2, 0.5, 1.0, 1e-4, 0.5) == 0.2  # excess 0: s itself
