"""Engine torque and brake pressure against what the car's acceleration needs.

Torque, by power, so that no gear ratio, final drive or tyre radius enters: while driving
in a gear (ratio steady), off the brake, at a good share of full load, the engine's power
T omega_e reaches the wheels less the driveline's losses and feeds
(m a + F_R(v)) v, a the accelerometer's reading (the road's slope included) or, without
one, dv/dt (then the slope is noise around it). Their ratio is the driveline's efficiency,
about TORQUE_GAIN; a torque read in the wrong unit or scale is off by that factor.

Brake pressure, by force: while braking, the brake's force bp kb is what decelerates the
car beyond the road load (and the little engine drag). A ratio far from 1 that a unit
explains (kPa, mbar, psi, x10) is the pressure's scale; one no unit explains, the brake
coefficient.
"""

from __future__ import annotations

import math

import numpy as np

from gradientd.commissioning.context import Context
from gradientd.commissioning.findings import Edit, Finding, fmt
from gradientd.commissioning.motion import Motion, held, motion, rotation_ratio, steady
from gradientd.commissioning.units import scale_edits, snap
from gradientd.model.vehicle import resistance_coefficients, road_load_n
from gradientd.samples import Signal

# the ratio expected, and the band it keeps on the shipped cars' simulated drives (country,
# urban, a_road, motorway, stop-and-go on slopes, 300 kg more): with the accelerometer
# 0.58-0.96; with dv/dt alone (the slope in it, and the car climbs at full load) 0.16-0.69
TORQUE_GAIN = {True: 0.8, False: 0.4}  # with / without the accelerometer
TORQUE_OK = {True: (0.4, 1.4), False: (0.12, 1.5)}
BRAKE_OK = (0.6, 1.7)  # within: the brake coefficient fits (30 s drives vary 1.3-2.0 x)
BRAKE_FAULT = (0.4, 2.5)  # beyond: a fault (a unit's factor, or the coefficient far off)
MIN_SAMPLES = 50  # braking
MIN_DRIVE_SAMPLES = 250  # driving in gear at load (5 s at 50 Hz)
CALM_MPS2 = 0.7
RAD_PER_S = 2.0 * math.pi / 60.0


def _accel(ctx: Context, m: Motion) -> tuple[np.ndarray, bool]:
    ax = held(ctx, Signal.LONGITUDINAL_ACCEL, m)
    if ax is not None and np.isfinite(ax).mean() > 0.5:
        return ax, True
    return m.dvdt_mps2, False


def _braking(ctx: Context, m: Motion) -> np.ndarray:
    """True where the brake is on (pressure or switch), False where off or unknown."""
    p = held(ctx, Signal.BRAKE_PRESSURE, m)
    if p is not None:
        return np.nan_to_num(p) > 0.02 * max(float(np.nanpercentile(p, 99)), 1e-9)
    sw = held(ctx, Signal.BRAKE_SWITCH, m)
    return np.nan_to_num(sw) > 0.5 if sw is not None else np.zeros(m.t_s.shape, dtype=bool)


def check_torque(ctx: Context) -> None:
    m = motion(ctx)
    src = ctx.source(Signal.ENGINE_TORQUE)
    if m is None or src is None:
        return
    torque = held(ctx, Signal.ENGINE_TORQUE, m)
    rpm = held(ctx, Signal.ENGINE_SPEED, m)
    if torque is None or rpm is None:
        return
    veh = ctx.config.vehicle
    a, has_ax = _accel(ctx, m)
    coeffs = resistance_coefficients(veh, ctx.config.estimator.model)
    v = m.speed_mps
    p_need = (veh.mass_kg * a + road_load_n(v, coeffs)) * v
    p_engine = torque * rpm * RAD_PER_S
    full = veh.engine.max_torque_nm if veh.engine is not None else np.nanpercentile(torque, 99)
    ratio = rotation_ratio(ctx, m, Signal.ENGINE_SPEED)
    locked = steady(m.t_s, ratio) if ratio is not None else np.ones(v.shape, dtype=bool)
    turbine = held(ctx, Signal.TURBINE_SPEED, m)
    if turbine is not None:  # a slipping converter or clutch passes less than T omega_e
        with np.errstate(invalid="ignore"):
            locked &= np.abs(rpm - turbine) < 0.03 * np.abs(rpm)
    # little change of speed: the engine's and driveline's rotating parts then take little
    # of the power (in 1st gear at full throttle they take more than the car)
    calm = np.abs(m.dvdt_mps2) < CALM_MPS2
    sel = (m.moving & (v > 5.0) & ~_braking(ctx, m) & locked & calm & np.isfinite(p_need)
           & np.isfinite(p_engine) & (np.abs(torque) > 0.25 * abs(full)))  # fmt: skip
    if sel.sum() < MIN_DRIVE_SAMPLES:
        strong = np.abs(torque) > 0.25 * np.nanmax(np.abs(torque))
        sel = (m.moving & (v > 5.0) & ~_braking(ctx, m) & calm & np.isfinite(p_need)
               & np.isfinite(p_engine) & strong)  # fmt: skip
        if sel.sum() < MIN_DRIVE_SAMPLES:
            return
    g = float(np.sum(p_need[sel] * p_engine[sel]) / np.sum(p_engine[sel] ** 2))
    lo, hi = TORQUE_OK[has_ax]
    if lo <= g <= hi:
        return
    read_over_true = TORQUE_GAIN[has_ax] / g
    cands = {"10x": 10.0, "a tenth": 0.1, "100x": 100.0, "a hundredth": 0.01,
             "lb-ft read as N*m": 1 / 1.3558179483314004,
             "N*m read as lb-ft": 1.3558179483314004}  # fmt: skip
    if veh.engine is not None:
        cands["% of the engine's full torque read as N*m"] = 100.0 / veh.engine.max_torque_nm
    hit = snap(read_over_true, cands, 0.4)
    what, factor = hit if hit is not None else (f"{fmt(read_over_true, 3)}x", read_over_true)
    basis = "the accelerometer" if has_ax else "dv/dt (no accelerometer: the slope is in it)"
    key = ctx.signal_key(Signal.ENGINE_TORQUE)
    new = src.scale / factor
    ctx.findings.add(Finding(
        "torque", key,
        f"the engine's power T x engine speed is {fmt(1 / g, 3)} x what the acceleration needs "
        f"({basis}, {int(sel.sum())} samples driving in gear; a driveline passes about "
        f"{TORQUE_GAIN[has_ax]:g} of it): the torque reads {what}",
        "; ".join(e.describe() for e in scale_edits(ctx, Signal.ENGINE_TORQUE, new)),
        scale_edits(ctx, Signal.ENGINE_TORQUE, new),
    ))  # fmt: skip
    ctx.corrections[Signal.ENGINE_TORQUE] = 1.0 / factor


