"""The paper's gradient estimator: streaming (`StreamingEstimator`) and batch (`estimate_batch`).

Mangan & Wang (2007): g sin(theta) = a_flat - a_meas, where a_flat is the flat-road
prediction of the coastdown (2) or standard (1) model with the per-gear offset of (3)
(or, with ``model: driveline``, of (2) with gradientd.driveline's equivalent mass per
gear and load/speed dependent losses, converter taken as coupled for the inertia, as
gradientd.calibrate_driveline fits it) and a_meas the derivative of the CAN speed. Both
go through the same least-squares window (gradientd.filters) so they carry the same lag.
Pure: no I/O, no clock.

Each vehicle_speed sample yields an Estimate; other signals update held values. An
estimate is valid only above the speed gate, in gears 1-5 (not 7, nor within the
hold-off after it), with fresh inputs, a warmed-up filter and inside the envelope.
Non-finite, implausible, unknown or out-of-order samples are counted and ignored.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from gradientd.driveline import DrivelineModel, wheel_force_n
from gradientd.filters import SlopeWindow, slope_window_batch, window_starts
from gradientd.params import (
    CONVERTER_SIGNALS,
    GRAVITY_MPS2,
    METHODS,
    REQUIRED_SIGNALS,
    EstimatorSettings,
    VehicleParams,
    resolve,
)
from gradientd.samples import Estimate, Sample, Signal, Status
from gradientd.vehicle import (
    FlatRoadModel,
    driveline_flat_road_accel_mps2,
    driveline_force_n,
    flat_road_accel_mps2,
    speed_ratio,
    torque_multiplication,
    torque_multiplication_array,
    turbine_rpm_from_speed,
)

__all__ = ["BatchResult", "StreamingEstimator", "estimate_batch", "make_estimator"]

# Slot numbers for the signals the estimator holds (plain lists beat dicts in the hot path).
_SIGNALS = (
    Signal.VEHICLE_SPEED,
    Signal.ENGINE_TORQUE,
    Signal.GEAR,
    Signal.BRAKE_PRESSURE,
    Signal.ENGINE_SPEED,
    Signal.TURBINE_SPEED,
    Signal.TC_SLIP,
    Signal.INCLINOMETER,
)
_SLOT = {s: i for i, s in enumerate(_SIGNALS)}
SPEED, TORQUE, GEAR, BRAKE, ENGINE, TURBINE, SLIP, INCL = range(8)

# Plausible physical ranges; anything outside is a decoding or sensor fault, not data.
_LIMITS = (
    (-150.0, 150.0),  # vehicle_speed m/s
    (-10000.0, 10000.0),  # engine_torque N*m
    (0.0, 7.0),  # gear code
    (-50.0, 1000.0),  # brake_pressure bar (small negative offsets happen; clamped to 0)
    (0.0, 20000.0),  # engine_speed rpm
    (0.0, 20000.0),  # turbine_speed rpm
    (-20000.0, 20000.0),  # tc_slip rpm
    (-90.0, 90.0),  # inclinometer deg
)

# Converter modes: how the speed ratio nu = turbine / engine speed is obtained.
_LOCKUP, _TURBINE, _SLIP, _WHEEL = range(4)
_NEG_INF = -math.inf
_VALID = Status.VALID
_INPUT_MISSING = Status.INPUT_MISSING
_INPUT_STALE = Status.INPUT_STALE
_BELOW_SPEED_GATE = Status.BELOW_SPEED_GATE
_REVERSE_OR_NEUTRAL = Status.REVERSE_OR_NEUTRAL
_SHIFT_IN_PROGRESS = Status.SHIFT_IN_PROGRESS
_WARMING_UP = Status.WARMING_UP
_OUTSIDE_ENVELOPE = Status.OUTSIDE_ENVELOPE


def _converter_mode(mapped: frozenset[Signal]) -> int:
    if Signal.ENGINE_SPEED not in mapped:
        return _LOCKUP  # nothing to form a speed ratio with: assume lock-up, mu = 1
    if Signal.TURBINE_SPEED in mapped:
        return _TURBINE
    if Signal.TC_SLIP in mapped:
        return _SLIP
    return _WHEEL  # turbine speed from wheel speed through the gear and final drive


def _checked_slots(settings: EstimatorSettings) -> tuple[int, ...]:
    """Inputs whose absence or staleness invalidates the estimate, in reporting order."""
    mapped = settings.mapped_signals
    mode = _converter_mode(mapped)
    used = set(REQUIRED_SIGNALS)
    if mode != _LOCKUP:
        used.add(Signal.ENGINE_SPEED)
    if mode == _TURBINE:
        used.add(Signal.TURBINE_SPEED)
    if mode == _SLIP:
        used.add(Signal.TC_SLIP)
    assert used <= set(REQUIRED_SIGNALS | CONVERTER_SIGNALS)
    return tuple(i for i, s in enumerate(_SIGNALS) if s in used and i != SPEED)


class StreamingEstimator:
    """Sample-by-sample gradient estimator of Mangan & Wang (2007)."""

    __slots__ = (
        "_a_prev",
        "_accel_max",
        "_brake_max",
        "_checked",
        "_coeffs",
        "_conv",
        "_drv",
        "_env_hold",
        "_etas",
        "_fwd_gear",
        "_gate",
        "_gear",
        "_grade_max",
        "_last",
        "_mode",
        "_prev_ok",
        "_ratios",
        "_seg_start",
        "_shift_hold",
        "_stale",
        "_t_env",
        "_t_gear7",
        "_t_latest",
        "_t_prev_speed",
        "_time",
        "_u",
        "_val",
        "_warmup",
        "_window",
        "ignored_implausible",
        "ignored_nonfinite",
        "ignored_out_of_order",
        "ignored_unknown",
        "settings",
        "vehicle",
    )

    def __init__(self, vehicle: VehicleParams, settings: EstimatorSettings) -> None:
        self.vehicle = vehicle
        self.settings = settings
        model = FlatRoadModel.build(vehicle, settings.model)
        self._coeffs = model.coeffs
        self._ratios = model.ratios
        self._etas = model.etas
        # the driveline model (issue #6): None for the paper's models (1) and (2)
        self._drv = DrivelineModel.build(vehicle) if settings.model == "driveline" else None
        self._conv = vehicle.converter
        self._mode = _converter_mode(settings.mapped_signals)
        self._checked = _checked_slots(settings)
        self._stale = tuple(settings.staleness(s) for s in _SIGNALS)
        self._gate = settings.speed_gate_mps
        self._shift_hold = settings.shift_holdoff_s
        self._warmup = settings.warmup_s
        env = settings.envelope
        self._brake_max = env.max_brake_bar
        self._accel_max = env.max_abs_accel_mps2
        self._grade_max = env.max_abs_grade_deg
        self._env_hold = env.holdoff_s
        self._window = SlopeWindow(settings.filter.window_s, settings.filter.max_samples)
        self.ignored_nonfinite = 0
        self.ignored_implausible = 0
        self.ignored_out_of_order = 0
        self.ignored_unknown = 0
        self.reset()

    def reset(self) -> None:
        """Forget all held inputs and filter state (the ignored-sample counters are kept)."""
        self._val = [0.0] * len(_SIGNALS)
        self._time = [_NEG_INF] * len(_SIGNALS)
        self._gear = -1
        self._fwd_gear = 0
        self._t_gear7 = _NEG_INF
        self._t_env = _NEG_INF
        self._t_latest = _NEG_INF
        self._t_prev_speed = _NEG_INF
        self._prev_ok = False
        self._a_prev = 0.0
        self._u = 0.0
        self._seg_start = _NEG_INF
        self._last: Estimate | None = None
        self._window.reset()

    @property
    def ignored_samples(self) -> int:
        """All samples ignored so far, whatever the reason."""
        return (
            self.ignored_nonfinite
            + self.ignored_implausible
            + self.ignored_out_of_order
            + self.ignored_unknown
        )

    def counts(self) -> dict[str, int]:
        """Ignored samples by reason (for metrics)."""
        return {
            "nonfinite": self.ignored_nonfinite,
            "implausible": self.ignored_implausible,
            "out_of_order": self.ignored_out_of_order,
            "unknown": self.ignored_unknown,
        }

    # -- input ------------------------------------------------------------------
    def push(self, sample: Sample) -> Estimate | None:
        """Take one sample; returns an Estimate for each accepted vehicle_speed sample."""
        try:
            slot = _SLOT[sample.signal]
            t = sample.t_s
            x = sample.value
            if not (math.isfinite(t) and math.isfinite(x)):
                self.ignored_nonfinite += 1
                return None
        except (KeyError, TypeError, AttributeError):
            self.ignored_unknown += 1
            return None
        if t < self._t_latest:
            self.ignored_out_of_order += 1
            return None
        lo, hi = _LIMITS[slot]
        if not lo <= x <= hi or (slot == GEAR and x != int(x)):
            self.ignored_implausible += 1
            return None
        t = float(t)
        x = float(x)
        self._t_latest = t
        if slot == SPEED:
            est = self._on_speed(t, x)
            self._last = est
            return est
        self._val[slot] = x
        self._time[slot] = t
        if slot == GEAR:
            g = int(x)
            self._gear = g
            if 1 <= g <= 5:
                self._fwd_gear = g
            elif g == 7:
                self._t_gear7 = t
        return None

    def _mu(self, v: float, ratio: float) -> float:
        mode = self._mode
        if mode == _LOCKUP:
            return 1.0
        val = self._val
        engine = val[ENGINE]
        if mode == _TURBINE:
            turbine = val[TURBINE]
        elif mode == _SLIP:
            turbine = engine - val[SLIP]
        else:
            turbine = turbine_rpm_from_speed(v, ratio, self.vehicle)
        return torque_multiplication(speed_ratio(turbine, engine), self._conv)

    def _on_speed(self, t: float, v: float) -> Estimate:
        val = self._val
        times = self._time
        stale = self._stale
        # 1. every input the model uses must be present and fresh
        status = _VALID
        bad_signal: Signal | None = None
        for slot in self._checked:
            tr = times[slot]
            if tr == _NEG_INF:
                status, bad_signal = _INPUT_MISSING, _SIGNALS[slot]
                break
            if t - tr > stale[slot]:
                status, bad_signal = _INPUT_STALE, _SIGNALS[slot]
                break

        # 2. flat-road prediction, eq. (3) with (2) or (1); during a shift the ratio of
        #    the gear being left and eta(7)
        gear = self._gear
        brake = val[BRAKE]
        a: float | None = None
        if bad_signal is None:
            if 0 <= gear <= 5:
                ratio_gear, eta_gear = gear, gear
            elif gear == 7 and self._fwd_gear > 0:
                ratio_gear, eta_gear = self._fwd_gear, 7
            else:
                ratio_gear = -1
            if ratio_gear >= 0:
                ratio = self._ratios[ratio_gear]
                mu = self._mu(v, ratio)
                bp = brake if brake > 0.0 else 0.0
                drv = self._drv
                if drv is None:
                    a = flat_road_accel_mps2(
                        val[TORQUE], mu, ratio, bp, v, self._etas[eta_gear], self.vehicle,
                        self._coeffs,
                    )  # fmt: skip
                else:
                    vh = self.vehicle
                    ideal = driveline_force_n(
                        val[TORQUE], mu, ratio, vh.final_drive_ratio, vh.tyre_radius_m
                    )
                    a = driveline_flat_road_accel_mps2(
                        drv.wheel_force(ideal, v, ratio_gear), bp, v,
                        drv.extra_mass_kg(ratio_gear, True), self._etas[eta_gear], vh,
                        self._coeffs,
                    )  # fmt: skip

        # 3. integrate a_flat to a flat-road speed u and filter u and v identically
        window = self._window
        slopes = None
        if a is not None:
            dt = t - self._t_prev_speed
            if self._prev_ok and dt <= stale[SPEED]:
                self._u += 0.5 * (self._a_prev + a) * dt
            else:
                window.reset()
                self._seg_start = t
            window.push(t, v, self._u)
            self._a_prev = a
            self._prev_ok = True
            slopes = window.slopes()
        elif self._prev_ok:
            window.reset()
            self._prev_ok = False
        self._t_prev_speed = t

        # 4. gradient: g sin(theta) = a_flat - a_meas (both filtered)
        accel_meas = accel_flat = grade = 0.0
        violation = brake > self._brake_max
        have = False
        if slopes is not None:
            am, af = slopes
            if math.isfinite(am) and math.isfinite(af):
                have = True
                accel_meas, accel_flat = am, af
                x = (af - am) / GRAVITY_MPS2
                x = 1.0 if x > 1.0 else (-1.0 if x < -1.0 else x)
                grade = math.degrees(math.asin(x))
                if abs(am) > self._accel_max or abs(grade) > self._grade_max:
                    violation = True
            else:
                violation = True
        if violation:
            self._t_env = t

        # 5. the reason, first match wins
        if bad_signal is None:
            if v < self._gate:
                status = _BELOW_SPEED_GATE
            elif gear == 0 or gear == 6:
                status = _REVERSE_OR_NEUTRAL
            elif gear == 7 or t - self._t_gear7 < self._shift_hold:
                status = _SHIFT_IN_PROGRESS
            elif not have or t - self._seg_start < self._warmup:
                status = _WARMING_UP
            elif violation or t - self._t_env < self._env_hold:
                status = _OUTSIDE_ENVELOPE
        valid = status is _VALID
        # positional: a frozen dataclass's keyword init is measurably slower per sample
        return Estimate(
            t,
            grade if valid else 0.0,
            valid,
            status,
            v,
            accel_meas,
            accel_flat,
            0.0,
            0.0,
            bad_signal,
        )

    # -- output -----------------------------------------------------------------
    def current(self, t_s: float) -> Estimate:
        """The latest estimate as of t_s, invalid if any input has gone stale since."""
        last = self._last
        if last is None:
            return Estimate(
                t_s if math.isfinite(t_s) else 0.0,
                0.0,
                False,
                Status.INPUT_MISSING,
                stale_signal=Signal.VEHICLE_SPEED,
            )
        if not math.isfinite(t_s):
            t_s = last.t_s
        times = self._time
        for slot in (SPEED, *self._checked):
            tr = last.t_s if slot == SPEED else times[slot]
            if tr == _NEG_INF:
                status = Status.INPUT_MISSING
            elif t_s - tr > self._stale[slot]:
                status = Status.INPUT_STALE
            else:
                continue
            return Estimate(
                t_s,
                0.0,
                False,
                status,
                last.speed_mps,
                last.accel_measured_mps2,
                last.accel_flat_mps2,
                stale_signal=_SIGNALS[slot],
            )
        if t_s == last.t_s:
            return last
        return Estimate(
            t_s,
            last.grade_deg,
            last.valid,
            last.status,
            last.speed_mps,
            last.accel_measured_mps2,
            last.accel_flat_mps2,
            last.grade_std_deg,
            last.mass_kg,
            last.stale_signal,
        )


def make_estimator(vehicle: VehicleParams, settings: EstimatorSettings) -> StreamingEstimator:
    """The streaming estimator of settings.method (see gradientd.params.METHODS)."""
    try:
        spec = METHODS[settings.method]
    except KeyError:
        raise ValueError(f"unknown estimator method {settings.method!r}") from None
    return resolve(spec.factory)(vehicle, settings)


# ---------------------------------------------------------------------------------
# Batch twin: the same decisions, whole arrays at once.


@dataclass(frozen=True)
class BatchResult:
    """One row per accepted vehicle_speed sample, as StreamingEstimator.push would return."""

    t_s: np.ndarray
    grade_deg: np.ndarray
    valid: np.ndarray
    status: np.ndarray  # Status values (int)
    speed_mps: np.ndarray
    accel_measured_mps2: np.ndarray
    accel_flat_mps2: np.ndarray
    gear: np.ndarray  # held gear code at each row, -1 before the first
    ignored: dict[str, int] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.t_s)


def _samples_to_arrays(samples: Sequence[Sample]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    n = len(samples)
    t = np.empty(n)
    code = np.empty(n, dtype=np.int64)
    value = np.empty(n)
    get = _SLOT.get
    for i, s in enumerate(samples):
        c = get(getattr(s, "signal", None), -1)
        try:
            ti, vi = float(s.t_s), float(s.value)
        except (TypeError, ValueError, AttributeError):
            c, ti, vi = -1, math.nan, math.nan
        t[i], code[i], value[i] = ti, c, vi
    return t, code, value


def _last_index(mask: np.ndarray) -> np.ndarray:
    """For each position, the index of the latest True at or before it (-1 if none)."""
    return np.maximum.accumulate(np.where(mask, np.arange(len(mask)), -1))


def estimate_batch(
    samples: Sequence[Sample], vehicle: VehicleParams, settings: EstimatorSettings
) -> BatchResult:
    """Run the paper's method over a whole sequence of samples with numpy."""
    t, code, value = _samples_to_arrays(samples)
    return estimate_arrays(t, code, value, vehicle, settings)


