"""The `signals:` section: one entry per input, checked against the DBC message it names.

`parse_source` reads one `signals.<input>` entry (message, signal(s), unit or scale, gear
codes, the forms of gradientd.can.forms) into a `SignalSource`; names that are not in the
DBC are refused with close matches. `staleness` gives the input's timeout from the
message's cycle time (GenMsgCycleTime) unless the entry sets `timeout_s`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

from gradientd.can.dbc import DbcFile
from gradientd.can.forms import _GEAR_NAMES, _NOT_FORWARD_NAMES, GEAR_PRESETS, UNITS, SignalSource
from gradientd.samples import MAX_FORWARD_GEARS, Gear, Signal
from gradientd.validate import ConfigError, Section
from gradientd.validate import close_hint as _close

CLASSIC_MAX_BYTES = 8  # gradientd reads and writes classic CAN frames (0-8 bytes)
MAX_STALENESS_S = 5.0  # an input older than this is no measurement of the car's state now


def used_at(sec: Section, key: str) -> str:
    return f"from {sec.key_path(key)} in {sec.file}:{sec.line_of(key)}"


def _gear_codes(sec: Section, dbc_signal: Any) -> dict[int, int]:
    """signals.gear.gears: DBC code or value-table name -> gear code, or a preset name."""
    choices = {str(v): int(k) for k, v in (dbc_signal.choices or {}).items()}
    names = {code: name for name, code in choices.items()}
    presets = ", ".join(f"gears: {p}" for p in GEAR_PRESETS)
    if "gears" not in sec:
        raise sec.error(
            "gears",
            f"the gear needs a `gears:` mapping (DBC code or value name -> 1..{MAX_FORWARD_GEARS}"
            f", neutral, park, reverse, shifting, drive or ignore), or a preset ({presets}; "
            "`paper` is 1-5 forward, 6 reverse, 7 shifting)",
        )
    raw = sec.raw("gears")
    if isinstance(raw, str):
        if raw not in GEAR_PRESETS:
            raise sec.error("gears", f"unknown preset {raw!r} (known: {presets})")
        return dict(GEAR_PRESETS[raw])
    gears = sec.section("gears")
    table: dict[int, int] = {}
    for key in tuple(gears.keys()):
        if isinstance(key, bool):
            raise gears.error(key, "a gear code must be an integer or a value-table name")
        if isinstance(key, int):
            code = key
        elif isinstance(key, str) and key in choices:
            code = round(choices[key] * dbc_signal.scale + dbc_signal.offset)
        else:
            raise gears.error(
                key,
                f"{key!r} is not a value of {dbc_signal.name}'s value table"
                f"{_close(str(key), choices)}",
            )
        target = gears.raw(key, None)
        if target is None or target == "ignore":
            gears.mark_used(key)
            continue  # this code gives no sample (the gear goes stale)
        if isinstance(target, int) and not isinstance(target, bool):
            if target == 0:
                table[code] = int(Gear.NEUTRAL)
                continue
            if not 1 <= target <= MAX_FORWARD_GEARS:
                raise gears.error(
                    key, f"expected a forward gear 1..{MAX_FORWARD_GEARS} or a name, got {target}"
                )
            label = str(key) if isinstance(key, str) else names.get(code, "")
            if any(w in label.upper() for w in _NOT_FORWARD_NAMES):
                raise gears.error(
                    key,
                    f"{label} mapped to forward gear {target}: write reverse, shifting, neutral "
                    "or park (the paper's 6/7 codes are the preset `gears: paper`)",
                )
            table[code] = target
        elif isinstance(target, str) and target.lower() in _GEAR_NAMES:
            table[code] = _GEAR_NAMES[target.lower()]
        else:
            raise gears.error(
                key,
                f"expected a forward gear 1..{MAX_FORWARD_GEARS} or one of "
                f"{', '.join(sorted(_GEAR_NAMES))}, or ignore, got {target!r}",
            )
    gears.finish()
    return table


def parse_source(sec: Section, signal: Signal, dbc: DbcFile) -> SignalSource:
    db = dbc.db
    names = [m.name for m in db.messages]
    message_name = sec.string("message")
    if message_name in dbc.skipped:
        raise dbc.error(message_name, used_at(sec, "message"))
    if message_name not in names:
        raise sec.error(
            "message", f"message {message_name!r} is not in the DBC{_close(message_name, names)}"
        )
    message = db.get_message_by_name(message_name)
    signal_names = sec.strings("signal")
    if len(signal_names) > 1 and signal is not Signal.VEHICLE_SPEED:
        raise sec.error("signal", "only vehicle_speed may average a list of signals")
    known = [s.name for s in message.signals]
    dbc_signals = []
    for name in signal_names:
        if name not in known:
            raise sec.error(
                "signal",
                f"signal {name!r} is not in message {message_name}{_close(name, known)}",
            )
        dbc_signal = message.get_signal_by_name(name)
        if dbc_signal.is_float and dbc_signal.length not in (32, 64):
            raise sec.error(
                "signal",
                f"signal {name!r} is a float of {dbc_signal.length} bits in the DBC: only "
                "32- and 64-bit floats exist, so every frame would fail to decode",
            )
        dbc_signals.append(dbc_signal)
    src = _parse_value(sec, signal, message, message_name, signal_names, dbc_signals)
    return dataclasses.replace(src, **_forms(sec, signal, message, dbc_signals))


def _helper(sec: Section, key: str, message: Any) -> str | None:
    """A helper signal of the same message (scale_by, sign_signal, valid_signal)."""
    if key not in sec:
        sec.mark_used(key)
        return None
    name = sec.string(key)
    known = [s.name for s in message.signals]
    if name not in known:
        raise sec.error(
            key, f"signal {name!r} is not in message {message.name}{_close(name, known)}"
        )
    return name


def _forms(sec: Section, signal: Signal, message: Any, dbc_signals: list[Any]) -> dict[str, Any]:
    """The real cars' forms of one input (issue #12 item 3), as SignalSource fields."""
    out: dict[str, Any] = {}
    muxed = {(s.multiplexer_signal, frozenset(s.multiplexer_ids or ())) for s in dbc_signals}
    if any(ids for _, ids in muxed):
        if len(muxed) > 1:
            raise sec.error("signal", "the signals are on different multiplexer pages")
        ((mux_signal, ids),) = muxed
        out["mux_signal"], out["mux_ids"] = mux_signal, frozenset(int(i) for i in ids)
    sign = _helper(sec, "sign_signal", message)
    if sign is not None:
        if signal in (Signal.GEAR, Signal.BRAKE_SWITCH):
            raise sec.error("sign_signal", f"{signal.value} takes no sign")
        out["sign_signal"] = sign
        out["negative_values"] = frozenset(sec.numbers("negative_values", [1.0]))
    elif "negative_values" in sec:
        raise sec.error("negative_values", "negative_values: needs sign_signal:")
    valid = _helper(sec, "valid_signal", message)
    has_valid, has_invalid = "valid_values" in sec, "invalid_values" in sec
    if valid is not None:
        if has_valid == has_invalid:
            raise sec.error(
                "valid_signal",
                "say which values of the qualifier mean valid: give valid_values or "
                "invalid_values (one of them)",
            )
        out["valid_signal"] = valid
        if has_valid:
            out["valid_values"] = frozenset(sec.numbers("valid_values"))
        else:
            out["invalid_values"] = frozenset(sec.numbers("invalid_values"))
    elif has_valid or has_invalid:
        raise sec.error("valid_values" if has_valid else "invalid_values", "needs valid_signal:")
    subtract = _helper(sec, "subtract", message)
    if subtract is not None:
        if signal in (Signal.GEAR, Signal.BRAKE_SWITCH) or len(dbc_signals) > 1:
            raise sec.error("subtract", "subtract: takes one signal of a number input")
        units = {(s.unit or "").strip() for s in dbc_signals}
        other = (message.get_signal_by_name(subtract).unit or "").strip()
        if units != {other}:
            raise sec.error(
                "subtract",
                f"{subtract} is in {other or 'no unit'}, {dbc_signals[0].name} in "
                f"{', '.join(sorted(units)) or 'no unit'}: subtract: needs the same unit",
            )
        out["subtract"] = subtract
    shift = _helper(sec, "shifting_signal", message)
    if shift is not None:
        if signal is not Signal.GEAR:
            raise sec.error("shifting_signal", "shifting_signal: applies to the gear only")
        out["shift_signal"] = shift
        out["shift_values"] = frozenset(sec.numbers("shifting_values", [1.0]))
    elif "shifting_values" in sec:
        raise sec.error("shifting_values", "shifting_values: needs shifting_signal:")
    if signal is Signal.VEHICLE_SPEED and len(dbc_signals) > 1:
        out["per_wheel"] = True
    return out


