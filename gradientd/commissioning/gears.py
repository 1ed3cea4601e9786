"""The gear signal against the ratio the gearbox shows: which code is which gear.

While a gear is engaged and nothing slips, input shaft (or engine) speed over wheel speed
is that gear's ratio times the final drive (gradientd.commissioning.motion). Each code
the gear signal sends while the ratio is steady is learned as the gear whose ratio it
sits on (after the common factor the peaks share); codes the config maps to another gear
are a wrong table (off by one: counted from 0), and a signal that keeps one code while
the ratio takes several is not the gear: then every integer signal of the recording's
messages is tried, and the one whose codes split the ratio into its gears is named.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from gradientd.commissioning.context import Context
from gradientd.commissioning.findings import DELETE, Edit, Finding, fmt, pct
from gradientd.commissioning.inputs import hold
from gradientd.commissioning.motion import (
    MATCH_LOG,
    Motion,
    RatioMatch,
    expected_ratios,
    match,
    motion,
    peaks,
    rotation_ratio,
    steady,
)
from gradientd.samples import Gear, Signal

MIN_CODE_SAMPLES = 15  # steady samples a code needs before it is learned
LEARN_LOG = 1.5 * MATCH_LOG  # a code is a gear when its ratio is this close
SUBSTITUTE_SCORE = 0.9  # a substitute gear signal explains this share of the steady samples
_NAMES = {int(Gear.NEUTRAL): "neutral", int(Gear.REVERSE): "reverse",
          int(Gear.SHIFTING): "shifting"}  # fmt: skip


@dataclass(frozen=True)
class Learned:
    """One code of a gear signal, as the ratio shows it."""

    code: int
    gear: int | None  # forward gear 1..N, or None: its ratio is no gear's
    n: int
    ratio: float  # the ratio (x the config's final drive, corrected) it sits on
    purity: float  # share of its steady samples on that ratio


@dataclass(frozen=True)
class _Ratio:
    """The steady samples: ln(ratio) and the gear each one's ratio is nearest to."""

    t_s: np.ndarray
    log_ratio: np.ndarray  # at the steady samples
    gear: np.ndarray  # nearest forward gear of each (0: none within LEARN_LOG)
    match: RatioMatch
    expected_log: dict[int, float]  # gear -> ln(ratio x final drive x common factor)


def _ratio(ctx: Context, m: Motion) -> _Ratio | None:
    signal = Signal.TURBINE_SPEED if Signal.TURBINE_SPEED in ctx.inputs else Signal.ENGINE_SPEED
    r = rotation_ratio(ctx, m, signal)
    if r is None:
        return None
    ok = steady(m.t_s, r)
    lr = np.log(r[ok])
    rm = match(peaks(lr), expected_ratios(ctx))
    if rm is None:
        return None
    e = {g: math.log(x * rm.factor) for g, x in expected_ratios(ctx).items()}
    gears, le = np.array(list(e)), np.array(list(e.values()))
    d = np.abs(lr[:, None] - le[None, :])
    nearest = np.where(d.min(axis=1) < LEARN_LOG, gears[np.argmin(d, axis=1)], 0)
    return _Ratio(m.t_s[ok], lr, nearest, rm, e)


def learn(codes: np.ndarray, ratio: _Ratio) -> dict[int, Learned]:
    """code -> the gear it sits on, for codes with enough steady samples."""
    out: dict[int, Learned] = {}
    for c in np.unique(codes):
        sel = codes == c
        if sel.sum() < MIN_CODE_SAMPLES or not math.isfinite(float(c)):
            continue
        x = ratio.log_ratio[sel]
        top = peaks(x)
        mode = top[0].log_ratio if top else float(np.median(x))
        purity = float(np.mean(np.abs(x - mode) < MATCH_LOG))
        g, d = min(((g, abs(mode - le)) for g, le in ratio.expected_log.items()),
                   key=lambda kv: kv[1])  # fmt: skip
        gear = g if d < LEARN_LOG and purity >= 0.6 else None
        out[int(c)] = Learned(int(c), gear, int(sel.sum()), math.exp(mode), purity)
    return out


