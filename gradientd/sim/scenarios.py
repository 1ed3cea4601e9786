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

The plans (road, legs, style drawn from the plan stream) are in plans.py; the truth a
Drive carries is made from the physics record in drive.py.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from gradientd.sim import geo as geo_styles
from gradientd.sim import plans
from gradientd.sim.car import simulate
from gradientd.sim.cars import DEFAULT_CAR, CarSpec, get_car
from gradientd.sim.drive import Drive, truth_from_record
from gradientd.sim.driver import Driver
from gradientd.sim.geo import GeoStyle, make_geo
from gradientd.sim.plans import Plan, Variant, vary_run
from gradientd.sim.sensors import SensorSpec, make_added_messages, make_messages
from gradientd.sim.types import Environment

DT_S = 0.005
TRUTH_DT_S = 0.01


@dataclass(frozen=True)
class Scenario:
    """A named drive: its plan (plans.py), length, variant, sensors, weather and map style."""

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


# ---------------------------------------------------------------- registry

SCENARIOS: dict[str, Scenario] = {}


def _add(sc: Scenario) -> None:
    SCENARIOS[sc.name] = sc


_add(
    Scenario(
        "cal_coastdown",
        "calibration",
        "coastdown runs in neutral on a level road, two each way (33 -> 5 m/s)",
        560.0,
        plans.coastdown,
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
        plans.braking,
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
        plans.level_mixed,
        geo=geo_styles.TRACK,
    )
)
_add(
    Scenario(
        "cal_mixed_hilly",
        "calibration",
        "mixed hilly driving with the inclinometer fitted (eta fit, benchmark)",
        300.0,
        plans.mixed_hilly,
    )
)
_add(
    Scenario(
        "cal_mixed_urban",
        "calibration",
        "town driving on rolling roads with the inclinometer fitted, a reverse manoeuvre",
        240.0,
        plans.mixed_urban,
        geo=geo_styles.TOWN,
    )
)

_add(
    Scenario(
        "urban",
        "evaluation",
        "urban stop-and-go, gears 1-3, speed bumps",
        300.0,
        plans.urban,
        geo=geo_styles.TOWN,
    )
)
_add(
    Scenario(
        "motorway",
        "evaluation",
        "motorway cruise in 5th gear, little gradient",
        300.0,
        plans.motorway,
        geo=geo_styles.MOTORWAY,
    )
)
_add(
    Scenario(
        "a_road",
        "evaluation",
        "fast hilly A-road, -2..+4 deg, 10 -> 20 m/s, shifts, sharp stops at crossroads",
        300.0,
        plans.a_road,
    )
)
_add(
    Scenario(
        "country", "evaluation", "hilly country road, +/-5 deg, many shifts", 300.0, plans.country
    )
)
_add(
    Scenario(
        "hilly_urban",
        "evaluation",
        "hilly urban roads, +/-6 deg, stops, bumps",
        300.0,
        plans.hilly_urban,
        geo=geo_styles.TOWN,
    )
)
_add(
    Scenario(
        "dual_carriageway_acc",
        "evaluation",
        "dual carriageway on ACC behind a lead car, 5th gear, no braking",
        300.0,
        plans.dual_acc,
        geo=geo_styles.MOTORWAY,
    )
)

_ROBUST_BASE = plans.country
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
        plans.a_road,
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
        plans.a_road,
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
        plans.a_road,
        Variant(mass_change_kg=300.0),
    )
)
_add(
    Scenario(
        "a_road_dropouts",
        "robustness",
        "A-road with 1 % of frames lost and four 0.2-1 s gaps in single messages",
        300.0,
        plans.a_road,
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
        plans.long_mixed,
        Variant(ac_mode="cycling"),
    )
)

_add(
    Scenario(
        "loaded_300kg",
        "robustness",
        "country road, 300 kg of luggage and passengers: the body pitched +0.25 deg",
        300.0,
        _ROBUST_BASE,
        Variant(mass_offset_kg=300.0, load_pitch_deg=0.25),
        base="country",
    )
)
_add(
    Scenario(
        "rough_road",
        "robustness",
        "the country road with broken stretches (ISO 8608 class C and D surface)",
        300.0,
        plans.rough_country,
        base="country",
    )
)
_add(
    Scenario(
        "kickdown",
        "robustness",
        "fast A-road with overtakes: full throttle from 75-100 km/h, kickdown 5 -> 4 -> 3",
        300.0,
        plans.kickdown,
        geo=geo_styles.COUNTRY,
    )
)

_add(
    Scenario(
        "hill_starts",
        "low_speed",
        "steep town streets, 3-9 deg up and down, stops on the slopes, hill-start assist",
        240.0,
        plans.hill_starts,
        geo=geo_styles.TOWN,
    )
)
_add(
    Scenario(
        "stop_go_slopes",
        "low_speed",
        "stop-and-go queue on 2-6 deg slopes, 0-25 km/h, standing on the brake between",
        300.0,
        plans.stop_go_slopes,
        geo=geo_styles.TOWN,
    )
)
_add(
    Scenario(
        "hilly_route",
        "fleet",
        "a 6.5 km hilly route through villages, +/-6 deg, for repeated runs (--route-seed)",
        600.0,
        plans.hilly_route,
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
        plan, run_params = vary_run(plan, rng_run)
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
    if v.load_pitch_deg:
        car_params = dataclasses.replace(car_params, load_pitch_deg=v.load_pitch_deg)
    wind = float(rng_env.uniform(-1.0, 1.0)) * sc.mean_wind_mps + v.headwind_mps
    env = Environment(headwind_mps=wind, gust_sigma_mps=sc.gust_sigma_mps, ac_mode=v.ac_mode)
    driver = Driver(
        plan.legs, rng_drv, plan.style, spec.driver, initial_speed_mps=plan.initial_speed_mps
    )
    rec = simulate(car_params, road, driver, env, duration, rng_car, DT_S, plan.initial_speed_mps)
    # a rough road's wheel-speed ripple: a stream of its own (the others stay as they were)
    rough = np.random.default_rng(ss.spawn(1)[0]) if plan.road.roughness_m is not None else None
    messages = make_messages(rec, car_params, sens, rng_sens, DT_S, rough)
    messages.update(make_added_messages(rec, car_params, sens, ss_added, DT_S, road))
    truth = truth_from_record(rec, road, car_params.rolling_radius_m, DT_S, TRUTH_DT_S)
    params = {
        "mass_offset_kg": v.mass_offset_kg,
        "headwind_mps": v.headwind_mps,
        "torque_bias": v.torque_bias,
        "rolling_factor": v.rolling_factor,
        "mass_change_kg": v.mass_change_kg,
        "mean_wind_mps": wind,
    }
    if v.load_pitch_deg:
        params["load_pitch_deg"] = v.load_pitch_deg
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
