"""The new cars: an 8-speed automatic, a dual-clutch and a CVT car behave like their kind."""

import math

import numpy as np
import pytest

from gradientd.sim import CARS, build_drive, get_car
from gradientd.sim.car import simulate
from gradientd.sim.driver import Driver, Route, Wait
from gradientd.sim.powertrain import RPM, GearboxParams
from gradientd.sim.road import RoadBuilder, level_road
from gradientd.sim.types import CvtParams, DctParams, Environment

CALM = Environment(headwind_mps=0.0, gust_sigma_mps=0.0)


def _run(car: str, road, legs, seconds: float, seed: int = 1):
    spec = get_car(car)
    drv = Driver(legs, np.random.default_rng(seed), model=spec.driver)
    return simulate(spec.params, road, drv, CALM, seconds, np.random.default_rng(seed + 1))


def _launch(car: str):
    """Pull away on the level and accelerate to 30 m/s."""
    return _run(car, level_road(4000), [Route(3500, [(0.0, 30.0)])], 45.0)


@pytest.fixture(scope="module")
def launches():
    return {name: _launch(name) for name in ("bmw_330i", "golf_dsg", "golf_dsg_flag", "civic_cvt")}


def _balance(rec, road, mass):
    """Energy in minus every loss minus the change of mechanical energy (should be ~0)."""
    e = rec.energy
    dh = float(road.elevation_at(e["final_s_m"]) - road.elevation_at(0.0))
    losses = sum(
        e.get(k, 0.0)
        for k in (
            "converter_loss_j", "lockup_loss_j", "clutch_loss_j", "input_drag_j",
            "mesh_clutch_loss_j", "brake_j", "resistance_j", "snap_j",
        )
    )  # fmt: skip
    d_mech = e["kinetic_end_j"] - e["kinetic_start_j"] + mass * 9.80665 * dh
    return e["engine_j"] - losses - d_mech, e["engine_j"] + e["brake_j"]


def test_every_car_has_a_sourced_datasheet():
    kinds = {c.transmission for c in CARS.values()}
    assert {"automatic", "dct", "cvt"} <= kinds
    for car in CARS.values():
        assert len(car.source) > 40, car.name
        sheet = car.datasheet
        assert sheet["mass_kg"] > 1000 and 0.25 < sheet["wheel_radius_m"] < 0.36
        assert sheet["engine_max_power_kw"] > 60
    assert len(CARS["bmw_330i"].datasheet["gear_ratios"]) == 8
    assert len(CARS["golf_dsg"].datasheet["gear_ratios"]) == 7
    assert CARS["civic_cvt"].datasheet["cvt_ratio_range"] == (0.405, 2.645)
    with pytest.raises(KeyError, match="golf_dsg"):
        get_car("golf_dgs")


@pytest.mark.parametrize("car", ["bmw_330i", "golf_dsg", "civic_cvt"])
def test_the_engine_stays_between_idle_and_the_rev_limit(launches, car):
    a = launches[car].arrays
    rpm = a["we_rads"] * RPM
    eng = CARS[car].params.engine
    assert rpm.max() < eng.max_rpm
    assert np.percentile(rpm, 1) > 0.85 * eng.idle_rpm
    assert a["v_mps"][-1] > 28.0  # it gets there


def test_eight_speed_automatic_shifts_through_all_gears_and_locks_up(launches):
    a = launches["bmw_330i"].arrays
    code = a["gear_code"]
    gears = [int(g) for g in code[np.flatnonzero(np.diff(code) != 0) + 1] if g > 0]
    assert gears[:7] == [2, 3, 4, 5, 6, 7, 8]
    # shift in progress is flagged, for a few tenths of a second each time
    flagged = code == -2
    starts = np.flatnonzero(np.diff(flagged.astype(int)) == 1)
    ends = np.flatnonzero(np.diff(flagged.astype(int)) == -1)
    durations = (ends[: starts.size] - starts[: ends.size]) * 0.005
    assert starts.size >= 7 and np.all((durations > 0.1) & (durations < 0.6))
    # converter multiplies at launch, lock-up closes from 2nd gear on
    moving = (a["v_mps"] > 0.3) & (a["v_mps"] < 2.0)
    assert np.all(a["we_rads"][moving] > a["wt_rads"][moving])
    locked_gears = {int(g) for g, c in zip(code, a["clutch"], strict=True) if c == 2}
    assert {2, 8} <= locked_gears and 1 not in locked_gears
    # in gear and locked: engine = turbine = ratio * final drive / r * v
    gb = CARS["bmw_330i"].params.gearbox
    r = CARS["bmw_330i"].params.rolling_radius_m
    steady = (a["clutch"] == 2) & (code > 0)
    steady[1:] &= steady[:-1]  # a row is the state before the step: skip the locking one
    kin = a["ratio"][steady] * gb.final_drive / r * a["v_mps"][steady]
    assert np.max(np.abs(a["input_rads"][steady] - kin)) < 1e-6
    assert np.max(np.abs(a["we_rads"][steady] - kin)) < 1e-6


