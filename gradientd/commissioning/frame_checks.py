"""The checks on frames alone: each mapped message's cycle time and the staleness it gives,
its counter and checksum, and the DBC ranges its real values leave."""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import numpy as np

from gradientd.can.codec import Codec
from gradientd.can.integrity import SCHEME_OPTIONS, ProtectionSpec, SchemeError, detect_fields
from gradientd.can.ranges import NO_RANGE, apply_range
from gradientd.commissioning.context import Context
from gradientd.commissioning.findings import DELETE, Edit, Finding, fmt, pct
from gradientd.commissioning.protection import (
    FAILS,
    HOLDS,
    Holding,
    find_protection,
    holding,
)
from gradientd.commissioning.recording import MessageFrames
from gradientd.samples import Signal

STALE_CYCLES = 2.0  # a timeout shorter than this many (slowest) gaps goes stale between frames
LATE_CYCLES = 20.0  # ... longer than this many cycles (and LATE_S) notices a lost input late
LATE_S = 0.25


def _ms(seconds: float) -> str:
    return f"{seconds * 1e3:.3g} ms"


def suggested_timeout_s(cycle_s: float, cycles: float = 5.0, min_s: float = 0.1) -> float:
    """What the config's staleness rule gives for this cycle time (can.staleness_*)."""
    return float(f"{max(min_s, cycles * cycle_s):.2g}")


# -- timing --------------------------------------------------------------------------------


def check_timing(ctx: Context) -> None:
    """Each mapped message's measured cycle time against the DBC's and the staleness timeout
    of each input it carries."""
    can = ctx.raw.get("can") or {}
    cycles = float(can.get("staleness_cycles", 5.0))
    min_s = float(can.get("staleness_min_s", 0.1))
    for mm in ctx.config.signals.messages.values():
        frames = ctx.recording.get(mm.name)
        inputs = [s.signal for s in mm.sources]
        names = ", ".join(ctx.signal_key(s) for s in inputs)
        if frames is None:
            ctx.findings.add(Finding(
                "timing", mm.name,
                f"no frame of {mm.name} (0x{mm.frame_id:X}) in the recording: {names} never "
                "arrive (INPUT_MISSING)",
                "map them from a message that is on this bus (or record the bus gradientd "
                f"listens on, can.channel {ctx.config.can.channel})",
            ))  # fmt: skip
            continue
        cycle = frames.cycle_s()
        if cycle is None:
            continue
        gaps = np.diff(frames.t_s)
        slow = float(np.percentile(gaps, 99)) if gaps.size else cycle
        dbc = mm.cycle_time_s
        want = suggested_timeout_s(cycle, cycles, min_s)
        stale, late = [], []
        for signal in inputs:
            timeout = ctx.config.signals.staleness_s[signal]
            given = "timeout_s" in ctx.signal_entry(signal)
            if timeout < STALE_CYCLES * slow:
                stale.append((signal, timeout))
            elif not given and timeout > max(LATE_S, LATE_CYCLES * cycle):
                late.append((signal, timeout))
        dbc_text = f"the DBC says {_ms(dbc)}" if dbc else "no cycle time in the DBC"
        measured = f"measured every {_ms(cycle)} (99 % of gaps within {_ms(slow)}), {dbc_text}"
        if stale:
            which = ", ".join(f"{ctx.signal_key(s)} after {t:g} s" for s, t in stale)
            fixed = max(want, suggested_timeout_s(STALE_CYCLES * slow * 1.25, 1.0, min_s))
            ctx.findings.add(_timeout_finding(
                ctx, mm.name, f"{measured}: {which}: stale between two frames", stale, fixed
            ))  # fmt: skip
        elif late:
            which = ", ".join(f"{ctx.signal_key(s)} stale only after {t:g} s" for s, t in late)
            why = "the 1 s default" if not dbc else f"{cycles:g} DBC cycles"
            ctx.findings.add(_timeout_finding(
                ctx, mm.name,
                f"{measured}: {which} ({why}, {late[0][1] / cycle:.0f} cycles: a lost input is "
                "noticed late)",
                late, want,
            ))  # fmt: skip
        elif dbc is not None and not 0.5 <= cycle / dbc <= 2.0:
            ctx.findings.note("timing", mm.name, f"{measured}; the timeouts still fit")


