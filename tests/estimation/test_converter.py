"""Tests for gradientd.estimation.converter: the converter's learned capacity and state gate."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from gradientd.estimation.converter import SEEN_ROWS, ConverterMap, converter_map_batch

_RPM = 2.0 * math.pi / 60.0
CAP = 2.2e-3  # N m / (rad/s)^2: 116 N m at 2200 rpm


def test_an_unseen_speed_ratio_is_not_known_until_driven_steadily() -> None:
    cm = ConverterMap(0.86)
    w = 2000.0 * _RPM
    t = 0.0
    # never seen at SR 0.62: not a state the model knows
    assert not cm.step(t, 0.62, 2000.0, CAP * w * w, steady=False)
    for _ in range(SEEN_ROWS + 1):
        t += 0.02
        cm.step(t, 0.62, 2000.0, CAP * w * w, steady=True)
    assert cm.step(t + 0.02, 0.63, 2000.0, CAP * w * w, steady=False)
    assert abs(cm.learned()[12][1] - CAP) < 1e-9
    # the same speed ratio, the torque 60 % over what the capacity says (a flare, the
    # lock-up slipping): not known either
    assert not cm.step(t + 0.04, 0.62, 2000.0, 1.6 * CAP * w * w, steady=False)
    # a speed ratio a kickdown reaches and ordinary driving did not
    assert not cm.step(t + 0.06, 0.3, 2000.0, CAP * w * w, steady=False)
    # coupled (at or above the coupling point): nothing to check
    assert cm.step(t + 0.08, 0.9, 2000.0, CAP * w * w, steady=False)


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    n=st.integers(1, 400),
)
def test_batch_twin_agrees_with_streaming(seed, n) -> None:
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.uniform(0.005, 0.05, n))
    sr = np.clip(0.55 + np.cumsum(rng.normal(0.0, 0.01, n)), 0.0, 1.0)
    rpm = np.clip(1800.0 + np.cumsum(rng.normal(0.0, 10.0, n)), 600.0, 6000.0)
    torque = CAP * (rpm * _RPM) ** 2 * rng.uniform(0.8, 1.2, n)
    steady = rng.uniform(size=n) < 0.8
    active = rng.uniform(size=n) < 0.9
    cm = ConverterMap(0.86)
    want = np.ones(n, dtype=bool)
    for i in np.flatnonzero(active):
        want[i] = cm.step(t[i], sr[i], rpm[i], torque[i], bool(steady[i]))
    got = converter_map_batch(t, sr, rpm, torque, steady, active, 0.86)
    np.testing.assert_array_equal(got, want)
