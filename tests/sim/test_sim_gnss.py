"""Roads on the map, the GNSS receiver, and one route driven many times (issue #16)."""

import dataclasses
import math

import numpy as np
import pytest

from gradientd.sim import SCENARIOS, build_drive, build_route_runs
from gradientd.sim.geo import COUNTRY, TOWN, heading_profile, make_geo
from gradientd.sim.gnss import ACCURACY_UNKNOWN_M, FIX_NONE
from gradientd.sim.road import random_hilly_road

R_EARTH = 6371000.0


def _metres(lat1, lon1, lat2, lon2):
    """Local flat-earth distance (m) between two nearby points."""
    dn = np.radians(lat2 - lat1) * R_EARTH
    de = np.radians(lon2 - lon1) * R_EARTH * np.cos(np.radians(lat1))
    return dn, de


@pytest.fixture(scope="module")
def drive():
    return build_drive("country", 1, 300.0)


@pytest.mark.slow
def test_the_trace_follows_the_driven_distance_and_the_elevation(drive):
    tr = drive.truth
    lat, lon = tr.extra["latitude_deg"], tr.extra["longitude_deg"]
    assert 51.5 < lat[0] < 53.0 and -2.5 < lon[0] < -0.5
    dn, de = _metres(lat[:-1], lon[:-1], lat[1:], lon[1:])
    horizontal = np.hypot(dn, de).sum()
    ds = np.diff(tr.distance_m) * np.cos(np.radians(0.5 * (tr.grade_deg[1:] + tr.grade_deg[:-1])))
    assert horizontal == pytest.approx(ds.sum(), rel=0.005)
    alt = tr.extra["altitude_m"]
    assert np.allclose(np.diff(alt), np.diff(tr.elevation_m), atol=1e-9)
    # the road bends: the heading turns, but never tighter than the road's curves
    heading = np.unwrap(np.radians(tr.extra["heading_deg"]))
    moved = tr.distance_m[-1] - tr.distance_m[0]
    assert np.ptp(heading) > math.radians(20)
    assert np.abs(np.diff(heading)).sum() < moved / COUNTRY.radius_m[0] + 1e-6


def test_heading_profile_is_made_of_straights_and_curves():
    rng = np.random.default_rng(5)
    h = heading_profile(rng, 40000, 0.25, TOWN)
    k = np.diff(h) / 0.25
    assert np.abs(k).max() <= 1.0 / TOWN.radius_m[0] + 1e-9
    assert np.mean(np.abs(k) < 1e-12) > 0.2  # straights
    road = random_hilly_road(np.random.default_rng(1), 3000, (-3.0, 3.0))
    geo = make_geo(np.random.default_rng(2), road.grade_rad, road.step_m, COUNTRY)
    e, n = geo.east_north(np.array([0.0, road.length_m, road.length_m + 100.0]))
    assert e[0] == 0.0 and n[0] == 0.0
    # beyond the end the road goes straight on along its end heading
    assert math.hypot(e[2] - e[1], n[2] - n[1]) == pytest.approx(100.0, rel=1e-6)


def test_gnss_frames_have_metre_level_wandering_errors(drive):
    pos, st, tr = drive.messages["GNSS_POSITION"], drive.messages["GNSS_STATUS"], drive.truth
    assert len(pos) == len(st) == pytest.approx(3000, rel=0.01)  # 10 Hz
    assert np.median(np.diff(pos.t_s)) == pytest.approx(0.1, abs=0.002)
    assert np.all(st.t_s > pos.t_s - 1e-3) and np.all(st.t_s - pos.t_s < 0.002)
    t_epoch = pos.t_s - 0.075
    lat = np.interp(t_epoch, tr.t_s, tr.extra["latitude_deg"])
    lon = np.interp(t_epoch, tr.t_s, tr.extra["longitude_deg"])
    dn, de = _metres(lat, lon, pos.signals["Latitude"], pos.signals["Longitude"])
    fix = st.signals["FixQuality"] > 0
    horiz = np.hypot(dn, de)[fix]
    assert 1.0 < np.sqrt(np.mean(horiz**2)) < 6.0  # "a few metres"
    # random-walk-ish: the error 10 s later is still much the same error
    lag = 100
    assert np.corrcoef(dn[fix][:-lag], dn[fix][lag:])[0, 1] > 0.6
    alt = np.interp(t_epoch, tr.t_s, tr.extra["altitude_m"])
    dz = (st.signals["Altitude"] - alt)[fix]
    assert np.sqrt(np.mean(dz**2)) > 1.2 * np.sqrt(np.mean(dn[fix] ** 2))  # altitude worse
    # the receiver's own accuracy figure is of the size of the error
    assert 0.5 < np.median(st.signals["HorizontalAccuracy"][fix]) / np.sqrt(np.mean(horiz**2)) < 2
    assert np.all(st.signals["Satellites"][fix] >= 5)
    assert np.allclose(np.round(pos.signals["Latitude"] / 1e-7) * 1e-7, pos.signals["Latitude"])


