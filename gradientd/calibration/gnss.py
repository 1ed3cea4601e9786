"""GNSS as the calibration's reference: the road's gradient and the wheel speeds' scale.

A plain GNSS module's altitude wanders by metres over minutes (ionosphere, multipath,
geometry), with a little white noise on top, and now and then the fix is lost; its
position is off by a metre or two, wandering too. The wheel odometer (the integral of
the wheel speed) is smooth and exact over metres but off in scale by the tyres' rolling
radius against the one the ABS module assumes, and by their slip. So:

- `speed_scale`: k = odometer distance / road distance (> 1: the wheel speeds read
  fast), from the GNSS path's tangent against the odometer, d(east, north)/d(odometer),
  by a local quadratic over +/-`path_half_m` of odometer (a tangent, not a chord:
  neither a bend nor the position noise shortens it), where the car is fast and the
  path nearly straight, over cos(grade). The effective rolling radius is the ABS
  module's radius / k.
- `grade_profile`: the altitude over road distance (odometer / k) binned every `bin_m`
  (a stop's thousand fixes are one place, not a thousand), then a local linear fit with
  Gaussian weights (one-sigma `half_window_m / 2`), Huber re-weighted against a bad fix,
  gives dh/ds = sin(grade) at every bin (a bin more than 3 k sigma off its local fit is
  left out). The long baseline is what makes it usable: the
  altitude's slow error of sigma_h changes by about sigma_h sqrt(2 dt / tau) over dt,
  a few tenths of a degree of slope over a hundred metres, independent of the driving
  and zero on average; a reference for fits that average over many windows, not for one
  sample. A bin without enough fixes on both sides (loss of fix, the drive's ends) has
  none (NaN). The fit's slope is a linear function of the altitudes, so it is a
  weighted average of the road's sin(grade) over the window: `GradeProfile.smooth`
  applies the very same weights to anything else given per row (a model's gradient),
  which is how gradientd.calibration.gnss_fit compares model and GNSS without the
  smoothing's error (a crest, a sag, the steep bit of a hill: flattened on both sides).

Fixes come from the bus (`fixes_from_samples`: the `latitude`, `longitude`, `altitude`
and `gnss_fix` signals of the config) or from a track file beside the log
(gradientd.calibration.tracks: GPX, NMEA, CSV), on the log's clock.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from gradientd.samples import Sample, Signal

__all__ = [
    "GnssFixes",
    "GradeProfile",
    "GradeSettings",
    "SpeedScale",
    "fixes_from_samples",
    "grade_profile",
    "odometer_m",
    "speed_scale",
]

WGS84_A_M = 6_378_137.0  # semi-major axis
WGS84_E2 = 6.69437999014e-3  # first eccentricity squared


@dataclass(frozen=True)
class GnssFixes:
    """GNSS solutions on the log's clock; fix quality 0 = no fix (the values then are not
    a solution: a receiver holds its last one)."""

    t_s: np.ndarray
    lat_deg: np.ndarray
    lon_deg: np.ndarray
    alt_m: np.ndarray
    fix: np.ndarray  # quality code, 0 no fix

    def __post_init__(self) -> None:
        n = len(self.t_s)
        if any(len(a) != n for a in (self.lat_deg, self.lon_deg, self.alt_m, self.fix)):
            raise ValueError("GNSS fixes: arrays of different lengths")

    def __len__(self) -> int:
        return len(self.t_s)

    def select(self, keep: np.ndarray) -> GnssFixes:
        return GnssFixes(self.t_s[keep], self.lat_deg[keep], self.lon_deg[keep],
                         self.alt_m[keep], self.fix[keep])  # fmt: skip

    def shifted(self, offset_s: float) -> GnssFixes:
        return GnssFixes(self.t_s + offset_s, self.lat_deg, self.lon_deg, self.alt_m, self.fix)

    def good(self) -> GnssFixes:
        """The fixes that are new solutions, in time order: quality > 0, finite, and not
        a repeat of the one before (a receiver without a fix repeats its last one; so do
        logs that hold a message's values)."""
        o = np.argsort(self.t_s, kind="stable")
        s = self.select(o)
        t, lat, lon, alt = s.t_s, s.lat_deg, s.lon_deg, s.alt_m
        ok = (s.fix > 0) & np.isfinite(t) & np.isfinite(lat) & np.isfinite(lon)
        idx = np.flatnonzero(ok & np.isfinite(alt))
        keep = np.ones(len(idx), bool)
        if len(idx) > 1:
            a, b = idx[1:], idx[:-1]
            same = (lat[a] == lat[b]) & (lon[a] == lon[b]) & (alt[a] == alt[b])
            keep[1:] = ~same & (t[a] > t[b])
        return s.select(idx[keep])

    def east_north_m(self) -> tuple[np.ndarray, np.ndarray]:
        """A local east/north plane at the first fix, with the WGS84 ellipsoid's radii of
        curvature there (a sphere's radius is 0.1-0.3 % off them at mid latitudes: as much
        as the tyre fit is after)."""
        if not len(self.t_s):
            return np.zeros(0), np.zeros(0)
        lat0, lon0 = math.radians(self.lat_deg[0]), math.radians(self.lon_deg[0])
        w = math.sqrt(1.0 - WGS84_E2 * math.sin(lat0) ** 2)
        r_north = WGS84_A_M * (1.0 - WGS84_E2) / w**3  # meridian
        r_east = WGS84_A_M / w * math.cos(lat0)  # prime vertical, times cos(latitude)
        lat, lon = np.radians(self.lat_deg), np.radians(self.lon_deg)
        return r_east * np.unwrap(lon - lon0), r_north * (lat - lat0)


_POSITION = (Signal.LATITUDE, Signal.LONGITUDE, Signal.ALTITUDE, Signal.GNSS_FIX)


def fixes_from_samples(samples: Sequence[Sample], pair_s: float = 0.05) -> GnssFixes | None:
    """The GNSS solutions among a drive's decoded samples (None without an altitude).

    One solution per altitude sample, with the latitude, longitude and fix quality
    decoded within `pair_s` of it (the position and status messages of one epoch arrive
    a fraction of a millisecond apart); without a fix quality signal every solution
    counts as a fix (repeats of the last one are still dropped by `GnssFixes.good`)."""
    cols: dict[Signal, tuple[list[float], list[float]]] = {s: ([], []) for s in _POSITION}
    for s in samples:
        col = cols.get(s.signal)
        if col is not None and math.isfinite(s.t_s):
            col[0].append(s.t_s)
            col[1].append(s.value)
    t_alt, alt = (np.array(c, float) for c in cols[Signal.ALTITUDE])
    if not len(t_alt):
        return None
    o = np.argsort(t_alt, kind="stable")
    t_alt, alt = t_alt[o], alt[o]

    def nearest(sig: Signal, default: float) -> np.ndarray:
        ts, xs = (np.array(c, float) for c in cols[sig])
        if not len(ts):
            return np.full(len(t_alt), default)
        o = np.argsort(ts, kind="stable")
        ts, xs = ts[o], xs[o]
        j = np.clip(np.searchsorted(ts, t_alt), 1, max(len(ts) - 1, 1))
        if len(ts) == 1:
            k = np.zeros(len(t_alt), int)
        else:
            k = np.where(np.abs(ts[j - 1] - t_alt) <= np.abs(ts[j] - t_alt), j - 1, j)
        return np.where(np.abs(ts[k] - t_alt) <= pair_s, xs[k], np.nan)

    fix = nearest(Signal.GNSS_FIX, 1.0)
    return GnssFixes(
        t_alt,
        nearest(Signal.LATITUDE, math.nan),
        nearest(Signal.LONGITUDE, math.nan),
        alt,
        np.where(np.isfinite(fix), fix, 0.0),
    )


def odometer_m(t_s: np.ndarray, speed_mps: np.ndarray) -> np.ndarray:
    """Distance driven (trapezoidal integral of |speed|), 0 at the first sample."""
    out = np.zeros(len(t_s))
    if len(t_s) > 1:
        v = np.abs(np.where(np.isfinite(speed_mps), speed_mps, 0.0))
        out[1:] = np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t_s))
    return out