def test_dual_clutch_launches_with_clutch_slip_and_hands_the_torque_over(launches):
    a = launches["golf_dsg"].arrays
    code, clutch = a["gear_code"], a["clutch"]
    # pulling away: the clutch slips, the engine well above the input shaft, then closes
    pulling = (a["v_mps"] > 0.2) & (a["v_mps"] < 1.5)
    assert np.all(clutch[pulling] == 1)
    slip_rpm = (a["we_rads"][pulling] - a["input_rads"][pulling]) * RPM
    assert slip_rpm.max() > 500.0
    first_lock = np.flatnonzero(clutch == 2)[0]
    assert a["t_s"][first_lock] < 6.0 and code[first_lock] == 1
    # no converter, no shift flag on this car: the engaged gear steps 1 -> 7
    assert not np.any(code == -2)
    gears = [int(g) for g in code[np.flatnonzero(np.diff(code) != 0) + 1]]
    assert gears[:6] == [2, 3, 4, 5, 6, 7]
    # every upshift is a powershift: the drive force never falls to zero while shifting
    # (the torque phase hands it from one clutch to the other), and each is quick
    f = a["drive_force_n"]
    for k in np.flatnonzero(np.diff(code) > 0)[:5]:
        before = f[k - 40]
        window = slice(k - 30, k + 60)
        assert f[window].min() > 0.3 * before
        slipping = np.flatnonzero(clutch[k : k + 200] != 2)
        assert slipping.size * 0.005 < 0.4
    # locked: the engine turns with the input shaft of the engaged gear
    gb = CARS["golf_dsg"].params.gearbox
    r = CARS["golf_dsg"].params.rolling_radius_m
    locked = clutch == 2
    locked[1:] &= locked[:-1]
    kin = a["ratio"][locked] * gb.final_drive / r * a["v_mps"][locked]
    assert np.max(np.abs(a["we_rads"][locked] - kin)) < 1e-6


def test_dual_clutch_with_a_shift_flag_reports_it_and_drives_the_same(launches):
    flag, plain = launches["golf_dsg_flag"].arrays, launches["golf_dsg"].arrays
    assert np.any(flag["gear_code"] == -2)
    assert np.array_equal(flag["v_mps"], plain["v_mps"])  # only the signal differs
    shifting = flag["gear_code"] == -2
    assert 0.005 * shifting.sum() < 0.5 * np.sum(np.diff(plain["gear_code"]) > 0)


def test_cvt_ratio_varies_continuously_within_its_range(launches):
    a = launches["civic_cvt"].arrays
    gb: CvtParams = CARS["civic_cvt"].params.gearbox
    lo, hi = gb.ratio_range
    ratio = a["ratio"]
    assert lo - 1e-9 <= ratio.min() and ratio.max() <= hi + 1e-9
    assert np.all(a["gear_code"] == 1)  # drive: no gears
    assert np.unique(np.round(ratio, 4)).size > 500  # continuous, not stepped
    assert np.max(np.abs(np.diff(ratio))) < 0.05 * 0.005 / 0.005  # rate limited
    slow, fast = a["v_mps"] < 3.0, a["v_mps"] > 25.0
    assert ratio[slow].min() > 2.5 and ratio[fast].max() < 1.2
    # primary pulley = ratio * final drive / r * v; converter slips at launch, locks later
    r = CARS["civic_cvt"].params.rolling_radius_m
    kin = ratio * gb.final_drive / r * a["v_mps"]
    assert np.max(np.abs(a["input_rads"] - kin)) < 1e-6
    assert np.all(a["we_rads"][(a["v_mps"] > 0.3) & (a["v_mps"] < 2.0)] > a["wt_rads"][
        (a["v_mps"] > 0.3) & (a["v_mps"] < 2.0)])  # fmt: skip
    assert np.all(a["clutch"][a["v_mps"] > 12.0] == 2)


@pytest.mark.parametrize("car", ["bmw_330i", "golf_dsg", "civic_cvt"])
def test_energy_is_conserved_on_a_closed_hilly_loop(car):
    road = RoadBuilder().level(100).grade(3.0, 300).grade(-3.0, 300).level(200).build()
    legs = [Route(900, [(0.0, 18.0)], stops=[(850.0, 3.0, 2.0)])]
    rec = _run(car, road, legs, 110.0)
    assert rec.arrays["v_mps"][-1] == 0.0
    res, throughput = _balance(rec, road, CARS[car].params.mass_kg)
    assert abs(res) < 2e-3 * throughput


