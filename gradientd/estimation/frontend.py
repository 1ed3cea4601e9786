"""The shared front end of every estimation method, streaming: `Estimator` and `FrontRow`.

Every method of the family (gradientd.estimation.paper, .robust, and later ones) sees
the car through the same front end, so validity is decided once and identically:

1. sample acceptance: unknown, non-finite, out-of-order and physically impossible
   samples are counted by reason and ignored (never raised);
2. held values: each input keeps its latest accepted value and time; a non-finite value
   (NaN: the sender flags the input invalid) makes that input INPUT_INVALID until its
   next finite sample (a NaN speed gives an INPUT_INVALID estimate at once);
3. staleness: every input the model uses must be present, fresh and valid; the brake is
   brake_pressure, or on a car that has only a switch brake_switch: released = no brake
   force, pressed = BRAKE_NO_PRESSURE (the force is unknown: no prediction);
4. gear, ratio and converter resolution: which gear's ratio and eta apply (during a
   shift the gear being left), by transmission (vehicle.transmission):
   - automatic: the converter's torque multiplication mu from the speed ratio (turbine
     speed, slip, or turbine speed from the wheels; lock-up when the bus gives neither);
   - dct, amt, manual: no converter (mu = 1); the clutch slip is engine speed minus the
     gearbox input speed (turbine_speed / input_shaft_speed) where mapped, else minus
     wheel speed x ratio where engine speed is mapped, else lock-up once engaged; more than
     estimator.max_clutch_slip_rpm is CLUTCH_OPEN (no prediction: the clutch, not the
     engine, sets the torque);
   - cvt: the drive range is gear 1 with the ratio measured: the gear_ratio signal, else
     gearbox input speed over wheel speed, else engine speed over wheel speed (converter
     taken as locked); a ratio outside vehicle.cvt_ratio_range is IMPLAUSIBLE_INPUT
     (reason cvt_ratio); mu from the converter chart if the car has one;
5. the flat-road prediction a_flat of eq. (3) (models (1), (2) or the driveline model)
   and the measured acceleration, both through the same least-squares window
   (gradientd.estimation.filters) so that they carry the same lag;
6. the status decision (first match wins): input missing/stale, below the speed gate,
   reverse or neutral, shift in progress (a shifting code, or a forward-gear change
   without one, and the hold-off after either), implausible input, clutch open, warming
   up, outside the envelope; and the force-balance gradient
   g sin(theta) = a_flat - a_meas (the paper's direct inversion, Mangan & Wang 2007).

A method implements `Method`: `step(row) -> Estimate` takes the front end's `FrontRow`
(one per vehicle_speed sample) and makes the estimate; `reset()` forgets its state.
The row object is reused: a method reads it during `step` and keeps no reference.
Pure: no I/O, no clock.
"""

from __future__ import annotations

import math
from typing import Protocol

from gradientd.estimation.filters import SlopeWindow
from gradientd.estimation.plausibility import WheelCheck, check_row
from gradientd.model.driveline import DrivelineModel
from gradientd.model.params import (
    BRAKE_SIGNALS,
    CLUTCH_TRANSMISSIONS,
    GRAVITY_MPS2,
    REQUIRED_SIGNALS,
    EstimatorSettings,
    VehicleParams,
)
from gradientd.model.vehicle import (
    FlatRoadModel,
    driveline_flat_road_accel_mps2,
    driveline_force_n,
    flat_road_accel_mps2,
    speed_ratio,
    torque_multiplication,
    turbine_rpm_from_speed,
    wheel_rpm,
)
from gradientd.samples import POSITION_SIGNALS, Estimate, Gear, Sample, Signal, Status

__all__ = [
    "HELD_SIGNALS",
    "LOCKUP",
    "NO_GEAR",
    "SLIP",
    "TURBINE",
    "WHEEL",
    "Estimator",
    "FrontRow",
    "Method",
    "Modes",
    "checked_signals",
    "limits",
    "modes",
]

