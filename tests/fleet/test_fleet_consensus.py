"""The drives' consensus per segment (gradientd.fleet.consensus): the gate, the sigma floor,
the honest sigma, the drives left out; and map matching's roads (mapmatch.split_roads)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gradientd.fleet import consensus, mapmatch
from gradientd.fleet.consensus import SIGMA_FLOOR_DEG, combine, screen_drives


def fleet(n_drives: int, n_seg: int = 200, sigma: float = 0.12, seed: int = 0):
    """Segment means of n drives of one road: the truth plus each drive's error (its own
    sigma, independent), and their sigmas."""
    rng = np.random.default_rng(seed)
    truth = 3.0 * np.sin(np.arange(n_seg) / 15.0)
    g = truth + rng.normal(0.0, sigma, (n_drives, n_seg))
    return truth, g, np.full(g.shape, sigma)


def test_without_outliers_the_gate_changes_nothing() -> None:
    """Clean drives: nothing gated out, the inverse-variance mean and its sigma as before."""
    _, g, sg = fleet(6, seed=1)
    robust, plain = combine(g, sg), combine(g, sg, gate=None)
    assert not robust.rejected.any()
    np.testing.assert_allclose(robust.grade_deg, plain.grade_deg)
    np.testing.assert_allclose(plain.sigma_deg, 0.12 / math.sqrt(6))
    # the honest sigma is never below the drives' own (Birge ratio >= 1)
    assert np.all(robust.sigma_deg >= plain.sigma_deg - 1e-15)


def test_one_drive_far_off_in_one_segment_is_gated_out_of_it() -> None:
    truth, g, sg = fleet(5, seed=2)
    g[3, 50] = truth[50] + 6.0  # a single bad segment mean (one spike in the drive)
    c = combine(g, sg)
    assert c.rejected[3, 50] and c.rejected.sum() == 1
    assert c.n_drives[50] == 4
    assert c.grade_deg[50] == pytest.approx(np.mean(np.delete(g[:, 50], 3)))


def test_a_tiny_sigma_is_floored_and_cannot_dominate() -> None:
    """A drive that says sigma 1e-9: weighed as SIGMA_FLOOR_DEG. At 89 deg it is gated out;
    0.15 deg off it moves the mean by its floored weight's share only, and where the noise
    takes it beyond 5 of its (floored) sigmas from the median, it is gated out there."""
    _, g, sg = fleet(5, seed=3)
    g[0, :], sg[0, :] = 89.0, 1e-9
    c = combine(g, sg)
    assert c.rejected[0].all()
    np.testing.assert_allclose(c.grade_deg, np.mean(g[1:], axis=0), atol=1e-12)
    _, g, sg = fleet(5, seed=4)
    g[0, :] += 0.15
    sg[0, :] = 1e-9
    c = combine(g, sg)
    w0 = 1 / SIGMA_FLOOR_DEG**2
    expected = (w0 * g[0] + np.sum(g[1:], axis=0) / 0.12**2) / (w0 + 4 / 0.12**2)
    kept = ~c.rejected[0]
    assert 0 < kept.mean() < 1 and kept.mean() > 0.9 and not c.rejected[1:].any()
    np.testing.assert_allclose(c.grade_deg[kept], expected[kept])
    np.testing.assert_allclose(c.grade_deg[~kept], np.mean(g[1:], axis=0)[~kept])
    assert np.all(c.sigma_deg >= 1 / math.sqrt(w0 + 4 / 0.12**2))


def test_two_drives_that_disagree_widen_the_sigma() -> None:
    """Two drives 1 deg apart at sigma 0.1 each: neither can be called wrong, but the sigma
    is not 0.07: the Birge ratio makes it as wide as their scatter says (0.5 deg)."""
    g = np.array([[1.0], [2.0]])
    sg = np.full(g.shape, 0.1)
    c = combine(g, sg)
    assert not c.rejected.any() and c.grade_deg[0] == pytest.approx(1.5)
    assert c.sigma_deg[0] == pytest.approx(0.5)
    assert combine(g, sg, gate=None).sigma_deg[0] == pytest.approx(0.1 / math.sqrt(2))


def test_without_sigmas_the_gate_uses_each_drives_spread() -> None:
    """The paper's method reports no sigma: the gate takes each drive's spread about the
    other drives' median over the road; one drive's spike is gated, the rest kept. The
    sigma: the drives' spread in the segment over sqrt(n), never below their spread over
    the road (two drives that agree by chance do not know the grade better)."""
    truth, g, _ = fleet(4, seed=5, sigma=0.4)
    sg = np.zeros(g.shape)
    g[2, 120] = truth[120] + 5.0
    c = combine(g, sg)
    assert c.rejected[2, 120]
    assert c.rejected.sum() <= 2  # 800 clean means, 5 sigma: a heavy tail at most
    assert c.grade_deg[120] == pytest.approx(np.mean(np.delete(g[:, 120], 2)))
    ok = ~c.rejected.any(axis=0)
    here = np.std(g, axis=0, ddof=1)
    road = np.sqrt(np.mean(consensus.drive_spreads(g, sg) ** 2))
    assert 0.4 < road < 0.4 * 1.3  # each drive's 0.4 and the others' median's error
    np.testing.assert_allclose(c.sigma_deg[ok], (np.maximum(here, road) / 2)[ok])
    g[:2, 60] = truth[60]  # two drives alone in a segment, agreeing exactly
    g[2:, 60] = np.nan
    c = combine(g, sg)
    assert c.sigma_deg[60] == pytest.approx(road / np.sqrt(2), rel=0.05)
    assert combine(g, sg, gate=None).sigma_deg[60] == 0.0  # as the map was


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    bad=st.floats(-89.0, 89.0).filter(lambda x: abs(x) > 2.0),
    bad_sigma=st.floats(1e-12, 1.0),
)
def test_one_bad_drive_of_five_moves_no_segment_far(seed, bad, bad_sigma) -> None:
    """Whatever one drive of five says (value, sigma), every segment stays within a few of
    the good drives' sigmas of their mean: the gate or the floor holds it."""
    truth, g, sg = fleet(5, n_seg=50, seed=seed)
    g[4] = truth + bad
    sg[4] = bad_sigma
    c = combine(g, sg)
    good = np.mean(g[:4], axis=0)
    assert np.all(np.abs(c.grade_deg - good) < 0.5)