@dataclass(frozen=True)
class GradeSettings:
    """Tunables of the GNSS references (defaults for a car and a plain GNSS module)."""

    bin_m: float = 5.0  # altitude binned along the road this often
    half_window_m: float = 100.0  # the local fit's reach each way (its weights' 2 sigma)
    min_side_share: float = 0.25  # of a full side's weight, needed on each side of a bin
    huber_k: float = 2.0  # altitude residuals beyond k robust sigmas weigh less, 3 k none
    # the tyre fit
    path_half_m: float = 20.0  # local quadratic of east/north over +/- this of odometer
    path_every: int = 4  # a tangent at every this many fixes (they overlap anyway)
    min_speed_mps: float = 8.0  # tangents where the car is at least this fast ...
    max_curvature_per_m: float = 1.0 / 400.0  # ... and the path at most this curved
    max_fix_gap_s: float = 1.0  # fixes farther apart than this: a gap, not a path


# -- the wheel speeds' scale -----------------------------------------------------------


@dataclass(frozen=True)
class SpeedScale:
    """Wheel odometer distance over GNSS road distance (> 1: the wheel speeds read fast)."""

    scale: float
    stderr: float
    tangents: int
    distance_m: float  # road distance the tangents stand for

    def format(self) -> str:
        return (
            f"GNSS: the wheel speeds read {100.0 * (self.scale - 1.0):+.2f} % "
            f"(+/- {100.0 * self.stderr:.2f}) against the GNSS path "
            f"({self.tangents} tangents over {self.distance_m / 1000.0:.1f} km)"
        )


