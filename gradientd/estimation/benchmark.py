"""The paper's gradient benchmark (section II-III): inclinometer with acceleration correction.

An accelerometer-type inclinometer reads the specific force along the car's axis,
g sin(theta_incl) = g sin(theta) + a (+ body pitch, itself about proportional to a),
plus vibration. The benchmark low-pass filters it and subtracts the acceleration
derived from the CAN speed times a gain that also absorbs pitch, then removes the
offset found on a level stretch:

    theta_bench = asin((LP[g sin(incl)] - gain * LP'[v]) / g) - zero

Both LP[.] and LP'[.] are the same least-squares window of gradientd.estimation.filters (the
inclinometer's specific force is integrated, then differentiated like the speed), so
both terms carry the same lag. Used as the reference for calibration (eta) and for
validation in replay; it is not part of the estimator.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from gradientd.estimation.filters import SlopeWindow, slope_window_batch, window_starts
from gradientd.model.params import GRAVITY_MPS2
from gradientd.samples import Sample, Signal

__all__ = [
    "BenchmarkParams",
    "BenchmarkResult",
    "GradientBenchmark",
    "benchmark_batch",
    "calibrate_benchmark",
]


@dataclass(frozen=True)
class BenchmarkParams:
    """Benchmark tuning: low-pass window, correction gain and the level-road zero."""

    window_s: float = 1.0  # the low-pass (least-squares) window, lag about window_s / 2
    max_samples: int = 256
    gain: float = 1.0  # acceleration correction gain (1 + pitch per unit acceleration)
    zero_deg: float = 0.0  # inclinometer reading on a level road after correction
    max_gap_s: float = 0.5  # an inclinometer or speed gap longer than this restarts the filter


@dataclass(frozen=True)
class BenchmarkResult:
    """One row per vehicle_speed sample."""

    t_s: np.ndarray
    grade_deg: np.ndarray  # 0 where not ok
    ok: np.ndarray
    accel_mps2: np.ndarray  # low-passed derivative of the CAN speed
    specific_force_mps2: np.ndarray  # low-passed g sin(inclinometer)


def _accept(t: float, x: float, latest: float) -> bool:
    return math.isfinite(t) and math.isfinite(x) and t >= latest


class GradientBenchmark:
    """Streaming benchmark: push samples; each speed sample returns the benchmark or None."""

    __slots__ = ("_f", "_int", "_latest", "_seg", "_t_incl", "_t_speed", "_window", "params")

    def __init__(self, params: BenchmarkParams = BenchmarkParams()) -> None:
        self.params = params
        self._window = SlopeWindow(params.window_s, params.max_samples)
        self.reset()

    def reset(self) -> None:
        self._window.reset()
        self._latest = -math.inf
        self._t_incl = -math.inf  # time of the last inclinometer sample
        self._f = 0.0  # its specific force g sin(incl)
        self._int = 0.0  # integral of the specific force up to _t_incl
        self._t_speed = -math.inf
        self._seg = False  # is the window continuing a contiguous run?

    def push(self, sample: Sample) -> float | None:
        """Returns the benchmark gradient (deg) at each usable speed sample, else None."""
        t, x = sample.t_s, sample.value
        if not _accept(t, x, self._latest):
            return None
        if sample.signal is Signal.INCLINOMETER:
            if not -90.0 <= x <= 90.0:
                return None
            self._latest = t
            f = GRAVITY_MPS2 * math.sin(math.radians(x))
            if t - self._t_incl <= self.params.max_gap_s:
                self._int += 0.5 * (self._f + f) * (t - self._t_incl)
            self._t_incl, self._f = t, f
            return None
        if sample.signal is not Signal.VEHICLE_SPEED:
            return None
        self._latest = t
        gap = self.params.max_gap_s
        fresh = t - self._t_incl <= gap
        if not fresh:
            self._window.reset()
            self._seg = False
            self._t_speed = t
            return None
        if not (self._seg and t - self._t_speed <= gap):
            self._window.reset()
        self._seg = True
        self._t_speed = t
        self._window.push(t, x, self._int + self._f * (t - self._t_incl))
        slopes = self._window.slopes()
        if slopes is None:
            return None
        return _grade(slopes[1], slopes[0], self.params)


def _grade(force: float, accel: float, p: BenchmarkParams) -> float:
    s = (force - p.gain * accel) / GRAVITY_MPS2
    s = 1.0 if s > 1.0 else (-1.0 if s < -1.0 else s)
    return math.degrees(math.asin(s)) - p.zero_deg


def benchmark_batch(
    samples: Sequence[Sample], params: BenchmarkParams = BenchmarkParams()
) -> BenchmarkResult:
    """The numpy twin of GradientBenchmark over a whole sequence of samples."""
    n = len(samples)
    t = np.fromiter((s.t_s for s in samples), float, n)
    x = np.fromiter((s.value for s in samples), float, n)
    incl = np.fromiter((s.signal is Signal.INCLINOMETER for s in samples), bool, n)
    spd = np.fromiter((s.signal is Signal.VEHICLE_SPEED for s in samples), bool, n)
    with np.errstate(all="ignore"):
        cand = np.isfinite(t) & np.isfinite(x) & (spd | (incl & (x >= -90.0) & (x <= 90.0)))
        run = np.maximum.accumulate(np.where(cand, t, -np.inf)) if n else t
        prev = np.concatenate(([-np.inf], run[:-1])) if n else t
        acc = cand & (t >= prev)
        ta, xa, ia = t[acc], x[acc], incl[acc]
        # inclinometer: specific force and its trapezoid integral (reset across gaps)
        ti = ta[ia]
        f = GRAVITY_MPS2 * np.sin(np.radians(xa[ia]))
        dti = np.diff(ti, prepend=-np.inf)
        f_prev = np.concatenate(([0.0], f[:-1]))
        inc = np.where(dti <= params.max_gap_s, 0.5 * (f_prev + f) * dti, 0.0)
        integral = np.cumsum(inc)
        # speed rows, with the last inclinometer sample before each
        last_i = np.maximum.accumulate(np.where(ia, np.cumsum(ia) - 1, -1))
        rows = np.flatnonzero(~ia)
        tr, v = ta[rows], xa[rows]
        j = last_i[rows]
        have = j >= 0
        jc = np.maximum(j, 0)
        t_incl = np.where(have, ti[jc] if len(ti) else 0.0, -np.inf)
        fresh = tr - t_incl <= params.max_gap_s
        y = np.where(fresh, (integral[jc] + f[jc] * (tr - t_incl)) if len(ti) else 0.0, 0.0)
        m = len(rows)
        dts = np.diff(tr, prepend=-np.inf)
        prev_fresh = np.concatenate(([False], fresh[:-1])) if m else fresh
        continuing = fresh & prev_fresh & (dts <= params.max_gap_s)
        k = np.arange(m)
        seg = np.maximum.accumulate(np.where(fresh & ~continuing, k, -1)) if m else k
        seg = np.where(fresh, seg, k)
        starts = window_starts(tr, seg, params.window_s, params.max_samples)
        a, force, ok = slope_window_batch(tr, v, y, starts)
        ok &= fresh
        s = np.clip((force - params.gain * a) / GRAVITY_MPS2, -1.0, 1.0)
        grade = np.degrees(np.arcsin(s)) - params.zero_deg
    return BenchmarkResult(tr, np.where(ok, grade, 0.0), ok, a, force)


def calibrate_benchmark(
    result: BenchmarkResult, level: np.ndarray, params: BenchmarkParams = BenchmarkParams()
) -> BenchmarkParams:
    """Fit gain and zero on rows known to be level: LP[g sin incl] = gain * a + g sin(zero).

    The gain needs acceleration and deceleration on the level stretch; with too little
    (std of a below 0.05 m/s^2) only the zero is fitted and the gain is kept.
    """
    sel = np.asarray(level, bool) & result.ok
    if sel.sum() < 10:
        raise ValueError("need at least 10 benchmark rows on the level stretch")
    a = result.accel_mps2[sel]
    f = result.specific_force_mps2[sel]
    if np.std(a) >= 0.05:
        gain, c = np.polyfit(a, f, 1)
    else:
        gain = params.gain
        c = float(np.mean(f - gain * a))
    zero = math.degrees(math.asin(max(-1.0, min(1.0, c / GRAVITY_MPS2))))
    return BenchmarkParams(params.window_s, params.max_samples, float(gain), zero, params.max_gap_s)
