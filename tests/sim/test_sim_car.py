"""Shifts, converter, lock-up and the energy balance of the simulated car."""

import math

import numpy as np
import pytest

from gradientd.sim.car import simulate
from gradientd.sim.driver import Coastdown, Driver, Route
from gradientd.sim.powertrain import converter_mu
from gradientd.sim.road import RoadBuilder, level_road
from gradientd.sim.types import CarParams, Environment

CAR = CarParams()
CALM = Environment(headwind_mps=0.0, gust_sigma_mps=0.0)


def _run(road, legs, seconds, dt=0.005, env=CALM, seed=1):
    drv = Driver(legs, np.random.default_rng(seed))
    return simulate(CAR, road, drv, env, seconds, np.random.default_rng(seed + 1), dt)


@pytest.fixture(scope="module")
def launch():
    """Pull away and accelerate to 25 m/s on the level: shifts 1 -> 5, lock-up."""
    return _run(level_road(4000), [Route(3500, [(0.0, 25.0)])], 60.0)


def _shifts(a):
    sig = a["gear_sig"]
    in_shift = (sig == 7).astype(int)
    starts = np.flatnonzero(np.diff(in_shift) == 1) + 1
    ends = np.flatnonzero(np.diff(in_shift) == -1) + 1
    return [(s, e) for s, e in zip(starts, ends, strict=False) if e > s]


def test_upshifts_show_gear_7_for_a_few_tenths_and_a_torque_dip(launch):
    a = launch.arrays
    shifts = _shifts(a)
    assert len(shifts) >= 4
    gears = [int(a["gear_sig"][e]) for _, e in shifts]
    assert gears[:4] == [2, 3, 4, 5]
    for s, e in shifts:
        dur = a["t_s"][e] - a["t_s"][s]
        assert 0.2 <= dur <= 0.8
        before, during = a["gear_sig"][s - 1], a["gear_sig"][s:e]
        assert before in (1, 2, 3, 4) and np.all(during == 7)
        # the ECU cuts torque during the inertia phase of an upshift, and only then
        assert a["torque_cut"][s:e].min() < 0.7
    outside = a["gear_sig"] != 7
    assert np.all(a["torque_cut"][outside] == 1.0)
    # the wheel torque dips during a shift relative to just before it
    s, e = shifts[1]
    assert a["drive_force_n"][s:e].min() < 0.8 * a["drive_force_n"][s - 1]


def test_converter_multiplies_at_launch_and_locks_up_at_speed(launch):
    a = launch.arrays
    we, wt = a["we_rads"], a["wt_rads"]
    moving = (a["v_mps"] > 0.5) & (a["v_mps"] < 3.0)
    sr = wt[moving] / we[moving]
    assert sr.min() < 0.6  # well below the coupling point: multiplication
    assert converter_mu(CAR.converter, float(sr.min())) > 1.3
    fast = (a["v_mps"] > 22.0) & (a["gear_sig"] == 5)
    assert fast.sum() > 100
    assert np.all(a["lockup"][fast][-50:] == 2)
    assert np.max(np.abs(we[fast][-50:] - wt[fast][-50:])) < 1e-9
    slow = (a["v_mps"] > 3) & (a["v_mps"] < 8)
    assert np.all(a["lockup"][slow] == 0)


def _balance(rec, road, mass):
    e = rec.energy
    dh = float(road.elevation_at(e["final_s_m"]) - road.elevation_at(0.0))
    losses = sum(
        e[k]
        for k in (
            "converter_loss_j",
            "lockup_loss_j",
            "input_drag_j",
            "mesh_clutch_loss_j",
            "brake_j",
            "resistance_j",
            "snap_j",
        )
    )
    d_mech = e["kinetic_end_j"] - e["kinetic_start_j"] + mass * 9.80665 * dh
    return e["engine_j"] - losses - d_mech, e["engine_j"] + e["brake_j"]


def test_energy_is_conserved_on_a_closed_hilly_loop_to_integration_error():
    # up a hill and back down to the starting elevation, from rest to rest
    road = RoadBuilder().level(100).grade(3.0, 300).grade(-3.0, 300).level(200).build()
    assert abs(road.elevation_at(road.length_m)) < 2.0
    legs = [Route(900, [(0.0, 18.0)], stops=[(850.0, 3.0, 2.0)])]
    residuals = []
    for dt in (0.005, 0.0025):
        rec = _run(road, legs, 110.0, dt)
        assert rec.arrays["v_mps"][-1] == 0.0
        res, throughput = _balance(rec, road, CAR.mass_kg)
        residuals.append(abs(res))
        assert abs(res) < 2e-3 * throughput
    # the residual is integration error: it shrinks with the step
    assert residuals[1] < 0.75 * residuals[0]


def test_coastdown_in_neutral_loses_kinetic_energy_to_resistance_only():
    rec = _run(level_road(8000), [Coastdown(28.0, 6.0, False)], 150.0)
    a = rec.arrays
    neutral = a["gear_sig"] == 0
    assert neutral.sum() > 1000
    coasting = neutral & (a["v_mps"] > 6.0)
    i0, i1 = np.flatnonzero(coasting)[[0, -1]]
    assert a["brake_bar"][i0:i1].max() < 0.5
    res, throughput = _balance(rec, level_road(8000), CAR.mass_kg)
    assert abs(res) < 2e-3 * throughput
    # deceleration in neutral follows the resistance: about 0.1 m/s^2 at 6 m/s, > 0.3 at 28
    v, acc = a["v_mps"][i0:i1], a["a_mps2"][i0:i1]
    assert -0.16 < np.mean(acc[v < 8]) < -0.08
    assert np.mean(acc[v > 26]) < -0.3


def test_brake_force_is_not_exactly_the_papers_kb():
    from gradientd.sim.types import CarParams as P

    p = P()
    pb = 20.0 - p.brake_pushout_bar
    f = p.brake_gain_n_per_bar * pb * (1 + p.brake_progression_per_bar * pb)
    assert not math.isclose(f / 20.0, 253.5, rel_tol=0.02)


def test_accessories_load_the_engine_but_not_the_ecu_torque(launch):
    a = launch.arrays
    unreported = a["te_gross_nm"] - a["te_net_nm"]
    # alternator (about 900 W / 0.55 at engine speed), A/C compressor, transmission pump
    assert np.all(unreported > 5.0)
    assert unreported.max() > 15.0


def test_coastdown_of_the_simulated_car_gives_about_the_papers_coefficients():
    from gradientd.sim import build_drive

    tr = build_drive("cal_coastdown", 0, 380.0).truth  # one run each way
    coasting = (tr.gear == 0) & (tr.speed_mps > 6.0) & (tr.brake_force_n == 0)
    v, a = tr.speed_mps[coasting], tr.accel_mps2[coasting]
    # F = m a as a coastdown fit sees it (m = 1950 kg, rotating parts lumped in)
    x = np.column_stack([np.ones_like(v), v, v * v])
    a_n, b_n, c_n = np.linalg.lstsq(x, -1950.0 * a, rcond=None)[0]
    assert a_n == pytest.approx(207.2, rel=0.10)
    assert b_n == pytest.approx(2.1085, rel=0.6)
    assert c_n == pytest.approx(0.5809, rel=0.10)
