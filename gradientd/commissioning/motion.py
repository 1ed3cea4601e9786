"""The recording as the car's motion: every input held at the speed's frame times, dv/dt,
and the gearbox's ratio from rotation speeds over wheel speed.

In a gear, with the clutch or converter locked, an input shaft's speed over the wheels'
is the gear's ratio times the final drive, exactly: omega_in / omega_wheel = i_g i_f,
omega_wheel = v / r. Over a drive that ratio sits on one value per gear (a peak in its
histogram) and moves only during a shift; the peaks, matched to the config's
gear_ratios x final_drive_ratio up to one common factor, say whether speeds, rotation
speeds and final drive / tyre radius agree, and which gear code is which gear.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gradientd.commissioning.context import Context
from gradientd.samples import Signal

MOVING_MPS = 3.0  # ratios and gains are read above this speed
MIN_DRIVING_S = 20.0  # less driving than this (above MOVING_MPS) gives no physics check
STEADY_LOG = 0.01  # the ratio within 1 % of itself STEADY_S before and after: no shift
STEADY_S = 0.3
BIN_LOG = 0.004  # histogram bins of ln(ratio): 0.4 %
PEAK_MIN_SHARE = 0.02  # a peak holds at least this share of the steady samples...
PEAK_MIN_N = 20  # ... and this many
MATCH_LOG = 0.02  # a peak is a gear when within 2 % of its ratio x the common factor
MIN_GEARS = 3  # peaks on fewer gears than this can match a wrong factor by chance
RPM_PER_RAD_S = 60.0 / (2.0 * math.pi)


@dataclass(frozen=True)
class Motion:
    """Inputs at the speed's frame times (corrections applied)."""

    t_s: np.ndarray
    speed_mps: np.ndarray
    dvdt_mps2: np.ndarray

    @property
    def moving(self) -> np.ndarray:
        return np.isfinite(self.speed_mps) & (self.speed_mps > MOVING_MPS)

    @property
    def driving_s(self) -> float:
        """Time spent above MOVING_MPS (gaps of over a second not counted)."""
        dt = np.diff(self.t_s)
        return float(np.sum(dt[(dt < 1.0) & self.moving[1:]]))


def derivative(t: np.ndarray, x: np.ndarray, window_s: float = 0.5) -> np.ndarray:
    """Central difference over `window_s` (interpolated; NaN-free x assumed)."""
    if t.size < 3:
        return np.full(t.shape, np.nan)
    h = window_s / 2.0
    return (np.interp(t + h, t, x) - np.interp(t - h, t, x)) / window_s


def motion(ctx: Context) -> Motion | None:
    """The speed's time base, with the corrections measured so far (None: no speed, or
    less than MIN_DRIVING_S of driving)."""
    speed = ctx.corrected(Signal.VEHICLE_SPEED)
    if speed is None or speed.t_s.size < 10:
        return None
    ok = np.isfinite(speed.value)
    t, v = speed.t_s[ok], np.abs(speed.value[ok])
    if t.size < 10:
        return None
    m = Motion(t, v, derivative(t, v))
    return m if m.driving_s >= MIN_DRIVING_S else None


def held(ctx: Context, signal: Signal, m: Motion) -> np.ndarray | None:
    """A corrected input held at the motion's times (None: not mapped or not recorded)."""
    s = ctx.corrected(signal)
    return None if s is None else s.at(m.t_s)


def wheel_rpm(speed_mps: np.ndarray, radius_m: float) -> np.ndarray:
    return speed_mps / radius_m * RPM_PER_RAD_S


def rotation_ratio(ctx: Context, m: Motion, signal: Signal) -> np.ndarray | None:
    """The rotation input (rpm) over the wheels' rpm, with the config's tyre radius."""
    rot = held(ctx, signal, m)
    if rot is None:
        return None
    with np.errstate(divide="ignore", invalid="ignore"):
        r = rot / wheel_rpm(m.speed_mps, ctx.config.vehicle.tyre_radius_m)
    r[~m.moving | ~np.isfinite(r) | (r <= 0)] = np.nan
    return r


def steady(t: np.ndarray, ratio: np.ndarray) -> np.ndarray:
    """Samples where the ratio stays within STEADY_LOG of itself STEADY_S before and after."""
    lr = np.log(np.where(np.isfinite(ratio) & (ratio > 0), ratio, np.nan))
    ok = np.isfinite(lr)
    if ok.sum() < 10:
        return np.zeros(t.shape, dtype=bool)
    tt, ll = t[ok], lr[ok]
    before = np.interp(t - STEADY_S, tt, ll)
    after = np.interp(t + STEADY_S, tt, ll)
    return ok & (np.abs(before - lr) < STEADY_LOG) & (np.abs(after - lr) < STEADY_LOG)


