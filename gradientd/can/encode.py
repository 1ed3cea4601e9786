"""A simulated drive through ANY config's mapping: the inverse of the decoder.

The simulator (gradientd.sim) writes its drives on gradientd's own DBC. To test a real
car's config (an opendbc DBC, its signal forms, its counters and checksums) on a drive
of known gradient, `encode_drive(drive, config)` re-expresses the drive in that car's
messages: each logical input (`Signal`) is read from the drive through gradientd's own
mapping (`SOURCE_MAPPING`, the very decoder path), then written into the DBC signals the
config maps it from, by inverting each form of `SignalSource`:

  unit / scale / offset     x = (value - offset) / scale
  subtract OTHER            x and OTHER >= 0 with x - OTHER the value (OTHER: what is below 0)
  scale_by REF              x = value / (scale * REF), REF held at a fixed value
  sign_signal               |value|, the sign signal set to a negative value when < 0
  several wheel signals     each wheel's own speed (Sample.values)
  valid_signal              a valid value, or an invalid one for a NaN input
  multiplexed               the multiplexer set to the signals' page
  gear codes                the DBC code of the gear (the first one the table maps to it);
                            a shift bit (shifting_signal) set while the drive shifts;
                            during a shift, in a table without `shifting`, the gear being
                            engaged (`shift_gear="next"`: a target-gear signal such as VW's
                            GE_Zielgang) or the gear being left ("last": an engaged-gear
                            signal); any other state the table cannot say keeps the last code
  brake switch              a pressed value while the brake pressure is above
                            BRAKE_SWITCH_BAR (when the drive has no switch of its own)

A target message is sent at the send times of the first input it carries (its own
message in the drive); the other inputs of the same message hold their latest value
(zero-order hold), as an ECU sends its latest reading. Counters and checksums are filled
by `write_config_log` with the scheme the config declares per message
(`gradientd.can.integrity.Protection`, the decoder's own computation); a message the
config declares unprotected still counts its counter, and its checksum is left 0.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Collection, Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from gradientd.can.forms import SignalSource
from gradientd.can.integrity import Protection, ProtectionSpec, SchemeError, detect_fields
from gradientd.can.mapping import SignalMap
from gradientd.samples import Gear, Signal

BRAKE_SWITCH_BAR = 1.0  # a brake switch reads "pressed" above this line pressure

# gradientd's own DBC, as the simulator writes it: which message and signal carries each
# input (the same forms a user config writes; parsed and checked like one).
SOURCE_MAPPING = """
can:
  dbc: gradientd:gradientd.dbc
  integrity:
    scheme: gradientd
    messages: {WHEEL_SPEEDS: unprotected, INCLINOMETER: unprotected, GNSS_POSITION: unprotected,
               GNSS_STATUS: unprotected}
signals:
  vehicle_speed:
    message: WHEEL_SPEEDS
    signal: [WheelSpeedFL, WheelSpeedFR, WheelSpeedRL, WheelSpeedRR]
    unit: km/h
  engine_torque: {message: ENGINE_DATA, signal: EngineTorque}
  engine_speed: {message: ENGINE_DATA, signal: EngineSpeed}
  turbine_speed: {message: TRANSMISSION_DATA, signal: TurbineSpeed}
  gear: {message: TRANSMISSION_DATA, signal: GearEngaged, gears: gradientd}
  gear_ratio: {message: CVT_DATA, signal: CvtRatio}
  brake_pressure: {message: BRAKE_DATA, signal: BrakePressure}
  brake_switch: {message: BRAKE_DATA, signal: BrakeSwitch}
  longitudinal_accel:
    message: ESC_DATA
    signal: LongitudinalAccel
    valid_signal: LongAccelValid
    valid_values: [1]
  inclinometer:
    message: INCLINOMETER
    signal: InclinationAngle
    valid_signal: InclinometerValid
    valid_values: [1]
  latitude: {message: GNSS_POSITION, signal: Latitude}
  longitude: {message: GNSS_POSITION, signal: Longitude}
  altitude: {message: GNSS_STATUS, signal: Altitude}
  gnss_fix: {message: GNSS_STATUS, signal: FixQuality}
"""


class EncodeError(ValueError):
    """The config maps an input in a way that cannot be encoded from this drive."""


@dataclass(frozen=True)
class _Series:
    """One logical input from the drive: times, values, and per-wheel values (or None)."""

    t_s: np.ndarray
    value: np.ndarray
    wheels: np.ndarray | None  # shape (n, k) for vehicle_speed from k wheels

    def at(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """Zero-order hold at `t_s` (each time at or after the first sample)."""
        i = np.searchsorted(self.t_s, t_s, side="right") - 1
        i = np.clip(i, 0, self.t_s.size - 1)
        return self.value[i], (self.wheels[i] if self.wheels is not None else None)


def source_map() -> SignalMap:
    """gradientd's own DBC mapping (SOURCE_MAPPING), parsed as a config is."""
    from gradientd.can.can_section import parse_can
    from gradientd.validate import parse_yaml

    root = parse_yaml(SOURCE_MAPPING, "<gradientd.can.encode.SOURCE_MAPPING>")
    _, smap = parse_can(root.section("can"), root.section("signals"), Path("."))
    return smap