def estimate_arrays(
    t_all: np.ndarray,
    code_all: np.ndarray,
    value_all: np.ndarray,
    vehicle: VehicleParams,
    settings: EstimatorSettings,
) -> BatchResult:
    """`estimate_batch` on arrays: time, signal slot (index into the estimator's signal
    tuple, -1 unknown) and value per sample, in arrival order."""
    with np.errstate(all="ignore"):
        return _estimate_arrays(t_all, code_all, value_all, vehicle, settings)


def _estimate_arrays(
    t_all: np.ndarray,
    code_all: np.ndarray,
    value_all: np.ndarray,
    vehicle: VehicleParams,
    settings: EstimatorSettings,
) -> BatchResult:
    # -- acceptance, exactly as push(): unknown, non-finite, out of order, implausible
    known = code_all >= 0
    cc = np.where(known, code_all, 0)
    finite = np.isfinite(t_all) & np.isfinite(value_all)
    lo = np.array([lim[0] for lim in _LIMITS])[cc]
    hi = np.array([lim[1] for lim in _LIMITS])[cc]
    plausible = (value_all >= lo) & (value_all <= hi)
    plausible &= (cc != GEAR) | (value_all == np.trunc(value_all))
    cand = known & finite & plausible
    run_max = np.maximum.accumulate(np.where(cand, t_all, -np.inf)) if len(t_all) else t_all
    prev_max = np.concatenate(([-np.inf], run_max[:-1])) if len(t_all) else t_all
    in_order = t_all >= prev_max
    accepted = cand & in_order
    ignored = {
        "nonfinite": int(np.sum(known & ~finite)),
        "implausible": int(np.sum(known & finite & in_order & ~plausible)),
        "out_of_order": int(np.sum(known & finite & ~in_order)),
        "unknown": int(np.sum(~known)),
    }
    ta = t_all[accepted]
    ca = code_all[accepted]
    va = value_all[accepted]
    rows = np.flatnonzero(ca == SPEED)
    tr = ta[rows]
    v = va[rows]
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
    for slot in (TORQUE, GEAR, BRAKE, ENGINE, TURBINE, SLIP):
        vals[slot], times[slot] = held(ca == slot)
    has_gear = times[GEAR] > -np.inf
    gear = np.where(has_gear, vals[GEAR], -1).astype(np.int64)
    fwd_val, fwd_t = held((ca == GEAR) & (va >= 1) & (va <= 5))
    fwd = np.where(fwd_t > -np.inf, fwd_val, 0).astype(np.int64)
    _, t7 = held((ca == GEAR) & (va == 7))

    # 1. inputs present and fresh (first bad one in reporting order wins)
    stale_limits = tuple(settings.staleness(s) for s in _SIGNALS)
    input_status = np.zeros(m, dtype=np.int64)
    for slot in reversed(_checked_slots(settings)):
        missing = times[slot] == -np.inf
        is_stale = ~missing & (tr - times[slot] > stale_limits[slot])
        input_status = np.where(missing, int(Status.INPUT_MISSING), input_status)
        input_status = np.where(is_stale, int(Status.INPUT_STALE), input_status)
    inputs_ok = input_status == 0

    # 2. flat-road prediction
    model = FlatRoadModel.build(vehicle, settings.model)
    ratios = np.array(model.ratios)
    etas = np.array(model.etas)
    forward = (gear >= 0) & (gear <= 5)
    shifting = (gear == 7) & (fwd > 0)
    model_ok = inputs_ok & (forward | shifting)
    ratio_gear = np.where(shifting, fwd, np.clip(gear, 0, 7))
    eta_gear = np.where(shifting, 7, np.clip(gear, 0, 7))
    ratio = ratios[ratio_gear]
    mode = _converter_mode(settings.mapped_signals)
    if mode == _LOCKUP:
        mu = np.ones(m)
    else:
        engine = vals[ENGINE]
        if mode == _TURBINE:
            turbine = vals[TURBINE]
        elif mode == _SLIP:
            turbine = engine - vals[SLIP]
        else:
            turbine = turbine_rpm_from_speed(v, ratio, vehicle)
        sr = np.where(engine >= 200.0, turbine / np.where(engine >= 200.0, engine, 1.0), 1.0)
        mu = torque_multiplication_array(sr, vehicle.converter)
    brake = vals[BRAKE]
    bp = np.where(brake > 0.0, brake, 0.0)
    if settings.model == "driveline":
        drv = DrivelineModel.build(vehicle)
        ideal = driveline_force_n(
            vals[TORQUE], mu, ratio, vehicle.final_drive_ratio, vehicle.tyre_radius_m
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
            vals[TORQUE], mu, ratio, bp, v, etas[eta_gear], vehicle, model.coeffs
        )

    # 3. segments of contiguous model rows; integrate a_flat to u
    row = np.arange(m)
    dt = np.diff(tr, prepend=-np.inf) if m else tr
    prev_ok = np.concatenate(([False], model_ok[:-1])) if m else model_ok
    continuing = model_ok & prev_ok & (dt <= stale_limits[SPEED])
    a_prev = np.concatenate(([0.0], a[:-1])) if m else a
    inc = np.where(continuing, 0.5 * (a_prev + a) * dt, 0.0)
    u = np.cumsum(inc)
    seg_first = _last_index(model_ok & ~continuing)
    seg_start_row = np.where(model_ok, seg_first, row)
    seg_start_t = np.where(model_ok & (seg_first >= 0), tr[np.maximum(seg_first, 0)], -np.inf)
    flt = settings.filter
    starts = window_starts(tr, seg_start_row, flt.window_s, flt.max_samples)
    am, af, ok = slope_window_batch(tr, v, u, starts)
    ok &= model_ok
    finite_slopes = np.isfinite(am) & np.isfinite(af)
    have = ok & finite_slopes
    am = np.where(have, am, 0.0)
    af = np.where(have, af, 0.0)

    # 4. gradient
    x = np.clip((af - am) / GRAVITY_MPS2, -1.0, 1.0)
    grade = np.degrees(np.arcsin(x))
    env = settings.envelope
    violation = (brake > env.max_brake_bar) | (ok & ~finite_slopes)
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
    shift = (gear == 7) | (tr - t7 < settings.shift_holdoff_s)
    status = np.where(shift, int(Status.SHIFT_IN_PROGRESS), status)
    status = np.where((gear == 0) | (gear == 6), int(Status.REVERSE_OR_NEUTRAL), status)
    status = np.where(v < settings.speed_gate_mps, int(Status.BELOW_SPEED_GATE), status)
    status = np.where(inputs_ok, status, input_status)
    valid = status == int(Status.VALID)
    return BatchResult(
        t_s=tr,
        grade_deg=np.where(valid, grade, 0.0),
        valid=valid,
        status=status,
        speed_mps=v,
        accel_measured_mps2=am,
        accel_flat_mps2=af,
        gear=gear,
        ignored=ignored,
    )