def _parse_value(
    sec: Section,
    signal: Signal,
    message: Any,
    message_name: str,
    signal_names: tuple[str, ...],
    dbc_signals: list[Any],
) -> SignalSource:
    """The input's value and unit: gear codes, brake switch, or a scaled number."""

    if signal is Signal.GEAR:
        for key in ("unit", "scale", "offset"):
            if key in sec:
                raise sec.error(key, "the gear takes no unit conversion; map codes with gears:")
        codes = _gear_codes(sec, dbc_signals[0])
        return SignalSource(signal, message_name, tuple(signal_names), gear_codes=codes)

    if "gears" in sec:
        raise sec.error("gears", "gears: applies to the gear signal only")
    if signal is Signal.BRAKE_SWITCH:
        for key in ("unit", "scale", "offset"):
            if key in sec:
                raise sec.error(key, "the brake switch takes no unit; say pressed_values:")
        pressed = frozenset(sec.numbers("pressed_values", [1.0]))
        return SignalSource(signal, message_name, tuple(signal_names), pressed_values=pressed)
    if "pressed_values" in sec:
        raise sec.error("pressed_values", "pressed_values: applies to brake_switch only")
    units = UNITS[signal]
    scale_by = _helper(sec, "scale_by", message)
    if scale_by is not None and "scale" not in sec and "unit" not in sec:
        # e.g. torque in % of a reference torque in N*m: 0.01 x the reference's unit
        ref = message.get_signal_by_name(scale_by)
        own = {(s.unit or "").strip() for s in dbc_signals}
        percent = 0.01 if own == {"%"} else 1.0 if own <= {""} else None
        factor = units.get((ref.unit or "").strip().lower())
        if percent is None or factor is None:
            raise sec.error(
                "scale_by",
                f"cannot tell the product's unit ({', '.join(sorted(own))} x "
                f"{ref.unit or 'no unit'}); give scale: (value x scale_by x scale, in the "
                "estimator's unit)",
            )
        sec.mark_used("unit", "scale", "offset")
        return SignalSource(
            signal, message_name, signal_names, percent * factor, 0.0, scale_by=scale_by
        )
    explicit = "scale" in sec or "offset" in sec
    if explicit and "unit" in sec:
        raise sec.error("unit", "give either unit: or scale:/offset:, not both")
    if explicit:
        scale = sec.number("scale", 1.0)
        offset = sec.number("offset", 0.0)
        if scale == 0.0:
            raise sec.error("scale", "expected a non-zero number")
        return SignalSource(signal, message_name, signal_names, scale, offset, scale_by=scale_by)
    dbc_units = {(s.unit or "").strip() for s in dbc_signals}
    if "unit" in sec:
        unit = sec.string("unit")
    elif len(dbc_units) == 1:
        unit = dbc_units.pop()
    else:
        raise sec.error("signal", f"the signals have different DBC units {sorted(dbc_units)}")
    factor = units.get(unit.lower())
    if factor is None:
        where = "unit" if "unit" in sec else "signal"
        shown = f"{unit!r}" if unit else "no unit"
        raise sec.error(
            where,
            f"{shown} cannot be converted for {signal.value} (known: "
            f"{', '.join(sorted(units))}); give unit: or scale:/offset:",
        )
    return SignalSource(signal, message_name, signal_names, factor, 0.0, scale_by=scale_by)


