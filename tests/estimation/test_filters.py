"""Tests for gradientd.estimation.filters: the least-squares differentiator and its batch twin."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gradientd.estimation.filters import (
    MIN_SPAN_S,
    RangeWindow,
    SlopeWindow,
    range_window_batch,
    slope_window_batch,
    window_starts,
)


def run(t, y1, y2, window_s=0.5, max_samples=64):
    w = SlopeWindow(window_s, max_samples)
    out = []
    for a, b, c in zip(t, y1, y2, strict=True):
        w.push(a, b, c)
        out.append(w.slopes())
    return out


def test_linear_signal_exact_with_irregular_epoch_timestamps() -> None:
    rng = np.random.default_rng(1)
    t = 1.7e9 + np.cumsum(rng.uniform(0.005, 0.035, 200))
    y1 = 3.0 + 0.7 * (t - t[0])
    y2 = -2.0 * (t - t[0])
    out = run(t, y1, y2)
    assert out[0] is None
    for s in out[5:]:
        assert s[0] == pytest.approx(0.7, abs=1e-6) and s[1] == pytest.approx(-2.0, abs=1e-6)


def test_quadratic_gives_derivative_at_window_mean_time() -> None:
    # constant acceleration 1.5 m/s^2: slope is exact at the mean time -> lag = t_k - mean(t)
    t = np.arange(0, 5, 0.02)
    v = 10 + 0.75 * t**2
    out = run(t, v, v)
    k = 200
    inside = t[(t > t[k] - 0.5) & (t <= t[k])]
    assert out[k][0] == pytest.approx(1.5 * inside.mean(), rel=1e-9)
    assert t[k] - inside.mean() == pytest.approx(0.24)  # lag about window_s / 2


def test_quantised_speed_noise_is_small() -> None:
    # 0.01 km/h steps at 20 ms: a naive difference jumps by 0.14 m/s^2
    rng = np.random.default_rng(2)
    t = np.arange(0, 60, 0.02) + rng.normal(0, 0.001, 3000)
    t.sort()
    q = 0.01 / 3.6
    v = np.round((15 + 0.2 * t) / q) * q
    naive = np.diff(v) / np.diff(t)
    assert np.abs(naive - 0.2).max() > 0.1
    out = np.array([s[0] for s in run(t, v, v)[100:]])
    assert np.abs(out - 0.2).max() < 0.02
    assert np.std(out) < 0.005


@pytest.mark.parametrize(("f_t", "gain"), [(0.32, 0.9), (0.58, 0.707), (1.43, 0.02)])
def test_documented_frequency_response(f_t, gain) -> None:
    window = 0.5
    f = f_t / window
    t = np.arange(0, 20, 0.02)
    v = np.sin(2 * np.pi * f * t) / (2 * np.pi * f)  # derivative has amplitude 1
    out = np.array([s[0] if s else 0.0 for s in run(t, v, v, window)])[200:]
    assert np.abs(out).max() == pytest.approx(gain, abs=0.02)


def test_window_limits_and_reset() -> None:
    w = SlopeWindow(0.5, 10)
    for i in range(40):
        w.push(i * 0.02, float(i), 0.0)
    assert len(w) == 10  # max_samples
    w2 = SlopeWindow(0.1, 100)
    for i in range(40):
        w2.push(i * 0.02, float(i), 0.0)
    assert len(w2) == 5 and w2.span_s() == pytest.approx(0.08)
    w2.reset()
    assert len(w2) == 0 and w2.slopes() is None and w2.span_s() == 0.0


def test_too_short_window_gives_none() -> None:
    w = SlopeWindow(0.5, 10)
    w.push(1.0, 1.0, 1.0)
    assert w.slopes() is None
    w.push(1.0 + MIN_SPAN_S / 2, 2.0, 2.0)
    assert w.slopes() is None
    w.push(1.0 + 2 * MIN_SPAN_S, 2.0, 2.0)
    assert w.slopes() is not None


def test_batch_equals_streaming_with_segments() -> None:
    rng = np.random.default_rng(4)
    n = 500
    t = np.cumsum(rng.choice([0.0, 0.0005, 0.01, 0.02, 0.03, 0.3], n))
    y1 = rng.normal(0, 1, n).cumsum()
    y2 = rng.normal(0, 5, n)
    resets = rng.random(n) < 0.03
    resets[0] = True
    seg = np.maximum.accumulate(np.where(resets, np.arange(n), 0))
    w = SlopeWindow(0.2, 7)
    stream = []
    for k in range(n):
        if resets[k]:
            w.reset()
        w.push(t[k], y1[k], y2[k])
        stream.append(w.slopes())
    starts = window_starts(t, seg, 0.2, 7)
    s1, s2, ok = slope_window_batch(t, y1, y2, starts)
    for k in range(n):
        if stream[k] is None:
            assert not ok[k]
        else:
            assert ok[k] and s1[k] == stream[k][0] and s2[k] == stream[k][1]


@pytest.mark.slow
@settings(max_examples=60, deadline=None)
@given(
    dts=st.lists(st.floats(0.001, 0.3), min_size=1, max_size=120),
    xs=st.lists(st.floats(-50.0, 50.0), min_size=120, max_size=120),
    t0=st.sampled_from([0.0, 1.7e9, 6.4e16]),
    cut=st.integers(0, 119),
)
def test_range_window_is_max_minus_min_and_its_batch_twin_agrees(dts, xs, t0, cut) -> None:
    """max - min over (t - window, t], the newest sample always in (also where t - window
    rounds to t at huge epoch times); the batch twin the same, a segment restarting it."""
    t = t0 + np.cumsum(dts)
    x = np.array(xs[: len(t)])
    cut = min(cut, len(t) - 1)
    seg = np.where(np.arange(len(t)) >= cut, cut, 0)
    w = RangeWindow(0.5)
    stream = []
    for i in range(len(t)):
        if i == cut and cut > 0:
            w.reset()
        stream.append(w.push(float(t[i]), float(x[i])))
    for i in range(len(t)):
        inside = [x[k] for k in range(seg[i], i + 1) if t[k] > t[i] - 0.5 or k == i]
        assert stream[i] == pytest.approx(max(inside) - min(inside))
    np.testing.assert_allclose(range_window_batch(t, x, 0.5, seg), stream)
