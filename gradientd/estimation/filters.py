"""A causal least-squares differentiator for irregular, quantised samples, and its batch twin.

`SlopeWindow` fits a straight line, over the actual timestamps, to the samples of the
last ``window_s`` seconds (at most ``max_samples`` of them) and returns its slope.
A 0.01 km/h speed step (0.0028 m/s) at 20 ms gives 0.14 m/s^2 jumps in a naive
difference; the least-squares slope over N samples spanning T seconds has a
quantisation noise of about q / sqrt(12) * sqrt(12 / (N T^2)), 0.0011 m/s^2 for
T = 0.5 s at 50 Hz, and timestamp jitter is handled because the real times are used.

Lag: for evenly spaced samples the fitted slope is exactly the derivative at the
window's mean time for any quadratic signal, so the group delay is (t_k - mean t),
about window_s / 2 (0.25 s for the default 0.5 s). In the frequency domain it is a
parabolic-weighted moving average of the true derivative: measured gain 0.9 at
f = 0.32 / T, -3 dB (0.707) at f = 0.58 / T (1.2 Hz for T = 0.5 s at 50 Hz), and it
falls to about 2 % near 1.43 / T (tests/estimation/test_filters.py checks these figures).

The estimator must give the model's flat-road acceleration the SAME lag, or every
acceleration transient reads as gradient. It does so by integrating the predicted
acceleration to a "flat-road speed" u(t) (trapezoid rule at the speed samples) and
feeding u through the very same window as v: slope(u) - slope(v) = slope(u - v),
one linear operator on both sides of g sin(theta) = a_flat - a_meas. Both channels
share the time weights, so the second one costs little.
"""

from __future__ import annotations

from collections import deque
from operator import mul

import numpy as np

__all__ = [
    "MIN_SPAN_S",
    "RangeWindow",
    "SlopeWindow",
    "range_window_batch",
    "slope_window_batch",
    "window_starts",
]

# A window must span at least this long, or the slope is not defined (no division by ~0).
MIN_SPAN_S = 1e-3


class SlopeWindow:
    """Streaming least-squares slopes of two channels y1(t), y2(t) over a sliding time window."""

    __slots__ = ("_t", "_y1", "_y2", "window_s")

    def __init__(self, window_s: float, max_samples: int) -> None:
        self.window_s = float(window_s)
        self._t: deque[float] = deque(maxlen=max_samples)
        self._y1: deque[float] = deque(maxlen=max_samples)
        self._y2: deque[float] = deque(maxlen=max_samples)

    def reset(self) -> None:
        """Forget all samples (after a gap or an input fault)."""
        self._t.clear()
        self._y1.clear()
        self._y2.clear()

    def __len__(self) -> int:
        return len(self._t)

    def push(self, t_s: float, y1: float, y2: float) -> None:
        """Add a sample; times must be non-decreasing. Drops samples older than the window."""
        ts, a, b = self._t, self._y1, self._y2
        ts.append(t_s)
        a.append(y1)
        b.append(y2)
        cut = t_s - self.window_s
        while len(ts) > 1 and ts[0] <= cut:
            ts.popleft()
            a.popleft()
            b.popleft()

    def span_s(self) -> float:
        """Time between the oldest and the newest sample in the window."""
        return self._t[-1] - self._t[0] if self._t else 0.0

    def slopes(self) -> tuple[float, float] | None:
        """(dy1/dt, dy2/dt) by least squares, or None if the window is too short."""
        ts = self._t
        n = len(ts)
        if n < 2:
            return None
        tk = ts[-1]
        if not tk - ts[0] >= MIN_SPAN_S:
            return None
        # Times relative to the newest sample: exact differences even for epoch times.
        d = [x - tk for x in ts]
        dbar = sum(d) / n
        e = [x - dbar for x in d]
        s = sum(map(mul, e, e))
        return sum(map(mul, e, self._y1)) / s, sum(map(mul, e, self._y2)) / s


class RangeWindow:
    """max - min of one channel over a sliding time window (monotonic deques: O(1) a
    sample on average)."""

    __slots__ = ("_hi", "_lo", "window_s")

    def __init__(self, window_s: float) -> None:
        self.window_s = float(window_s)
        self._hi: deque[tuple[float, float]] = deque()
        self._lo: deque[tuple[float, float]] = deque()

    def reset(self) -> None:
        self._hi.clear()
        self._lo.clear()

    def push(self, t_s: float, x: float) -> float:
        """Add a sample; the range of the samples within (t_s - window_s, t_s] (the new
        one always counts, also where t_s - window_s rounds to t_s)."""
        hi, lo = self._hi, self._lo
        while hi and hi[-1][1] <= x:
            hi.pop()
        hi.append((t_s, x))
        while lo and lo[-1][1] >= x:
            lo.pop()
        lo.append((t_s, x))
        cut = t_s - self.window_s
        while len(hi) > 1 and hi[0][0] <= cut:
            hi.popleft()
        while len(lo) > 1 and lo[0][0] <= cut:
            lo.popleft()
        return hi[0][1] - lo[0][1]