def _timeout_finding(
    ctx: Context, message: str, text: str, inputs: list[tuple[Signal, float]], timeout_s: float
) -> Finding:
    keys = [ctx.signal_key(s) for s, _ in inputs]
    edits = tuple(Edit(("signals", k, "timeout_s"), timeout_s) for k in keys)
    return Finding("timing", message, text, f"timeout_s: {timeout_s:g} on {', '.join(keys)}",
                   edits)  # fmt: skip


# -- integrity ---------------------------------------------------------------------------


def _integrity_raw(ctx: Context) -> Any:
    return (ctx.raw.get("can") or {}).get("integrity")


def declared_scheme(ctx: Context, name: str) -> str | None:
    """The scheme the config declares for the message (its own entry, else the car's)."""
    integ = _integrity_raw(ctx)
    if isinstance(integ, str):
        return integ
    if not isinstance(integ, dict):
        return None
    entry = (integ.get("messages") or {}).get(name)
    if isinstance(entry, str) and entry != "unprotected":
        return entry
    if isinstance(entry, dict) and isinstance(entry.get("scheme"), str):
        return str(entry["scheme"])
    scheme = integ.get("scheme")
    return scheme if isinstance(scheme, str) else None


def integrity_edits(ctx: Context, name: str, entry: dict[str, Any] | str) -> tuple[Edit, ...]:
    """The edits that make can.integrity.messages.NAME say `entry` (keys of an existing
    entry that the new scheme does not take are removed)."""
    integ = _integrity_raw(ctx)
    if integ is None:
        return (Edit(("can", "integrity"), {"messages": {name: entry}}),)
    if isinstance(integ, str):
        return (Edit(("can", "integrity"), {"scheme": integ, "messages": {name: entry}}),)
    existing = (integ.get("messages") or {}).get(name)
    path = ("can", "integrity", "messages", name)
    if not isinstance(existing, dict) or not isinstance(entry, dict):
        return (Edit(path, entry),)
    scheme = entry.get("scheme", existing.get("scheme", integ.get("scheme")))
    keep = {"scheme", "counter", "checksum", "counter_modulus", "counter_step"}
    keep |= SCHEME_OPTIONS.get(str(scheme), frozenset())
    edits = [Edit((*path, k), v) for k, v in entry.items()]
    edits += [Edit((*path, k), DELETE) for k in existing if k not in keep and k not in entry]
    return tuple(edits)


def spec_entry(spec: ProtectionSpec, scheme: str | None, message: Any) -> dict[str, Any]:
    """The can.integrity.messages entry for a found spec (only what the DBC and the car's
    scheme do not already say)."""
    try:
        found = detect_fields(message)
    except SchemeError:
        found = ((), ())
    entry: dict[str, Any] = {}
    if spec.scheme is not None and spec.scheme != scheme:
        entry["scheme"] = spec.scheme
    if tuple(spec.counter) != tuple(found[0]):
        entry["counter"] = _names(spec.counter)
    if tuple(spec.checksum) != tuple(found[1]):
        entry["checksum"] = _names(spec.checksum)
    if spec.counter_modulus is not None:
        entry["counter_modulus"] = spec.counter_modulus
    for key, value in spec.options.items():
        entry[key] = [int(v) for v in value] if isinstance(value, tuple) else value
    return entry


def _names(fields: tuple[str, ...]) -> Any:
    if not fields:
        return "none"
    return fields[0] if len(fields) == 1 else list(fields)


def _what(spec: ProtectionSpec) -> str:
    parts = []
    if spec.checksum:
        parts.append(f"{'+'.join(spec.checksum)} holds as the {spec.scheme} checksum")
    if spec.counter:
        parts.append(f"{'+'.join(spec.counter)} counts")
    return " and ".join(parts)


