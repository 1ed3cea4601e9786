"""Signal forms: how one DBC message's signals become one estimator input.

`SignalSource` is one logical input (`gradientd.samples.Signal`) read from one DBC
message: the unit conversion, the gear code table, the brake switch's pressed values and
the real cars' forms (a qualifier, a sign signal, a second signal subtracted or multiplied
by, a multiplexer page, several wheel signals). The unit tables and gear presets here are
what the `signals:` section (gradientd.can.signals_section) converts with.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

from gradientd.samples import Gear, Sample, Signal

# DBC unit spellings -> factor to the estimator's unit for that signal (value * factor).
_SPEED_UNITS = {"m/s": 1.0, "mps": 1.0, "km/h": 1 / 3.6, "kph": 1 / 3.6, "kmh": 1 / 3.6,
                "km/hr": 1 / 3.6, "mph": 0.44704}  # fmt: skip
_TORQUE_UNITS = {"nm": 1.0, "n.m": 1.0, "n*m": 1.0, "n m": 1.0, "n-m": 1.0,
                 "lbft": 1.3558179483314004, "lb-ft": 1.3558179483314004,
                 "lb.ft": 1.3558179483314004, "ft-lb": 1.3558179483314004}  # fmt: skip
_ROTATION_UNITS = {"rpm": 1.0, "1/min": 1.0, "min-1": 1.0, "u/min": 1.0, "rev/min": 1.0,
                   "rad/s": 60.0 / (2.0 * math.pi)}  # fmt: skip
_PRESSURE_UNITS = {"bar": 1.0, "mbar": 1e-3, "kpa": 1e-2, "mpa": 10.0, "pa": 1e-5,
                   "hpa": 1e-3, "psi": 0.0689475729}  # fmt: skip
_ANGLE_UNITS = {"deg": 1.0, "degree": 1.0, "degrees": 1.0, "°": 1.0,
                "rad": 180.0 / math.pi}  # fmt: skip

_DIMENSIONLESS = {"": 1.0, "-": 1.0, "1": 1.0, "ratio": 1.0}
_ACCEL_UNITS = {"m/s^2": 1.0, "m/s2": 1.0, "m/s²": 1.0, "mps2": 1.0, "m/s/s": 1.0,
                "g": 9.80665}  # fmt: skip
_LENGTH_UNITS = {"m": 1.0, "km": 1000.0, "ft": 0.3048}

UNITS: dict[Signal, dict[str, float]] = {
    Signal.VEHICLE_SPEED: _SPEED_UNITS,
    Signal.ENGINE_TORQUE: _TORQUE_UNITS,
    Signal.ENGINE_SPEED: _ROTATION_UNITS,
    Signal.TURBINE_SPEED: _ROTATION_UNITS,
    Signal.TC_SLIP: _ROTATION_UNITS,
    Signal.BRAKE_PRESSURE: _PRESSURE_UNITS,
    Signal.INCLINOMETER: _ANGLE_UNITS,
    Signal.GEAR_RATIO: _DIMENSIONLESS,
    Signal.BRAKE_SWITCH: _DIMENSIONLESS,  # 1 pressed, 0 released
    Signal.LONGITUDINAL_ACCEL: _ACCEL_UNITS,
    Signal.LATITUDE: _ANGLE_UNITS,
    Signal.LONGITUDE: _ANGLE_UNITS,
    Signal.ALTITUDE: _LENGTH_UNITS,
    Signal.GNSS_FIX: _DIMENSIONLESS,
}

# other config keys of an input: the gearbox input speed of a DCT/AMT/manual is its input
# shaft's, of an automatic the converter turbine's (one input, Signal.TURBINE_SPEED)
SIGNAL_ALIASES = {"input_shaft_speed": Signal.TURBINE_SPEED}

# gears: targets by name (forward gears are the numbers 1..16)
_GEAR_NAMES = {
    "neutral": int(Gear.NEUTRAL),
    "park": int(Gear.NEUTRAL),
    "reverse": int(Gear.REVERSE),
    "shifting": int(Gear.SHIFTING),
    "shift": int(Gear.SHIFTING),
    "drive": 1,  # a CVT's drive range
}
# gears: presets, DBC code -> gear code. `paper`: Mangan & Wang's positions (1-5 forward,
# 6 reverse, 7 shift in progress, 0 neutral/park), as GearPosition of gradientd's DBC.
# `gradientd`: GearEngaged of gradientd's DBC (0 neutral/park, 1-10 forward, 13 reverse,
# 14 shift in progress, 15 invalid: no sample).
GEAR_PRESETS: dict[str, dict[int, int]] = {
    "paper": {0: 0, 1: 1, 2: 2, 3: 3, 4: 4, 5: 5, 6: int(Gear.REVERSE), 7: int(Gear.SHIFTING)},
    "gradientd": {
        0: 0,
        **{g: g for g in range(1, 11)},
        13: int(Gear.REVERSE),
        14: int(Gear.SHIFTING),
    },
}
# value-table names that say what a code is; mapping one to a forward gear number is the
# paper-code habit (REVERSE: 6) and is refused
_NOT_FORWARD_NAMES = ("REV", "SHIFT", "NEUTRAL", "PARK")


@dataclass(frozen=True, slots=True)
class SignalSource:
    """One logical input fed by one DBC message.

    value = (mean(dbc_signals) [- subtract]) * scale [* scale_by] + offset, negated when
    `sign_signal` is one of `negative_values`; NaN (the sender says: invalid) when
    `valid_signal` is not one of `valid_values` (or is one of `invalid_values`); no sample
    at all when the message's multiplexer (`mux_signal`, raw) does not select the page the
    signals are on.
    For the gear, `gear_codes` maps the DBC signal's (integer) value to a gear code; codes
    not in the table give no sample (e.g. an INVALID code), so the gear goes stale
    instead; while `shift_signal` is one of `shift_values` the gear is SHIFTING.
    `per_wheel`: vehicle_speed from several wheel signals carries each wheel's speed in
    Sample.values.
    """

    signal: Signal
    message: str
    dbc_signals: tuple[str, ...]
    scale: float = 1.0
    offset: float = 0.0
    gear_codes: Mapping[int, int] | None = None
    pressed_values: frozenset[float] | None = None  # brake_switch: DBC values meaning pressed
    scale_by: str | None = None  # another signal of the message the value is multiplied by
    subtract: str | None = None  # another signal of the message taken off before scaling
    # (e.g. Hyundai's friction torque TQFR from the indicated torque TQI_ACOR, both in %)
    sign_signal: str | None = None
    negative_values: frozenset[float] = frozenset({1.0})
    valid_signal: str | None = None
    valid_values: frozenset[float] | None = None
    invalid_values: frozenset[float] | None = None
    mux_signal: str | None = None
    mux_ids: frozenset[int] = frozenset()
    per_wheel: bool = False
    # the gear: a separate shift-in-progress signal of the message; while it is one of
    # `shift_values` the gear is SHIFTING whatever the gear code says (VW's GE_Schaltablauf)
    shift_signal: str | None = None
    shift_values: frozenset[float] = frozenset({1.0})

    @property
    def needed(self) -> tuple[str, ...]:
        """Every DBC signal this input reads: values first, then the helpers."""
        helpers = (
            self.scale_by,
            self.subtract,
            self.sign_signal,
            self.valid_signal,
            self.mux_signal,
            self.shift_signal,
        )
        return tuple(dict.fromkeys(self.dbc_signals + tuple(n for n in helpers if n)))

    def is_valid(self, v: float) -> bool:
        if self.valid_values is not None:
            return v in self.valid_values
        return self.invalid_values is None or v not in self.invalid_values

    def sample(
        self, t_s: float, phys: Mapping[str, float], raw_mux: int | None = None
    ) -> Sample | None:
        """The Sample from the DBC physical values by name (None: no sample from this frame).

        `raw_mux`: the multiplexer's raw value (None: take it from `phys`)."""
        if self.mux_signal is not None:
            mux = round(phys[self.mux_signal]) if raw_mux is None else raw_mux
            if mux not in self.mux_ids:
                return None
        vals = [phys[n] for n in self.dbc_signals]
        x = vals[0] if len(vals) == 1 else sum(vals) / len(vals)
        if (self.valid_signal is not None and not self.is_valid(phys[self.valid_signal])) or (
            not math.isfinite(x)
        ):
            return Sample(t_s, self.signal, math.nan)
        if self.gear_codes is not None:
            if self.shift_signal is not None and phys[self.shift_signal] in self.shift_values:
                return Sample(t_s, self.signal, float(Gear.SHIFTING))
            gear = self.gear_codes.get(round(x))
            return None if gear is None else Sample(t_s, self.signal, float(gear))
        if self.pressed_values is not None:
            return Sample(t_s, self.signal, 1.0 if x in self.pressed_values else 0.0)
        if self.subtract is not None:
            x -= phys[self.subtract]
        scale = self.scale * phys[self.scale_by] if self.scale_by is not None else self.scale
        value = x * scale + self.offset
        if self.sign_signal is not None and phys[self.sign_signal] in self.negative_values:
            value = -value
        values = tuple(v * scale + self.offset for v in vals) if self.per_wheel else ()
        return Sample(t_s, self.signal, value, values)