@dataclass(frozen=True)
class Peak:
    log_ratio: float
    n: int

    @property
    def ratio(self) -> float:
        return math.exp(self.log_ratio)


def peaks(log_ratio: np.ndarray) -> list[Peak]:
    """The ratio's peaks (the gears it sits in), largest first."""
    x = log_ratio[np.isfinite(log_ratio)]
    if x.size < PEAK_MIN_N:
        return []
    lo, hi = float(x.min()), float(x.max())
    nbins = max(1, math.ceil((hi - lo) / BIN_LOG) + 1)
    hist, edges = np.histogram(x, bins=nbins, range=(lo - BIN_LOG / 2, lo + nbins * BIN_LOG))
    smooth = np.convolve(np.pad(hist, 2), [1, 2, 3, 2, 1], mode="valid") / 9.0
    need = max(PEAK_MIN_N, PEAK_MIN_SHARE * x.size)
    out: list[Peak] = []
    order = np.argsort(smooth)[::-1]
    for i in order:
        if smooth[i] <= 0:
            break
        left = smooth[i - 1] if i > 0 else -1
        right = smooth[i + 1] if i + 1 < smooth.size else -1
        if smooth[i] < left or smooth[i] < right:
            continue
        centre = 0.5 * (edges[i] + edges[i + 1])
        near = x[np.abs(x - centre) < 2.5 * BIN_LOG]
        if near.size < need or any(abs(p.log_ratio - centre) < 4 * BIN_LOG for p in out):
            continue
        out.append(Peak(float(np.median(near)), int(near.size)))
    return out


@dataclass(frozen=True)
class RatioMatch:
    """Peaks matched to the config's gears x final drive, up to a common factor."""

    factor: float  # measured / config's, the same in every matched gear
    gears: dict[int, Peak]  # forward gear (1..N) -> its peak
    peaks: tuple[Peak, ...]
    spread_log: float  # the matched peaks' scatter about the common factor

    @property
    def n(self) -> int:
        return len(self.gears)


def expected_ratios(ctx: Context) -> dict[int, float]:
    """gear -> gear ratio x final drive, from the config."""
    v = ctx.config.vehicle
    return {g: r * v.final_drive_ratio for g, r in enumerate(v.gear_ratios, start=1)}


def match(found: list[Peak], expected: dict[int, float]) -> RatioMatch | None:
    """The common factor that puts most peaks on a gear (at least MIN_GEARS, or every
    gear of a gearbox with fewer; None: no such)."""
    need = min(MIN_GEARS, len(expected))
    if len(found) < need or need < 2:
        return None
    e = {g: math.log(r) for g, r in expected.items()}
    best: tuple[tuple[int, int, float], float, dict[int, Peak]] | None = None
    for p in found:
        for le in e.values():
            k = p.log_ratio - le
            gears: dict[int, Peak] = {}
            for q in found:
                g, d = min(((g, abs(q.log_ratio - k - lg)) for g, lg in e.items()),
                           key=lambda x: x[1])  # fmt: skip
                if d < MATCH_LOG and (g not in gears or gears[g].n < q.n):
                    gears[g] = q
            if len(gears) < need:
                continue
            res = [q.log_ratio - e[g] for g, q in gears.items()]
            kk = float(np.average(res, weights=[q.n for q in gears.values()]))
            spread = float(np.max(np.abs(np.array(res) - kk)))
            score = (len(gears), sum(q.n for q in gears.values()), -spread)
            if best is None or score > best[0]:
                best = (score, kk, gears)
    if best is None:
        return None
    (_, _, neg_spread), k, gears = best
    return RatioMatch(math.exp(k), dict(sorted(gears.items())), tuple(found), -neg_spread)


def ratio_match(ctx: Context, m: Motion, signal: Signal) -> RatioMatch | None:
    """The rotation input's peaks matched to the config's gears (None: not enough)."""
    if ctx.config.vehicle.transmission == "cvt":
        return None
    r = rotation_ratio(ctx, m, signal)
    if r is None:
        return None
    ok = steady(m.t_s, r)
    return match(peaks(np.log(r[ok])), expected_ratios(ctx))
