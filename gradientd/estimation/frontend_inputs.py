"""What the front end holds and knows about its inputs, resolved once per config.

- `HELD_SIGNALS` / `SLOT`: the inputs the front end holds, in slot order (plain lists beat
  dicts in the hot path), and `limits`: each one's physical range (sample acceptance);
- `modes`: how the converter's or clutch's slip and a CVT's ratio are known from the
  mapped inputs (`Modes`);
- `brake_signal` and `checked_signals`: the inputs whose absence or staleness invalidates
  the estimate.
"""

from __future__ import annotations

from gradientd.model.params import (
    BRAKE_SIGNALS,
    CLUTCH_TRANSMISSIONS,
    REQUIRED_SIGNALS,
    EstimatorSettings,
    VehicleParams,
)
from gradientd.samples import POSITION_SIGNALS, Gear, Signal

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
    "Modes",
    "brake_signal",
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
    # GNSS altitude and fix: the fusion method's absolute reference for the
    # accelerometer's offset (issue #27); held like the others, never required
    Signal.ALTITUDE,
    Signal.GNSS_FIX,
)
SLOT = {s: i for i, s in enumerate(HELD_SIGNALS)}
(_SPEED, _TORQUE, _GEAR, _BRAKE, _ENGINE, _TURBINE, _SLIP, _INCL, _RATIO, _SWITCH,
 _LONG_ACCEL, _ALTITUDE, _GNSS_FIX) = range(len(HELD_SIGNALS))  # fmt: skip
# accepted and ignored (not counted as unknown): the fleet work's, not an estimator input
IGNORED_SIGNALS = POSITION_SIGNALS - set(HELD_SIGNALS)

# The held gear before the first gear sample (not a code any car sends).
NO_GEAR = -9
_SHIFTING = int(Gear.SHIFTING)
_REVERSE = int(Gear.REVERSE)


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
        (-1000.0, 20000.0),  # altitude m
        (0.0, 15.0),  # gnss_fix code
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