# The signals the front end holds, in slot order (plain lists beat dicts in the hot path).
HELD_SIGNALS = (
    Signal.VEHICLE_SPEED,
    Signal.ENGINE_TORQUE,
    Signal.GEAR,
    Signal.BRAKE_PRESSURE,
    Signal.ENGINE_SPEED,
    Signal.TURBINE_SPEED,
    Signal.TC_SLIP,
    Signal.INCLINOMETER,
    Signal.GEAR_RATIO,
    Signal.BRAKE_SWITCH,
    Signal.LONGITUDINAL_ACCEL,
)
SLOT = {s: i for i, s in enumerate(HELD_SIGNALS)}
(_SPEED, _TORQUE, _GEAR, _BRAKE, _ENGINE, _TURBINE, _SLIP, _INCL, _RATIO, _SWITCH,
 _LONG_ACCEL) = range(len(HELD_SIGNALS))  # fmt: skip
_INPUT_INVALID = Status.INPUT_INVALID
_BRAKE_NO_PRESSURE = Status.BRAKE_NO_PRESSURE
# accepted and ignored (not counted as unknown): the fleet work's, not an estimator input
IGNORED_SIGNALS = POSITION_SIGNALS

# The held gear before the first gear sample (not a code any car sends).
NO_GEAR = -9
_SHIFTING = int(Gear.SHIFTING)
_REVERSE = int(Gear.REVERSE)
_NEG_INF = -math.inf
_VALID = Status.VALID
_INPUT_MISSING = Status.INPUT_MISSING
_INPUT_STALE = Status.INPUT_STALE
_BELOW_SPEED_GATE = Status.BELOW_SPEED_GATE
_REVERSE_OR_NEUTRAL = Status.REVERSE_OR_NEUTRAL
_SHIFT_IN_PROGRESS = Status.SHIFT_IN_PROGRESS
_WARMING_UP = Status.WARMING_UP
_OUTSIDE_ENVELOPE = Status.OUTSIDE_ENVELOPE
_IMPLAUSIBLE_INPUT = Status.IMPLAUSIBLE_INPUT
_CLUTCH_OPEN = Status.CLUTCH_OPEN


def limits(vehicle: VehicleParams) -> tuple[tuple[float, float], ...]:
    """Plausible physical ranges by slot; anything outside is a decoding or sensor fault.

    The gear code must be one of this car's: SHIFTING, REVERSE, NEUTRAL or 1..N (a code
    above N would index a gear table's shifting/reverse slots).
    """
    return (
        (-150.0, 150.0),  # vehicle_speed m/s
        (-10000.0, 10000.0),  # engine_torque N*m
        (float(_SHIFTING), float(vehicle.forward_gears)),  # gear code
        (-50.0, 1000.0),  # brake_pressure bar (small negative offsets happen; clamped to 0)
        (0.0, 20000.0),  # engine_speed rpm
        (0.0, 20000.0),  # turbine_speed rpm
        (-20000.0, 20000.0),  # tc_slip rpm
        (-90.0, 90.0),  # inclinometer deg
        (0.0, 100.0),  # gear_ratio
        (0.0, 1.0),  # brake_switch
        (-50.0, 50.0),  # longitudinal_accel m/s^2
    )


# How the gearbox input speed is known against the engine's (converter or clutch slip).
LOCKUP, TURBINE, SLIP, WHEEL = range(4)  # LOCKUP: not at all (mu = 1, no slip check)
# How a CVT's ratio is known: not a CVT (the gear's table ratio), the ratio signal, input
# speed over wheel speed, engine speed over wheel speed.
RATIO_TABLE, RATIO_SIGNAL, RATIO_INPUT, RATIO_ENGINE = range(4)


class Modes:
    """What the mapped inputs let the front end know, resolved once per config.

    mu: how the converter's speed ratio is formed (LOCKUP = no converter or no speeds:
    mu = 1); clutch: how a clutch's slip is formed (LOCKUP = no check); ratio: a CVT's
    ratio source (RATIO_TABLE for geared transmissions).
    """

    __slots__ = ("clutch", "mu", "ratio")

    def __init__(self, mu: int, clutch: int, ratio: int) -> None:
        self.mu, self.clutch, self.ratio = mu, clutch, ratio


def _speed_mode(mapped: frozenset[Signal]) -> int:
    if Signal.ENGINE_SPEED not in mapped:
        return LOCKUP
    if Signal.TURBINE_SPEED in mapped:
        return TURBINE
    if Signal.TC_SLIP in mapped:
        return SLIP
    return WHEEL  # gearbox input speed from wheel speed through the ratio and final drive


