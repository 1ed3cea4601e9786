"""The front end's numpy twin: the same acceptance, held values and decisions, whole arrays.

`front_end_batch(samples, vehicle, settings)` returns a `FrontBatch`: one row per accepted
vehicle_speed sample, the columns of `gradientd.estimation.frontend.FrontRow`, agreeing
with the streaming front end to rounding (the tests check 1e-9 deg). Methods build their
batch twins on it (the paper's is the front end itself; a sequential method walks its
rows with `FrontBatch.fill_row`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gradientd.estimation.converter import converter_map_batch
from gradientd.estimation.filters import range_window_batch, slope_window_batch, window_starts
from gradientd.estimation.frontend import (
    IGNORED_SIGNALS,
    LOCKUP,
    NO_GEAR,
    RATIO_ENGINE,
    RATIO_INPUT,
    RATIO_SIGNAL,
    RATIO_TABLE,
    SLIP,
    SLOT,
    TURBINE,
    FrontRow,
    brake_signal,
    checked_signals,
    limits,
    modes,
)
from gradientd.estimation.plausibility import WheelCheck, check_row, max_torque_nm_array
from gradientd.estimation.suspects import SUSPECT_BY_REASON
from gradientd.model.driveline import DrivelineModel, wheel_force_n
from gradientd.model.params import GRAVITY_MPS2, EstimatorSettings, VehicleParams
from gradientd.model.vehicle import (
    MIN_ENGINE_RPM,
    FlatRoadModel,
    driveline_flat_road_accel_mps2,
    driveline_force_n,
    flat_road_accel_mps2,
    torque_multiplication_array,
    turbine_rpm_from_speed,
    wheel_rpm,
)
from gradientd.samples import Estimate, Gear, Sample, Signal, Status

__all__ = ["BatchResult", "FrontBatch", "front_end_arrays", "front_end_batch", "sample_arrays"]

_SPEED = SLOT[Signal.VEHICLE_SPEED]
_TORQUE = SLOT[Signal.ENGINE_TORQUE]
_GEAR = SLOT[Signal.GEAR]
_BRAKE = SLOT[Signal.BRAKE_PRESSURE]
_ENGINE = SLOT[Signal.ENGINE_SPEED]
_TURBINE = SLOT[Signal.TURBINE_SPEED]
_SLIP = SLOT[Signal.TC_SLIP]
_RATIO = SLOT[Signal.GEAR_RATIO]
_SWITCH = SLOT[Signal.BRAKE_SWITCH]
_SHIFTING = int(Gear.SHIFTING)
_REVERSE = int(Gear.REVERSE)
_BRAKE_SIGNAL = Signal.BRAKE_PRESSURE
_IGNORED = -2  # the slot code of a signal taken and ignored (not counted as unknown)


@dataclass(frozen=True)
class FrontBatch:
    """One row per accepted vehicle_speed sample, as the streaming front end's rows.

    grade_deg is 0 where the row is not valid (what the paper's method outputs); the
    other columns are FrontRow's.
    """

    t_s: np.ndarray
    grade_deg: np.ndarray
    valid: np.ndarray
    status: np.ndarray  # Status values (int)
    speed_mps: np.ndarray
    accel_measured_mps2: np.ndarray
    accel_flat_mps2: np.ndarray
    gear: np.ndarray  # held gear code at each row, NO_GEAR before the first
    ignored: dict[str, int] = field(default_factory=dict)
    model_gear: np.ndarray | None = None  # the gear whose ratio was used, -1 none
    ratio: np.ndarray | None = None  # the gear ratio used (a CVT's measured one)
    reason: tuple[str, ...] = ()  # the failed check of IMPLAUSIBLE_INPUT rows, else ""
    brake_bar: np.ndarray | None = None
    torque_nm: np.ndarray | None = None
    mu: np.ndarray | None = None
    slip_rpm: np.ndarray | None = None
    stale_signal: tuple[Signal | None, ...] = ()
    suspect: tuple[Signal | None, ...] = ()  # FrontRow.suspect of each row
    raw_grade_deg: np.ndarray | None = None  # the force-balance gradient, unmasked
    have_slopes: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.t_s)

    def fill_row(self, i: int, row: FrontRow) -> FrontRow:
        """Row i as the streaming front end would have handed it to a method."""
        row.t_s = float(self.t_s[i])
        row.speed_mps = float(self.speed_mps[i])
        row.accel_measured_mps2 = float(self.accel_measured_mps2[i])
        row.accel_flat_mps2 = float(self.accel_flat_mps2[i])
        row.grade_deg = float(self.raw_grade_deg[i])  # type: ignore[index]
        row.have_slopes = bool(self.have_slopes[i])  # type: ignore[index]
        row.status = Status(int(self.status[i]))
        row.stale_signal = self.stale_signal[i]
        row.reason = self.reason[i]
        row.suspect = self.suspect[i]
        row.ratio = float(self.ratio[i])  # type: ignore[index]
        row.gear = int(self.gear[i])
        row.model_gear = int(self.model_gear[i])  # type: ignore[index]
        row.brake_bar = float(self.brake_bar[i])  # type: ignore[index]
        row.torque_nm = float(self.torque_nm[i])  # type: ignore[index]
        row.mu = float(self.mu[i])  # type: ignore[index]
        row.slip_rpm = float(self.slip_rpm[i])  # type: ignore[index]
        return row


BatchResult = FrontBatch  # the paper's batch result is the front end's


@dataclass(frozen=True)
class MethodBatchResult:
    """One row per accepted vehicle_speed sample, as a sequential method's Estimator.push
    would return (the robust and fusion methods' batch twins)."""

    t_s: np.ndarray
    grade_deg: np.ndarray
    valid: np.ndarray
    status: np.ndarray
    speed_mps: np.ndarray
    grade_std_deg: np.ndarray
    mass_kg: np.ndarray
    source: np.ndarray  # GradientSource (0 for the sensorless methods)
    accel_measured_mps2: np.ndarray | None = None
    accel_flat_mps2: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.t_s)


def walk_rows(front: FrontBatch, step: Callable[[int, FrontRow], Estimate]) -> MethodBatchResult:
    """A sequential method over the front end's rows: `step(i, row)` is the method's step on
    row i (filled as the streaming front end hands it over), its Estimates collected."""
    row = FrontRow()
    n = len(front)
    grade = np.zeros(n)
    std = np.zeros(n)
    mass = np.zeros(n)
    source = np.zeros(n, dtype=np.int64)
    valid = np.zeros(n, dtype=bool)
    status = np.zeros(n, dtype=np.int64)
    for i in range(n):
        out = step(i, front.fill_row(i, row))
        grade[i], std[i], mass[i] = out.grade_deg, out.grade_std_deg, out.mass_kg
        valid[i], status[i], source[i] = out.valid, int(out.status), out.source
    return MethodBatchResult(
        front.t_s, grade, valid, status, front.speed_mps, std, mass, source,
        front.accel_measured_mps2, front.accel_flat_mps2,
    )  # fmt: skip


def sample_arrays(
    samples: Sequence[Sample],
) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[tuple[float, ...]]]:
    """(time, slot, value, wheels) per sample; slot -1 for anything the front end does not
    know, -2 for what it takes and ignores (POSITION_SIGNALS); wheels: Sample.values."""
    n = len(samples)
    t = np.empty(n)
    code = np.empty(n, dtype=np.int64)
    value = np.empty(n)
    wheels: list[tuple[float, ...]] = [()] * n
    get = SLOT.get
    for i, s in enumerate(samples):
        sig: Any = getattr(s, "signal", None)  # not a Sample: refused below
        c = get(sig, _IGNORED if sig in IGNORED_SIGNALS else -1)
        try:
            ti, vi = float(s.t_s), float(s.value)
        except (TypeError, ValueError, AttributeError):
            c, ti, vi = -1, math.nan, math.nan
        if c == _SPEED:
            wheels[i] = getattr(s, "values", ())
        t[i], code[i], value[i] = ti, c, vi
    return t, code, value, wheels


