"""Each input's sign and scale against the others: speed (against the accelerometer, the
engine's and gearbox's rotation through the gears, GNSS), wheel speeds against each other,
the accelerometer against dv/dt, rotation speeds against the gears, and what is left, one
factor common to every gear: the final drive over the tyre radius.

A unit confusion is a factor that a wrong unit explains (km/h read as m/s: 3.6; wheel rpm
read as km/h: 60 / (3.6 x 2 pi r)); the evidence for it must agree: two independent
measurements on the same factor, or one where the other has nothing to say. A factor no
unit explains is reported as measured.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from gradientd.commissioning.context import Context
from gradientd.commissioning.findings import DELETE, Edit, Finding, fmt
from gradientd.commissioning.flow import emit
from gradientd.commissioning.motion import (
    Motion,
    RatioMatch,
    derivative,
    held,
    motion,
    ratio_match,
)
from gradientd.samples import Signal

GRAVITY = 9.80665
# unit spellings gradientd.can.mapping knows, per input: factor to the estimator's unit
SPEED_UNITS = {"m/s": 1.0, "km/h": 1 / 3.6, "mph": 0.44704}
ACCEL_UNITS = {"m/s^2": 1.0, "g": GRAVITY}
ROTATION_UNITS = {"rpm": 1.0, "rad/s": 60.0 / (2.0 * math.pi)}
PRESSURE_UNITS = {"bar": 1.0, "mbar": 1e-3, "kPa": 1e-2, "MPa": 10.0, "psi": 0.0689475729}
TORQUE_UNITS = {"Nm": 1.0, "lbft": 1.3558179483314004}
UNIT_NAMES: dict[Signal, Mapping[str, float]] = {
    Signal.VEHICLE_SPEED: SPEED_UNITS,
    Signal.LONGITUDINAL_ACCEL: ACCEL_UNITS,
    Signal.ENGINE_SPEED: ROTATION_UNITS,
    Signal.TURBINE_SPEED: ROTATION_UNITS,
    Signal.BRAKE_PRESSURE: PRESSURE_UNITS,
    Signal.ENGINE_TORQUE: TORQUE_UNITS,
}

SPEED_TOL = {"accelerometer": 0.15, "rotation": 0.03, "GNSS": 0.03}
AGREE = 0.05  # two measured factors are one when within 5 %
TYRE_RADIUS_PLAUSIBLE = 0.07  # a tyre radius is known to within this: beyond, the final drive


def snap(x: float, candidates: Mapping[str, float], tol: float) -> tuple[str, float] | None:
    """The candidate factor nearest to x (in ratio) within tol, with its name."""
    if not math.isfinite(x) or x == 0:
        return None
    name, c = min(candidates.items(), key=lambda kv: abs(math.log(abs(x) / abs(kv[1])))
                  if (x > 0) == (kv[1] > 0) else math.inf)  # fmt: skip
    if (x > 0) != (c > 0) or abs(math.log(x / c)) > math.log1p(tol):
        return None
    return name, c


def scale_edits(ctx: Context, signal: Signal, new_scale: float) -> tuple[Edit, ...]:
    """The edits that make the input's factor `new_scale` (a unit name where one says it)."""
    src = ctx.source(signal)
    entry = ctx.signal_entry(signal)
    base = ("signals", ctx.signal_key(signal))
    corr = new_scale / src.scale
    offset = src.offset * corr
    if src.scale_by is None and offset == 0.0:
        for name, factor in UNIT_NAMES.get(signal, {}).items():
            if math.isclose(factor, new_scale, rel_tol=1e-6):
                edits = [Edit((*base, "unit"), name)]
                edits += [Edit((*base, k), DELETE) for k in ("scale", "offset") if k in entry]
                return tuple(edits)
    edits = [Edit((*base, "scale"), float(f"{new_scale:.6g}"))]
    if offset != 0.0 or "offset" in entry:
        edits.append(Edit((*base, "offset"), float(f"{offset:.6g}")))
    if "unit" in entry:
        edits.append(Edit((*base, "unit"), DELETE))
    return tuple(edits)


def _describe_scale(ctx: Context, signal: Signal, new_scale: float) -> str:
    return "; ".join(e.describe() for e in scale_edits(ctx, signal, new_scale))