def cycle_time_s(message: Any) -> float | None:
    cycle = message.cycle_time
    return cycle / 1000.0 if cycle else None


def message_sanity(sec: Section, key: str, message: Any, what: str) -> None:
    """A message gradientd reads or writes must fit a classic CAN frame."""
    if not 0 <= message.length <= CLASSIC_MAX_BYTES:
        kind = (
            "a CAN FD length"
            if message.length in (12, 16, 20, 24, 32, 48, 64)
            else ("no CAN length")
        )
        raise sec.error(
            key,
            f"{what} {message.name} is {message.length} bytes long in the DBC ({kind}); "
            f"gradientd reads and writes classic CAN frames of 0-{CLASSIC_MAX_BYTES} bytes",
        )


def input_timeout(
    sub: Section,
    signal: Signal,
    cycle_s: float | None,
    cycles: float,
    min_s: float,
    default_s: float,
    message: str,
) -> float:
    """The input's timeout: given (timeout_s), or from the message's cycle time."""
    if "timeout_s" in sub:
        value = sub.number("timeout_s", gt=0.0, le=MAX_STALENESS_S)
        if cycle_s and value < cycle_s:
            raise sub.error(
                "timeout_s",
                f"{value:g} s is shorter than {message}'s cycle time ({cycle_s:g} s): the "
                "input would go stale between two frames",
            )
        return value
    sub.mark_used("timeout_s")
    value = max(min_s, cycles * cycle_s) if cycle_s else default_s
    if value > MAX_STALENESS_S:
        raise sub.error(
            "message",
            f"{message}'s cycle time ({cycle_s:g} s) gives {signal.value} a timeout of "
            f"{value:g} s, more than {MAX_STALENESS_S:g} s; set timeout_s",
        )
    return value


def required_inputs(signals_section: Section, sources: Mapping[Signal, Any]) -> None:
    """The inputs without which the estimator can never give a VALID estimate."""
    brake = tuple(
        s for s in (Signal.BRAKE_PRESSURE, getattr(Signal, "BRAKE_SWITCH", None)) if s is not None
    )
    for need in ((Signal.VEHICLE_SPEED,), (Signal.ENGINE_TORQUE,), (Signal.GEAR,), brake):
        if not any(s in sources for s in need):
            names = " or ".join(s.value for s in need)
            raise ConfigError(
                f"missing required input {names}: without it the estimate is never valid "
                "(INPUT_MISSING)",
                file=signals_section.file,
                line=signals_section.line_of(need[0].value),
                key=signals_section.key_path(need[0].value),
            )
