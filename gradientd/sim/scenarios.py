"""Named, seeded scenarios: the calibration drives a user records and the paper's test drives.

`build_drive(name, seed)` runs one scenario end to end (road, driver, car, sensors) and
returns a `Drive`.  Every scenario takes the knobs of issue #6 (mass offset, headwind,
torque-signal bias, rolling-resistance factor, mass change at a stop), so variants are
one `Variant` away from the nominal drives; every scenario runs with every car
(`car=`, gradientd.sim.cars), and a scenario's route can be driven many times
(`route_seed=`: the road, its place on the map, its limits and junctions fixed by the
route seed; traffic, driver, load, weather and sensors by `seed`).

Random streams: one SeedSequence per (scenario, seed) gives, in this order, the plan
(road, limits, stops), the driver, the car, the sensors, the weather -- the streams of
the original drives, which never change -- and then the road's geographic trace, the
added messages (CVT ratio, accelerometer, GNSS) and a run's variation.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from gradientd.sim import geo as geo_styles
from gradientd.sim.accelerometer import specific_force
from gradientd.sim.car import simulate
from gradientd.sim.cars import DEFAULT_CAR, CarSpec, get_car
from gradientd.sim.drive import Drive, Truth
from gradientd.sim.driver import (
    AccFollow,
    BrakeTest,
    Coastdown,
    Driver,
    Reverse,
    Route,
    StopAndGo,
    Style,
    Wait,
)
from gradientd.sim.geo import GeoStyle, make_geo
from gradientd.sim.road import Road, RoadBuilder, level_road, random_hilly_road
from gradientd.sim.sensors import SensorSpec, make_added_messages, make_messages
from gradientd.sim.types import Environment

DT_S = 0.005
TRUTH_DT_S = 0.01
MPH = 0.44704


@dataclass(frozen=True)
class Variant:
    """Departures of the real car from the calibrated one (issue #6)."""

    mass_offset_kg: float = 0.0
    headwind_mps: float = 0.0
    torque_bias: float = 0.0  # relative error added to the ECU torque signal, e.g. +0.05
    rolling_factor: float = 1.0  # rolling resistance x this (wet road, tyres)
    mass_change_kg: float = 0.0  # passengers getting in at a stop halfway through
    ac_mode: str = "variable"  # A/C compressor: variable, cycling or off


@dataclass(frozen=True)
class Plan:
    road: Road
    legs: Sequence[object]
    style: Style = field(default_factory=Style)
    initial_speed_mps: float = 0.0  # 0: start at rest


@dataclass(frozen=True)
class Scenario:
    name: str
    kind: str  # "calibration", "evaluation" or "robustness"
    description: str
    duration_s: float
    plan: Callable[[np.random.Generator, float, Variant], Plan]
    variant: Variant = field(default_factory=Variant)
    sensors: SensorSpec = field(default_factory=SensorSpec)
    gust_sigma_mps: float = 1.0
    mean_wind_mps: float = 1.5  # scale of the day's random wind
    base: str = ""  # a variant draws road, driver and weather as this scenario does
    geo: GeoStyle = geo_styles.COUNTRY  # how the road bends on the map


# ---------------------------------------------------------------- route helpers


def _limits(rng: np.random.Generator, length_m: float, choices, seg=(250.0, 700.0), start=0.0):
    out = []
    s = start
    while s < length_m:
        out.append((s, float(rng.choice(choices))))
        s += float(rng.uniform(*seg))
    return out


def _stops(rng, length_m, spacing, dwell, decel=2.0, start=200.0):
    out = []
    s = start + float(rng.uniform(*spacing))
    while s < length_m:
        out.append((s, float(rng.uniform(*dwell)), decel))
        s += float(rng.uniform(*spacing))
    return out


def _with_mass_change(legs: list, v: Variant) -> list:
    if v.mass_change_kg:
        half = len(legs) // 2 or 1
        legs = [*legs[:half], Wait(20.0, v.mass_change_kg), *legs[half:]]
    return legs


def _maybe_split(route: Route, v: Variant, duration_s: float, mean_speed_mps: float) -> list:
    """The route as one leg, or two with a stop between them halfway through the drive
    (expected distance = mean speed x duration / 2) when the variant has a mass change."""
    if not v.mass_change_kg:
        return [route]
    s_split = 0.5 * mean_speed_mps * duration_s
    first = dataclasses.replace(
        route, end_m=s_split, stops=[x for x in route.stops if x[0] < s_split]
    )
    second = dataclasses.replace(route, stops=[x for x in route.stops if x[0] >= s_split])
    return _with_mass_change([first, second], v)


# ---------------------------------------------------------------- plans


def _plan_coastdown(rng, duration_s, v):
    return Plan(
        level_road(30000.0),
        [
            Coastdown(33.0, 5.0, True),
            Coastdown(33.0, 5.0, True),
            Coastdown(30.0, 5.0, True),
            Coastdown(30.0, 5.0, True),
        ],
    )


def _plan_braking(rng, duration_s, v):
    legs = [BrakeTest(p, 25.0, 6.0) for p in (6.0, 10.0, 14.0, 18.0, 24.0, 30.0, 8.0, 20.0)]
    return Plan(level_road(30000.0), legs)


def _plan_level_mixed(rng, duration_s, v):
    length = 32.0 * duration_s + 1000
    road = level_road(length)
    limits = _limits(rng, length, [13.4, 17.9, 22.4, 26.8, 31.0], seg=(400, 1200))
    stops = _stops(rng, length, (900, 2500), (4, 12))
    return Plan(road, _with_mass_change([Route(length, limits, stops)], v))


def _plan_mixed_hilly(rng, duration_s, v):
    length = 26.0 * duration_s + 1000
    road = random_hilly_road(rng, length, (-4.0, 4.0), segment_m=(200, 700))
    limits = _limits(rng, length, [11.0, 13.4, 17.9, 22.4, 26.0], seg=(300, 900))
    stops = _stops(rng, length, (1200, 3000), (3, 10), decel=2.5)
    return Plan(road, _with_mass_change([Route(length, limits, stops)], v))


def _plan_mixed_urban(rng, duration_s, v):
    length = 14.0 * duration_s + 500
    road = random_hilly_road(rng, length, (-3.0, 3.0), segment_m=(120, 400), bumps_per_km=0.5)
    limits = _limits(rng, length, [8.9, 11.2, 13.4, 15.6], seg=(200, 600))
    stops = _stops(rng, length, (250, 700), (4, 20))
    return Plan(road, [Reverse(6.0), Route(length, limits, stops, bumps_m=road.bumps_m)])


def _plan_urban(rng, duration_s, v):
    length = 12.0 * duration_s + 500
    road = random_hilly_road(rng, length, (-1.5, 1.5), segment_m=(150, 400), bumps_per_km=0.8)
    limits = _limits(rng, length, [8.9, 11.2, 13.4, 13.4], seg=(250, 700))
    stops = _stops(rng, length, (150, 420), (5, 25))
    route = Route(length, limits, stops, bumps_m=road.bumps_m)
    style = Style(accel_mps2=1.9, decel_mps2=2.2, noise_mps2=0.08)
    return Plan(road, _maybe_split(route, v, duration_s, 7.7), style)


def _plan_hilly_urban(rng, duration_s, v):
    length = 12.0 * duration_s + 500
    road = random_hilly_road(
        rng, length, (-6.0, 6.0), segment_m=(100, 350), bumps_per_km=0.6, vertical_curve_m=30.0
    )
    limits = _limits(rng, length, [8.9, 11.2, 13.4], seg=(200, 600))
    stops = _stops(rng, length, (250, 600), (4, 15))
    route = Route(length, limits, stops, bumps_m=road.bumps_m)
    return Plan(road, _maybe_split(route, v, duration_s, 7.7))


def _plan_motorway(rng, duration_s, v):
    length = 33.0 * duration_s + 1000
    road = random_hilly_road(rng, length, (-1.2, 1.2), segment_m=(600, 1500), vertical_curve_m=150)
    more = _limits(rng, length, [29.0, 30.5, 31.3, 32.0], seg=(1500, 3000), start=2000.0)
    limits = [(0.0, 31.3), *more]
    # joined from the slip road: already cruising
    return Plan(road, [Route(length, limits)], Style(accel_mps2=1.4, noise_mps2=0.04), 30.0)


def _plan_a_road(rng, duration_s, v):
    """Fast hilly A-road: -2..+4 deg, 10 -> 20 m/s, a sharp stop at each crossroad."""
    length = 21.0 * duration_s + 1000
    b = RoadBuilder(vertical_curve_m=70.0).level(150.0)
    pattern = [
        ("hill", 4.0),
        ("grade", -2.0),
        ("grade", 1.5),
        ("crest", 2.5),
        ("grade", 3.5),
        ("level", 0.0),
        ("grade", -1.5),
        ("hill", 3.0),
        ("grade", 2.0),
        ("grade", -2.0),
    ]
    while b.length_m < length:
        for kind, g in [pattern[i] for i in rng.permutation(len(pattern))]:
            seg = float(rng.uniform(250.0, 600.0))
            getattr(b, kind)(*((seg,) if kind == "level" else (g, seg)))
    road = b.undulate(rng, 0.12, 30.0).build()
    limits, stops = [], []
    s = 0.0
    while s < length:
        limits.append((s, 10.0))
        limits.append((s + 250.0, 20.0))
        leg = float(rng.uniform(1400.0, 2000.0))
        stops.append((s + leg, float(rng.uniform(3.0, 8.0)), 4.5))
        s += leg + 1.0
    route = Route(length, limits, stops)
    style = Style(accel_mps2=0.9, decel_mps2=4.5, noise_mps2=0.05)
    # the paper's run starts at 10 m/s and accelerates slowly to 20 m/s
    return Plan(road, _maybe_split(route, v, duration_s, 13.5), style, 10.0)


def _plan_country(rng, duration_s, v):
    """Hilly country road: bends and villages, many shifts."""
    length = 17.0 * duration_s + 1000
    road = random_hilly_road(rng, length, (-5.0, 5.0), segment_m=(150, 450), vertical_curve_m=40)
    limits = _limits(rng, length, [9.0, 11.0, 13.4, 15.6, 18.0, 22.0], seg=(150, 450))
    stops = _stops(rng, length, (1500, 3000), (3, 8), decel=2.5)
    route = Route(length, limits, stops)
    style = Style(accel_mps2=1.7, decel_mps2=2.2, noise_mps2=0.07)
    return Plan(road, _maybe_split(route, v, duration_s, 11.0), style)


def _plan_dual_acc(rng, duration_s, v):
    length = 29.0 * duration_s + 1000
    road = random_hilly_road(rng, length, (-2.0, 2.0), segment_m=(400, 1200), vertical_curve_m=120)
    lead = float(rng.uniform(25.0, 27.0))
    legs = [Route(600.0, [(0.0, lead)]), AccFollow(duration_s, 29.0, lead, 0.8)]
    return Plan(road, legs, initial_speed_mps=lead)  # the paper's run: cruising on ACC


def _plan_long(rng, duration_s, v):
    """A long mixed drive: town, A-road, motorway, country, town (issue #7's 30 minutes)."""
    b = RoadBuilder(vertical_curve_m=60.0)
    parts = [
        (-2.0, 2.0, 3000.0),
        (-2.0, 4.0, 9000.0),
        (-1.2, 1.2, 25000.0),
        (-5.0, 5.0, 8000.0),
        (-2.0, 2.0, 3000.0),
    ]
    roads = [random_hilly_road(rng, ln, (lo, hi)) for lo, hi, ln in parts]
    grade = np.concatenate([np.degrees(r.grade_rad) for r in roads])
    b._append(grade)
    road = b.build()
    ends = np.cumsum([p[2] for p in parts])
    legs = [
        Route(
            ends[0],
            _limits(rng, ends[0], [8.9, 11.2, 13.4]),
            _stops(rng, ends[0], (250, 600), (5, 20)),
        ),
        Route(
            ends[1],
            _limits(rng, ends[1], [15.6, 20.0, 22.4], start=ends[0]),
            _stops(rng, ends[1], (2500, 4000), (3, 8), 3.5, start=ends[0]),
        ),
        Route(ends[2], [(ends[1], 31.0)]),
        Route(ends[3], _limits(rng, ends[3], [11.0, 15.6, 20.0], start=ends[2])),
        Route(
            ends[4],
            _limits(rng, ends[4], [8.9, 13.4], start=ends[3]),
            _stops(rng, ends[4], (250, 600), (5, 20), start=ends[3]),
        ),
    ]
    return Plan(road, _with_mass_change(legs, v))


def _plan_hill_starts(rng, duration_s, v):
    """Steep town streets (3-9 deg up and down) with a stop on nearly every slope: hold on
    the brake, pull away with the hill-start assist (issue #13's standstill and low-speed
    gradient)."""
    length = 7.0 * duration_s + 400
    b = RoadBuilder(vertical_curve_m=20.0).level(60.0)
    stops = []
    while b.length_m < length:
        g = float(rng.uniform(3.0, 9.0)) * (1.0 if rng.random() < 0.55 else -1.0)
        seg = float(rng.uniform(120.0, 220.0))
        start = b.length_m
        b.grade(g, seg)
        if rng.random() < 0.85:
            at = start + float(rng.uniform(0.45, 0.7)) * seg
            stops.append((at, float(rng.uniform(4, 20)), 2.0))
        b.level(float(rng.uniform(30.0, 80.0)))
    road = b.undulate(rng, 0.08, 20.0).build()
    limits = _limits(rng, length, [8.3, 9.7, 11.1], seg=(150, 400))
    route = Route(length, limits, stops, hill_start_assist=True)
    style = Style(accel_mps2=1.5, decel_mps2=1.8, noise_mps2=0.06)
    return Plan(road, _maybe_split(route, v, duration_s, 4.5), style)


def _plan_stop_go_slopes(rng, duration_s, v):
    """A queue creeping up and down 2-6 deg slopes: stop-and-go behind a lead car, walking
    pace to 25 km/h, standing on the brake in between."""
    b = RoadBuilder(vertical_curve_m=30.0).level(40.0)
    while b.length_m < 4.0 * duration_s + 400:
        g = float(rng.uniform(2.0, 6.0)) * (1.0 if rng.random() < 0.5 else -1.0)
        b.grade(g, float(rng.uniform(150.0, 350.0)))
        if rng.random() < 0.3:
            b.level(float(rng.uniform(40.0, 100.0)))
    road = b.undulate(rng, 0.08, 20.0).build()
    legs = _with_mass_change([StopAndGo(duration_s / 2), StopAndGo(duration_s)], v)
    return Plan(road, legs, Style(accel_mps2=1.3, decel_mps2=2.0, noise_mps2=0.05))


def _plan_hilly_route(rng, duration_s, v):
    """One hilly route through villages (issue #16's fleet map): fixed by its seed, it is
    meant to be driven many times (`route_seed`)."""
    length = 6500.0
    road = random_hilly_road(
        rng, length + 500.0, (-6.0, 6.0), segment_m=(150, 450), vertical_curve_m=40.0
    )
    limits = _limits(rng, length, [11.1, 13.4, 17.9, 22.4], seg=(300, 900))
    stops = _stops(rng, length, (900, 2200), (3, 12), decel=2.2)
    route = Route(length, limits, stops)
    style = Style(accel_mps2=1.6, decel_mps2=2.0, noise_mps2=0.06)
    return Plan(road, _maybe_split(route, v, duration_s, 12.0), style)


# ---------------------------------------------------------------- registry

_CAL_SENSORS = SensorSpec(inclinometer=True)

SCENARIOS: dict[str, Scenario] = {}


def _add(sc: Scenario) -> None:
    SCENARIOS[sc.name] = sc


_add(
    Scenario(
        "cal_coastdown",
        "calibration",
        "coastdown runs in neutral on a level road, two each way (33 -> 5 m/s)",
        560.0,
        _plan_coastdown,
        gust_sigma_mps=0.4,
        mean_wind_mps=1.0,
        geo=geo_styles.TRACK,
    )
)
_add(
    Scenario(
        "cal_braking",
        "calibration",
        "braking tests in neutral on the level at 6-30 bar from 25 m/s",
        330.0,
        _plan_braking,
        gust_sigma_mps=0.4,
        mean_wind_mps=1.0,
        geo=geo_styles.TRACK,
    )
)
_add(
    Scenario(
        "cal_level_mixed",
        "calibration",
        "mixed driving on a level road, inclinometer fitted (flat-road model check)",
        300.0,
        _plan_level_mixed,
        geo=geo_styles.TRACK,
    )
)
_add(
    Scenario(
        "cal_mixed_hilly",
        "calibration",
        "mixed hilly driving with the inclinometer fitted (eta fit, benchmark)",
        300.0,
        _plan_mixed_hilly,
    )
)
_add(
    Scenario(
        "cal_mixed_urban",
        "calibration",
        "town driving on rolling roads with the inclinometer fitted, a reverse manoeuvre",
        240.0,
        _plan_mixed_urban,
        geo=geo_styles.TOWN,
    )
)

_add(
    Scenario(
        "urban",
        "evaluation",
        "urban stop-and-go, gears 1-3, speed bumps",
        300.0,
        _plan_urban,
        geo=geo_styles.TOWN,
    )
)
_add(
    Scenario(
        "motorway",
        "evaluation",
        "motorway cruise in 5th gear, little gradient",
        300.0,
        _plan_motorway,
        geo=geo_styles.MOTORWAY,
    )
)
_add(
    Scenario(
        "a_road",
        "evaluation",
        "fast hilly A-road, -2..+4 deg, 10 -> 20 m/s, shifts, sharp stops at crossroads",
        300.0,
        _plan_a_road,
    )
)
_add(
    Scenario(
        "country", "evaluation", "hilly country road, +/-5 deg, many shifts", 300.0, _plan_country
    )
)
_add(
    Scenario(
        "hilly_urban",
        "evaluation",
        "hilly urban roads, +/-6 deg, stops, bumps",
        300.0,
        _plan_hilly_urban,
        geo=geo_styles.TOWN,
    )
)
_add(
    Scenario(
        "dual_carriageway_acc",
        "evaluation",
        "dual carriageway on ACC behind a lead car, 5th gear, no braking",
        300.0,
        _plan_dual_acc,
        geo=geo_styles.MOTORWAY,
    )
)

_ROBUST_BASE = _plan_country
_add(
    Scenario(
        "heavy_300kg",
        "robustness",
        "country road, car 300 kg heavier than calibrated",
        300.0,
        _ROBUST_BASE,
        Variant(mass_offset_kg=300.0),
        base="country",
    )
)
_add(
    Scenario(
        "headwind_10mps",
        "robustness",
        "A-road into a 10 m/s headwind",
        300.0,
        _plan_a_road,
        Variant(headwind_mps=10.0),
        base="a_road",
    )
)
_add(
    Scenario(
        "torque_plus5",
        "robustness",
        "country road, ECU torque signal +5 %",
        300.0,
        _ROBUST_BASE,
        Variant(torque_bias=0.05),
        base="country",
    )
)
_add(
    Scenario(
        "torque_minus5",
        "robustness",
        "country road, ECU torque signal -5 %",
        300.0,
        _ROBUST_BASE,
        Variant(torque_bias=-0.05),
        base="country",
    )
)
_add(
    Scenario(
        "rolling_plus30",
        "robustness",
        "A-road on a wet road, rolling resistance +30 %",
        300.0,
        _plan_a_road,
        Variant(rolling_factor=1.3),
        base="a_road",
    )
)
_add(
    Scenario(
        "mass_change",
        "robustness",
        "long A-road drive, 300 kg of passengers get in at a stop halfway",
        600.0,
        _plan_a_road,
        Variant(mass_change_kg=300.0),
    )
)
_add(
    Scenario(
        "a_road_dropouts",
        "robustness",
        "A-road with 1 % of frames lost and four 0.2-1 s gaps in single messages",
        300.0,
        _plan_a_road,
        sensors=SensorSpec(dropout_rate=0.01, dropout_bursts=4, accel_invalid_windows=2),
        base="a_road",
    )
)
_add(
    Scenario(
        "long_mixed",
        "robustness",
        "30 minutes: town, A-road, motorway, country road, town (replay benchmarks)",
        1800.0,
        _plan_long,
        Variant(ac_mode="cycling"),
    )
)

_add(
    Scenario(
        "hill_starts",
        "low_speed",
        "steep town streets, 3-9 deg up and down, stops on the slopes, hill-start assist",
        240.0,
        _plan_hill_starts,
        geo=geo_styles.TOWN,
    )
)
_add(
    Scenario(
        "stop_go_slopes",
        "low_speed",
        "stop-and-go queue on 2-6 deg slopes, 0-25 km/h, standing on the brake between",
        300.0,
        _plan_stop_go_slopes,
        geo=geo_styles.TOWN,
    )
)
_add(
    Scenario(
        "hilly_route",
        "fleet",
        "a 6.5 km hilly route through villages, +/-6 deg, for repeated runs (--route-seed)",
        600.0,
        _plan_hilly_route,
    )
)

EVALUATION = [n for n, s in SCENARIOS.items() if s.kind == "evaluation"]
CALIBRATION = [n for n, s in SCENARIOS.items() if s.kind == "calibration"]


# ---------------------------------------------------------------- running


def _seed_of(name: str, seed: int) -> np.random.SeedSequence:
    return np.random.SeedSequence([seed, *name.encode()])


def build_drive(
    name: str,
    seed: int = 0,
    duration_s: float | None = None,
    variant: Variant | None = None,
    sensors: SensorSpec | None = None,
    car: str | CarSpec = DEFAULT_CAR,
    route_seed: int | None = None,
) -> Drive:
    """Simulate scenario `name` with `seed`; the same arguments always give the same Drive.

    `car`: a gradientd.sim.cars name (or CarSpec); the XKR by default.  `route_seed`: drive
    the route (road, map trace, limits, stops) of `build_drive(name, route_seed)` with
    this run's own traffic, driver, load, weather and sensors drawn from `seed`.
    """
    if name not in SCENARIOS:
        raise KeyError(name)
    sc = SCENARIOS[name]
    spec = car if isinstance(car, CarSpec) else get_car(car)
    v = variant or sc.variant
    sens = sensors or sc.sensors
    # the car's own sensor errors, where the scenario keeps the defaults
    defaults = SensorSpec()
    own = {k: x for k, x in spec.sensors.items() if getattr(sens, k) == getattr(defaults, k)}
    if own:
        sens = dataclasses.replace(sens, **own)
    if v.torque_bias:
        sens = dataclasses.replace(
            sens, torque_gain_bias=(1 + sens.torque_gain_bias) * (1 + v.torque_bias) - 1
        )
    duration = float(duration_s if duration_s is not None else sc.duration_s)
    ss = _seed_of(sc.base or name, seed)
    rng_plan, rng_drv, rng_car, rng_sens, rng_env = (np.random.default_rng(x) for x in ss.spawn(5))
    ss_geo, ss_added, ss_run = ss.spawn(3)
    rng_geo, rng_run = np.random.default_rng(ss_geo), np.random.default_rng(ss_run)
    run_params: dict[str, float] = {}
    if route_seed is not None:
        rs = _seed_of(sc.base or name, route_seed)
        rng_plan = np.random.default_rng(rs.spawn(5)[0])
        rng_geo = np.random.default_rng(rs.spawn(1)[0])
    plan = sc.plan(rng_plan, duration, v)
    if route_seed is not None:
        plan, run_params = _vary_run(plan, rng_run)
    road = dataclasses.replace(
        plan.road, geo=make_geo(rng_geo, plan.road.grade_rad, plan.road.step_m, sc.geo)
    )
    base = spec.params
    car_params = dataclasses.replace(
        base,
        mass_kg=base.mass_kg + v.mass_offset_kg + run_params.get("load_kg", 0.0),
        f0=base.f0 * v.rolling_factor,
        f2_s2pm2=base.f2_s2pm2 * v.rolling_factor,
    )
    wind = float(rng_env.uniform(-1.0, 1.0)) * sc.mean_wind_mps + v.headwind_mps
    env = Environment(headwind_mps=wind, gust_sigma_mps=sc.gust_sigma_mps, ac_mode=v.ac_mode)
    driver = Driver(
        plan.legs, rng_drv, plan.style, spec.driver, initial_speed_mps=plan.initial_speed_mps
    )
    rec = simulate(car_params, road, driver, env, duration, rng_car, DT_S, plan.initial_speed_mps)
    messages = make_messages(rec, car_params, sens, rng_sens, DT_S)
    messages.update(make_added_messages(rec, car_params, sens, ss_added, DT_S, road))
    truth = _truth(rec, road, car_params.rolling_radius_m)
    params = {
        "mass_offset_kg": v.mass_offset_kg,
        "headwind_mps": v.headwind_mps,
        "torque_bias": v.torque_bias,
        "rolling_factor": v.rolling_factor,
        "mass_change_kg": v.mass_change_kg,
        "mean_wind_mps": wind,
    }
    if route_seed is not None:
        params["route_seed"] = float(route_seed)
        params.update(run_params)
    return Drive(sc.name, seed, messages, truth, sc.description, params, spec.name)


def build_route_runs(
    name: str, route_seed: int, seeds, car: str | CarSpec = DEFAULT_CAR,
    duration_s: float | None = None,
) -> list[Drive]:  # fmt: skip
    """One route driven once per seed (issue #16's fleet: the same road, other runs)."""
    return [build_drive(name, s, duration_s, car=car, route_seed=route_seed) for s in seeds]


def _vary_run(plan: Plan, rng: np.random.Generator) -> tuple[Plan, dict[str, float]]:
    """Another run of the same route: other traffic (lights red or green, other waits, a
    slow stretch behind traffic), another driver's style and another load."""
    style = plan.style
    speed = float(rng.uniform(0.88, 1.04))
    style = dataclasses.replace(
        style,
        speed_factor=style.speed_factor * speed,
        accel_mps2=style.accel_mps2 * float(rng.uniform(0.8, 1.2)),
        decel_mps2=style.decel_mps2 * float(rng.uniform(0.8, 1.2)),
        noise_mps2=style.noise_mps2 * float(rng.uniform(0.6, 1.5)),
    )
    legs = []
    for leg in plan.legs:
        if isinstance(leg, Route):
            stops = [
                (x, float(rng.uniform(2.0, 30.0)), dec)
                for x, _, dec in leg.stops
                if rng.random() < 0.7
            ]
            limits = [
                (x, lim * (float(rng.uniform(0.55, 0.85)) if rng.random() < 0.25 else 1.0))
                for x, lim in leg.limits
            ]
            leg = dataclasses.replace(leg, stops=stops, limits=limits)
        elif isinstance(leg, AccFollow):
            leg = dataclasses.replace(leg, lead_mean_mps=leg.lead_mean_mps * speed)
        legs.append(leg)
    load = float(rng.uniform(0.0, 320.0))
    params = {"load_kg": load, "speed_factor": speed}
    return dataclasses.replace(plan, legs=legs, style=style), params


def _truth(rec, road: Road, r: float) -> Truth:
    a = rec.arrays
    stride = max(1, round(TRUTH_DT_S / DT_S))
    sl = slice(0, None, stride)
    s = a["s_m"][sl]
    extra = {
        "pedal": a["pedal"][sl].copy(),
        "brake_bar": a["brake_bar"][sl].copy(),
        "engine_speed_rpm": a["we_rads"][sl] * 60 / (2 * math.pi),
        "turbine_speed_rpm": a["wt_rads"][sl] * 60 / (2 * math.pi),
        "lockup": a["lockup"][sl].copy(),
        "pitch_deg": a["pitch_deg"][sl].copy(),
        "ecu_side_torque_nm": a["te_gross_nm"][sl].copy(),
        "gear_engaged": a["gear_engaged"][sl].copy(),
        # added with the new cars, the accelerometer and GNSS
        "gear_code": a["gear_code"][sl].copy(),
        "gear_ratio": a["ratio"][sl].copy(),
        "clutch_state": a["clutch"][sl].copy(),
        "input_speed_rpm": np.abs(a["input_rads"][sl]) * 60 / (2 * math.pi),
        "specific_force_mps2": specific_force(a, DT_S)[sl],
    }
    if road.geo is not None:
        lat, lon = road.geo.position_at(s)
        extra["latitude_deg"] = lat
        extra["longitude_deg"] = lon
        extra["altitude_m"] = road.geo.alt0_m + road.elevation_at(s)
        extra["heading_deg"] = np.degrees(road.geo.heading_at(s)) % 360.0
    return Truth(
        t_s=a["t_s"][sl].copy(),
        speed_mps=a["v_mps"][sl].copy(),
        accel_mps2=a["a_mps2"][sl].copy(),
        grade_deg=np.degrees(a["grade_rad"][sl]),
        elevation_m=road.elevation_at(s),
        distance_m=s.copy(),
        mass_kg=a["mass_kg"][sl].copy(),
        gear=a["gear_sig"][sl].astype(np.int64),
        brake_force_n=a["brake_force_n"][sl].copy(),
        engine_torque_nm=a["te_net_nm"][sl].copy(),
        wheel_torque_nm=a["drive_force_n"][sl] * r,
        wind_mps=a["wind_mps"][sl].copy(),
        extra=extra,
    )