def check_integrity(ctx: Context) -> dict[str, Holding]:
    """Each mapped message's counter and checksum on its frames; returns what holds."""
    out: dict[str, Holding] = {}
    for mm in ctx.config.signals.messages.values():
        frames = ctx.recording.get(mm.name)
        if frames is not None:
            out[mm.name] = check_message_integrity(ctx, mm.name, frames)
    return out


def check_message_integrity(ctx: Context, name: str, frames: MessageFrames) -> Holding:
    """One message (mapped, or about to be mapped by a fix)."""
    can = ctx.config.can
    message = can.db.get_message_by_name(name)
    spec = can.protections.get(name)
    scheme = declared_scheme(ctx, name)
    held = holding(spec, message, frames)
    add = ctx.findings.add
    if spec is not None:
        failed_sum = held.checksum_share is not None and held.checksum_share < FAILS
        failed_cnt = held.counter_share is not None and held.counter_share < FAILS
        if not (failed_sum or failed_cnt):
            _missing_field(ctx, name, message, frames, spec, scheme)
            return held
        what = (
            f"the {spec.scheme} checksum holds on {pct(held.checksum_share or 0.0)} of "
            f"{frames.n} frames"
            if failed_sum
            else f"the counter {'+'.join(spec.counter)} steps on only "
            f"{pct(held.counter_share or 0.0)} of {frames.n} frames"
        )
        other = _alternative(ctx, message, frames, spec, failed_sum)
        if other is not None:
            entry = spec_entry(other, scheme, message)
            add(Finding(
                "integrity", name,
                f"{what} (the decoder rejects them), while {_what(other)} on 100 %",
                f"can.integrity.messages.{name}: {_flow(entry)}",
                integrity_edits(ctx, name, entry),
            ))  # fmt: skip
        else:
            add(Finding(
                "integrity", name,
                f"{what} (the decoder rejects them), and no scheme gradientd knows holds",
                f"can.integrity.messages.{name}: unprotected until its scheme is known",
                integrity_edits(ctx, name, "unprotected"),
            ))  # fmt: skip
        return held
    why = can.unprotected.get(name, "dbc")
    if why == "config" and not ctx.notes:
        return held
    found, _ = find_protection(message, frames, [scheme] if scheme else [])
    if found is None:
        return held
    entry = spec_entry(found, scheme, message)
    if why == "config":
        ctx.findings.note(
            "integrity", name,
            f"declared unprotected, yet {_what(found)} on 100 % of {frames.n} frames "
            f"(to check it: can.integrity.messages.{name}: {_flow(entry)})",
        )  # fmt: skip
        return held
    add(Finding(
        "integrity", name,
        f"used unchecked (no counter or checksum by name in the DBC), yet {_what(found)} on "
        f"100 % of {frames.n} frames",
        f"can.integrity.messages.{name}: {_flow(entry)}",
        integrity_edits(ctx, name, entry),
    ))  # fmt: skip
    return held


def _missing_field(
    ctx: Context,
    name: str,
    message: Any,
    frames: MessageFrames,
    spec: ProtectionSpec,
    scheme: str | None,
) -> None:
    """A protected message whose checksum (where a scheme is declared) or counter the
    config does not name, while the recording shows one that holds."""
    if not spec.checksum and scheme is not None:
        found, _ = find_protection(message, frames, [scheme])
        if found is not None and found.checksum:
            entry = spec_entry(found, scheme, message)
            ctx.findings.add(Finding(
                "integrity", name,
                f"only its counter is checked (the DBC names no checksum), while "
                f"{_what(found)} on 100 % of {frames.n} frames: a forged payload with the "
                "right counter passes",
                f"can.integrity.messages.{name}: {_flow(entry)}",
                integrity_edits(ctx, name, entry),
            ))  # fmt: skip
        return
    if spec.counter or not spec.checksum:
        return
    found, _ = find_protection(message, frames, [spec.scheme] if spec.scheme else [])
    if found is None or not found.counter:
        return
    entry = spec_entry(replace(spec, counter=found.counter,
                               counter_modulus=found.counter_modulus), scheme, message)  # fmt: skip
    ctx.findings.add(Finding(
        "integrity", name,
        f"no counter is checked (the DBC names none), while {'+'.join(found.counter)} counts "
        f"on 100 % of {frames.n} frames: a replayed or stuck frame passes",
        f"can.integrity.messages.{name}: {_flow(entry)}",
        integrity_edits(ctx, name, entry),
    ))  # fmt: skip