def _last_index(mask: np.ndarray) -> np.ndarray:
    """For each position, the index of the latest True at or before it (-1 if none)."""
    return np.maximum.accumulate(np.where(mask, np.arange(len(mask)), -1))


def front_end_batch(
    samples: Sequence[Sample], vehicle: VehicleParams, settings: EstimatorSettings
) -> FrontBatch:
    """Run the front end over a whole sequence of samples with numpy."""
    t, code, value, wheels = sample_arrays(samples)
    return front_end_arrays(t, code, value, vehicle, settings, wheels)


def front_end_arrays(
    t_all: np.ndarray,
    code_all: np.ndarray,
    value_all: np.ndarray,
    vehicle: VehicleParams,
    settings: EstimatorSettings,
    wheels: Sequence[tuple[float, ...]] | None = None,
) -> FrontBatch:
    """`front_end_batch` on arrays: time, slot, value and wheel speeds per sample (see
    `sample_arrays`), in arrival order."""
    with np.errstate(all="ignore"):
        return _front_end_arrays(t_all, code_all, value_all, vehicle, settings, wheels)


def _front_end_arrays(
    t_all: np.ndarray,
    code_all: np.ndarray,
    value_all: np.ndarray,
    vehicle: VehicleParams,
    settings: EstimatorSettings,
    wheels: Sequence[tuple[float, ...]] | None,
) -> FrontBatch:
    # -- acceptance, exactly as push(): unknown, non-finite time, NaN value (invalid),
    #    out of order, implausible
    known = code_all >= 0
    cc = np.where(known, code_all, 0)
    finite_t = np.isfinite(t_all)
    finite_v = np.isfinite(value_all)
    lims = limits(vehicle)
    lo = np.array([lim[0] for lim in lims])[cc]
    hi = np.array([lim[1] for lim in lims])[cc]
    plausible = (value_all >= lo) & (value_all <= hi)
    plausible &= (cc != _GEAR) | (value_all == np.trunc(value_all))
    plausible |= ~finite_v  # a NaN is taken: it marks the input invalid
    cand = known & finite_t & plausible
    run_max = np.maximum.accumulate(np.where(cand, t_all, -np.inf)) if len(t_all) else t_all
    prev_max = np.concatenate(([-np.inf], run_max[:-1])) if len(t_all) else t_all
    in_order = t_all >= prev_max
    accepted = cand & in_order
    ignored = {
        "nonfinite": int(np.sum(known & ~finite_t)),
        "invalid": int(np.sum(known & finite_t & in_order & ~finite_v)),
        "implausible": int(np.sum(known & finite_t & in_order & ~plausible)),
        "out_of_order": int(np.sum(known & finite_t & ~in_order)),
        "unknown": int(np.sum(code_all == -1)),
    }
    # the wheel check (push() runs it on accepted finite speed samples, in order)
    value_all = np.array(value_all, dtype=float)
    wheels_ok_all = np.ones(len(t_all), dtype=bool)
    if wheels is not None and "wheel_speeds" in settings.plausibility.checks:
        wc = WheelCheck(settings.plausibility)
        for i in np.flatnonzero(accepted & (code_all == _SPEED) & finite_v).tolist():
            w = wheels[i]
            if w:
                value_all[i], wheels_ok_all[i] = wc.step(float(t_all[i]), w, value_all[i])
    ta = t_all[accepted]
    ca = code_all[accepted]
    va = value_all[accepted]
    fa = np.isfinite(va)
    rows = np.flatnonzero(ca == _SPEED)
    wheels_bad = ~wheels_ok_all[accepted][rows]
    tr = ta[rows]
    speed_invalid = ~fa[rows]
    v = np.where(speed_invalid, 0.0, va[rows])
    m = len(rows)

    def held(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        idx = _last_index(mask)[rows] if m else np.zeros(0, dtype=np.int64)
        have = idx >= 0
        ic = np.where(have, idx, 0)
        vals = np.where(have, va[ic], 0.0) if len(va) else np.zeros(m)
        times = np.where(have, ta[ic], -np.inf) if len(ta) else np.zeros(m)
        return vals, times

    vals = {}
    times = {}
    invalid = {}
    for slot in (_TORQUE, _GEAR, _BRAKE, _ENGINE, _TURBINE, _SLIP, _RATIO, _SWITCH):
        vals[slot], _ = held((ca == slot) & fa)  # the latest finite value
        last, times[slot] = held(ca == slot)  # the latest arrival, finite or not
        invalid[slot] = ~np.isfinite(last)
    has_gear = times[_GEAR] > -np.inf
    gear = np.where(has_gear, vals[_GEAR], NO_GEAR).astype(np.int64)
    fwd_val, fwd_t = held((ca == _GEAR) & fa & (va >= 1))
    fwd = np.where(fwd_t > -np.inf, fwd_val, 0).astype(np.int64)
    # shift hold-off starts: every shifting sample, and a forward-gear change without a
    # shifting code (the previous gear sample was not shifting)
    gi = np.flatnonzero((ca == _GEAR) & fa)
    gv = va[gi].astype(np.int64)
    prev_code = np.concatenate(([NO_GEAR], gv[:-1])) if len(gv) else gv
    fwd_idx = _last_index(gv >= 1)
    fwd_before = np.concatenate(([0], np.where(fwd_idx >= 0, gv[np.maximum(fwd_idx, 0)], 0)[:-1]))
    fwd_before = fwd_before[: len(gv)]
    change = (gv >= 1) & (fwd_before > 0) & (gv != fwd_before) & (prev_code != _SHIFTING)
    shift_mark = np.zeros(len(ca), dtype=bool)
    shift_mark[gi[(gv == _SHIFTING) | change]] = True
    _, t_shift = held(shift_mark)

    # 1. inputs present and fresh (first bad one in reporting order wins)
    stale_limits = {s: settings.staleness(s) for s in SLOT}
    input_status = np.zeros(m, dtype=np.int64)
    input_bad = np.full(m, -1, dtype=np.int64)
    for sig in reversed(checked_signals(vehicle, settings)):
        slot = SLOT[sig]
        missing = times[slot] == -np.inf
        is_stale = ~missing & (tr - times[slot] > stale_limits[sig])
        bad = ~missing & ~is_stale & invalid[slot]
        input_status = np.where(missing, int(Status.INPUT_MISSING), input_status)
        input_status = np.where(is_stale, int(Status.INPUT_STALE), input_status)
        input_status = np.where(bad, int(Status.INPUT_INVALID), input_status)
        input_bad = np.where(missing | is_stale | bad, slot, input_bad)
    input_status = np.where(speed_invalid, int(Status.INPUT_INVALID), input_status)
    input_bad = np.where(speed_invalid, _SPEED, input_bad)
    inputs_ok = input_status == 0
    switch_only = brake_signal(settings.mapped_signals) is Signal.BRAKE_SWITCH
    pressed = (vals[_SWITCH] >= 0.5) if switch_only else np.zeros(m, dtype=bool)

    # 2. flat-road prediction
    model = FlatRoadModel.build(vehicle, settings.model)
    ratios = np.array(model.ratios)
    etas = np.array(model.etas)
    forward = gear >= 0
    shifting = (gear == _SHIFTING) & (fwd > 0)
    geared = inputs_ok & (forward | shifting)
    safe_gear = np.where(forward, gear, 0)  # NO_GEAR / reverse never index a table here
    ratio_gear = np.where(shifting, fwd, safe_gear)
    eta_gear = np.where(shifting, _SHIFTING, safe_gear)
    md = modes(vehicle, settings.mapped_signals)
    ratio = ratios[ratio_gear]
    reason_cvt = np.zeros(m, dtype=bool)
    if md.ratio != RATIO_TABLE:
        if md.ratio == RATIO_SIGNAL:
            measured = vals[_RATIO]
        else:
            out_rpm = wheel_rpm(v, vehicle) * vehicle.final_drive_ratio
            speed_in = vals[_TURBINE] if md.ratio == RATIO_INPUT else vals[_ENGINE]
            measured = np.where(out_rpm > 0.0, speed_in / np.where(out_rpm > 0.0, out_rpm, 1.0),
                                np.inf)  # fmt: skip
        drive = ratio_gear != 0
        ratio = np.where(drive, measured, ratio)
        lo_hi = vehicle.cvt_ratio_range or (0.0, 0.0)
        reason_cvt = drive & ~((ratio >= lo_hi[0]) & (ratio <= lo_hi[1]))
    mu = np.ones(m)
    sr_all = np.full(m, math.nan)
    slip = np.zeros(m)
    clutch_open = np.zeros(m, dtype=bool)
    mode = md.mu if md.mu != LOCKUP else md.clutch
    if mode != LOCKUP:
        engine = vals[_ENGINE]
        if mode == TURBINE:
            turbine = vals[_TURBINE]
        elif mode == SLIP:
            turbine = engine - vals[_SLIP]
        else:
            turbine = turbine_rpm_from_speed(v, ratio, vehicle)
        slip = vals[_SLIP] if mode == SLIP else engine - turbine
        if md.mu != LOCKUP:
            running = engine >= MIN_ENGINE_RPM
            sr = np.where(running, turbine / np.where(running, engine, 1.0), 1.0)
            assert vehicle.converter is not None  # modes() gives mu only with a converter
            mu = torque_multiplication_array(sr, vehicle.converter)
            sr_all = sr
        else:
            clutch_open = (ratio_gear > 0) & (np.abs(slip) > settings.max_clutch_slip_rpm)
    # cross-signal plausibility (gradientd.estimation.plausibility), row by row where an
    # estimate could be valid, exactly as the streaming front end decides it
    pl = settings.plausibility
    gate = settings.speed_gate_mps
    brake = vals[_BRAKE]
    reasons = np.where(geared & reason_cvt, "cvt_ratio", "").astype(object)
    brake_held = np.zeros(m, dtype=bool)  # the brake held suspect (brake_with_drive)
    reasons = np.where(inputs_ok & wheels_bad & (v >= gate) & (reasons == ""), "wheel_speeds",
                       reasons)  # fmt: skip
    if pl.checks - {"wheel_speeds"}:
        shift_now = (gear == _SHIFTING) | (tr - t_shift < settings.shift_holdoff_s)
        cand = geared & (reasons == "") & (v >= gate) & (ratio_gear > 0) & ~shift_now
        eng_known = md.mu != LOCKUP or md.clutch != LOCKUP or md.ratio == RATIO_ENGINE
        mode = md.mu if md.mu != LOCKUP else md.clutch
        if mode == TURBINE or md.ratio == RATIO_INPUT:
            inp = vals[_TURBINE]
        elif mode == SLIP:
            inp = vals[_ENGINE] - vals[_SLIP]
        else:
            inp = np.full(m, math.nan)
        eng = vals[_ENGINE] if eng_known else np.full(m, math.nan)
        exp = (
            turbine_rpm_from_speed(v, ratio, vehicle)
            if md.ratio == RATIO_TABLE
            else np.full(m, math.nan)
        )
        engine_env = vehicle.engine or pl.default_engine
        torque = vals[_TORQUE]
        conv = md.mu != LOCKUP
        for i in np.flatnonzero(cand).tolist():
            reasons[i] = check_row(
                pl, engine_env, pl.checks, float(exp[i]), float(eng[i]), float(inp[i]),
                float(torque[i]), conv, float(brake[i]),
            )  # fmt: skip
        if "brake_with_drive" in pl.checks:
            # as FlatRoadPrediction decides it row by row: over the rows with every input
            # fresh, the brake and the drive coinciding for brake_drive_min_s on end trip
            # it; it stays suspect from a trip until a row where the brake reads released
            ok = np.flatnonzero(inputs_ok)
            both = reasons[ok] == "brake_with_drive"
            k = np.arange(ok.size)
            run0 = np.maximum.accumulate(np.where(both, -1, k)) + 1  # each run's first row
            t_ok = tr[ok]
            trip = both & (t_ok - t_ok[np.minimum(run0, ok.size - 1)] >= pl.brake_drive_min_s)
            released = ~(brake[ok] > pl.brake_drive_min_bar)
            latched_ok = np.maximum.accumulate(np.where(trip, k, -1)) > np.maximum.accumulate(
                np.where(released, k, -1)
            )
            latched = np.zeros(m, dtype=bool)
            latched[ok] = latched_ok
            # the streaming front end keeps its latch over rows it does not check (an
            # input stale): each row as the latest row with every input fresh left it
            last_ok = np.maximum.accumulate(np.where(inputs_ok, np.arange(m), -1))
            brake_held = np.where(last_ok >= 0, latched[np.maximum(last_ok, 0)], False)
            reasons = np.where((reasons == "brake_with_drive") & ~latched, "", reasons)
            reasons = np.where(cand & (reasons == "") & latched, "brake_with_drive", reasons)
    implausible_row = reasons != ""
    model_ok = geared & ~implausible_row & ~clutch_open & ~pressed
    bp = np.where(brake > 0.0, brake, 0.0)
    if settings.model == "driveline":
        drv = DrivelineModel.build(vehicle)
        ideal = driveline_force_n(
            vals[_TORQUE], mu, ratio, vehicle.final_drive_ratio, vehicle.tyre_radius_m
        )
        wheel = wheel_force_n(
            ideal,
            v,
            np.array(drv.efficiency)[ratio_gear],
            np.array(drv.loss_n)[ratio_gear],
            drv.params,
            np.array(drv.ratio)[ratio_gear] != 0.0,
        )
        extra = np.array(drv.inertia_coupled_kg)[ratio_gear]
        a = driveline_flat_road_accel_mps2(
            wheel, bp, v, extra, etas[eta_gear], vehicle, model.coeffs
        )
    else:
        a = flat_road_accel_mps2(
            vals[_TORQUE], mu, ratio, bp, v, etas[eta_gear], vehicle, model.coeffs
        )

    # the car's speed: the wheels' less the tyres' slip under traction (the streaming
    # front end's v (1 - eps traction), 0 traction where there is no prediction)
    eps = vehicle.tyre_slip_per_mps2
    if eps:
        traction = (
            driveline_force_n(vals[_TORQUE], mu, ratio, vehicle.final_drive_ratio,
                              vehicle.tyre_radius_m)
            - bp * vehicle.brake_coefficient_n_per_bar
        ) / vehicle.mass_kg  # fmt: skip
        v_car = v * (1.0 - eps * np.where(model_ok, traction, 0.0))
    else:
        v_car = v

    # 3. segments of contiguous model rows; integrate a_flat to u
    row = np.arange(m)
    dt = np.diff(tr, prepend=-np.inf) if m else tr
    prev_ok = np.concatenate(([False], model_ok[:-1])) if m else model_ok
    continuing = model_ok & prev_ok & (dt <= stale_limits[Signal.VEHICLE_SPEED])
    a_prev = np.concatenate(([0.0], a[:-1])) if m else a
    inc = np.where(continuing, 0.5 * (a_prev + a) * dt, 0.0)
    u = np.cumsum(inc)
    seg_first = _last_index(model_ok & ~continuing)
    seg_start_row = np.where(model_ok, seg_first, row)
    seg_start_t = np.where(model_ok & (seg_first >= 0), tr[np.maximum(seg_first, 0)], -np.inf)
    flt = settings.filter
    starts = window_starts(tr, seg_start_row, flt.window_s, flt.max_samples)
    am, af, ok = slope_window_batch(tr, v_car, u, starts)
    ok &= model_ok
    finite_slopes = np.isfinite(am) & np.isfinite(af)
    have = ok & finite_slopes
    am = np.where(have, am, 0.0)
    af = np.where(have, af, 0.0)

    # 4. gradient
    x = np.clip((af - am) / GRAVITY_MPS2, -1.0, 1.0)
    grade = np.degrees(np.arcsin(x))
    env = settings.envelope
    violation = ((brake > env.max_brake_bar) & ~speed_invalid) | (ok & ~finite_slopes)
    if env.max_accel_change_mps2 > 0.0:
        # the prediction changing fast within the window (a tip-in, a lift-off)
        a_model = np.where(model_ok, a, 0.0)
        jerk = range_window_batch(tr, a_model, flt.window_s, seg_start_row)
        violation |= model_ok & (jerk > env.max_accel_change_mps2)
    if env.converter_states and md.mu != LOCKUP and vehicle.converter is not None:
        # the converter in a state its learned capacity does not know (as streaming)
        active = model_ok & (ratio_gear > 0) & ~np.isnan(sr_all)
        steady = (gear >= 1) & (tr - t_shift >= settings.shift_holdoff_s) & (brake <= 0.5)
        conv_ok = converter_map_batch(
            tr, sr_all, vals[_ENGINE], vals[_TORQUE], steady, active,
            vehicle.converter.coupling_speed_ratio,
        )  # fmt: skip
        violation |= ~conv_ok
    if vehicle.engine is not None and env.max_torque_share > 0.0:
        # full load, as the streaming front end decides it on rows with a prediction
        e_rpm = vals[_ENGINE] if Signal.ENGINE_SPEED in settings.mapped_signals else np.zeros(m)
        full = vals[_TORQUE] > env.max_torque_share * max_torque_nm_array(vehicle.engine, e_rpm)
        violation |= full & model_ok
    violation |= have & (
        (np.abs(am) > env.max_abs_accel_mps2) | (np.abs(grade) > env.max_abs_grade_deg)
    )
    t_env = np.maximum.accumulate(np.where(violation, tr, -np.inf)) if m else tr

    # 5. reasons, first match wins (assigned in reverse priority)
    status = np.full(m, int(Status.VALID), dtype=np.int64)
    envelope = violation | (tr - t_env < env.holdoff_s)
    status = np.where(envelope, int(Status.OUTSIDE_ENVELOPE), status)
    warming = ~have | (tr - seg_start_t < settings.warmup_s)
    status = np.where(warming, int(Status.WARMING_UP), status)
    status = np.where(geared & clutch_open, int(Status.CLUTCH_OPEN), status)
    status = np.where(inputs_ok & implausible_row, int(Status.IMPLAUSIBLE_INPUT), status)
    status = np.where(pressed, int(Status.BRAKE_NO_PRESSURE), status)
    shift = (gear == _SHIFTING) | (tr - t_shift < settings.shift_holdoff_s)
    status = np.where(shift, int(Status.SHIFT_IN_PROGRESS), status)
    status = np.where((gear == 0) | (gear == _REVERSE), int(Status.REVERSE_OR_NEUTRAL), status)
    status = np.where(v < settings.speed_gate_mps, int(Status.BELOW_SPEED_GATE), status)
    status = np.where(inputs_ok, status, input_status)
    valid = status == int(Status.VALID)
    held_signals = list(SLOT)
    implausible = status == int(Status.IMPLAUSIBLE_INPUT)
    final_reasons = np.where(implausible, reasons, "").tolist()
    named = SUSPECT_BY_REASON.get
    suspect = tuple(
        named(r) if r else (_BRAKE_SIGNAL if held else None)
        for r, held in zip(final_reasons, brake_held.tolist(), strict=True)
    )
    return FrontBatch(
        t_s=tr,
        grade_deg=np.where(valid, grade, 0.0),
        valid=valid,
        status=status,
        speed_mps=v,
        accel_measured_mps2=am,
        accel_flat_mps2=af,
        gear=gear,
        ignored=ignored,
        model_gear=np.where(geared, ratio_gear, -1),
        ratio=np.where(geared, ratio, 0.0),
        reason=tuple(final_reasons),
        suspect=suspect,
        brake_bar=brake,
        torque_nm=vals[_TORQUE],
        mu=np.where(geared, mu, 1.0),
        slip_rpm=np.where(geared, slip, 0.0),
        stale_signal=tuple(held_signals[k] if k >= 0 else None for k in input_bad.tolist()),
        raw_grade_deg=np.where(have, grade, 0.0),
        have_slopes=have,
    )
