"""Tests for gradientd.estimation.kalman: the scalar update against numpy's matrix form."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from gradientd.estimation.kalman import Kalman

N = 4


def _filter(p: np.ndarray, x: np.ndarray) -> Kalman:
    kf = Kalman(x.tolist(), [0.0] * len(x))
    kf.p = [list(map(float, row)) for row in p]
    return kf


def _joseph(p, x, h, innovation, r, hold):
    """The update with gain K (K[hold] = 0: a Schmidt "consider" state) in Joseph form,
    P+ = (I - K H) P (I - K H)^T + K r K^T, valid for any gain."""
    ph = p @ h
    s = h @ ph + r
    k = ph / s
    if hold >= 0:
        k[hold] = 0.0
    a = np.eye(len(x)) - np.outer(k, h)
    return x + k * innovation, a @ p @ a.T + r * np.outer(k, k)


spd = st.lists(st.floats(-1.0, 1.0), min_size=N * N, max_size=N * N).map(
    lambda v: np.array(v).reshape(N, N) @ np.array(v).reshape(N, N).T + 0.1 * np.eye(N)
)


@settings(max_examples=200, deadline=None)
@given(
    p=spd,
    h=st.lists(st.floats(-2.0, 2.0), min_size=N, max_size=N),
    innovation=st.floats(-1.0, 1.0),
    r=st.floats(0.01, 1.0),
    hold=st.integers(-1, N - 1),
)
def test_update_and_consider_state_match_the_matrix_form(p, h, innovation, r, hold) -> None:
    x = np.linspace(0.1, 0.4, N)
    kf = _filter(p, x)
    rows = [(i, hi) for i, hi in enumerate(h) if hi != 0.0]
    assert kf.update(rows, innovation, r, gate=1e9, hold=hold)
    want_x, want_p = _joseph(p, x, np.array(h), innovation, r, hold)
    np.testing.assert_allclose(kf.x, want_x, atol=1e-9)
    np.testing.assert_allclose(np.array(kf.p), want_p, atol=1e-9)
    if hold >= 0:  # a consider state keeps its value and its variance
        assert kf.x[hold] == x[hold]
        assert kf.p[hold][hold] == p[hold][hold]


def test_a_consider_state_still_widens_the_others_gain_denominator() -> None:
    """Its uncertainty enters the innovation's variance: the others learn less than if
    it were known exactly (the point of considering rather than ignoring it)."""
    p = np.diag([1.0, 1.0])
    considered = _filter(p, np.zeros(2))
    considered.update([(0, 1.0), (1, 1.0)], 1.0, 1.0, gate=1e9, hold=1)
    known = _filter(np.diag([1.0, 0.0]), np.zeros(2))
    known.update([(0, 1.0), (1, 1.0)], 1.0, 1.0, gate=1e9)
    assert considered.x[1] == 0.0
    assert 0.0 < considered.x[0] < known.x[0]


@settings(max_examples=100, deadline=None)
@given(p=spd, c=st.floats(-3.0, 3.0), ij=st.sampled_from([(0, 1), (2, 0), (3, 1), (1, 3)]))
def test_integrate_is_the_matrix_prediction(p, c, ij) -> None:
    """x_i += c x_j: x <- F x, P <- F P F^T with F = I + c e_i e_j^T."""
    i, j = ij
    x = np.linspace(0.1, 0.4, N)
    kf = _filter(p, x)
    kf.integrate(i, j, c)
    f = np.eye(N)
    f[i, j] += c
    np.testing.assert_allclose(kf.x, f @ x, atol=1e-12)
    np.testing.assert_allclose(np.array(kf.p), f @ p @ f.T, atol=1e-9)


@settings(max_examples=100, deadline=None)
@given(p=spd, a=st.floats(0.0, 1.0), q=st.floats(0.0, 2.0), i=st.integers(0, N - 1))
def test_decay_is_the_gauss_markov_prediction(p, a, q, i) -> None:
    x = np.linspace(0.1, 0.4, N)
    kf = _filter(p, x)
    kf.decay(i, a, q)
    f = np.eye(N)
    f[i, i] = a
    want = f @ p @ f.T
    want[i, i] += q
    np.testing.assert_allclose(kf.x, f @ x, atol=1e-12)
    np.testing.assert_allclose(np.array(kf.p), want, atol=1e-9)