def speed_scale(
    drives: Sequence[tuple[GnssFixes, np.ndarray, np.ndarray, np.ndarray | None]],
    settings: GradeSettings = GradeSettings(),
) -> SpeedScale | None:
    """k = wheel odometer distance / GNSS road distance over drives given as (fixes, t_s,
    speed_mps, grade_deg at t_s or None), see the module docstring; None without 50
    usable tangents (fast, straight, no gap)."""
    ratios: list[np.ndarray] = []
    weights: list[np.ndarray] = []
    for fixes, t_s, speed, grade in drives:
        g = fixes.good()
        if len(t_s) < 2 or len(g) < 10:
            continue
        g = g.select((g.t_s >= t_s[0]) & (g.t_s <= t_s[-1]))
        if len(g) < 10:
            continue
        east, north = g.east_north_m()
        odo = np.interp(g.t_s, t_s, odometer_m(t_s, speed))
        v = np.interp(g.t_s, t_s, np.abs(np.where(np.isfinite(speed), speed, 0.0)))
        cos_g = np.ones(len(g))
        if grade is not None:
            cos_g = np.cos(np.radians(np.interp(g.t_s, t_s, grade)))  # NaN stays NaN
        r, wt = _tangents(g.t_s, odo, east, north, v, cos_g, settings)
        ratios.append(r)
        weights.append(wt)
    if not ratios:
        return None
    r, w = np.concatenate(ratios), np.concatenate(weights)
    ok = np.isfinite(r) & (w > 0)
    if int(ok.sum()) < 50:
        return None
    r, w = r[ok], w[ok]
    # the distance-weighted median (robust to a bad stretch); its error from the spread
    # over the independent tangents (one per window length: the slow position error's
    # change, not its level, tilts a tangent, and that is independent window to window)
    o = np.argsort(r)
    cw = np.cumsum(w[o])
    k = float(r[o][np.searchsorted(cw, 0.5 * cw[-1])])
    n_indep = max(1.0, float(w.sum()) / (2.0 * settings.path_half_m))
    spread = 1.4826 * float(np.median(np.abs(r - k)))
    return SpeedScale(k, 1.25 * spread / math.sqrt(n_indep), len(r), float(w.sum()))


def _tangents(
    t: np.ndarray,
    odo: np.ndarray,
    east: np.ndarray,
    north: np.ndarray,
    speed: np.ndarray,
    cos_grade: np.ndarray,
    st: GradeSettings,
) -> tuple[np.ndarray, np.ndarray]:
    """At every `path_every`-th fix: odometer / road distance from the path's tangent,
    and the odometer distance it stands for (NaN, 0 where not usable)."""
    n = len(t)
    every = max(1, st.path_every)
    ratio = np.full(n, np.nan)
    weight = np.zeros(n)
    lo = np.searchsorted(odo, odo - st.path_half_m)
    hi = np.searchsorted(odo, odo + st.path_half_m, side="right")
    gap = np.concatenate(([0], np.cumsum(np.diff(t) > st.max_fix_gap_s)))
    spacing = np.gradient(odo) * every if n > 1 else np.zeros(n)
    for i in range(0, n, every):
        a, b = lo[i], hi[i]
        if speed[i] < st.min_speed_mps or b - a < 12 or gap[a] != gap[b - 1]:
            continue
        if min(odo[b - 1] - odo[i], odo[i] - odo[a]) < 0.8 * st.path_half_m:
            continue  # the window reaches the drive's end or a stop
        u = odo[a:b] - odo[i]
        x = np.column_stack([np.ones(b - a), u, u * u])
        (_, de, de2), (_, dn, dn2) = np.linalg.lstsq(x, np.column_stack(
            [east[a:b], north[a:b]]), rcond=None)[0].T  # fmt: skip
        tang = math.hypot(de, dn)  # horizontal metres per odometer metre
        if not (tang > 0.0 and math.isfinite(cos_grade[i])):
            continue
        curvature = abs(de * 2.0 * dn2 - dn * 2.0 * de2) / tang**3  # |r' x r''| / |r'|^3
        if curvature <= st.max_curvature_per_m:
            ratio[i] = cos_grade[i] / tang
            weight[i] = spacing[i]
    return ratio, weight