def _alternative(
    ctx: Context, message: Any, frames: MessageFrames, spec: ProtectionSpec, checksum: bool
) -> ProtectionSpec | None:
    """A scheme (or counter) that holds where the config's does not."""
    if checksum:
        found, _ = find_protection(
            message, frames, fields=(tuple(spec.counter), tuple(spec.checksum))
        )
        if found is not None and found.checksum:
            return found
    found, _ = find_protection(message, frames, [spec.scheme] if spec.scheme else [])
    return found


def _flow(value: Any) -> str:
    from gradientd.commissioning.flow import emit

    return emit(value)


# -- ranges --------------------------------------------------------------------------------


def _nice(x: float, up: bool) -> float:
    """x rounded outward to two significant digits."""
    if x == 0 or not math.isfinite(x):
        return 0.0
    mag = 10 ** (math.floor(math.log10(abs(x))) - 1)
    return (math.ceil(x / mag) if up else math.floor(x / mag)) * mag


def check_ranges(ctx: Context) -> None:
    """The DBC ranges of every signal the decoder checks, against the recording's values."""
    can = ctx.config.can
    for mm in ctx.config.signals.messages.values():
        frames = ctx.recording.get(mm.name)
        if frames is None:
            continue
        message = can.db.get_message_by_name(mm.name)
        for name in mm.dbc_signals:
            sig = message.get_signal_by_name(name)
            codec = Codec(sig, mm.length)
            override = (mm.name, name) in can.ranges
            if override:
                apply_range(codec, can.ranges[(mm.name, name)])
            if (codec.range_min, codec.range_max) == (codec.field_min, codec.field_max):
                continue
            raw = frames.raw(name)
            out = (raw < codec.range_min) | (raw > codec.range_max)
            n = int(out.sum())
            if not n:
                continue
            phys = frames.physical(name)
            lo_p, hi_p = codec.physical(codec.range_min), codec.physical(codec.range_max)
            lo_p, hi_p = min(lo_p, hi_p), max(lo_p, hi_p)
            seen_lo, seen_hi = float(np.nanmin(phys)), float(np.nanmax(phys))
            placeholder = (hi_p - lo_p) <= 1.0 < (codec.physical(codec.field_max)
                                                 - codec.physical(codec.field_min))  # fmt: skip
            gear = any(s.gear_codes is not None and name in s.dbc_signals for s in mm.sources)
            value: Any
            if placeholder or gear:
                value = NO_RANGE
                fix = f"no range check on it (the DBC's [{fmt(lo_p)}|{fmt(hi_p)}] is a placeholder)"
            else:
                value = [_nice(min(lo_p, seen_lo), False), _nice(max(hi_p, seen_hi), True)]
                fix = f"widen it to {_flow(value)}"
            where = "the config's can.ranges" if override else "the DBC's range"
            ctx.findings.add(Finding(
                "range", f"{mm.name}.{name}",
                f"leaves {where} [{fmt(lo_p)}|{fmt(hi_p)}] on {n} of {frames.n} frames "
                f"({pct(n / frames.n)}; the recording's values {fmt(seen_lo)} .. {fmt(seen_hi)}): "
                f"the decoder drops each (out_of_range) with every input of {mm.name}",
                f"can.ranges: {{{mm.name}.{name}: {_flow(value)}}}: {fix}",
                (Edit(("can", "ranges", f"{mm.name}.{name}"), value),),
            ))  # fmt: skip


__all__ = [
    "HOLDS",
    "check_integrity",
    "check_message_integrity",
    "check_ranges",
    "check_timing",
    "declared_scheme",
    "integrity_edits",
    "spec_entry",
    "suggested_timeout_s",
]