def _score(learned: Mapping[int, Learned], codes: np.ndarray, ratio: _Ratio) -> float:
    """The share of steady samples whose code's gear is the gear their ratio shows."""
    table = {c: lv.gear for c, lv in learned.items() if lv.gear is not None}
    if len(set(table.values())) < 2 or len(set(table.values())) != len(table):
        return 0.0
    code_gear = np.array([table.get(int(c), -1) for c in codes])
    return float(np.mean(code_gear == ratio.gear))


def check_gear(ctx: Context) -> None:
    """The mapped gear's codes against the ratios, or a substitute when it is stuck."""
    if ctx.config.vehicle.transmission == "cvt":
        return
    src = ctx.source(Signal.GEAR)
    m = motion(ctx)
    if src is None or m is None:
        return
    ratio = _ratio(ctx, m)
    if ratio is None:
        return
    series = ctx.inputs.get(Signal.GEAR)
    codes = series.code_at(ratio.t_s) if series is not None else np.full(ratio.t_s.shape, -1.0)
    fin = np.isfinite(codes)
    learned = _pulling(ctx, src, learn(codes[fin], _subset(ratio, fin)), codes[fin],
                       ratio.t_s[fin])  # fmt: skip
    busy = [lv for lv in learned.values() if lv.n >= MIN_CODE_SAMPLES]
    if len(busy) <= 1:
        _stuck(ctx, src, ratio, busy[0] if busy else None)
        return
    _codes(ctx, src, learned)


def _pulling(
    ctx: Context, src: Any, learned: dict[int, Learned], codes: np.ndarray, t_s: np.ndarray
) -> dict[int, Learned]:
    """A code the config maps to neutral, park or reverse is relearned as a forward gear
    only while the engine pulls through it: with the clutch open, a DCT's input shaft (or
    a gearbox's turbine) still turns with the wheels through a gear that is engaged and
    shows its ratio, while the engine idles (braking or coasting in N)."""
    n_fwd = ctx.config.vehicle.forward_gears
    torque = ctx.corrected(Signal.ENGINE_TORQUE)
    tq = torque.at(t_s) if torque is not None else None
    engine = ctx.config.vehicle.engine
    full = (engine.max_torque_nm if engine is not None
            else float(np.nanpercentile(tq, 99)) if tq is not None else math.nan)  # fmt: skip
    out = dict(learned)
    for c, lv in learned.items():
        target = src.gear_codes.get(c)
        if lv.gear is None or target is None or 1 <= target <= n_fwd:
            continue
        pulls = tq is not None and float(np.nanmedian(tq[codes == c])) > 0.15 * full
        if not pulls:
            out[c] = Learned(lv.code, None, lv.n, lv.ratio, lv.purity)
    return out


def _subset(ratio: _Ratio, keep: np.ndarray) -> _Ratio:
    return _Ratio(ratio.t_s[keep], ratio.log_ratio[keep], ratio.gear[keep], ratio.match,
                  ratio.expected_log)  # fmt: skip


def _gear_name(code: int) -> Any:
    return _NAMES.get(code, code)


def _table_text(table: Mapping[int, Any]) -> str:
    return "{" + ", ".join(f"{c}: {t}" for c, t in sorted(table.items())) + "}"