# -- the gradient -----------------------------------------------------------------------


def _bins(d: np.ndarray, z: np.ndarray, bin_m: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(bin centres, mean altitude per bin, 1 where the bin has a fix) from 0 to max(d)."""
    n = math.floor(float(np.max(d)) / bin_m) + 1 if len(d) else 0
    k = np.clip(np.floor(d / bin_m).astype(int), 0, max(n - 1, 0))
    count = np.bincount(k, minlength=n).astype(float)
    total = np.bincount(k, weights=z, minlength=n)
    have = count > 0
    return (np.arange(n) + 0.5) * bin_m, np.where(have, total / np.maximum(count, 1.0), 0.0), \
        have.astype(float)  # fmt: skip


def _band(x: np.ndarray, half: int) -> np.ndarray:
    """(n, 2 half + 1): x at offsets -half..half around each index (0 beyond the ends)."""
    pad = np.concatenate([np.zeros(half), x, np.zeros(half)])
    return pad[np.arange(len(x))[:, None] + np.arange(2 * half + 1)[None, :]]


def _local_slope(
    z: np.ndarray, w: np.ndarray, bin_m: float, sigma_m: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The weighted local linear fit at every bin (Gaussian weights of one-sigma sigma_m
    times w): level, slope, and the slope's coefficients c (n, 2 half + 1) on the bins'
    altitudes, slope_i = sum_j c_ij z_(i - half + j)."""
    half = max(1, math.ceil(3.0 * sigma_m / bin_m))
    u = (np.arange(-half, half + 1) * bin_m)[None, :]  # metres from the bin
    ww = _band(w, half) * np.exp(-0.5 * (u / sigma_m) ** 2)
    zb = _band(z, half)
    s0 = ww.sum(1, keepdims=True)
    s1 = (ww * u).sum(1, keepdims=True)
    s2 = (ww * u * u).sum(1, keepdims=True)
    det = s0 * s2 - s1 * s1
    ok = det > 1e-9 * np.maximum(s0 * s2, 1e-300)
    c = np.where(ok, ww * (s0 * u - s1) / np.where(ok, det, 1.0), 0.0)
    slope = np.where(ok[:, 0], (c * zb).sum(1), np.nan)
    level = ((ww * zb).sum(1) - slope * s1[:, 0]) / np.maximum(s0[:, 0], 1e-300)
    return np.where(ok[:, 0], level, np.nan), slope, c


@dataclass(frozen=True)
class GradeProfile:
    """The road's gradient from the GNSS altitude over road distance, per bin of `bin_m`.

    `sin_grade[i]`, the local linear slope of altitude at bin i, is a linear function of
    the altitudes: sum over m of kernel[i, m] (h(x_m) - h(x_(m-1))), the altitude's
    increments between bin centres, offsets m - i = -half+1..half (the slope's
    coefficients summed from the far side: a smooth, positive weight of 1 per metre in
    total). `smooth` puts the same weights on anything else given per row.
    """

    bin_m: float
    x_m: np.ndarray  # bin centres: road distance from the drive's start
    sin_grade: np.ndarray  # NaN where there is no reference
    kernel: np.ndarray  # (n, 2 half)
    covered_share: float  # of the bins
    residual_rms_m: float  # altitude about the local fits (GNSS noise + what they smooth)
    fixes: int
    scale: float  # the odometer scale it was made with (odometer / road distance)

    @property
    def half(self) -> int:
        return self.kernel.shape[1] // 2

    def grade_deg_at(self, d_m: np.ndarray) -> np.ndarray:
        """The gradient (deg) at road distances d_m, NaN where there is none."""
        if not len(self.x_m):
            return np.full(len(d_m), np.nan)
        g = np.degrees(np.arcsin(self.sin_grade))
        k = np.clip(np.searchsorted(self.x_m, d_m) - 1, 0, len(self.x_m) - 1)
        k1 = np.minimum(k + 1, len(self.x_m) - 1)
        out = np.interp(d_m, self.x_m, np.where(np.isfinite(g), g, 0.0))
        return np.where(np.isfinite(g[k]) & np.isfinite(g[k1]), out, np.nan)

    def smooth(
        self, d_m: np.ndarray, values: np.ndarray, valid: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Per bin: the slope's weights put on `values` of the valid rows (rows at road
        distances d_m in order, each standing for the distance to the next; invalid or
        non-finite rows count as 0), and the share of the weights on valid rows.

        Were `values` the road's sin(grade) on every row, the first is the GNSS slope
        exactly; a model that holds on the valid rows only is compared with the GNSS
        slope less the invalid rows' part (gradientd.calibration.gnss_fit puts the GNSS
        gradient itself in for them, a tenth of the weight at most)."""
        n, half = len(self.x_m), self.half
        if n == 0 or len(d_m) < 2:
            return np.full(n, np.nan), np.zeros(n)
        step = np.diff(d_m, append=d_m[-1])
        # increment m covers (x_(m-1), x_m]: the first bin centre at or beyond the row
        m = np.clip(np.ceil((d_m + 0.5 * step) / self.bin_m - 0.5).astype(int), 0, n - 1)
        ok = np.asarray(valid, bool) & np.isfinite(values)
        length = np.bincount(m, weights=np.where(ok, step, 0.0), minlength=n)
        total = np.bincount(m, weights=np.where(ok, step * values, 0.0), minlength=n)
        full = np.bincount(m, weights=step, minlength=n)
        k = self.kernel
        num = (k * _band(total, half)[:, 1:]).sum(1)
        den = (k * _band(length, half)[:, 1:]).sum(1)
        whole = (k * _band(full, half)[:, 1:]).sum(1)
        has = whole > 0
        share = np.where(has, den / np.where(has, whole, 1.0), 0.0)
        return np.where(has, num / np.where(has, whole, 1.0), np.nan), share


def grade_profile(
    fixes: GnssFixes,
    t_s: np.ndarray,
    speed_mps: np.ndarray,
    scale: float = 1.0,
    settings: GradeSettings = GradeSettings(),
) -> GradeProfile:
    """The GNSS gradient profile of one drive from its speed samples (t_s, speed_mps; the
    road distance is their odometer / `scale`, see `speed_scale`) and its fixes."""
    good = fixes.good()
    step = settings.bin_m
    inside = (good.t_s >= t_s[0]) & (good.t_s <= t_s[-1]) if len(t_s) else good.t_s < 0
    n_fix = int(inside.sum())
    if len(t_s) < 2 or n_fix < 10:
        none = np.zeros(0)
        return GradeProfile(step, none, none, np.zeros((0, 2)), 0.0, math.nan, n_fix, scale)
    odo = odometer_m(t_s, speed_mps) / scale
    x, zb, have = _bins(np.interp(good.t_s[inside], t_s, odo), good.alt_m[inside], step)
    sigma = settings.half_window_m / 2.0
    level, slope, c = _local_slope(zb, have, step, sigma)
    resid_m = math.nan
    for _ in range(4):  # IRLS against bad fixes: Huber weights, none beyond 3 k sigma
        resid = np.where(have > 0, zb - level, np.nan)
        r = resid[np.isfinite(resid)]
        if not len(r):
            break
        resid_m = max(1.4826 * float(np.median(np.abs(r - np.median(r)))), 0.1)
        a = np.abs(np.where(np.isfinite(resid), resid, 0.0)) / (settings.huber_k * resid_m)
        w = np.where(a <= 3.0, have / np.maximum(a, 1.0), 0.0)
        level, slope, c = _local_slope(zb, w, step, sigma)
    half = c.shape[1] // 2
    # fixes on both sides of the bin: a one-sided fit extrapolates the slope
    kern = np.exp(-0.5 * ((np.arange(-half, half + 1) * step) / sigma) ** 2)
    hb = _band(have, half) * kern
    need = settings.min_side_share * float(kern[:half].sum())
    sides = (hb[:, :half].sum(1) >= need) & (hb[:, half + 1 :].sum(1) >= need)
    slope = np.where(sides & (np.abs(slope) < 0.5), slope, np.nan)
    kernel = np.cumsum(c[:, ::-1], axis=1)[:, ::-1][:, 1:]  # summed from the far side
    covered = float(np.mean(np.isfinite(slope)))
    return GradeProfile(step, x, slope, kernel, covered, resid_m, n_fix, scale)