def gain(x: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """Least-squares slope of y on x (with an intercept) and the correlation."""
    ok = np.isfinite(x) & np.isfinite(y)
    if ok.sum() < 20 or np.std(x[ok]) == 0 or np.std(y[ok]) == 0:
        return math.nan, math.nan
    slope = float(np.polyfit(x[ok], y[ok], 1)[0])
    return slope, float(np.corrcoef(x[ok], y[ok])[0, 1])


def accel_gain(ctx: Context, m: Motion) -> tuple[float, float]:
    """The accelerometer over dv/dt (gain, correlation) while moving."""
    ax = held(ctx, Signal.LONGITUDINAL_ACCEL, m)
    if ax is None:
        return math.nan, math.nan
    ok = m.moving & np.isfinite(ax) & np.isfinite(m.dvdt_mps2)
    if ok.sum() < 50 or np.std(m.dvdt_mps2[ok]) < 0.15:
        return math.nan, math.nan  # too little speeding up and slowing down to tell
    return gain(m.dvdt_mps2[ok], ax[ok])


def _rotation_match(ctx: Context, m: Motion) -> tuple[Signal, RatioMatch] | None:
    for signal in (Signal.TURBINE_SPEED, Signal.ENGINE_SPEED):
        rm = ratio_match(ctx, m, signal)
        if rm is not None:
            return signal, rm
    return None


# -- wheel speeds --------------------------------------------------------------------------


def check_wheels(ctx: Context) -> None:
    """Each wheel's speed against the others' (vehicle_speed from several wheel signals)."""
    s = ctx.inputs.get(Signal.VEHICLE_SPEED)
    src = ctx.source(Signal.VEHICLE_SPEED)
    if s is None or s.wheels is None or s.wheels.shape[1] < 2:
        return
    w = s.wheels
    med = np.nanmedian(w, axis=1)
    moving = med > 3.0 * (src.scale / abs(src.scale))
    if moving.sum() < 20:
        return
    bad = []
    for k, name in enumerate(src.dbc_signals):
        ratio = float(np.nanmedian(w[moving, k] / med[moving]))
        if not 0.97 <= ratio <= 1.03:
            bad.append((name, ratio))
    if not bad or len(bad) * 2 >= len(src.dbc_signals):
        return
    good = [k for k, n in enumerate(src.dbc_signals) if n not in {b for b, _ in bad}]
    others = _other_wheels(ctx, src, np.nanmedian(w[:, good], axis=1), moving)
    names, columns = [], []
    for k, name in enumerate(src.dbc_signals):
        if k in good:
            names.append(name)
            columns.append(w[:, k])
        elif others:
            other, column = others.pop(0)
            names.append(other)
            columns.append(column)
    what = ", ".join(f"{n} reads {fmt(r, 3)} x the others" for n, r in bad)
    replaced = len(names) == len(src.dbc_signals)
    why = ("the message's signals that read as the other wheels" if replaced
           else "the wheels that agree; no other signal of the message does")  # fmt: skip
    value: Any = names if len(names) > 1 else names[0]
    ctx.findings.add(Finding(
        "wheels", ctx.signal_key(Signal.VEHICLE_SPEED),
        f"{what} while moving: not the same wheel speed (another signal, or unit)",
        f"signal: {emit(value)} ({why})",
        (Edit(("signals", ctx.signal_key(Signal.VEHICLE_SPEED), "signal"), value),),
    ))  # fmt: skip
    # the mean of those wheels: what the corrected config will read
    ctx.inputs[Signal.VEHICLE_SPEED] = type(s)(
        s.signal, s.message, s.t_s, np.nanmean(np.stack(columns, 1), axis=1), None, s.code,
    )  # fmt: skip


def _other_wheels(
    ctx: Context, src: Any, reference: np.ndarray, moving: np.ndarray
) -> list[tuple[str, np.ndarray]]:
    """Signals of the speed's message (not mapped) that read as the good wheels do."""
    frames = ctx.recording.get(src.message)
    if frames is None:
        return []
    out = []
    for sig in frames.message.signals:
        if sig.name in src.needed or sig.multiplexer_ids:
            continue
        column = frames.physical(sig.name) * src.scale + src.offset
        if column.size != reference.size:
            continue
        ratio = float(np.nanmedian(column[moving] / reference[moving]))
        if 0.97 <= ratio <= 1.03:
            out.append((sig.name, column))
    return out


# -- vehicle speed -------------------------------------------------------------------------


def speed_candidates(ctx: Context) -> dict[str, float]:
    """read / true speed for each unit the signal might really be in (1: as configured)."""
    src = ctx.source(Signal.VEHICLE_SPEED)
    r = ctx.config.vehicle.tyre_radius_m
    true_units = dict(SPEED_UNITS)
    true_units["wheel rpm"] = 2.0 * math.pi * r / 60.0
    out = {"as configured": 1.0}
    for name, f in true_units.items():
        c = src.scale / f
        if not math.isclose(c, 1.0, rel_tol=1e-3):
            out[name] = c
    return out


def check_speed(ctx: Context) -> None:
    """vehicle_speed's unit and scale from the accelerometer, the gears and GNSS."""
    m = motion(ctx)
    src = ctx.source(Signal.VEHICLE_SPEED)
    if m is None or src is None:
        return
    cands = speed_candidates(ctx)
    evidence: list[tuple[str, float, str]] = []  # (source, read/true factor, how)
    g, r = accel_gain(ctx, m)
    if math.isfinite(g) and abs(r) > 0.6:
        evidence.append(("accelerometer", 1.0 / abs(g), f"dv/dt is {fmt(1 / abs(g), 3)} x "
                         f"the accelerometer (r = {abs(r):.2f})"))  # fmt: skip
    rot = _rotation_match(ctx, m)
    if rot is not None:
        signal, rm = rot
        how = (f"{ctx.signal_key(signal)} over the wheels sits on {rm.n} of the config's "
               f"gear ratios x final drive at {fmt(rm.factor, 3)} x")  # fmt: skip
        evidence.append(("rotation", 1.0 / rm.factor, how))
    snapped = {name: snap(x, cands, SPEED_TOL[name]) for name, x, _ in evidence}
    votes = {name: hit for name, hit in snapped.items() if hit is not None}
    if not votes:
        _unexplained_speed(ctx, evidence)
        return
    units = {hit for hit in votes.values()}
    if len(units) > 1:
        if ("as configured", 1.0) in units:
            return
        ctx.findings.note(
            "speed",
            ctx.signal_key(Signal.VEHICLE_SPEED),
            "the evidence disagrees: " + "; ".join(h for _, _, h in evidence),
        )
        return
    unit, factor = units.pop()
    if unit == "as configured":
        return
    true_scale = src.scale / factor
    how = "; ".join(h for name, _, h in evidence if name in votes)
    ctx.findings.add(Finding(
        "speed", ctx.signal_key(Signal.VEHICLE_SPEED),
        f"reads {fmt(factor, 3)} x the car's speed ({how}; peak {fmt(np.nanmax(m.speed_mps))}"
        f" m/s as read): the signal is in {unit}",
        _describe_scale(ctx, Signal.VEHICLE_SPEED, true_scale),
        scale_edits(ctx, Signal.VEHICLE_SPEED, true_scale),
    ))  # fmt: skip
    ctx.corrections[Signal.VEHICLE_SPEED] = 1.0 / factor


def _unexplained_speed(ctx: Context, evidence: list[tuple[str, float, str]]) -> None:
    """Two measurements agree on a factor no unit explains: report it as measured."""
    if len(evidence) < 2:
        return
    xs = [x for _, x, _ in evidence]
    if max(xs) / min(xs) > 1 + AGREE or abs(math.log(float(np.mean(xs)))) < math.log(1.1):
        return
    factor = float(np.exp(np.mean(np.log(xs))))
    src = ctx.source(Signal.VEHICLE_SPEED)
    ctx.findings.add(Finding(
        "speed", ctx.signal_key(Signal.VEHICLE_SPEED),
        f"reads {fmt(factor, 3)} x the car's speed ({'; '.join(h for _, _, h in evidence)}),"
        " a factor no unit explains",
        _describe_scale(ctx, Signal.VEHICLE_SPEED, src.scale / factor),
        scale_edits(ctx, Signal.VEHICLE_SPEED, src.scale / factor),
    ))  # fmt: skip
    ctx.corrections[Signal.VEHICLE_SPEED] = 1.0 / factor


# -- accelerometer -------------------------------------------------------------------------

ACCEL_CANDIDATES = {
    "as configured": 1.0,
    "the sign flipped (positive rearward)": -1.0,
    "g read as m/s^2": 1.0 / GRAVITY,
    "m/s^2 read as g": GRAVITY,
    "g read as m/s^2, sign flipped": -1.0 / GRAVITY,
    "m/s^2 read as g, sign flipped": -GRAVITY,
}


def check_accel(ctx: Context) -> None:
    """The accelerometer against dv/dt of the (corrected) speed: sign and gain."""
    m = motion(ctx)
    src = ctx.source(Signal.LONGITUDINAL_ACCEL)
    if m is None or src is None:
        return
    g, r = accel_gain(ctx, m)
    key = ctx.signal_key(Signal.LONGITUDINAL_ACCEL)
    if not math.isfinite(g):
        return
    if abs(r) < 0.5:
        ctx.findings.add(Finding(
            "accel", key,
            f"does not follow dv/dt of vehicle_speed (r = {r:.2f}, gain {fmt(g, 3)}): not the "
            "longitudinal acceleration",
            "map the ESC's longitudinal acceleration signal (or leave longitudinal_accel out)",
        ))  # fmt: skip
        return
    hit = snap(g, ACCEL_CANDIDATES, 0.25)
    if hit is not None and hit[1] == 1.0:
        return
    if hit is None:
        if abs(r) < 0.8 or 0.7 <= g <= 1.4:
            return
        what, factor = f"a gain of {fmt(g, 3)}", g
    else:
        what, factor = hit
    new = src.scale / factor
    ctx.findings.add(Finding(
        "accel", key,
        f"reads {fmt(g, 3)} x dv/dt of vehicle_speed (r = {abs(r):.2f}): {what}",
        _describe_scale(ctx, Signal.LONGITUDINAL_ACCEL, new),
        scale_edits(ctx, Signal.LONGITUDINAL_ACCEL, new),
    ))  # fmt: skip
    ctx.corrections[Signal.LONGITUDINAL_ACCEL] = 1.0 / factor


# -- rotation speeds and the final drive / tyre radius ------------------------------------------

ROTATION_CANDIDATES = {
    "twice the speed (a scale of 2x)": 2.0,
    "half the speed": 0.5,
    "four times the speed": 4.0,
    "a quarter of the speed": 0.25,
    "rad/s read as rpm": 2.0 * math.pi / 60.0,
    "rpm read as rad/s": 60.0 / (2.0 * math.pi),
}


def check_rotation(ctx: Context) -> None:
    """Engine and gearbox input speed against the wheels through the config's gears: a
    factor that a unit or scale explains is that input's; one common to both is the final
    drive over the tyre radius (`check_driveline`)."""
    m = motion(ctx)
    if m is None:
        return
    for signal in (Signal.ENGINE_SPEED, Signal.TURBINE_SPEED):
        src = ctx.source(signal)
        rm = ratio_match(ctx, m, signal) if src is not None else None
        if src is None or rm is None:
            continue
        hit = snap(rm.factor, ROTATION_CANDIDATES, 0.03)
        if hit is None:
            continue
        what, factor = hit
        key = ctx.signal_key(signal)
        new = src.scale / factor
        ctx.findings.add(Finding(
            "rotation", key,
            f"over the wheels it sits on {rm.n} of the config's gear ratios x final drive at "
            f"{fmt(rm.factor, 3)} x: {what}",
            _describe_scale(ctx, signal, new),
            scale_edits(ctx, signal, new),
        ))  # fmt: skip
        ctx.corrections[signal] = 1.0 / factor


def check_driveline(ctx: Context) -> None:
    """What is common to every gear once speeds are right: final drive / tyre radius."""
    m = motion(ctx)
    if m is None:
        return
    rot = _rotation_match(ctx, m)
    if rot is None:
        return
    signal, rm = rot
    k = rm.factor
    if abs(math.log(k)) < math.log(1.015):
        return
    v = ctx.config.vehicle
    fd, r = v.final_drive_ratio, v.tyre_radius_m
    fd_new, r_new = fd * k, r / k
    measured = (
        f"{ctx.signal_key(signal)} over the wheels sits on {rm.n} gears at {fmt(k, 4)} x the "
        f"config's gear ratios x final drive (within {100 * rm.spread_log:.1f} %): final drive /"
        f" tyre radius is {fmt(fd_new / r, 4)} per m, not {fmt(fd / r, 4)}"
    )
    either = f"the final drive is {fmt(fd_new, 4)} or the tyre radius {fmt(r_new, 4)} m"
    if abs(k - 1.0) <= TYRE_RADIUS_PLAUSIBLE:
        edit = Edit(("vehicle", "tyre_radius_m"), round(r_new, 4))
        why = "a tyre's effective radius is what differs by a few %"
    else:
        edit = Edit(("vehicle", "final_drive_ratio"), round(fd_new, 4))
        why = f"a tyre radius is not {100 * abs(k - 1):.0f} % off"
    ctx.findings.add(Finding(
        "driveline", "vehicle",
        f"{measured}: {either} (only their ratio enters the estimate, and the bus gives "
        "neither alone)",
        f"{edit.describe()} ({why}; check it on the car's data sheet)",
        (edit,),
    ))  # fmt: skip
    ctx.driveline_factor = k


__all__ = [
    "UNIT_NAMES",
    "check_accel",
    "check_driveline",
    "check_rotation",
    "check_speed",
    "check_wheels",
    "derivative",
    "gain",
    "scale_edits",
    "snap",
]