@pytest.mark.parametrize("car", ["golf_dsg", "civic_cvt", "bmw_330i"])
def test_creeps_holds_on_the_brake_and_pulls_away_on_a_slope(car):
    """Standing on a 6 deg slope on the brake, then pulling away: no roll-back to speak of
    (the cars' hill-start assist), and the car goes up the hill."""
    road = RoadBuilder().level(30).grade(6.0, 300).build()
    legs = [Route(90, [(0.0, 8.0)], stops=[(60.0, 6.0, 2.0)]), Wait(3.0), Route(250, [(0.0, 8.0)])]
    rec = _run(car, road, legs, 70.0)
    a = rec.arrays
    assert a["v_mps"].min() > -0.15
    assert a["s_m"][-1] > 150.0
    rest = (a["v_mps"] == 0.0) & (a["t_s"] > 5.0)
    assert rest.sum() > 800  # it did stand on the slope


def test_any_scenario_with_any_car_and_the_signals_follow_the_gearbox():
    for car in ("bmw_330i", "golf_dsg", "civic_cvt"):
        for name in ("cal_mixed_urban", "motorway", "cal_coastdown"):
            d = build_drive(name, 3, 20.0, car=car)
            assert d.car == car
            tx = d.messages["TRANSMISSION_DATA"].signals
            assert np.all(tx["GearPosition"] == 15)  # not the paper's codes: GearEngaged
            engaged = set(np.unique(tx["GearEngaged"]).tolist())
            assert engaged <= {0, 1, 2, 3, 4, 5, 6, 7, 8, 13, 14}
            assert ("CVT_DATA" in d.messages) == (car == "civic_cvt")
            assert np.all(np.isfinite(d.truth.speed_mps))
    xkr = build_drive("urban", 3, 20.0).messages["TRANSMISSION_DATA"].signals
    paper_to_engaged = {0: 0, 1: 1, 2: 2, 3: 3, 4: 4, 5: 5, 6: 13, 7: 14}
    mapped = np.array([paper_to_engaged[int(g)] for g in xkr["GearPosition"]])
    assert np.array_equal(mapped, xkr["GearEngaged"])


def test_cvt_ratio_message_follows_the_true_ratio():
    d = build_drive("country", 2, 60.0, car="civic_cvt")
    msg = d.messages["CVT_DATA"]
    true = np.interp(msg.t_s - 0.006, d.truth.t_s, d.truth.extra["gear_ratio"])
    moving = np.interp(msg.t_s, d.truth.t_s, d.truth.speed_mps) > 2.0
    rel = np.abs(msg.signals["CvtRatio"][moving] / true[moving] - 1.0)
    assert np.median(rel) < 2e-3 and rel.max() < 0.05


def test_reverse_with_every_gearbox():
    for car in ("bmw_330i", "golf_dsg", "civic_cvt"):
        tr = build_drive("cal_mixed_urban", 1, 25.0, car=car).truth
        rev = tr.extra["gear_code"] == -1
        assert rev.any(), car
        assert tr.speed_mps.min() < -1.0
        assert np.all(tr.speed_mps[rev] <= 0.05)


def test_gearbox_types():
    assert isinstance(CARS["bmw_330i"].params.gearbox, GearboxParams)
    assert isinstance(CARS["golf_dsg"].params.gearbox, DctParams)
    assert CARS["golf_dsg_flag"].params.gearbox.gear_signal == "flag"
    assert math.isclose(CARS["golf_dsg"].params.gearbox.final_drive, 4.8)


def test_dual_clutch_reporting_the_target_gear_announces_it_at_the_shift_start():
    import dataclasses

    base = CARS["golf_dsg"]
    params = dataclasses.replace(
        base.params, gearbox=dataclasses.replace(base.params.gearbox, gear_signal="target")
    )
    target = dataclasses.replace(base, params=params)
    legs = [Route(3500, [(0.0, 30.0)])]
    recs = {}
    for name, spec in (("engaged", base), ("target", target)):
        drv = Driver(legs, np.random.default_rng(1), model=spec.driver)
        recs[name] = simulate(
            spec.params, level_road(4000), drv, CALM, 30.0, np.random.default_rng(2)
        ).arrays
    eng, tgt = recs["engaged"]["gear_code"], recs["target"]["gear_code"]
    assert np.array_equal(recs["engaged"]["v_mps"], recs["target"]["v_mps"])
    assert not np.any(tgt == -2)
    # the target gear shows up before the engaged one, never after, and they agree in gear
    first_eng = [int(np.flatnonzero(eng == g)[0]) for g in (2, 3, 4)]
    first_tgt = [int(np.flatnonzero(tgt == g)[0]) for g in (2, 3, 4)]
    assert all(t < e for t, e in zip(first_tgt, first_eng, strict=True))
    # they differ only while a shift is under way (a few tenths of a second each)
    differ = (eng != tgt).astype(int)
    starts = np.flatnonzero(np.diff(differ) == 1)
    ends = np.flatnonzero(np.diff(differ) == -1)
    assert starts.size >= 3 and np.all((ends - starts) * 0.005 < 0.5)
