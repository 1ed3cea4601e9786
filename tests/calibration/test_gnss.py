"""Tests for gradientd.calibration.gnss: the GNSS gradient and the wheel speeds' scale from
synthetic drives with a known road and a GNSS receiver's realistic errors (a slowly
wandering error of metres, white noise, loss of fix, bad fixes), seeded."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gradientd.calibration.gnss import (
    GnssFixes,
    fixes_from_samples,
    grade_profile,
    odometer_m,
    speed_scale,
)
from gradientd.samples import Sample, Signal

LAT0, LON0 = 52.2, -1.6
R_NORTH, R_EAST = 6_375_410.0, 6_391_320.0 * math.cos(math.radians(LAT0))  # WGS84 radii


def gauss_markov(rng: np.random.Generator, n: int, sigma: float, tau_s: float, dt: float):
    rho = math.exp(-dt / tau_s)
    x = np.empty(n)
    x[0] = rng.normal(0.0, sigma)
    w = rng.standard_normal(n) * sigma * math.sqrt(1.0 - rho * rho)
    for i in range(1, n):
        x[i] = rho * x[i - 1] + w[i]
    return x


def road_grade_rad(s_m: np.ndarray) -> np.ndarray:
    """Rolling hills: +/-3 deg over 1.2 km, a 5 deg climb, and ripples of 250 m."""
    g = 3.0 * np.sin(2 * np.pi * s_m / 1200.0) + 0.8 * np.sin(2 * np.pi * s_m / 250.0)
    g = g + np.where((s_m > 4000.0) & (s_m < 5000.0), 5.0, 0.0)
    return np.radians(g)


def drive(seed: int, *, speed_mps: float = 18.0, length_m: float = 9000.0, scale: float = 1.01,
          alt_sigma_m: float = 4.0, outage: tuple[float, float] | None = (200.0, 220.0),
          spike: tuple[float, float] | None = (300.0, 302.0)):  # fmt: skip
    """(fixes, t_s, wheel speed, true sin(grade) at t_s) of a drive at constant speed."""
    rng = np.random.default_rng(seed)
    grid = np.arange(0.0, length_m + 1.0, 0.25)
    h = np.concatenate(([0.0], np.cumsum(np.sin(road_grade_rad(grid[1:])) * 0.25)))
    t = np.arange(0.0, length_m / speed_mps, 0.02)
    s = speed_mps * t
    sin_true = np.sin(road_grade_rad(s))
    t_fix = np.arange(0.0, t[-1], 0.1)
    s_fix = speed_mps * t_fix
    n = len(t_fix)
    alt = 100.0 + np.interp(s_fix, grid, h)
    alt = alt + gauss_markov(rng, n, alt_sigma_m, 150.0, 0.1) + rng.normal(0, 0.8, n)
    fix = np.full(n, 2.0)
    if outage is not None:  # the receiver holds its last solution, quality 0
        out = (t_fix >= outage[0]) & (t_fix < outage[1])
        k0 = np.flatnonzero(out)[0] - 1
        alt[out] = alt[k0]
        fix[out] = 0.0
    if spike is not None:  # a bad fix: multipath, 60 m high
        alt[(t_fix >= spike[0]) & (t_fix < spike[1])] += 60.0
    north = s_fix  # straight north: the path is not what these tests are about
    lat = LAT0 + np.degrees(north / R_NORTH)
    lon = np.full(n, LON0)
    fixes = GnssFixes(t_fix, lat, lon, alt, fix)
    return fixes, t, np.full(len(t), speed_mps * scale), sin_true, s


def test_the_profile_is_the_smoothed_road_exactly_without_noise() -> None:
    # the GNSS slope is a linear function of the altitudes: the same weights put on the
    # road's own sin(grade) (GradeProfile.smooth) give it to rounding
    fixes, t, v, sin_true, _ = drive(1, alt_sigma_m=0.0, outage=None, spike=None)
    fixes = GnssFixes(fixes.t_s, fixes.lat_deg, fixes.lon_deg,
                      100.0 + np.interp(fixes.t_s, t, np.cumsum(sin_true) * 18.0 * 0.02),
                      fixes.fix)  # fmt: skip
    prof = grade_profile(fixes, t, v, 1.01)
    d = odometer_m(t, v) / 1.01
    sm, share = prof.smooth(d, sin_true, np.ones(len(t), bool))
    ok = np.isfinite(prof.sin_grade) & (share > 0.999)
    assert ok.mean() > 0.95
    err = np.degrees(prof.sin_grade[ok] - sm[ok])
    assert np.max(np.abs(err)) < 0.02, np.max(np.abs(err))
    # while against the road itself the 100 m window flattens the 250 m ripples
    pointwise = prof.grade_deg_at(d) - np.degrees(np.arcsin(sin_true))
    assert np.sqrt(np.nanmean(pointwise**2)) > 0.2


def test_the_gnss_gradient_within_its_noise_bound() -> None:
    # Realistic receiver (4 m, 150 s wandering altitude error; 0.8 m white; a 20 s loss of
    # fix; a 60 m bad fix): against the smoothed road, each bin is off by the altitude
    # error's slope over the window, sigma_h sqrt(2 / (tau v)) / sqrt(window) ~ 0.4 deg
    # (RMS bound 0.6), independent of the road; on average over 9 km, the error's
    # change end to end over the distance, one-sigma 4 m sqrt(2) / 9 km = 0.036 deg
    # (bound 0.12 over four drives)
    rms, mean = [], []
    for seed in range(4):
        fixes, t, v, sin_true, _ = drive(seed)
        prof = grade_profile(fixes, t, v, 1.01)
        d = odometer_m(t, v) / 1.01
        sm, share = prof.smooth(d, sin_true, np.ones(len(t), bool))
        ok = np.isfinite(prof.sin_grade) & (share > 0.999)
        err = np.degrees(prof.sin_grade[ok] - sm[ok])
        rms.append(float(np.sqrt(np.mean(err**2))))
        mean.append(float(np.mean(err)))
        assert prof.covered_share > 0.9
    print("RMS", np.round(rms, 3), "mean", np.round(mean, 3))
    assert max(rms) < 0.6
    assert max(np.abs(mean)) < 0.12


def test_loss_of_fix_and_a_bad_fix() -> None:
    fixes, t, v, sin_true, _ = drive(7, alt_sigma_m=0.0)
    prof = grade_profile(fixes, t, v, 1.01)
    d = odometer_m(t, v) / 1.01
    grade = prof.grade_deg_at(d)
    # 20 s without a fix at 18 m/s is 360 m: no reference in its middle (one side only)
    mid = (t > 208.0) & (t < 212.0)
    assert np.all(np.isnan(grade[mid]))
    # the 60 m bad fix (2 s) is left out: the gradient near it as good as elsewhere, within
    # 0.25 deg of the road (the white noise alone: 0.15 at most there)
    sm, _ = prof.smooth(d, sin_true, np.ones(len(t), bool))
    near = (prof.x_m > 18.0 * 280.0 / 1.01) & (prof.x_m < 18.0 * 322.0 / 1.01)
    assert np.nanmax(np.abs(np.degrees(prof.sin_grade[near] - sm[near]))) < 0.25


def test_smooth_leaves_out_invalid_rows_and_says_so() -> None:
    fixes, t, v, _, _ = drive(2, alt_sigma_m=0.0, outage=None, spike=None)
    prof = grade_profile(fixes, t, v, 1.0)
    d = odometer_m(t, v)
    valid = ~((t > 100.0) & (t < 104.0))  # 72 m of rows missing
    x = np.where(valid, 1.0, 1e6)  # what the invalid rows carry must not count
    sm, share = prof.smooth(d, x, valid)
    k = np.searchsorted(prof.x_m, 18.0 * 102.0)
    assert 0.3 < share[k] < 0.8
    assert sm[k] == pytest.approx(share[k])  # the valid rows' part of the weights
    assert share[k + 80] == pytest.approx(1.0) and sm[k + 80] == pytest.approx(1.0)  # 400 m on
    # the valid rows' part and the invalid rows' part make the whole
    rest, _ = prof.smooth(d, np.ones(len(t)), ~valid)
    assert sm[k] + rest[k] == pytest.approx(1.0)


def curved_path(seed: int, scale: float, grade_deg: float):
    """A drive round straights and 100 m bends at 20 m/s on a constant grade, with a
    receiver's position error (1.6 m, 90 s wandering; 0.35 m white)."""
    rng = np.random.default_rng(seed)
    v = 20.0
    t = np.arange(0.0, 600.0, 0.02)
    s = v * t
    # heading: straights of 400 m, then a 90 deg bend of radius 100 m (157 m)
    period = 400.0 + 157.08
    phase = np.mod(s, period)
    turns = np.floor(s / period)
    heading = turns * np.pi / 2 + np.clip(phase - 400.0, 0.0, 157.08) / 100.0
    t_fix = np.arange(0.0, t[-1], 0.1)
    hd = np.interp(t_fix, t, heading)
    ds = v * 0.1 * math.cos(math.radians(grade_deg))  # horizontal
    east = np.cumsum(np.sin(hd) * ds)
    north = np.cumsum(np.cos(hd) * ds)
    n = len(t_fix)
    east = east + gauss_markov(rng, n, 1.6, 90.0, 0.1) + rng.normal(0, 0.35, n)
    north = north + gauss_markov(rng, n, 1.6, 90.0, 0.1) + rng.normal(0, 0.35, n)
    lat = LAT0 + np.degrees(north / R_NORTH)
    lon = LON0 + np.degrees(east / R_EAST)
    fixes = GnssFixes(t_fix, lat, lon, np.zeros(n), np.ones(n))
    return fixes, t, np.full(len(t), v * scale), np.full(len(t), grade_deg)


