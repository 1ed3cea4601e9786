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

Its parts: gradientd.estimation.frontend_inputs (the held inputs, their ranges and
modes), frontend_row (`FrontRow` and the flat-road prediction), frontend_status (the
status decision and `current`); this module holds the values and runs the row.
"""

from __future__ import annotations

import math
from typing import Protocol

from gradientd.estimation.converter import ConverterMap
from gradientd.estimation.filters import RangeWindow, SlopeWindow
from gradientd.estimation.frontend_inputs import (
    _BRAKE,
    _ENGINE,
    _GEAR,
    _SHIFTING,
    _SPEED,
    _SWITCH,
    _TORQUE,
    HELD_SIGNALS,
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
    WHEEL,
    Modes,
    brake_signal,
    checked_signals,
    limits,
    modes,
)
from gradientd.estimation.frontend_row import FlatRoadPrediction, FrontRow
from gradientd.estimation.frontend_status import StatusGates, current_estimate, input_status
from gradientd.estimation.plausibility import WheelCheck, max_torque_nm
from gradientd.estimation.suspects import SUSPECT_BY_REASON
from gradientd.model.params import GRAVITY_MPS2, EstimatorSettings, VehicleParams
from gradientd.samples import Estimate, Sample, Signal, Status

__all__ = [
    "HELD_SIGNALS",
    "IGNORED_SIGNALS",
    "LOCKUP",
    "NO_GEAR",
    "RATIO_ENGINE",
    "RATIO_INPUT",
    "RATIO_SIGNAL",
    "RATIO_TABLE",
    "SLIP",
    "SLOT",
    "TURBINE",
    "WHEEL",
    "Estimator",
    "FrontRow",
    "Method",
    "Modes",
    "brake_signal",
    "checked_signals",
    "limits",
    "modes",
]

_NEG_INF = -math.inf
_VALID = Status.VALID
_INPUT_INVALID = Status.INPUT_INVALID
_IMPLAUSIBLE_INPUT = Status.IMPLAUSIBLE_INPUT
_SUSPECT = SUSPECT_BY_REASON.get
_BRAKE_SIGNAL = Signal.BRAKE_PRESSURE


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
        "_conv_map",
        "_engine_env",
        "_engine_mapped",
        "_fwd_gear",
        "_gates",
        "_gear",
        "_grade_max",
        "_invalid",
        "_jerk",
        "_jerk_max",
        "_last",
        "_limits",
        "_load_max",
        "_pred",
        "_prev_ok",
        "_row",
        "_seg_start",
        "_shift_hold",
        "_slip",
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
        self._pred = FlatRoadPrediction(vehicle, settings)
        self._slip = vehicle.tyre_slip_per_mps2
        self._engine_env = vehicle.engine
        self._load_max = settings.envelope.max_torque_share if vehicle.engine else 0.0
        self._engine_mapped = Signal.ENGINE_SPEED in settings.mapped_signals
        self._shift_hold = settings.shift_holdoff_s
        self._jerk = RangeWindow(settings.filter.window_s)
        self._jerk_max = settings.envelope.max_accel_change_mps2
        conv_known = modes(vehicle, settings.mapped_signals).mu != LOCKUP
        self._conv_map = (
            ConverterMap(vehicle.converter.coupling_speed_ratio)
            if conv_known and vehicle.converter is not None and settings.envelope.converter_states
            else None
        )
        self._gates = StatusGates(settings)
        self._limits = limits(vehicle)
        self._checked = tuple(SLOT[s] for s in checked_signals(vehicle, settings))
        pl = settings.plausibility
        self._wheel_check = WheelCheck(pl) if "wheel_speeds" in pl.checks else None
        self.implausible_counts: dict[str, int] = {}
        # no brake pressure on the bus, only a switch
        self._switch_only = brake_signal(settings.mapped_signals) is Signal.BRAKE_SWITCH
        self._stale = tuple(settings.staleness(s) for s in HELD_SIGNALS)
        env = settings.envelope
        self._brake_max = env.max_brake_bar
        self._accel_max = env.max_abs_accel_mps2
        self._grade_max = env.max_abs_grade_deg
        self._window = SlopeWindow(settings.filter.window_s, settings.filter.max_samples)
        self._row = FrontRow()
        self.ignored_nonfinite = 0
        self.ignored_invalid = 0
        self.ignored_implausible = 0
        self.ignored_out_of_order = 0
        self.ignored_unknown = 0
        self.reset()
        self.implausible_counts = {}

    def set_method(self, method: Method) -> None:
        """Carry on with another method from the next row (gradientd.estimation.prior_check:
        the one that won the check of a restored state); nothing else is reset."""
        self.method = method
        self._step = method.step
        method.bind(self)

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
        self._jerk.reset()
        if self._conv_map is not None:
            self._conv_map.reset()
        self._pred.reset()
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
        stale = self._stale
        row = self._row
        # 1. every input the model uses must be present and fresh
        status, bad_signal = input_status(t, self._checked, self._time, stale, self._invalid)

        # 2. flat-road prediction (gradientd.estimation.frontend_row)
        gear = self._gear
        brake = val[_BRAKE]
        # only a brake switch: released = no brake force; pressed = force unknown
        pressed = self._switch_only and val[_SWITCH] >= 0.5
        if bad_signal is None:
            a, ratio_gear, ratio, mu, slip, reason, clutch_open, traction, sr = self._pred.predict(
                t, v, val, gear, self._fwd_gear, self._t_shift, self._wheels_ok, pressed
            )
        else:
            a, ratio_gear, ratio, mu, slip, reason, clutch_open = None, -1, 0.0, 1.0, 0.0, "", False
            traction = sr = 0.0

        # 3. integrate a_flat to a flat-road speed u and filter u and v identically
        window = self._window
        slopes = None
        jerk = False
        if a is not None:
            # the wheels turn faster than the car by the tyres' slip under traction: the
            # car's speed is what the window differentiates (vehicle.tyre_slip_per_mps2)
            v_car = v * (1.0 - self._slip * traction)
            dt = t - self._t_prev_speed
            if self._prev_ok and dt <= stale[_SPEED]:
                self._u += 0.5 * (self._a_prev + a) * dt
            else:
                window.reset()
                self._jerk.reset()
                self._seg_start = t
            window.push(t, v_car, self._u)
            if self._jerk_max > 0.0:
                jerk = self._jerk.push(t, a) > self._jerk_max
            self._a_prev = a
            self._prev_ok = True
            slopes = window.slopes()
        elif self._prev_ok:
            window.reset()
            self._prev_ok = False
        self._t_prev_speed = t

        # 4. gradient: g sin(theta) = a_flat - a_meas (both filtered)
        accel_meas = accel_flat = grade = 0.0
        violation = brake > self._brake_max or jerk
        conv = self._conv_map
        if conv is not None and a is not None and ratio_gear > 0 and sr == sr:
            # the converter in a state its learned capacity does not know (gradientd.
            # estimation.converter): an unseen speed ratio, a flare, the lock-up slipping
            steady = gear >= 1 and t - self._t_shift >= self._shift_hold and brake <= 0.5
            if not conv.step(t, sr, val[_ENGINE], val[_TORQUE], steady):
                violation = True
        env = self._engine_env
        if self._load_max > 0.0 and a is not None and env is not None:
            # full load (a kickdown): outside what the model was calibrated and verified on
            e_rpm = val[_ENGINE] if self._engine_mapped else 0.0
            if val[_TORQUE] > self._load_max * max_torque_nm(env, e_rpm):
                violation = True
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
            status = self._gates.decide(
                t, v, gear, self._t_shift, pressed, reason, clutch_open, have,
                self._seg_start, violation, self._t_env,
            )  # fmt: skip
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
        row.suspect = (
            _SUSPECT(reason) if reason else (_BRAKE_SIGNAL if self._pred.brake_latched else None)
        )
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
        return current_estimate(
            self._last, t_s, self._checked, self._time, self._stale, self._invalid
        )