def _codes(ctx: Context, src: Any, learned: Mapping[int, Learned]) -> None:
    """Learned codes the config maps to another gear: the corrected table."""
    table = dict(src.gear_codes)
    wrong = {c: lv for c, lv in learned.items()
             if lv.gear is not None and table.get(c) != lv.gear}  # fmt: skip
    if not wrong:
        return
    n_fwd = ctx.config.vehicle.forward_gears
    shifts = {lv.gear - table[c] for c, lv in learned.items()
              if lv.gear is not None and 1 <= table.get(c, 0) <= n_fwd}  # fmt: skip
    new: dict[int, int] = {}
    learned_gears = {lv.gear for lv in learned.values() if lv.gear is not None}
    for code, target in table.items():
        if code in learned and learned[code].gear is not None:
            continue
        if 1 <= target <= n_fwd and len(shifts) == 1:
            (d,) = shifts
            if 1 <= target + d <= n_fwd and target + d not in learned_gears:
                new[code] = target + d
            continue
        if 1 <= target <= n_fwd and target in learned_gears:
            continue  # another code is that gear
        new[code] = target
    for c, lv in learned.items():
        if lv.gear is not None:
            new[c] = lv.gear
    named = {c: _gear_name(g) for c, g in sorted(new.items())}
    shown = ", ".join(f"{c} is gear {lv.gear} (ratio {fmt(lv.ratio, 4)})"
                      for c, lv in sorted(learned.items()) if lv.gear is not None)  # fmt: skip
    read = ", ".join(f"{c} as {_gear_name(table[c]) if c in table else 'nothing'}"
                     for c in sorted(wrong))  # fmt: skip
    off = ""
    if len(shifts) == 1 and (d := next(iter(shifts))) != 0:
        off = f" (off by {abs(d)}: the signal counts from {0 if d > 0 else 2})"
    key = ctx.signal_key(Signal.GEAR)
    ctx.findings.add(Finding(
        "gear", key,
        f"{src.message}.{src.dbc_signals[0]}: code {shown}; the config reads {read}{off}",
        f"gears: {_table_text(named)}",
        (Edit(("signals", key, "gears"), named),),
    ))  # fmt: skip


def _stuck(ctx: Context, src: Any, ratio: _Ratio, only: Learned | None) -> None:
    """The gear signal holds one code while the ratio shows several gears."""
    key = ctx.signal_key(Signal.GEAR)
    gears = ", ".join(f"{g} ({fmt(p.ratio, 4)})" for g, p in ratio.match.gears.items())
    held = f"stays {only.code}" if only is not None else "never arrives"
    what = (f"{src.message}.{src.dbc_signals[0]} {held} while the ratio shows "
            f"{ratio.match.n} gears: {gears}")  # fmt: skip
    best = _substitute(ctx, src, ratio)
    if best is None:
        ctx.findings.add(Finding(
            "gear", key, f"{what}; no integer signal of the recording tracks them",
            "map the gear engaged (or target gear) signal of this car",
        ))  # fmt: skip
        return
    message, signal, learned, score = best
    table = {c: lv.gear for c, lv in sorted(learned.items()) if lv.gear is not None}
    base = ("signals", key)
    edits: list[Edit] = []
    if message != src.message:
        edits.append(Edit((*base, "message"), message))
        entry = ctx.signal_entry(Signal.GEAR)
        edits += [Edit((*base, k), DELETE) for k in entry
                  if k not in ("message", "signal", "gears", "timeout_s")]  # fmt: skip
    edits.append(Edit((*base, "signal"), signal))
    edits.append(Edit((*base, "gears"), dict(table)))
    ctx.findings.add(Finding(
        "gear", key,
        f"{what}; {message}.{signal} tracks them on {pct(score)} of the steady samples "
        f"(codes {_table_text(table)}; codes not seen while moving, e.g. park, neutral, "
        "reverse, give no sample until mapped)",
        f"message: {message}, signal: {signal}, gears: {_table_text(table)}",
        tuple(edits),
    ))  # fmt: skip


def _substitute(
    ctx: Context, src: Any, ratio: _Ratio
) -> tuple[str, str, dict[int, Learned], float] | None:
    """The recording's integer signal whose codes best split the ratio into its gears."""
    best: tuple[str, str, dict[int, Learned], float] | None = None
    span = ctx.recording.span_s
    for name, frames in ctx.recording.messages.items():
        if not frames.n or frames.message.length > 8:
            continue
        if frames.n < 3 or (frames.t_s[-1] - frames.t_s[0]) < 0.5 * span:
            continue
        for sig in frames.message.signals:
            if (name, sig.name) == (src.message, src.dbc_signals[0]):
                continue
            if sig.is_float or sig.multiplexer_ids or sig.length > 8 or sig.length < 2:
                continue
            codes = hold(frames.t_s, frames.raw(sig.name).astype(float), ratio.t_s)
            ok = np.isfinite(codes)
            if np.unique(codes[ok]).size < 2:
                continue
            learned = learn(codes[ok], _subset(ratio, ok))
            score = _score(learned, codes[ok], _subset(ratio, ok)) * float(ok.mean())
            if score >= SUBSTITUTE_SCORE and (best is None or score > best[3]):
                best = (name, sig.name, learned, score)
    return best