@pytest.mark.parametrize("grade_deg", [0.0, 4.0])
def test_speed_scale_from_the_path(grade_deg: float) -> None:
    # 12 km through bends: 1.2 % fast wheel speeds recovered to 0.15 % (the tangent is
    # not shortened by the bends, which are left out, nor by the position noise), the
    # road distance on a 4 deg grade is the horizontal one over cos(grade)
    drives = [curved_path(seed, 1.012, grade_deg) for seed in (1, 2)]
    sc = speed_scale(drives)
    assert sc is not None
    assert sc.scale == pytest.approx(1.012, abs=0.0015), sc.format()
    assert sc.stderr < 0.002
    assert "+1.2" in sc.format()


def test_speed_scale_needs_a_path() -> None:
    fixes, t, v, _ = curved_path(3, 1.0, 0.0)
    short = fixes.select(fixes.t_s < 3.0)
    assert speed_scale([(short, t, v, None)]) is None


def test_fixes_from_samples_pairs_the_messages_and_drops_no_fix() -> None:
    samples = []
    for k in range(20):
        t = 0.1 * k
        fix = 0.0 if 5 <= k < 8 else 2.0
        held = k if fix else 4  # without a fix the receiver repeats its last solution
        samples += [
            Sample(t, Signal.LATITUDE, 52.0 + 1e-5 * held),
            Sample(t, Signal.LONGITUDE, -1.0),
            Sample(t + 0.0003, Signal.ALTITUDE, 100.0 + 0.1 * held),
            Sample(t + 0.0003, Signal.GNSS_FIX, fix),
            Sample(t + 0.001, Signal.VEHICLE_SPEED, 10.0),
        ]
    fixes = fixes_from_samples(samples)
    assert fixes is not None and len(fixes) == 20
    good = fixes.good()
    assert len(good) == 17
    assert not np.any((good.t_s > 0.45) & (good.t_s < 0.75))
    assert fixes_from_samples([Sample(0.0, Signal.VEHICLE_SPEED, 1.0)]) is None
    # no fix quality on the bus: every new solution counts, repeats are dropped
    no_q = [s for s in samples if s.signal is not Signal.GNSS_FIX]
    assert len(fixes_from_samples(no_q).good()) == 17  # type: ignore[union-attr]
