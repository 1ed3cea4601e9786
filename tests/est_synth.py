"""Synthetic drives for the estimator's unit tests, generated WITH the estimator's own model.

This is not the simulator (gradientd.sim, issue #3, is richer and independent): it
drives eq. (3) itself, m a = F_drive - bp kb - F_R(v) - m g sin(theta) - m eta(gear),
so tests can check that the estimator and the calibration recover what went in.
Every random source is seeded.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from gradientd.model.params import GRAVITY_MPS2, VehicleParams
from gradientd.model.vehicle import resistance_coefficients
from gradientd.samples import Gear, Sample, Signal

KMH = 1 / 3.6


@dataclass(frozen=True)
class Truth:
    t_s: np.ndarray
    speed_mps: np.ndarray
    accel_mps2: np.ndarray
    grade_deg: np.ndarray
    gear: np.ndarray
    brake_bar: np.ndarray
    torque_nm: np.ndarray


@dataclass(frozen=True)
class SynthDrive:
    samples: list[Sample]
    truth: Truth


def _quantise(x: np.ndarray, step: float) -> np.ndarray:
    return np.round(x / step) * step


def _stamps(rng: np.random.Generator, t0: float, t1: float, period: float, jitter: float):
    t = np.arange(t0 + rng.uniform(0, period), t1, period)
    return np.sort(t + rng.normal(0.0, jitter, len(t)).clip(-3 * jitter, 3 * jitter))


SHIFTING = int(Gear.SHIFTING)


def default_gear(v: float, current: int) -> int:
    """A simple shift schedule with hysteresis (upshift speeds in m/s)."""
    up = (5.5, 10.0, 15.0, 21.0)
    g = current
    if g < 5 and v > up[g - 1]:
        return g + 1
    if g > 1 and v < up[g - 2] - 2.0:
        return g - 1
    return g


def synth_drive(
    vehicle: VehicleParams,
    *,
    duration_s: float = 120.0,
    seed: int = 0,
    v0_mps: float = 12.0,
    target: Callable[[float], float] | None = None,
    grade_deg: Callable[[float], float] | None = None,
    model: str = "coastdown",
    neutral: bool = False,
    brake_bar: Callable[[float], float] | None = None,
    shift_s: float = 0.3,
    dt_s: float = 0.001,
    speed_period_s: float = 0.02,
    torque_period_s: float = 0.01,
    jitter_s: float = 0.0005,
    torque_noise_nm: float = 0.0,
    quantise: bool = True,
    inclinometer: bool = False,
    pitch_deg_per_mps2: float = 0.3,
    vibration_deg: float = 0.5,
    gear_fn: Callable[[float, int], int] = default_gear,
    turbine: bool = False,
    cvt_ratio: Callable[[float], float] | None = None,
    geared_engine: bool = False,
    clutch_slip_rpm: Callable[[float], float] | None = None,
) -> SynthDrive:
    """Drive the model with a P speed controller (or coast in neutral / brake on command).

    cvt_ratio(v): a CVT (gear code 1, that ratio) publishing gear_ratio samples.
    geared_engine: engine speed = wheel speed x ratio x final drive (+ clutch_slip_rpm(t)),
    turbine (input shaft) speed the same without the slip; else a stand-in engine speed.
    """
    rng = np.random.default_rng(seed)
    target = target or (lambda t: 15.0 + 5.0 * math.sin(2 * math.pi * t / 40.0))
    grade_deg = grade_deg or (lambda s: 3.0 * math.sin(2 * math.pi * s / 700.0))
    coeffs = resistance_coefficients(vehicle, model)
    m = vehicle.mass_kg
    fd, r = vehicle.final_drive_ratio, vehicle.tyre_radius_m
    n = int(duration_s / dt_s) + 1
    rec: list[tuple[float, float, float, int, float, float]] = []
    n_fwd = vehicle.forward_gears
    codes = (*range(n_fwd + 1), SHIFTING, int(Gear.REVERSE))
    ratios = {g: vehicle.gear_ratio(g) for g in codes}
    etas = {g: vehicle.eta(g) for g in codes}
    c0, c1, c2 = coeffs
    kb = vehicle.brake_coefficient_n_per_bar
    mg = m * GRAVITY_MPS2
    sin, radians = math.sin, math.radians
    v, s, te = v0_mps, 0.0, 0.0
    gear = 0 if neutral else max(1, default_gear(v0_mps, 1))
    for _ in range(4):
        gear = 0 if neutral else gear_fn(v0_mps, gear)
    shifting_until, from_gear = -1.0, gear
    controlled = not neutral and brake_bar is None
    for i in range(n):
        ti = i * dt_s
        grade = grade_deg(s)
        # gear: schedule, shift in progress (the shifting code) for shift_s with the old
        # ratio and the shifting eta; shift_s = 0: the gear changes without a shifting code
        code = gear
        if not neutral:
            if ti < shifting_until:
                code = SHIFTING
            else:
                new = gear_fn(v, gear)
                if new != gear:
                    from_gear, gear = gear, new
                    shifting_until = ti + shift_s
                    code = SHIFTING if shift_s > 0 else gear
        ratio = (ratios[from_gear] if code == SHIFTING else ratios[gear]) if code != 0 else 0.0
        if cvt_ratio is not None and code != 0:
            ratio = cvt_ratio(v)
        eta = etas[code]
        f_r = c0 + c1 * v + c2 * v * v
        grav = mg * sin(radians(grade))
        bp = brake_bar(ti) if brake_bar else 0.0
        if controlled:
            need = m * (0.6 * (target(ti) - v) + eta) + f_r + grav
            if need >= 0 and ratio > 0:
                te_cmd = need * r / (ratio * fd)
            else:
                te_cmd = -20.0
                bp = max(0.0, -need) / kb
            if code == SHIFTING:
                te_cmd *= 0.6  # torque dip during the shift
            te += (te_cmd - te) * dt_s / 0.1  # engine response
        else:
            te = 0.0
        acc = (te * ratio * fd / r - bp * kb - f_r - grav) / m - eta
        rec.append((v, acc, grade, code, bp, te, ratio))
        v = max(0.0, v + acc * dt_s)
        s += v * dt_s
    t = np.arange(n) * dt_s
    cols = np.array(rec).T
    v_arr, a_arr, th_arr, gear_sig, bp_arr, te_arr, ratio_arr = cols
    truth = Truth(t, v_arr, a_arr, th_arr, gear_sig.astype(int), bp_arr, te_arr)

    def at(ts: np.ndarray, x: np.ndarray) -> np.ndarray:
        idx = np.clip(np.floor(ts / dt_s).astype(int), 0, n - 1)
        return x[idx]

    out: list[tuple[float, Signal, float]] = []
    end = t[-1]
    ts = _stamps(rng, 0.0, end, speed_period_s, jitter_s)
    sp = at(ts, v_arr)
    sp = _quantise(sp / KMH, 0.01) * KMH if quantise else sp
    out += [(a, Signal.VEHICLE_SPEED, b) for a, b in zip(ts, sp, strict=True)]
    ts = _stamps(rng, 0.0, end, torque_period_s, jitter_s)
    tq = at(ts, te_arr) + rng.normal(0.0, torque_noise_nm, len(ts)) * (torque_noise_nm > 0)
    tq = _quantise(tq, 0.1) if quantise else tq
    out += [(a, Signal.ENGINE_TORQUE, b) for a, b in zip(ts, tq, strict=True)]
    if geared_engine or turbine:
        # gearbox input speed = wheel speed through the engaged ratio (the plausibility
        # checks hold it against the wheels); locked converter / closed clutch
        turb = at(ts, v_arr) / r * fd * at(ts, ratio_arr) * 60 / (2 * math.pi)
        slip = np.array([clutch_slip_rpm(x) for x in ts]) if clutch_slip_rpm else 0.0
        eng = turb + slip
    else:
        eng = np.maximum(800.0, at(ts, v_arr) / r * fd * 2.0 * 60 / (2 * math.pi))
        turb = eng
    out += [(a, Signal.ENGINE_SPEED, b) for a, b in zip(ts, eng, strict=True)]
    if turbine:  # converter locked up (or clutch closed): input speed = engine speed
        out += [(a, Signal.TURBINE_SPEED, b) for a, b in zip(ts, turb, strict=True)]
    if cvt_ratio is not None:
        out += [(a, Signal.GEAR_RATIO, b) for a, b in zip(ts, at(ts, ratio_arr), strict=True)]
    ts = _stamps(rng, 0.0, end, 0.02, jitter_s)
    out += [(a, Signal.GEAR, float(b)) for a, b in zip(ts, at(ts, gear_sig), strict=True)]
    br = at(ts + 0.003, bp_arr)
    br = _quantise(br, 0.1) if quantise else br
    out += [(a + 0.003, Signal.BRAKE_PRESSURE, b) for a, b in zip(ts, br, strict=True)]
    if inclinometer:
        ts = _stamps(rng, 0.0, end, 0.01, jitter_s)
        th = np.radians(at(ts, th_arr))
        acc = at(ts, a_arr)
        pitch = np.radians(pitch_deg_per_mps2 * acc)
        raw = np.degrees(np.arcsin(np.clip(np.sin(th) + acc / GRAVITY_MPS2, -1, 1)) + pitch)
        raw = raw + rng.normal(0.0, vibration_deg, len(ts))
        raw = _quantise(raw, 0.01) if quantise else raw
        out += [(a, Signal.INCLINOMETER, b) for a, b in zip(ts, raw, strict=True)]
    out.sort(key=lambda x: x[0])
    samples = [Sample(float(a), sig, float(b)) for a, sig, b in out if a >= 0.0]
    return SynthDrive(samples, truth)


def truth_at(truth: Truth, t_s: np.ndarray, name: str) -> np.ndarray:
    """A truth column at given times (sample-and-hold at the integration step)."""
    x = getattr(truth, name)
    dt = truth.t_s[1] - truth.t_s[0]
    idx = np.clip(np.floor(np.asarray(t_s) / dt).astype(int), 0, len(x) - 1)
    return x[idx]