def modes(vehicle: VehicleParams, mapped: frozenset[Signal]) -> Modes:
    """Resolve the converter, clutch and CVT-ratio modes from the car and the mapped inputs."""
    speed = _speed_mode(mapped)
    kind = vehicle.transmission
    if kind in CLUTCH_TRANSMISSIONS:
        return Modes(LOCKUP, speed, RATIO_TABLE)
    if kind == "cvt":
        if Signal.GEAR_RATIO in mapped:
            ratio = RATIO_SIGNAL
        elif Signal.TURBINE_SPEED in mapped:
            ratio = RATIO_INPUT
        elif Signal.ENGINE_SPEED in mapped:
            ratio = RATIO_ENGINE  # through a locked converter (or a closed clutch)
        else:
            ratio = RATIO_SIGNAL  # nothing to measure it with: the ratio signal is missing
        mu = speed if vehicle.converter is not None and ratio != RATIO_ENGINE else LOCKUP
        return Modes(mu, LOCKUP, ratio)
    return Modes(speed if vehicle.converter is not None else LOCKUP, LOCKUP, RATIO_TABLE)


def brake_signal(mapped: frozenset[Signal]) -> Signal:
    """brake_pressure if mapped, else brake_switch if mapped, else brake_pressure (missing)."""
    return next((s for s in BRAKE_SIGNALS if s in mapped), Signal.BRAKE_PRESSURE)


def checked_signals(vehicle: VehicleParams, settings: EstimatorSettings) -> tuple[Signal, ...]:
    """Inputs whose absence or staleness invalidates the estimate, in reporting order."""
    m = modes(vehicle, settings.mapped_signals)
    used = set(REQUIRED_SIGNALS)
    used.add(brake_signal(settings.mapped_signals))
    for mode in (m.mu, m.clutch):
        if mode != LOCKUP:
            used.add(Signal.ENGINE_SPEED)
        if mode == TURBINE:
            used.add(Signal.TURBINE_SPEED)
        if mode == SLIP:
            used.add(Signal.TC_SLIP)
    if m.ratio == RATIO_SIGNAL:
        used.add(Signal.GEAR_RATIO)
    elif m.ratio == RATIO_INPUT:
        used.add(Signal.TURBINE_SPEED)
    elif m.ratio == RATIO_ENGINE:
        used.add(Signal.ENGINE_SPEED)
    return tuple(s for s in HELD_SIGNALS if s in used and s is not Signal.VEHICLE_SPEED)


class FrontRow:
    """What the front end knows at one vehicle_speed sample (reused: read it in `step`).

    status is the front end's decision (VALID when every gate passes) and reason its
    detail (the failed check for IMPLAUSIBLE_INPUT); grade_deg the force-balance
    gradient asin((a_flat - a_meas) / g), meaningful when have_slopes. model_gear is the
    gear code whose ratio the prediction used (the gear being left during a shift; -1
    when there was no prediction); gear the held gear code (NO_GEAR before the first);
    ratio the gear ratio used (a CVT's measured one). mu and slip_rpm describe the
    converter or clutch (mu = 1 and slip 0 when not known); brake_bar is the held brake
    pressure (not clamped).
    """

    __slots__ = (
        "accel_flat_mps2",
        "accel_measured_mps2",
        "brake_bar",
        "gear",
        "grade_deg",
        "have_slopes",
        "model_gear",
        "mu",
        "ratio",
        "reason",
        "slip_rpm",
        "speed_mps",
        "stale_signal",
        "status",
        "t_s",
        "torque_nm",
    )

    def __init__(self) -> None:
        self.t_s = 0.0
        self.speed_mps = 0.0
        self.accel_measured_mps2 = 0.0
        self.accel_flat_mps2 = 0.0
        self.grade_deg = 0.0
        self.have_slopes = False
        self.status = Status.NOT_AVAILABLE
        self.stale_signal: Signal | None = None
        self.reason = ""
        self.gear = NO_GEAR
        self.model_gear = -1
        self.ratio = 0.0
        self.brake_bar = 0.0
        self.torque_nm = 0.0
        self.mu = 1.0
        self.slip_rpm = 0.0