def logical_series(drive: Any, smap: SignalMap | None = None) -> dict[Signal, _Series]:
    """Every logical input the drive carries, decoded through gradientd's own mapping."""
    smap = smap or source_map()
    by_signal: dict[Signal, tuple[list[float], list[float], list[tuple[float, ...]]]] = {}
    for s in smap.samples_from_drive(drive):
        t, v, w = by_signal.setdefault(s.signal, ([], [], []))
        t.append(s.t_s)
        v.append(s.value)
        w.append(s.values)
    out = {}
    for signal, (t, v, w) in by_signal.items():
        wheels = np.array(w, dtype=float) if w and all(len(x) == len(w[0]) > 0 for x in w) else None
        out[signal] = _Series(np.array(t), np.array(v, dtype=float), wheels)
    return out


def _not_in(values: Collection[float] | None, prefer: tuple[float, ...] = (0.0, 1.0)) -> float:
    """A value that is not in `values` (for "released", "positive", "valid" helpers)."""
    bad = set(values or ())
    for v in prefer + tuple(float(k) for k in range(2, 16)):
        if v not in bad:
            return v
    raise EncodeError(f"no free value outside {sorted(bad)}")


def _helper_values(src: SignalSource, n: int, invalid: np.ndarray) -> dict[str, np.ndarray]:
    """The qualifier and multiplexer columns of one input."""
    out: dict[str, np.ndarray] = {}
    if src.valid_signal is not None:
        if src.valid_values is not None:
            ok = min(src.valid_values)
            bad = _not_in(src.valid_values)
        else:
            ok = _not_in(src.invalid_values)
            bad = min(src.invalid_values or (1.0,))
        out[src.valid_signal] = np.where(invalid, bad, ok)
    if src.mux_signal is not None:
        out[src.mux_signal] = np.full(n, float(min(src.mux_ids)))
    return out


def _gear_column(src: SignalSource, gear: np.ndarray, shift_gear: str = "next") -> np.ndarray:
    """Gear codes -> the DBC codes of the config's table (held where it has none)."""
    assert src.gear_codes is not None
    inverse: dict[int, int] = {}
    for code, target in sorted(src.gear_codes.items()):
        inverse.setdefault(target, code)
    if not inverse:
        raise EncodeError(f"{src.message}: the gear table maps no code")
    shifting = int(Gear.SHIFTING)
    if shift_gear == "next" and shifting not in inverse:
        gear = gear.copy()
        upcoming = math.nan
        for i in range(gear.size - 1, -1, -1):  # each shift shows the gear it ends in
            if gear[i] == shifting:
                gear[i] = upcoming
            else:
                upcoming = gear[i]
    elif shift_gear not in ("next", "last"):
        raise ValueError("shift_gear must be 'next' or 'last'")
    out = np.empty(gear.size)
    last = float(inverse.get(int(Gear.NEUTRAL), next(iter(inverse.values()))))
    for i, g in enumerate(gear):
        dbc_code = inverse.get(int(g)) if math.isfinite(g) else None
        if dbc_code is not None:
            last = float(dbc_code)
        out[i] = last
    return out


def _columns(
    src: SignalSource,
    series: Mapping[Signal, _Series],
    t_s: np.ndarray,
    fixed: Mapping[str, float],
    shift_gear: str = "next",
    quantise: Callable[[str, str, np.ndarray], np.ndarray] | None = None,
) -> dict[str, np.ndarray]:
    """The DBC physical values that make the decoder give back this input at `t_s`."""
    signal = src.signal
    if signal not in series:
        if signal is Signal.BRAKE_SWITCH and Signal.BRAKE_PRESSURE in series:
            p, _ = series[Signal.BRAKE_PRESSURE].at(t_s)
            value, wheels = np.where(p > BRAKE_SWITCH_BAR, 1.0, 0.0), None
        else:
            raise EncodeError(f"the drive carries no {signal.value} (mapped from {src.message})")
    else:
        value, wheels = series[signal].at(t_s)
    invalid = ~np.isfinite(value)
    out = _helper_values(src, t_s.size, invalid)
    if src.gear_codes is not None:
        out[src.dbc_signals[0]] = _gear_column(src, value, shift_gear)
        if src.shift_signal is not None:  # the shift bit set while the drive shifts
            shifting = value == float(Gear.SHIFTING)
            off = _not_in(src.shift_values)
            out[src.shift_signal] = np.where(shifting, min(src.shift_values), off)
        return out
    if src.pressed_values is not None:
        on, off = min(src.pressed_values), _not_in(src.pressed_values)
        out[src.dbc_signals[0]] = np.where(value > 0.5, on, off)
        return out
    scale = src.scale
    if src.scale_by is not None:
        if src.scale_by not in fixed:
            raise EncodeError(
                f"{src.message}.{src.dbc_signals[0]} is scaled by {src.scale_by}: give its "
                f"value (fixed={{'{src.scale_by}': ...}})"
            )
        ref = float(fixed[src.scale_by])
        out[src.scale_by] = np.full(t_s.size, ref)
        scale *= ref
    x = np.where(invalid, 0.0, value)
    if src.sign_signal is not None:
        neg = min(src.negative_values)
        pos = _not_in(src.negative_values)
        out[src.sign_signal] = np.where(x < 0.0, neg, pos)
        x = np.abs(x)
    if src.per_wheel and wheels is not None and wheels.shape[1] == len(src.dbc_signals):
        for k, name in enumerate(src.dbc_signals):
            w = np.where(invalid, 0.0, np.abs(wheels[:, k]) if src.sign_signal else wheels[:, k])
            out[name] = (w - src.offset) / scale
    else:
        xs = (x - src.offset) / scale
        if src.subtract is not None:  # e.g. indicated - friction: both kept >= 0
            sub = np.maximum(0.0, -xs) + float(fixed.get(src.subtract, 0.0))
            if quantise is not None:  # as it will be sent, so that the difference holds
                sub = quantise(src.message, src.subtract, sub)
            out[src.subtract] = sub
            xs = xs + sub
        for name in src.dbc_signals:
            out[name] = xs
    return out


