"""Map-matching drives onto one road: a centre line from the drives, each estimate's place on it.

There is no road network here: the road is the driven trace itself. A plain GNSS module
is off by a metre or two, wandering slowly (minutes), with a little white noise and
gaps; wheel odometry is smooth and exact over metres but off in scale by a per cent or
so (tyre wear, pressure) and drifts over kilometres. So, as in dead-reckoning
map-matchers, odometry gives each drive's shape and GNSS anchors it:

1. Each drive's odometer d(t) = the integral of its wheel speed; each GNSS fix (a new
   fix, quality > 0) gets the odometer at its time.
2. Centre line: east/north as smooth functions of the odometer (a Gaussian-weighted local
   linear fit over +/- `smooth_m`, on a grid every `step_m`) of the first drive, then
   re-estimated as the mean over all drives of their smoothed positions at each arc
   length (the drives' GNSS errors are independent, so the mean line is better than any).
3. Alignment: each fix is projected onto the centre line (the nearest point within
   `window_m` of where the odometer says it should be; fixes farther than `max_offset_m`
   from the line are not on this road and are dropped) and s - d, the along-road offset,
   is smoothed over +/- `align_m` of odometer (a running median, robust to a bad fix):
   s(d) = d + offset(d). GNSS noise averages out over the hundreds of fixes in the
   window; what is left is each drive's slowly wandering GNSS error, independent between
   drives, so it averages out in the map.
4. An estimate at time t is about the road where the car was `lag_s` earlier: the
   estimator's least-squares differentiator has a group delay of half its window, so
   each estimate is placed at s(d(t) - v * lag_s). Method fusion carries its output
   forward over that lag along the gradient's trend (for the controllers on the bus,
   which want the road under the car now); a map can look back instead, so it takes the
   lag-matched estimate, grade_deg - lead_deg (less noise than the extrapolation).

5. Roads (`split_roads`): drives of different roads must not be merged into one. Each
   road is seeded by the longest drive not yet placed (its smoothed trace); a drive is on
   that road when its GNSS fixes align onto the trace (step 3) over at least
   `min_road_share` of its distance; the rest seed further roads. A drive that shares
   less (another road that crosses or runs along it for a while) gets a road of its
   own: without a road network, a map is of one driven trace.

Coordinates: a local east/north plane at the first fix (spherical earth radius; the
error is far below a metre over tens of km).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

EARTH_RADIUS_M = 6_371_008.8


@dataclass(frozen=True)
class MatchSettings:
    """Tunables of the map-matching (defaults for a car and a plain GNSS module)."""

    step_m: float = 2.0  # centre-line grid
    smooth_m: float = 8.0  # one-sigma of the Gaussian centre-line smoothing (GNSS noise)
    align_m: float = 150.0  # half-width of the along-road offset smoothing
    window_m: float = 60.0  # search window around the predicted arc length
    max_offset_m: float = 15.0  # farther from the line: not on this road
    lag_s: float = 0.25  # the estimator's group delay (filter window / 2)
    # a drive is on a road when this share of its distance is within max_offset_m of its line:
    # "most of it"; measured on the simulated fleet: the runs of one route 0.999-1.000 on
    # each other's trace, the runs of another route 0.000 (docs/fleet-map.md)
    min_road_share: float = 0.5


@dataclass
class DriveTrack:
    """One drive's estimates with odometer and (after matching) arc length on the road."""

    name: str
    t_s: np.ndarray
    grade_deg: np.ndarray
    valid: np.ndarray
    sigma_deg: np.ndarray
    speed_mps: np.ndarray
    odo_m: np.ndarray  # odometer at each estimate
    fix_odo_m: np.ndarray  # odometer at each GNSS fix
    fix_east_m: np.ndarray
    fix_north_m: np.ndarray
    fix_alt_m: np.ndarray | None = None  # GNSS altitude of each fix
    s_m: np.ndarray | None = None  # arc length of each estimate (NaN: not on the road)
    fix_s_m: np.ndarray | None = None  # arc length of each fix (NaN: not on the road)
    source: np.ndarray | None = None  # GradientSource of each estimate (None: not recorded)