def range_window_batch(
    t_s: np.ndarray, x: np.ndarray, window_s: float, segment_start: np.ndarray
) -> np.ndarray:
    """`RangeWindow.push` over arrays: max - min of x over (t - window_s, t] within each
    row's segment (segment_start: its first row)."""
    n = len(t_s)
    if n == 0:
        return np.zeros(0)
    rows = np.arange(n)
    first = np.searchsorted(t_s, t_s - window_s, side="right")
    first = np.minimum(np.maximum(first, segment_start), rows)  # the row itself counts
    out = np.empty(n)
    # windows hold few rows: each row's span as a column block, in chunks of rows so that
    # the (rows x span) block stays small
    span = int(np.max(rows - first)) + 1
    chunk = max(1, (1 << 22) // span)
    for c0 in range(0, n, chunk):
        r = rows[c0 : c0 + chunk]
        idx = r[:, None] - np.arange(span)[None, :]
        ok = idx >= first[r][:, None]
        vals = x[np.maximum(idx, 0)]
        hi = np.where(ok, vals, -np.inf).max(axis=1)
        lo = np.where(ok, vals, np.inf).min(axis=1)
        out[c0 : c0 + chunk] = hi - lo
    return out


def window_starts(
    t_s: np.ndarray, segment_start: np.ndarray, window_s: float, max_samples: int
) -> np.ndarray:
    """First row index of each row's window, as `SlopeWindow` would hold it.

    segment_start[k] is the row where the current run of contiguous samples began
    (the window is reset there); t_s must be non-decreasing.
    """
    k = np.arange(len(t_s))
    by_time = np.searchsorted(t_s, t_s - window_s, side="right")
    start = np.maximum(np.maximum(by_time, segment_start), k - max_samples + 1)
    return np.minimum(start, k)


def slope_window_batch(
    t_s: np.ndarray, y1: np.ndarray, y2: np.ndarray, start: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Vectorised `SlopeWindow.slopes` for every row k over rows start[k]..k.

    Returns (slope1, slope2, ok); where not ok the slopes are 0. The sums run over the
    window positions oldest first, in the same order as the streaming filter.
    """
    m = len(t_s)
    k = np.arange(m)
    n = k - start + 1
    tk = t_s
    ok = (n >= 2) & (tk - t_s[start] >= MIN_SPAN_S)
    width = int(n.max()) if m else 0
    acc = np.zeros(m)
    for j in range(width):
        idx = start + j
        inside = idx <= k
        acc += np.where(inside, t_s[np.where(inside, idx, k)] - tk, 0.0)
    dbar = acc / n
    s = np.zeros(m)
    s1 = np.zeros(m)
    s2 = np.zeros(m)
    for j in range(width):
        idx = start + j
        inside = idx <= k
        ic = np.where(inside, idx, k)
        e = np.where(inside, (t_s[ic] - tk) - dbar, 0.0)
        s += e * e
        s1 += e * y1[ic]
        s2 += e * y2[ic]
    safe = np.where(ok, s, 1.0)
    return np.where(ok, s1 / safe, 0.0), np.where(ok, s2 / safe, 0.0), ok


# The shortest time base a rate is judged over (s). Frames come in bursts (a guest or a
# reader thread descheduled, a USB adapter's or a gateway's batches): rows a fraction of
# a millisecond apart, where a pressure's noise between two of them read as a rate of
# thousands of bar/s (issue #29's HIL: 11-18 % of a drive's rows gated out live and not
# in the log's replay). Half a cycle of a 20 ms message: rows that come at their cycle
# are judged over their own spacing, as before.
RATE_BASE_S = 0.01


def rate_exceeded(
    t_s: float, x: float, t_ref: float, x_ref: float, rate: float, max_gap_s: float = 0.2
) -> tuple[bool, float, float]:
    """Is x moving faster than rate (per s) since the reference (t_ref, x_ref), judged over
    at least RATE_BASE_S? Returns (fast, the new reference): it moves on once RATE_BASE_S
    old, and restarts after a gap longer than max_gap_s or time going back."""
    dt = t_s - t_ref
    if not 0.0 <= dt <= max_gap_s:
        return False, t_s, x
    fast = abs(x - x_ref) > rate * (dt if dt > RATE_BASE_S else RATE_BASE_S)
    if dt >= RATE_BASE_S:
        return fast, t_s, x
    return fast, t_ref, x_ref