@pytest.mark.slow
def test_loss_of_fix_holds_the_last_position_and_says_so():
    sens = dataclasses.replace(SCENARIOS["a_road"].sensors, gnss_outages_per_h=60.0)
    d = build_drive("a_road", 0, 300.0, sensors=sens)
    pos, st = d.messages["GNSS_POSITION"], d.messages["GNSS_STATUS"]
    lost = st.signals["FixQuality"] == FIX_NONE
    assert 0.02 < lost.mean() < 0.5
    assert np.all(st.signals["HorizontalAccuracy"][lost] == ACCURACY_UNKNOWN_M)
    k = np.flatnonzero(lost)
    inner = k[np.isin(k - 1, k)]  # an outage's later frames repeat the one before
    assert np.all(pos.signals["Latitude"][inner] == pos.signals["Latitude"][inner - 1])
    assert np.all(st.signals["Satellites"][lost] < 4)
    normal = build_drive("a_road", 0, 300.0).messages["GNSS_STATUS"]
    assert np.mean(normal.signals["FixQuality"] == FIX_NONE) < lost.mean()


@pytest.mark.slow
def test_a_route_repeated_keeps_its_road_and_varies_everything_else():
    runs = build_route_runs("hilly_route", 3, [0, 1, 2], duration_s=150.0)
    s = np.linspace(50.0, 1200.0, 200)
    ref = runs[0].truth
    masses, speeds = [], []
    for d in runs:
        tr = d.truth
        assert tr.distance_m[-1] > 1200.0
        # (truth samples at other places along the road: interpolation error only)
        for key, tol in (("latitude_deg", 1e-9), ("longitude_deg", 1e-9), ("altitude_m", 1e-3)):
            a = np.interp(s, tr.distance_m, tr.extra[key])
            b = np.interp(s, ref.distance_m, ref.extra[key])
            assert np.max(np.abs(a - b)) < tol, key
        assert np.max(np.abs(np.interp(s, tr.distance_m, tr.grade_deg)
                             - np.interp(s, ref.distance_m, ref.grade_deg))) < 1e-4  # fmt: skip
        assert d.params["route_seed"] == 3.0
        masses.append(tr.mass_kg[0])
        speeds.append(np.interp(60.0, tr.t_s, tr.distance_m))
    assert len(set(masses)) == 3 and len(set(np.round(speeds, 1))) == 3
    # each run has its own sensor errors, too
    lat0 = [d.messages["GNSS_POSITION"].signals["Latitude"][:50] for d in runs]
    assert not np.array_equal(lat0[0], lat0[1])
    # the route of seed 3 is the road of the scenario's seed 3
    plain = build_drive("hilly_route", 3, 60.0).truth
    g = np.interp(s[:40], plain.distance_m, plain.grade_deg)
    assert np.max(np.abs(g - np.interp(s[:40], ref.distance_m, ref.grade_deg))) < 1e-4


def test_other_scenarios_have_their_own_place_and_bends():
    a = build_drive("urban", 0, 30.0).truth.extra
    b = build_drive("motorway", 0, 30.0).truth.extra
    assert (a["latitude_deg"][0], a["longitude_deg"][0]) != (
        b["latitude_deg"][0],
        b["longitude_deg"][0],
    )
    # variants drive the same road, at the same place
    base = build_drive("a_road", 2, 20.0).truth.extra
    windy = build_drive("headwind_10mps", 2, 20.0).truth.extra
    assert base["latitude_deg"][0] == windy["latitude_deg"][0]
