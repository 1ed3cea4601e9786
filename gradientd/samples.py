"""Timestamped samples going into the estimator and estimates coming out.

These are the only types shared by the codec, the estimator, the daemon and the
replay tool: data moves one way, bus -> codec -> Sample -> estimator -> Estimate
-> encoder -> bus.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass


class Signal(enum.StrEnum):
    """Logical estimator inputs, in the estimator's units (named in the value)."""

    VEHICLE_SPEED = "vehicle_speed"  # m/s, longitudinal, from wheel speeds or a speed signal
    ENGINE_TORQUE = "engine_torque"  # N*m, ECU estimate at the crankshaft
    ENGINE_SPEED = "engine_speed"  # rpm
    # rpm, gearbox input speed: converter turbine (automatic), clutch/input shaft (DCT, AMT,
    # manual), primary pulley (CVT); config key turbine_speed or input_shaft_speed
    TURBINE_SPEED = "turbine_speed"
    TC_SLIP = "tc_slip"  # rpm, engine speed minus turbine speed
    GEAR = "gear"  # gear code, see Gear
    BRAKE_PRESSURE = "brake_pressure"  # bar, brake line pressure
    INCLINOMETER = "inclinometer"  # deg, raw inclinometer (benchmark only)
    GEAR_RATIO = "gear_ratio"  # transmission input / output speed (a CVT's ratio signal)
    BRAKE_SWITCH = "brake_switch"  # 1 pressed, 0 released (cars without brake pressure)
    # m/s^2, ESC accelerometer: specific force, forward positive (issue #13)
    LONGITUDINAL_ACCEL = "longitudinal_accel"
    LATITUDE = "latitude"  # deg (issue #16; not an estimator input)
    LONGITUDE = "longitude"  # deg
    ALTITUDE = "altitude"  # m
    GNSS_FIX = "gnss_fix"  # fix quality code, 0 = no fix


# Taken by the estimator without being counted as unknown, and ignored (replay and batch
# tools hold them for the fleet work of issue #16).
POSITION_SIGNALS = frozenset({Signal.LATITUDE, Signal.LONGITUDE, Signal.ALTITUDE, Signal.GNSS_FIX})

# Forward gears are the plain codes 1..MAX_FORWARD_GEARS (a CVT's drive range is gear 1).
MAX_FORWARD_GEARS = 16


class Gear(enum.IntEnum):
    """The gear codes that are not forward gears (forward gears are plain ints 1..16).

    Negative on purpose: tables by gear code are laid out [neutral, g1 .. gN, shifting,
    reverse] (gradientd.model.vehicle.gear_table), so that table[-1] is reverse and table[-2]
    shifting for Python and numpy alike. The paper's codes (1-5, 6 reverse, 7 shifting)
    are the config preset ``gears: paper`` (gradientd.can.forms).
    """

    SHIFTING = -2  # shift in progress (the estimator remembers the gear being left)
    REVERSE = -1
    NEUTRAL = 0  # neutral or park


# Estimate.source by name, as GradientSource's VAL_ table in dbc/gradientd.dbc names it
SOURCE_NAMES = {0: "FORCE_BALANCE", 1: "FUSED", 2: "KINEMATIC"}


class Status(enum.IntEnum):
    """Validity of an estimate; values match GradientStatus in dbc/gradientd.dbc (4 bits).

    VALID             every gate passed: the gradient may be used
    BELOW_SPEED_GATE  slower than estimator.speed_gate_mps (the paper ignores < 8 m/s)
    SHIFT_IN_PROGRESS shifting code, a forward gear change, and the hold-off after either
    REVERSE_OR_NEUTRAL reverse, neutral or park
    INPUT_STALE       an input the model uses stopped arriving (stale_signal names it)
    INPUT_MISSING     an input the model uses never arrived (stale_signal names it)
    WARMING_UP        the lag-matched filter has not got a full history since a (re)start
    OUTSIDE_ENVELOPE  hard braking or acceleration, or an implausible result
    BUS_FAULT         the CAN controller is bus-off (set by the daemon)
    BRAKE_NO_PRESSURE the brake is pressed and the car gives only a brake switch
    IMPLAUSIBLE_INPUT inputs contradict each other; Estimate.reason names the check
    CLUTCH_OPEN       the driveline is not carrying the engine torque (clutch open/slipping)
    INPUT_INVALID     the sender flags an input invalid (qualifier, NaN; stale_signal), or
                      the codec withdrew it: its message's counter broke as a second
                      sender's does (gradientd.can.codec)
    NOT_AVAILABLE     no estimate at all (nothing received yet, or an encoder fallback)
    13, 14 are reserved for the fusion method (issue #13).
    """

    VALID = 0
    BELOW_SPEED_GATE = 1
    SHIFT_IN_PROGRESS = 2
    REVERSE_OR_NEUTRAL = 3
    INPUT_STALE = 4
    INPUT_MISSING = 5
    WARMING_UP = 6
    OUTSIDE_ENVELOPE = 7
    BUS_FAULT = 8
    BRAKE_NO_PRESSURE = 9
    IMPLAUSIBLE_INPUT = 10
    CLUTCH_OPEN = 11
    INPUT_INVALID = 12
    NOT_AVAILABLE = 15


@dataclass(frozen=True, slots=True)
class Sample:
    """One new value of one logical signal, stamped with its receive time in seconds.

    A non-finite value (NaN) means "the sender says this input is invalid now": the
    estimator marks the input invalid until its next finite sample. `values` carries the
    single wheels' speeds (m/s) when vehicle_speed comes from several wheel signals
    (value = their plain mean).
    """

    t_s: float
    signal: Signal
    value: float
    values: tuple[float, ...] = ()


@dataclass(frozen=True, slots=True)
class Estimate:
    """The estimator's output at time t_s; grade_deg is 0.0 unless valid."""

    t_s: float
    grade_deg: float
    valid: bool
    status: Status
    speed_mps: float = 0.0
    accel_measured_mps2: float = 0.0
    accel_flat_mps2: float = 0.0
    grade_std_deg: float = 0.0  # one-sigma uncertainty, 0 when the method gives none
    mass_kg: float = 0.0  # estimated mass, 0 when the method does not estimate it
    # the input that made it INPUT_STALE / INPUT_MISSING / INPUT_INVALID
    stale_signal: Signal | None = None
    # snake_case detail of why it is not VALID (the plausibility check for
    # IMPLAUSIBLE_INPUT, e.g. wheel_speeds, gear_ratio, torque_envelope); "" otherwise
    reason: str = ""
    # where a valid gradient came from (GradientSource in dbc/gradientd.dbc, issue #13):
    # 0 the sensorless force balance, 1 fused with the ESC accelerometer, 2 the
    # accelerometer and the wheel speeds only (gradientd.estimation.fusion)
    source: int = 0
    # the part of grade_deg carried forward over the estimator's lag along the gradient's
    # trend (method fusion; 0 otherwise): grade_deg - lead_deg is the lag-matched
    # estimate, the road where the car was the filter's lag ago (what a map places there)
    lead_deg: float = 0.0
    # the input a failed check no longer trusts (issue #25; gradientd.estimation.suspects),
    # also on a VALID row a view without it still gives; None: every input is trusted
    suspect: Signal | None = None