def encode_drive(
    drive: Any,
    signal_map: SignalMap,
    fixed: Mapping[str, float] | None = None,
    series: Mapping[Signal, _Series] | None = None,
    shift_gear: str = "next",
    db: Any = None,
) -> Any:
    """The drive's inputs as the messages of `signal_map` (DBC physical values).

    Returns a copy of the drive whose `messages` are the config's mapped messages
    (`MessageTrace`s by DBC name, ready for `write_config_log` / `write_drive_log`).
    `fixed`: values of helper signals the drive has no input for (e.g. the reference
    torque a `scale_by` multiplies by). `shift_gear`: what a gear signal without a
    shifting state shows during a shift ("next": the gear being engaged; "last": the one
    being left). `db`: the DBC, to quantise helper values another value depends on.
    """
    from gradientd.sim.drive import MessageTrace

    fixed = dict(fixed or {})
    series = series if series is not None else logical_series(drive)
    quantise = _quantiser(db) if db is not None else None
    messages: dict[str, MessageTrace] = {}
    for name, mm in signal_map.messages.items():
        first = mm.sources[0].signal
        clock = series.get(first)
        if clock is None and first is Signal.BRAKE_SWITCH:
            clock = series.get(Signal.BRAKE_PRESSURE)
        if clock is None:
            raise EncodeError(f"the drive carries no {first.value} (mapped from {name})")
        start = max(
            (float(series[s.signal].t_s[0]) for s in mm.sources if s.signal in series),
            default=-math.inf,
        )
        t = clock.t_s[clock.t_s >= start]
        t = t[np.concatenate(([True], np.diff(t) > 0))] if t.size else t  # one frame per time
        columns: dict[str, np.ndarray] = {k: np.full(t.size, float(v)) for k, v in fixed.items()}
        for src in mm.sources:
            for key, col in _columns(src, series, t, fixed, shift_gear, quantise).items():
                if key in columns and key not in fixed and not np.array_equal(columns[key], col):
                    raise EncodeError(f"{name}.{key} would carry two inputs")
                columns[key] = col
        messages[name] = MessageTrace(name, t, columns)
    return replace(drive, messages=messages)


def _quantiser(db: Any) -> Callable[[str, str, np.ndarray], np.ndarray]:
    """(message, signal, physical values) -> the values the DBC's scale can carry."""
    from gradientd.can.codec import Codec

    def quantise(message: str, signal: str, values: np.ndarray) -> np.ndarray:
        msg = db.get_message_by_name(message)
        codec = Codec(msg.get_signal_by_name(signal), msg.length)
        return np.array([codec.physical(codec.raw_clamped(float(v))) for v in values])

    return quantise


def protections(config: Any) -> dict[str, Protection | None]:
    """How each mapped message's counter and checksum are filled: the config's scheme; for a
    message it declares unprotected, its counter only (a real sender counts it anyway)."""
    db = config.can.db
    out: dict[str, Protection | None] = {}
    for name in config.signals.messages:
        message = db.get_message_by_name(name)
        spec = config.can.protections.get(name)
        if spec is None:
            try:
                counter, _ = detect_fields(message)
            except SchemeError:
                counter = ()
            spec = ProtectionSpec(None, counter) if counter else None
        out[name] = Protection(spec, message) if spec is not None else None
    return out


def write_config_log(
    drive: Any,
    config: Any,
    path: str | Path,
    *,
    fixed: Mapping[str, float] | None = None,
    shift_gear: str = "next",
    background: Any = None,
    channel: str = "can0",
) -> int:
    """Encode a simulated drive through `config` (its DBC, its mapping, its counters and
    checksums) into a `candump -L` log; returns the number of frames written."""
    from gradientd.can.logs import write_drive_log

    encoded = encode_drive(drive, config.signals, fixed, shift_gear=shift_gear, db=config.can.db)
    return write_drive_log(
        encoded,
        config.can.db,
        path,
        channel=channel,
        background=background,
        protections=protections(config),
    )
