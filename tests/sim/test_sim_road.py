import math

import numpy as np

from gradientd.sim.road import RoadBuilder, integrate_elevation, random_hilly_road


def test_elevation_is_the_integral_of_the_gradient():
    road = RoadBuilder().level(100).grade(4.0, 300).hill(-3.0, 400).crest(2.0, 300).build()
    dh = np.diff(road.elevation_m) / road.step_m
    mid = np.sin(0.5 * (road.grade_rad[1:] + road.grade_rad[:-1]))
    assert np.max(np.abs(dh - mid)) < 1e-6
    # constant 4 deg for most of 300 m climbs about 300 sin(4 deg) minus the vertical curve
    assert (
        15.0 < road.elevation_at(400.0) - road.elevation_at(100.0) < 300 * math.sin(math.radians(4))
    )


def test_grade_changes_are_smooth_vertical_curves():
    road = RoadBuilder(vertical_curve_m=40).level(50).grade(5.0, 200).build()
    step_deg = np.abs(np.diff(np.degrees(road.grade_rad)))
    assert step_deg.max() < 5.0 * road.step_m / 40 * 1.6  # no jumps


def test_speed_bump_rises_and_returns():
    road = RoadBuilder().level(50).speed_bump(0.08, 4.0).level(50).build()
    assert road.bumps_m
    h = road.elevation_m
    assert 0.07 < h.max() < 0.09
    assert abs(h[-1]) < 1e-6
    assert np.degrees(road.grade_rad).max() > 2.0


def test_random_road_respects_range_and_seed():
    a = random_hilly_road(np.random.default_rng(3), 5000, (-2.0, 4.0))
    b = random_hilly_road(np.random.default_rng(3), 5000, (-2.0, 4.0))
    assert np.array_equal(a.grade_rad, b.grade_rad)
    g = np.degrees(a.grade_rad)
    assert g.min() >= -4.8 and g.max() <= 4.8  # the range plus small undulation
    flat = random_hilly_road(np.random.default_rng(3), 5000, (-2.0, 4.0), undulation_deg=0.0)
    assert np.degrees(flat.grade_rad).max() <= 4.01
    assert np.allclose(a.elevation_m, integrate_elevation(a.grade_rad, a.step_m))
