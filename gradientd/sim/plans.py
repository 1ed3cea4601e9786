"""The scenarios' plans: a road, the driver's legs along it and a style, drawn from a seed.

Each plan function takes (rng, duration_s, variant) and returns a `Plan`; scenarios.py
names them.  `vary_run` makes another run of the same route (issue #16's repeated runs).
Every draw from `rng` is in a fixed order: the drives' random streams depend on it.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from gradientd.sim.driver import (
    AccFollow,
    BrakeTest,
    Coastdown,
    Reverse,
    Route,
    StopAndGo,
    Style,
    Wait,
)
from gradientd.sim.road import (
    ISO_8608_G0,
    Road,
    RoadBuilder,
    level_road,
    random_hilly_road,
    roughness_profile,
)


@dataclass(frozen=True)
class Variant:
    """Departures of the real car from the calibrated one (issue #6)."""

    mass_offset_kg: float = 0.0
    headwind_mps: float = 0.0
    torque_bias: float = 0.0  # relative error added to the ECU torque signal, e.g. +0.05
    rolling_factor: float = 1.0  # rolling resistance x this (wet road, tyres)
    mass_change_kg: float = 0.0  # passengers getting in at a stop halfway through
    ac_mode: str = "variable"  # A/C compressor: variable, cycling or off
    # the load's static pitch of the body, nose up (types.CarParams.load_pitch_deg)
    load_pitch_deg: float = 0.0


@dataclass(frozen=True)
class Plan:
    """One drive's road, the driver's legs along it, the driving style, the start."""

    road: Road
    legs: Sequence[object]
    style: Style = field(default_factory=Style)
    initial_speed_mps: float = 0.0  # 0: start at rest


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


def coastdown(rng, duration_s, v):
    return Plan(
        level_road(30000.0),
        [
            Coastdown(33.0, 5.0, True),
            Coastdown(33.0, 5.0, True),
            Coastdown(30.0, 5.0, True),
            Coastdown(30.0, 5.0, True),
        ],
    )


def braking(rng, duration_s, v):
    legs = [BrakeTest(p, 25.0, 6.0) for p in (6.0, 10.0, 14.0, 18.0, 24.0, 30.0, 8.0, 20.0)]
    return Plan(level_road(30000.0), legs)


def level_mixed(rng, duration_s, v):
    length = 32.0 * duration_s + 1000
    road = level_road(length)
    limits = _limits(rng, length, [13.4, 17.9, 22.4, 26.8, 31.0], seg=(400, 1200))
    stops = _stops(rng, length, (900, 2500), (4, 12))
    return Plan(road, _with_mass_change([Route(length, limits, stops)], v))


def mixed_hilly(rng, duration_s, v):
    length = 26.0 * duration_s + 1000
    road = random_hilly_road(rng, length, (-4.0, 4.0), segment_m=(200, 700))
    limits = _limits(rng, length, [11.0, 13.4, 17.9, 22.4, 26.0], seg=(300, 900))
    stops = _stops(rng, length, (1200, 3000), (3, 10), decel=2.5)
    return Plan(road, _with_mass_change([Route(length, limits, stops)], v))


def mixed_urban(rng, duration_s, v):
    length = 14.0 * duration_s + 500
    road = random_hilly_road(rng, length, (-3.0, 3.0), segment_m=(120, 400), bumps_per_km=0.5)
    limits = _limits(rng, length, [8.9, 11.2, 13.4, 15.6], seg=(200, 600))
    stops = _stops(rng, length, (250, 700), (4, 20))
    return Plan(road, [Reverse(6.0), Route(length, limits, stops, bumps_m=road.bumps_m)])


def urban(rng, duration_s, v):
    length = 12.0 * duration_s + 500
    road = random_hilly_road(rng, length, (-1.5, 1.5), segment_m=(150, 400), bumps_per_km=0.8)
    limits = _limits(rng, length, [8.9, 11.2, 13.4, 13.4], seg=(250, 700))
    stops = _stops(rng, length, (150, 420), (5, 25))
    route = Route(length, limits, stops, bumps_m=road.bumps_m)
    style = Style(accel_mps2=1.9, decel_mps2=2.2, noise_mps2=0.08)
    return Plan(road, _maybe_split(route, v, duration_s, 7.7), style)


def hilly_urban(rng, duration_s, v):
    length = 12.0 * duration_s + 500
    road = random_hilly_road(
        rng, length, (-6.0, 6.0), segment_m=(100, 350), bumps_per_km=0.6, vertical_curve_m=30.0
    )
    limits = _limits(rng, length, [8.9, 11.2, 13.4], seg=(200, 600))
    stops = _stops(rng, length, (250, 600), (4, 15))
    route = Route(length, limits, stops, bumps_m=road.bumps_m)
    return Plan(road, _maybe_split(route, v, duration_s, 7.7))


def motorway(rng, duration_s, v):
    length = 33.0 * duration_s + 1000
    road = random_hilly_road(rng, length, (-1.2, 1.2), segment_m=(600, 1500), vertical_curve_m=150)
    more = _limits(rng, length, [29.0, 30.5, 31.3, 32.0], seg=(1500, 3000), start=2000.0)
    limits = [(0.0, 31.3), *more]
    # joined from the slip road: already cruising
    return Plan(road, [Route(length, limits)], Style(accel_mps2=1.4, noise_mps2=0.04), 30.0)


def a_road(rng, duration_s, v):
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


def country(rng, duration_s, v):
    """Hilly country road: bends and villages, many shifts."""
    length = 17.0 * duration_s + 1000
    road = random_hilly_road(rng, length, (-5.0, 5.0), segment_m=(150, 450), vertical_curve_m=40)
    limits = _limits(rng, length, [9.0, 11.0, 13.4, 15.6, 18.0, 22.0], seg=(150, 450))
    stops = _stops(rng, length, (1500, 3000), (3, 8), decel=2.5)
    route = Route(length, limits, stops)
    style = Style(accel_mps2=1.7, decel_mps2=2.2, noise_mps2=0.07)
    return Plan(road, _maybe_split(route, v, duration_s, 11.0), style)


def rough_country(rng, duration_s, v):
    """The country road (the same road, limits and stops for a seed) with broken
    stretches: every 0.5-1.3 km 150-500 m of ISO 8608 class C or D surface (patched,
    potholed), which pitches the body and shakes the wheels and the accelerometer."""
    plan = country(rng, duration_s, v)
    road = plan.road
    sections = []
    s = float(rng.uniform(200.0, 600.0))
    while s < road.length_m:
        length = float(rng.uniform(150.0, 500.0))
        g0 = ISO_8608_G0["C"] if rng.random() < 0.6 else ISO_8608_G0["D"]
        sections.append((s, length, g0))
        s += length + float(rng.uniform(500.0, 1300.0))
    z, sev = roughness_profile(rng, road.length_m, sections)
    road = dataclasses.replace(road, roughness_m=z, roughness_class=sev)
    return dataclasses.replace(plan, road=road)


def kickdown(rng, duration_s, v):
    """A fast A-road with overtakes: cruising at 75-100 km/h in top gear with the
    converter locked, then 3-5 s at full throttle: kickdown (5 -> 4 -> 3 on the XKR),
    the lock-up open, the converter slipping and multiplying until the driver lifts."""
    length = 27.0 * duration_s + 1000
    road = random_hilly_road(rng, length, (-3.0, 4.0), segment_m=(300, 800), vertical_curve_m=80)
    limits = _limits(rng, length, [21.0, 23.6, 25.0, 26.4], seg=(600, 1500))
    stops = _stops(rng, length, (2500, 4500), (3, 8), decel=2.5)
    kicks = []
    s = float(rng.uniform(500.0, 900.0))
    while s < length:
        kicks.append((s, float(rng.uniform(3.0, 5.0))))
        s += float(rng.uniform(600.0, 1100.0))
    route = Route(length, limits, stops, kickdowns=kicks)
    style = Style(accel_mps2=1.2, decel_mps2=2.0, noise_mps2=0.05)
    return Plan(road, _maybe_split(route, v, duration_s, 22.0), style, 20.0)


def dual_acc(rng, duration_s, v):
    length = 29.0 * duration_s + 1000
    road = random_hilly_road(rng, length, (-2.0, 2.0), segment_m=(400, 1200), vertical_curve_m=120)
    lead = float(rng.uniform(25.0, 27.0))
    legs = [Route(600.0, [(0.0, lead)]), AccFollow(duration_s, 29.0, lead, 0.8)]
    return Plan(road, legs, initial_speed_mps=lead)  # the paper's run: cruising on ACC


def long_mixed(rng, duration_s, v):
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


def hill_starts(rng, duration_s, v):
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


def stop_go_slopes(rng, duration_s, v):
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


def hilly_route(rng, duration_s, v):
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


# ---------------------------------------------------------------- repeated runs


def vary_run(plan: Plan, rng: np.random.Generator) -> tuple[Plan, dict[str, float]]:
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