def test_a_biased_drive_is_named_and_left_out_the_others_kept() -> None:
    _, g, sg = fleet(5, seed=6)
    g[2] += 2.9  # an accelerometer 0.5 m/s^2 off: asin(0.5 / 9.81)
    verdicts = screen_drives(g, sg, [f"d{i}" for i in range(5)])
    assert [v.name for v in verdicts if v.excluded] == ["d2"]
    bad = verdicts[2]
    assert bad.bias_deg == pytest.approx(2.9, abs=0.05) and bad.z > 15
    assert "drive d2 left out" in bad.line() and f"{bad.bias_deg:+.2f} deg" in bad.line()
    assert all(abs(v.z) < consensus.DRIVE_BIAS_GATE for v in verdicts if not v.excluded)


def test_two_bad_drives_of_seven_agreeing_with_each_other_are_both_left_out() -> None:
    truth, g, sg = fleet(7, seed=7)
    g[1] += 89.0 - truth
    g[5] += 89.0 - truth
    sg[1] = sg[5] = 1e-9
    verdicts = screen_drives(g, sg, [f"d{i}" for i in range(7)])
    assert [v.name for v in verdicts if v.excluded] == ["d1", "d5"]


def test_a_small_bias_within_the_drives_sigma_is_kept() -> None:
    """0.1 deg (an accelerometer 0.017 m/s^2 off): within what a 0.12 deg drive allows."""
    _, g, sg = fleet(5, seed=8)
    g[0] += 0.1
    assert not any(v.excluded for v in screen_drives(g, sg, list("abcde")))


def test_two_drives_are_not_judged() -> None:
    _, g, sg = fleet(2, seed=9)
    g[0] += 3.0
    verdicts = screen_drives(g, sg, ["a", "b"])
    assert not any(v.excluded for v in verdicts)
    assert all("too few" in v.reason and math.isnan(v.z) for v in verdicts)


def _line_track(name: str, north0_m: float, seed: int, length_m: float = 2000.0):
    """A drive along a straight road east at north0_m: GNSS fixes every 2 m, 1.5 m noise."""
    rng = np.random.default_rng(seed)
    d = np.arange(0.0, length_m, 2.0)
    n = d.size
    t = d / 10.0
    return mapmatch.DriveTrack(name, t, np.zeros(n), np.ones(n, bool), np.full(n, 0.1),
                               np.full(n, 10.0), d, d, d + rng.normal(0, 1.5, n),
                               north0_m + rng.normal(0, 1.5, n))  # fmt: skip


@pytest.mark.slow
def test_drives_of_different_roads_are_split_into_roads() -> None:
    opt = mapmatch.MatchSettings()
    a = [_line_track(f"a{i}", 0.0, i) for i in range(3)]
    b = [_line_track(f"b{i}", 500.0, 10 + i) for i in range(2)]
    roads = mapmatch.split_roads([b[0], a[0], a[1], b[1], a[2]], opt)
    assert [[t.name for t in r] for r in roads] == [["a0", "a1", "a2"], ["b0", "b1"]]
    assert mapmatch.road_share(b[0], mapmatch.trace_line(a[0], opt), opt) == 0.0
    # a drive on the road for a third of its length, then off it: a road of its own
    c = _line_track("c", 0.0, 20, length_m=1800.0)
    c.fix_north_m = np.where(c.fix_odo_m < 600.0, c.fix_north_m, 300.0 + c.fix_north_m)
    roads = mapmatch.split_roads([*a, c], opt)
    assert [[t.name for t in r] for r in roads] == [["a0", "a1", "a2"], ["c"]]
    # a longer drive that takes in the whole road and goes on: the drives lie on its road
    d = _line_track("d", 0.0, 21, length_m=6000.0)
    d.fix_north_m = np.where(d.fix_odo_m < 2000.0, d.fix_north_m, 300.0 + d.fix_north_m)
    assert [len(r) for r in mapmatch.split_roads([*a, d], opt)] == [4]
    # a drive with two GNSS fixes has no trace: it is on no road
    e = _line_track("e", 0.0, 22, length_m=4.0)
    assert [[t.name for t in r] for r in mapmatch.split_roads([e, *a], opt)] == [["a0", "a1", "a2"]]