class Method(Protocol):
    """An estimation method on top of the front end."""

    def bind(self, front: Estimator) -> None:
        """Called once by the Estimator it belongs to (e.g. to keep `mark_envelope`)."""
        ...

    def step(self, row: FrontRow) -> Estimate:
        """The estimate for one front-end row (called once per vehicle_speed sample)."""
        ...

    def reset(self) -> None:
        """Forget everything learned (the front end resets itself)."""
        ...


class Estimator:
    """The streaming estimator: the shared front end with one `Method` on top.

    push() takes samples in non-decreasing time order and returns an Estimate for each
    accepted vehicle_speed sample; current() is the latest one with staleness re-checked.
    """

    __slots__ = (
        "_a_prev",
        "_accel_max",
        "_brake_max",
        "_checked",
        "_clutch_max",
        "_coeffs",
        "_conv",
        "_cvt_hi",
        "_cvt_lo",
        "_drv",
        "_env_hold",
        "_etas",
        "_fd",
        "_fwd_gear",
        "_gate",
        "_gear",
        "_grade_max",
        "_invalid",
        "_last",
        "_limits",
        "_modes",
        "_n_fwd",
        "_plaus",
        "_plaus_checks",
        "_plaus_engine",
        "_plaus_on",
        "_prev_ok",
        "_ratios",
        "_row",
        "_seg_start",
        "_shift_hold",
        "_stale",
        "_step",
        "_switch_only",
        "_t_env",
        "_t_latest",
        "_t_prev_speed",
        "_t_shift",
        "_time",
        "_u",
        "_val",
        "_warmup",
        "_wheel_check",
        "_wheels_ok",
        "_window",
        "ignored_implausible",
        "ignored_invalid",
        "ignored_nonfinite",
        "ignored_out_of_order",
        "ignored_unknown",
        "implausible_counts",
        "method",
        "settings",
        "vehicle",
    )

    def __init__(self, vehicle: VehicleParams, settings: EstimatorSettings, method: Method) -> None:
        self.vehicle = vehicle
        self.settings = settings
        self.method = method
        self._step = method.step
        method.bind(self)  # the Method interface: the method may keep its front end
        model = FlatRoadModel.build(vehicle, settings.model)
        self._coeffs = model.coeffs
        self._ratios = model.ratios
        self._etas = model.etas
        self._n_fwd = vehicle.forward_gears
        self._fd = vehicle.final_drive_ratio
        # the driveline model (issue #6): None for the paper's models (1) and (2)
        self._drv = DrivelineModel.build(vehicle) if settings.model == "driveline" else None
        self._conv = vehicle.converter
        self._modes = modes(vehicle, settings.mapped_signals)
        lo_hi = vehicle.cvt_ratio_range or (0.0, 0.0)
        self._cvt_lo, self._cvt_hi = lo_hi
        self._clutch_max = settings.max_clutch_slip_rpm
        self._limits = limits(vehicle)
        self._checked = tuple(SLOT[s] for s in checked_signals(vehicle, settings))
        pl = settings.plausibility
        self._plaus = pl
        self._plaus_checks = pl.checks
        self._plaus_on = bool(pl.checks - {"wheel_speeds"})
        self._plaus_engine = vehicle.engine or pl.default_engine
        self._wheel_check = WheelCheck(pl) if "wheel_speeds" in pl.checks else None
        self.implausible_counts: dict[str, int] = {}
        # no brake pressure on the bus, only a switch
        self._switch_only = brake_signal(settings.mapped_signals) is Signal.BRAKE_SWITCH
        self._stale = tuple(settings.staleness(s) for s in HELD_SIGNALS)
        self._gate = settings.speed_gate_mps
        self._shift_hold = settings.shift_holdoff_s
        self._warmup = settings.warmup_s
        env = settings.envelope
        self._brake_max = env.max_brake_bar
        self._accel_max = env.max_abs_accel_mps2
        self._grade_max = env.max_abs_grade_deg
        self._env_hold = env.holdoff_s
        self._window = SlopeWindow(settings.filter.window_s, settings.filter.max_samples)
        self._row = FrontRow()
        self.ignored_nonfinite = 0
        self.ignored_invalid = 0
        self.ignored_implausible = 0
        self.ignored_out_of_order = 0
        self.ignored_unknown = 0
        self.reset()
        self.implausible_counts = {}

    def reset(self) -> None:
        """Forget all held inputs, filter and method state (the ignored counts are kept)."""
        self._val = [0.0] * len(HELD_SIGNALS)
        self._time = [_NEG_INF] * len(HELD_SIGNALS)
        self._invalid = [False] * len(HELD_SIGNALS)  # flagged invalid by the sender (NaN)
        self._wheels_ok = True
        if self._wheel_check is not None:
            self._wheel_check.reset()
        self._gear = NO_GEAR
        self._fwd_gear = 0
        self._t_shift = _NEG_INF
        self._t_env = _NEG_INF
        self._t_latest = _NEG_INF
        self._t_prev_speed = _NEG_INF
        self._prev_ok = False
        self._a_prev = 0.0
        self._u = 0.0
        self._seg_start = _NEG_INF
        self._last: Estimate | None = None
        self._window.reset()
        self.method.reset()

    @property
    def ignored_samples(self) -> int:
        """All samples ignored so far, whatever the reason."""
        return (
            self.ignored_nonfinite
            + self.ignored_invalid
            + self.ignored_implausible
            + self.ignored_out_of_order
            + self.ignored_unknown
        )

    def counts(self) -> dict[str, int]:
        """Samples not used as values, by reason (for metrics): nonfinite (time), invalid
        (a NaN value: the input is INPUT_INVALID until its next finite one), implausible
        (outside the physical range), out_of_order, unknown."""
        return {
            "nonfinite": self.ignored_nonfinite,
            "invalid": self.ignored_invalid,
            "implausible": self.ignored_implausible,
            "out_of_order": self.ignored_out_of_order,
            "unknown": self.ignored_unknown,
        }

    def value(self, signal: Signal) -> float:
        """The held value of an input (0.0 before its first accepted sample)."""
        return self._val[SLOT[signal]]

    def updated_s(self, signal: Signal) -> float:
        """Time of the latest accepted sample of an input (-inf before the first)."""
        return self._time[SLOT[signal]]

    def invalid(self, signal: Signal) -> bool:
        """The sender flags the input invalid now (its latest sample was NaN; value() is
        then the last valid one). For inputs a method uses beyond the checked ones."""
        return self._invalid[SLOT[signal]]

    # -- input ------------------------------------------------------------------
    def push(self, sample: Sample) -> Estimate | None:
        """Take one sample; returns an Estimate for each accepted vehicle_speed sample."""
        try:
            slot = SLOT[sample.signal]
            t = sample.t_s
            x = sample.value
            if not math.isfinite(x):
                if not math.isfinite(t):
                    self.ignored_nonfinite += 1
                    return None
                return self._on_invalid(slot, float(t))
            if not math.isfinite(t):
                self.ignored_nonfinite += 1
                return None
        except (KeyError, TypeError, AttributeError):
            if getattr(sample, "signal", None) in IGNORED_SIGNALS:
                return None
            self.ignored_unknown += 1
            return None
        if t < self._t_latest:
            self.ignored_out_of_order += 1
            return None
        lo, hi = self._limits[slot]
        if not lo <= x <= hi or (slot == _GEAR and x != int(x)):
            self.ignored_implausible += 1
            return None
        t = float(t)
        x = float(x)
        self._t_latest = t
        self._invalid[slot] = False
        if slot == _SPEED:
            if self._wheel_check is not None:
                wheels = sample.values
                if wheels:
                    x, self._wheels_ok = self._wheel_check.step(t, wheels, x)
                else:
                    self._wheels_ok = True
            est = self._step(self._on_speed(t, x))
            self._last = est
            return est
        self._val[slot] = x
        self._time[slot] = t
        if slot == _GEAR:
            g = int(x)
            if g >= 1:
                # A forward-gear change without a shifting code (many cars never send one)
                # starts the shift hold-off as a shifting code would.
                fwd = self._fwd_gear
                if fwd and g != fwd and self._gear != _SHIFTING:
                    self._t_shift = t
                self._fwd_gear = g
            elif g == _SHIFTING:
                self._t_shift = t
            self._gear = g
        return None

    def _plausible(self, v: float, ratio: float, md: Modes) -> str:
        """The cross-signal checks of gradientd.estimation.plausibility for this row."""
        val = self._val
        mapped_engine = md.mu != LOCKUP or md.clutch != LOCKUP or md.ratio == RATIO_ENGINE
        engine = val[_ENGINE] if mapped_engine else math.nan
        mode = md.mu if md.mu != LOCKUP else md.clutch
        if mode == TURBINE or md.ratio == RATIO_INPUT:
            turbine = val[_TURBINE]
        elif mode == SLIP:
            turbine = val[_ENGINE] - val[_SLIP]
        else:
            turbine = math.nan
        expected = (
            turbine_rpm_from_speed(v, ratio, self.vehicle) if md.ratio == RATIO_TABLE else math.nan
        )
        return check_row(
            self._plaus, self._plaus_engine, self._plaus_checks, expected, engine, turbine,
            val[_TORQUE], md.mu != LOCKUP,
        )  # fmt: skip

    def plausibility_counts(self) -> dict[str, int]:
        """IMPLAUSIBLE_INPUT estimates by reason (the check that failed), for metrics."""
        return dict(self.implausible_counts)

    def _on_invalid(self, slot: int, t: float) -> Estimate | None:
        """A NaN value at t: the sender flags the input invalid until its next finite one."""
        if t < self._t_latest:
            self.ignored_out_of_order += 1
            return None
        self._t_latest = t
        self.ignored_invalid += 1
        self._invalid[slot] = True
        if slot != _SPEED:
            self._time[slot] = t  # it arrived: invalid, not stale
            return None
        # no speed: no row for the filter (it restarts, with warm-up, on the next one)
        if self._prev_ok:
            self._window.reset()
            self._prev_ok = False
        self._t_prev_speed = t
        row = self._row
        row.t_s = t
        row.speed_mps = 0.0
        row.accel_measured_mps2 = row.accel_flat_mps2 = row.grade_deg = 0.0
        row.have_slopes = False
        row.status = _INPUT_INVALID
        row.stale_signal = Signal.VEHICLE_SPEED
        row.reason = ""
        row.gear = self._gear
        row.model_gear = -1
        row.ratio = 0.0
        row.brake_bar = self._val[_BRAKE]
        row.torque_nm = self._val[_TORQUE]
        row.mu = 1.0
        row.slip_rpm = 0.0
        est = self._step(row)
        self._last = est
        return est

    def _on_speed(self, t: float, v: float) -> FrontRow:
        val = self._val
        times = self._time
        stale = self._stale
        row = self._row
        # 1. every input the model uses must be present and fresh
        status = _VALID
        bad_signal: Signal | None = None
        invalid = self._invalid
        for slot in self._checked:
            tr = times[slot]
            if tr == _NEG_INF:
                status, bad_signal = _INPUT_MISSING, HELD_SIGNALS[slot]
                break
            if t - tr > stale[slot]:
                status, bad_signal = _INPUT_STALE, HELD_SIGNALS[slot]
                break
            if invalid[slot]:
                status, bad_signal = _INPUT_INVALID, HELD_SIGNALS[slot]
                break

        # 2. flat-road prediction, eq. (3) with (2) or (1); during a shift the ratio of
        #    the gear being left and the shifting eta
        gear = self._gear
        brake = val[_BRAKE]
        # only a brake switch: released = no brake force; pressed = force unknown
        pressed = self._switch_only and val[_SWITCH] >= 0.5
        a: float | None = None
        ratio_gear = -1
        ratio = 0.0
        mu = 1.0
        slip = 0.0
        reason = ""
        clutch_open = False
        if bad_signal is None:
            if not self._wheels_ok and v >= self._gate:
                reason = "wheel_speeds"
            if gear >= 0:
                ratio_gear = eta_gear = gear
            elif gear == _SHIFTING and self._fwd_gear > 0:
                ratio_gear, eta_gear = self._fwd_gear, _SHIFTING
            if ratio_gear >= 0:
                md = self._modes
                if md.ratio == RATIO_TABLE or ratio_gear == 0:
                    ratio = self._ratios[ratio_gear]
                else:
                    # a CVT: the ratio measured now (input / output speed of the gearbox)
                    if md.ratio == RATIO_SIGNAL:
                        ratio = val[_RATIO]
                    else:
                        out_rpm = wheel_rpm(v, self.vehicle) * self._fd
                        speed_in = val[_TURBINE] if md.ratio == RATIO_INPUT else val[_ENGINE]
                        ratio = speed_in / out_rpm if out_rpm > 0.0 else math.inf
                    if not self._cvt_lo <= ratio <= self._cvt_hi:
                        reason = "cvt_ratio"
                mode = md.mu
                if mode == LOCKUP:
                    mode = md.clutch
                if mode != LOCKUP:
                    engine = val[_ENGINE]
                    if mode == SLIP:
                        slip = val[_SLIP]
                        turbine = engine - slip
                    else:
                        turbine = (
                            val[_TURBINE]
                            if mode == TURBINE
                            else turbine_rpm_from_speed(v, ratio, self.vehicle)
                        )
                        slip = engine - turbine
                    if md.mu != LOCKUP:
                        # modes() gives a converter mode only to a car with a converter
                        assert self._conv is not None
                        mu = torque_multiplication(speed_ratio(turbine, engine), self._conv)
                    elif ratio_gear > 0 and abs(slip) > self._clutch_max:
                        clutch_open = True  # the clutch, not the engine, sets the torque
                if (
                    self._plaus_on
                    and not reason
                    and v >= self._gate
                    and ratio_gear > 0
                    and gear != _SHIFTING
                    and t - self._t_shift >= self._shift_hold
                ):
                    reason = self._plausible(v, ratio, md)
                if not reason and not clutch_open and not pressed:
                    bp = brake if brake > 0.0 else 0.0
                    drv = self._drv
                    if drv is None:
                        a = flat_road_accel_mps2(
                            val[_TORQUE], mu, ratio, bp, v, self._etas[eta_gear], self.vehicle,
                            self._coeffs,
                        )  # fmt: skip
                    else:
                        vh = self.vehicle
                        ideal = driveline_force_n(
                            val[_TORQUE], mu, ratio, vh.final_drive_ratio, vh.tyre_radius_m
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
            if self._prev_ok and dt <= stale[_SPEED]:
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
            elif gear == 0 or gear == _REVERSE:
                status = _REVERSE_OR_NEUTRAL
            elif gear == _SHIFTING or t - self._t_shift < self._shift_hold:
                status = _SHIFT_IN_PROGRESS
            elif pressed:
                status = _BRAKE_NO_PRESSURE
            elif reason:
                status = _IMPLAUSIBLE_INPUT
            elif clutch_open:
                status = _CLUTCH_OPEN
            elif not have or t - self._seg_start < self._warmup:
                status = _WARMING_UP
            elif violation or t - self._t_env < self._env_hold:
                status = _OUTSIDE_ENVELOPE
        if status is not _IMPLAUSIBLE_INPUT:
            reason = ""
        else:
            counts = self.implausible_counts
            counts[reason] = counts.get(reason, 0) + 1
        row.t_s = t
        row.speed_mps = v
        row.accel_measured_mps2 = accel_meas
        row.accel_flat_mps2 = accel_flat
        row.grade_deg = grade
        row.have_slopes = have
        row.status = status
        row.stale_signal = bad_signal
        row.reason = reason
        row.gear = gear
        row.model_gear = ratio_gear
        row.ratio = ratio
        row.brake_bar = brake
        row.torque_nm = val[_TORQUE]
        row.mu = mu
        row.slip_rpm = slip
        return row

    def mark_envelope(self, t_s: float) -> None:
        """A method's own envelope violation at t_s: the envelope hold-off runs from here."""
        self._t_env = t_s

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
        invalid = self._invalid
        for slot in (_SPEED, *self._checked):
            tr = last.t_s if slot == _SPEED else times[slot]
            if tr == _NEG_INF:
                status = Status.INPUT_MISSING
            elif t_s - tr > self._stale[slot]:
                status = Status.INPUT_STALE
            elif invalid[slot]:
                status = Status.INPUT_INVALID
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
                stale_signal=HELD_SIGNALS[slot],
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
            last.reason,
        )