PRESSURE_CANDIDATES = {
    "10x (a scale of 10 too large)": 10.0,
    "a tenth (MPa read as bar? a scale 10 too small)": 0.1,
    "100x (kPa read as bar)": 100.0,
    "a hundredth (bar read as kPa)": 0.01,
    "1000x (mbar read as bar)": 1000.0,
    "psi read as bar": 1.0 / 0.0689475729,
    "bar read as psi": 0.0689475729,
}


def check_brake(ctx: Context) -> None:
    m = motion(ctx)
    src = ctx.source(Signal.BRAKE_PRESSURE)
    if m is None or src is None:
        return
    p = held(ctx, Signal.BRAKE_PRESSURE, m)
    if p is None:
        return
    veh = ctx.config.vehicle
    a, has_ax = _accel(ctx, m)
    coeffs = resistance_coefficients(veh, ctx.config.estimator.model)
    v = m.speed_mps
    torque = held(ctx, Signal.ENGINE_TORQUE, m)
    rpm = held(ctx, Signal.ENGINE_SPEED, m)
    drive = np.zeros(v.shape)
    if torque is not None and rpm is not None:
        with np.errstate(divide="ignore", invalid="ignore"):
            drive = np.nan_to_num(np.maximum(torque, 0.0) * rpm * RAD_PER_S / v * 0.8)
    f_need = -(veh.mass_kg * a + road_load_n(v, coeffs)) + drive
    f_brake = p * veh.brake_coefficient_n_per_bar
    top = float(np.nanpercentile(p, 99)) if np.isfinite(p).any() else 0.0
    # real braking: the brake on, and more deceleration than the road load and the
    # engine explain (0.5 m/s^2 beyond), so that the ratio is not of two small numbers
    sel = (m.moving & np.isfinite(f_need) & np.isfinite(f_brake) & (p > 0.1 * top)
           & (top > 0) & (f_need > 0.05 * veh.mass_kg * 9.80665))  # fmt: skip
    if sel.sum() < MIN_SAMPLES:
        return
    g = float(np.sum(f_need[sel] * f_brake[sel]) / np.sum(f_brake[sel] ** 2))
    if BRAKE_OK[0] <= g <= BRAKE_OK[1]:
        return
    if BRAKE_FAULT[0] <= g <= BRAKE_FAULT[1]:
        ctx.findings.note(
            "brake", "vehicle",
            f"the decelerations need {fmt(g, 3)} x the brake force the config's "
            f"brake_coefficient_n_per_bar ({veh.brake_coefficient_n_per_bar:g} N/bar) gives: "
            f"about {fmt(veh.brake_coefficient_n_per_bar * g, 3)} N/bar (gradientd calibrate "
            "fits it)",
        )  # fmt: skip
        return
    key = ctx.signal_key(Signal.BRAKE_PRESSURE)
    kb = veh.brake_coefficient_n_per_bar
    basis = "the accelerometer" if has_ax else "dv/dt"
    measured = (f"the decelerations ({basis}, {int(sel.sum())} samples braking) need "
                f"{fmt(g, 3)} x the brake force pressure x brake_coefficient_n_per_bar "
                f"({kb:g} N/bar) gives")  # fmt: skip
    hit = snap(1.0 / g, PRESSURE_CANDIDATES, 0.5) if g > 0 else None
    if hit is not None:
        what, factor = hit
        new = src.scale / factor
        ctx.findings.add(Finding(
            "brake", key, f"{measured}: the pressure reads {what}",
            "; ".join(e.describe() for e in scale_edits(ctx, Signal.BRAKE_PRESSURE, new)),
            scale_edits(ctx, Signal.BRAKE_PRESSURE, new),
        ))  # fmt: skip
        ctx.corrections[Signal.BRAKE_PRESSURE] = 1.0 / factor
        return
    if g <= 0:
        ctx.findings.add(Finding(
            "brake", key, f"{measured}: the pressure rises while the car speeds up",
            "map the brake pressure (master cylinder) signal",
        ))  # fmt: skip
        return
    edit = Edit(("vehicle", "brake_coefficient_n_per_bar"), float(f"{kb * g:.3g}"))
    ctx.findings.add(Finding(
        "brake", "vehicle", f"{measured}: no unit explains it",
        f"{edit.describe()} (or calibrate it: gradientd calibrate)",
        (edit,),
    ))  # fmt: skip