@dataclass(frozen=True)
class Projection:
    """Latitude/longitude <-> local east/north metres at an origin."""

    lat0_deg: float
    lon0_deg: float

    def to_en(self, lat_deg: np.ndarray, lon_deg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        k = math.cos(math.radians(self.lat0_deg))
        east = np.radians(np.asarray(lon_deg) - self.lon0_deg) * EARTH_RADIUS_M * k
        north = np.radians(np.asarray(lat_deg) - self.lat0_deg) * EARTH_RADIUS_M
        return east, north

    def to_latlon(self, east: np.ndarray, north: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        k = math.cos(math.radians(self.lat0_deg))
        lat = self.lat0_deg + np.degrees(np.asarray(north) / EARTH_RADIUS_M)
        lon = self.lon0_deg + np.degrees(np.asarray(east) / (EARTH_RADIUS_M * k))
        return lat, lon


def reproject(tracks: list[DriveTrack], projection: Projection) -> Projection:
    """The drives' fixes moved onto a plane of their own, at the first drive's first fix
    (in place; the projection returned). A road 30 km from the plane's origin would be
    0.7 % off in scale east-west (the plane keeps the origin's cos(latitude)): metres
    per segment against the odometer. The same origin: nothing changes."""
    first = next((t for t in tracks if t.fix_east_m.size), None)
    if first is None:
        return projection
    lat, lon = projection.to_latlon(first.fix_east_m[:1], first.fix_north_m[:1])
    new = Projection(float(lat[0]), float(lon[0]))
    if (new.lat0_deg, new.lon0_deg) == (projection.lat0_deg, projection.lon0_deg):
        return projection
    for t in tracks:
        lat, lon = projection.to_latlon(t.fix_east_m, t.fix_north_m)
        t.fix_east_m, t.fix_north_m = new.to_en(lat, lon)
    return new


def odometer(t_s: np.ndarray, speed_mps: np.ndarray, max_step_s: float = 1.0) -> np.ndarray:
    """Cumulative distance (trapezoid rule); steps longer than max_step_s (gaps) add none."""
    dt = np.diff(t_s, prepend=t_s[:1])
    dt = np.where((dt > 0) & (dt <= max_step_s), dt, 0.0)
    v = np.abs(speed_mps)
    mean_v = 0.5 * (v + np.concatenate([v[:1], v[:-1]]))
    return np.cumsum(mean_v * dt)


def track_from_table(
    name: str, table, projection: Projection | None
) -> tuple[DriveTrack, Projection]:
    """A DriveTrack from a drive's Parquet table (gradientd.fleet.table columns)."""
    col = {c: table.column(c).to_numpy(zero_copy_only=False) for c in table.column_names}
    t = col["t_s"].astype(float)
    speed = col["speed_mps"].astype(float)
    odo = odometer(t, speed)
    lat = np.asarray(col["latitude_deg"], dtype=float)
    lon = np.asarray(col["longitude_deg"], dtype=float)
    age = np.asarray(col["gnss_age_s"], dtype=float)
    fix = np.asarray(col["gnss_fix"], dtype=float)
    t_fix = t - age
    new = np.isfinite(t_fix) & np.isfinite(lat) & (fix > 0)
    # one row per fix: where its time changes
    change = np.concatenate([[True], np.abs(np.diff(t_fix)) > 1e-6])
    pick = new & change
    if projection is None:
        if not pick.any():
            raise ValueError(f"{name}: no GNSS fix")
        i = int(np.argmax(pick))
        projection = Projection(float(lat[i]), float(lon[i]))
    east, north = projection.to_en(lat[pick], lon[pick])
    alt = np.asarray(col["altitude_m"], dtype=float)[pick]
    fix_odo = np.interp(t_fix[pick], t, odo)
    sigma = np.asarray(col["grade_std_deg"], dtype=float)
    grade = col["grade_deg"].astype(float)
    if "lead_deg" in col:  # the lag-matched estimate (see the module doc, step 4)
        grade = grade - np.nan_to_num(np.asarray(col["lead_deg"], dtype=float))
    track = DriveTrack(
        name,
        t,
        grade,
        col["valid"].astype(bool),
        sigma,
        speed,
        odo,
        fix_odo,
        east,
        north,
        alt,
    )
    if "source" in col:  # drives written before the column existed: unknown
        track.source = np.asarray(col["source"], dtype=np.int8)
    return track, projection


def _smooth_xy(
    d: np.ndarray, east: np.ndarray, north: np.ndarray, grid: np.ndarray, sigma_m: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Gaussian-weighted local linear fit of east/north over d, at grid points; weight sum.
    NaN where the grid point is not among its fixes (no extrapolation)."""
    order = np.argsort(d)
    d, east, north = d[order], east[order], north[order]
    out_e = np.full(grid.size, np.nan)
    out_n = np.full(grid.size, np.nan)
    wsum = np.zeros(grid.size)
    lo = np.searchsorted(d, grid - 3 * sigma_m)
    hi = np.searchsorted(d, grid + 3 * sigma_m)
    for k, g in enumerate(grid):
        a, b = lo[k], hi[k]
        if b - a < 3:
            continue
        x = d[a:b] - g
        if x[0] > 0.25 * sigma_m or x[-1] < -0.25 * sigma_m:
            # fixes on one side only (a GNSS outage): a line fitted to them and carried
            # beyond them goes where their noise points (once 75 m off the road, before
            # a stop, where the slope came from fixes 0.3 m apart)
            continue
        w = np.exp(-0.5 * (x / sigma_m) ** 2)
        sw = w.sum()
        if np.ptp(x) < 1e-3:  # standing: all fixes at one place
            out_e[k] = np.sum(w * east[a:b]) / sw
            out_n[k] = np.sum(w * north[a:b]) / sw
        else:
            design = np.stack([np.ones_like(x), x], axis=1) * np.sqrt(w)[:, None]
            coef_e = np.linalg.lstsq(design, east[a:b] * np.sqrt(w), rcond=None)[0]
            coef_n = np.linalg.lstsq(design, north[a:b] * np.sqrt(w), rcond=None)[0]
            out_e[k], out_n[k] = coef_e[0], coef_n[0]
        wsum[k] = sw
    return out_e, out_n, wsum


@dataclass
class CentreLine:
    """The road as a polyline on an even arc-length grid."""

    s_m: np.ndarray
    east_m: np.ndarray
    north_m: np.ndarray

    @classmethod
    def from_points(cls, east: np.ndarray, north: np.ndarray, step_m: float) -> CentreLine:
        ok = np.isfinite(east) & np.isfinite(north)
        east, north = east[ok], north[ok]
        seg = np.hypot(np.diff(east), np.diff(north))
        s = np.concatenate([[0.0], np.cumsum(seg)])
        keep = np.concatenate([[True], seg > 1e-6])
        s, east, north = s[keep], east[keep], north[keep]
        grid = np.arange(0.0, s[-1] + 1e-9, step_m)
        return cls(grid, np.interp(grid, s, east), np.interp(grid, s, north))

    @property
    def length_m(self) -> float:
        return float(self.s_m[-1]) if self.s_m.size else 0.0

    def project(self, east: float, north: float, lo_m: float, hi_m: float) -> tuple[float, float]:
        """(arc length, distance) of the nearest point of the line between lo_m and hi_m."""
        a = max(0, int(np.searchsorted(self.s_m, lo_m)) - 1)
        b = min(self.s_m.size - 1, int(np.searchsorted(self.s_m, hi_m)) + 1)
        if b <= a:
            return math.nan, math.inf
        e0, n0 = self.east_m[a : b + 1], self.north_m[a : b + 1]
        de, dn = np.diff(e0), np.diff(n0)
        seg2 = de * de + dn * dn
        u = np.clip(
            ((east - e0[:-1]) * de + (north - n0[:-1]) * dn) / np.maximum(seg2, 1e-12), 0, 1
        )
        pe, pn = e0[:-1] + u * de, n0[:-1] + u * dn
        dist = np.hypot(east - pe, north - pn)
        k = int(np.argmin(dist))
        return float(self.s_m[a + k] + u[k] * math.sqrt(seg2[k])), float(dist[k])


def _running_median(x: np.ndarray, y: np.ndarray, half_width: float) -> np.ndarray:
    """Median of y over x within +/- half_width, at each x (x sorted)."""
    lo = np.searchsorted(x, x - half_width)
    hi = np.searchsorted(x, x + half_width, side="right")
    return np.array([np.median(y[a:b]) for a, b in zip(lo, hi, strict=True)])


def align(track: DriveTrack, line: CentreLine, opt: MatchSettings) -> np.ndarray:
    """Arc length of every estimate of the drive on the line (NaN where not on the road);
    also stores it in track.s_m. See the module doc, step 3 and 4."""
    d = track.fix_odo_m
    s_fix = np.full(d.size, np.nan)
    dist = np.full(d.size, np.inf)
    offset = math.nan  # s - d, running
    for i in range(d.size):
        if offset != offset:  # first: the whole line
            s, r = line.project(track.fix_east_m[i], track.fix_north_m[i], -1.0, line.length_m + 1)
        else:
            pred = d[i] + offset
            s, r = line.project(
                track.fix_east_m[i], track.fix_north_m[i], pred - opt.window_m, pred + opt.window_m
            )
        if r <= opt.max_offset_m:
            s_fix[i], dist[i] = s, r
            offset = s - d[i] if offset != offset else 0.9 * offset + 0.1 * (s - d[i])
    ok = np.isfinite(s_fix)
    s_m = np.full(track.t_s.size, np.nan)
    track.fix_s_m = np.full(d.size, np.nan)
    if ok.sum() >= 3:
        x = d[ok]
        off = _running_median(x, s_fix[ok] - x, opt.align_m)
        track.fix_s_m[ok] = x + off
        place = track.odo_m - track.speed_mps * opt.lag_s  # where the estimate is about
        s_m = place + np.interp(place, x, off)
        # only within the stretch the fixes cover on this road (plus half a window)
        covered = (place >= x[0] - opt.align_m / 4) & (place <= x[-1] + opt.align_m / 4)
        near = np.interp(place, x, dist[ok]) <= opt.max_offset_m
        s_m = np.where(covered & near & (s_m >= 0) & (s_m <= line.length_m), s_m, np.nan)
    track.s_m = s_m
    return s_m


def positions_at(
    track: DriveTrack, line: CentreLine, opt: MatchSettings
) -> tuple[np.ndarray, np.ndarray]:
    """The drive's smoothed GNSS east/north at each centre-line grid point (NaN elsewhere),
    from its aligned fixes: what the drives' mean centre line is made of."""
    d = track.fix_odo_m
    if track.s_m is None or not np.isfinite(track.s_m).any():
        return np.full(line.s_m.size, np.nan), np.full(line.s_m.size, np.nan)
    # the fixes' arc lengths from the estimates' mapping (odometer -> s) without the lag
    valid = np.isfinite(track.s_m)
    place = track.odo_m - track.speed_mps * opt.lag_s
    s_of_fix = np.interp(d, place[valid], track.s_m[valid], left=np.nan, right=np.nan)
    ok = np.isfinite(s_of_fix)
    e, n, w = _smooth_xy(s_of_fix[ok], track.fix_east_m[ok], track.fix_north_m[ok], line.s_m,
                         opt.smooth_m)  # fmt: skip
    e[w <= 0] = np.nan
    n[w <= 0] = np.nan
    return e, n


def trace_line(track: DriveTrack, opt: MatchSettings) -> CentreLine:
    """The drive's own smoothed GNSS trace as a line (over its odometer)."""
    grid = np.arange(track.fix_odo_m.min(), track.fix_odo_m.max(), opt.step_m)
    e, n, _ = _smooth_xy(track.fix_odo_m, track.fix_east_m, track.fix_north_m, grid, opt.smooth_m)
    return CentreLine.from_points(e, n, opt.step_m)


def road_share(track: DriveTrack, line: CentreLine, opt: MatchSettings) -> float:
    """The share of the drive's distance whose GNSS fixes align onto the line (step 3):
    by distance, not by fixes (a car standing a minute past the line's end is 600 fixes
    off it, and no metre of road)."""
    if track.fix_odo_m.size < 2 or line.s_m.size < 2:
        return 0.0
    align(track, line, opt)
    assert track.fix_s_m is not None
    on = np.isfinite(track.fix_s_m)
    step = np.gradient(track.fix_odo_m)  # the distance each fix stands for
    if step.sum() <= 0:  # it never moved
        return float(on.mean())
    return float(step[on].sum() / step.sum())


def split_roads(tracks: list[DriveTrack], opt: MatchSettings) -> list[list[DriveTrack]]:
    """The drives grouped by road (step 5), in their given order within a road (its centre
    line starts from its first, as build_centre_line does); the roads with the most
    drives first. A drive with fewer than 3 GNSS fixes is on none."""

    def length(t: DriveTrack) -> float:
        return float(np.ptp(t.fix_odo_m)) if t.fix_odo_m.size else 0.0

    left = sorted(range(len(tracks)), key=lambda i: (-length(tracks[i]), i))
    roads: list[list[int]] = []
    while left:
        seed = left[0]
        if tracks[seed].fix_odo_m.size < 3:  # no trace: on no road (the longest go first)
            left = left[1:]
            continue
        line = trace_line(tracks[seed], opt)
        on = [i for i in left[1:] if road_share(tracks[i], line, opt) >= opt.min_road_share]
        members = sorted([seed, *on])
        roads.append(members)
        left = [i for i in left if i not in members]
    roads.sort(key=lambda r: (-len(r), min(r)))
    return [[tracks[i] for i in r] for r in roads]


def build_centre_line(tracks: list[DriveTrack], opt: MatchSettings) -> CentreLine:
    """The first drive's smoothed trace, then the mean of every drive's trace on it."""
    line = trace_line(tracks[0], opt)
    for t in tracks:
        align(t, line, opt)
    if len(tracks) > 1:
        stack_e = np.array([positions_at(t, line, opt)[0] for t in tracks])
        stack_n = np.array([positions_at(t, line, opt)[1] for t in tracks])
        with np.errstate(all="ignore"):
            me, mn = np.nanmean(stack_e, axis=0), np.nanmean(stack_n, axis=0)
        line = CentreLine.from_points(me, mn, opt.step_m)
        for t in tracks:
            align(t, line, opt)
    return line
