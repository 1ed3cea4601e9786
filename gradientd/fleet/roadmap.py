"""The road-gradient map: many drives' estimates per road segment, combined by their sigma.

The road (gradientd.fleet.mapmatch's centre line) is cut into segments of `segment_m`
(default 10 m). Per drive and segment: the mean of the drive's valid estimates placed in
it, and the drive's sigma there. Successive estimates of one drive are strongly
correlated (the same filter window, the same model error over a manoeuvre), so a drive is
one measurement per segment, not one per estimate: its sigma is the mean of its
estimates' one-sigma, not that over the square root of their number.

Across drives, per segment:
- the **robust method** reports a one-sigma per estimate (`grade_std_deg` > 0): the map is
  the inverse-variance weighted mean, sum(g_i / s_i^2) / sum(1 / s_i^2), with the sigma
  1 / sqrt(sum(1 / s_i^2));
- the **paper's method** reports none (0): every drive weighs the same (the plain mean), and
  the sigma is the spread between drives over sqrt(n) (the standard error; NaN for n = 1);
- `spread_deg` is the (weighted) standard deviation between drives, `n_drives` their number.

With one drive the map is that drive's segment means (nothing else is mixed in).

Before combining (`altitude=True`, the command's default), each drive is corrected by its
own GNSS altitude over the route (`altitude_fit`): the gradient integrates to elevation,
and the GNSS altitude's error (metres, wandering over minutes) is independent of the
estimator's, so over kilometres of hills it pins what the estimates of one drive share
on every segment: an offset, and for a force balance (paper, robust) a scale (a mass or
loss error; a fused drive has none). The fits' own errors are independent between drives
and average out in the map; an offset common to every drive of one car (its calibration)
does not average out without them.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gradientd.fleet import consensus
from gradientd.fleet.mapmatch import CentreLine, DriveTrack, Projection


@dataclass
class RoadMap:
    """Per segment: edges, centre position, combined gradient, sigma, drives, spread."""

    line: CentreLine
    projection: Projection
    segment_m: float
    s0_m: np.ndarray  # segment start
    grade_deg: np.ndarray
    sigma_deg: np.ndarray
    spread_deg: np.ndarray
    n_drives: np.ndarray
    n_estimates: np.ndarray
    drive_means: np.ndarray  # (drives, segments) each drive's segment mean (NaN: none)
    drive_names: list[str]
    altitude_fits: list[tuple[float, float]] | None = None  # per drive (c, b), see altitude_fit
    # (drives, segments): the segment means the gate left out (consensus.combine)
    rejected: np.ndarray | None = None
    verdicts: list[consensus.DriveVerdict] | None = None  # per drive (consensus.screen_drives)

    @property
    def excluded(self) -> list[consensus.DriveVerdict]:
        """The drives left out of the map: they disagree with the others systematically."""
        return [v for v in self.verdicts or [] if v.excluded]

    @property
    def covered(self) -> np.ndarray:
        return self.n_drives > 0


def drive_segment_means(
    track: DriveTrack, n_segments: int, segment_m: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(mean grade, mean sigma, count) of the drive's valid, placed estimates per segment."""
    s = track.s_m if track.s_m is not None else np.full(track.t_s.size, np.nan)
    ok = track.valid & np.isfinite(s) & np.isfinite(track.grade_deg)
    k = np.floor(s[ok] / segment_m).astype(int)
    inside = (k >= 0) & (k < n_segments)
    k = k[inside]
    g = track.grade_deg[ok][inside]
    sig = track.sigma_deg[ok][inside]
    count = np.bincount(k, minlength=n_segments).astype(float)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.bincount(k, weights=g, minlength=n_segments) / count
        msig = np.bincount(k, weights=sig, minlength=n_segments) / count
    return mean, msig, count


def altitude_fit(
    track: DriveTrack,
    drive_deg: np.ndarray,
    map_deg: np.ndarray,
    segment_m: float,
    min_relief_m: float = 10.0,
    scale: bool = True,
) -> tuple[float, float]:
    """(c, b) with the drive's GNSS altitude z = h0 + c * H(s) + b * s over its stretch of
    road, H the elevation its own estimates give (integral of sin(grade), the map where
    the drive has no estimate): sin(grade) is then c * sin(estimate) + b.

    Why: an error of the calibrated mass or of the losses scales the estimated gradient
    and shifts it (the paper's method; the fleet's cars carry loads), the same on every
    segment of a drive and unlike the GNSS altitude's error, which wanders over minutes
    around zero; fitted over kilometres of hills it pins both. With `scale` False only b
    is fitted (c = 1): a fused drive's gradient is kinematic (the accelerometer against
    the wheel speeds), with no mass or loss in it and so no per-drive scale error to
    remove; a fitted c would only bring in the altitude's own error, multiplied by every
    grade on the road. What it keeps is an offset, the same on every segment: the
    accelerometer's mounting offset as calibrated and its bias drift. (1, 0) where the
    drive's stretch has less relief than `min_relief_m` or too few fixes.
    """
    z = track.fix_alt_m
    s = track.fix_s_m
    if z is None or s is None:
        return 1.0, 0.0
    theta = np.where(np.isfinite(drive_deg), drive_deg, map_deg)
    theta = np.where(np.isfinite(theta), theta, 0.0)
    edges = np.arange(theta.size + 1) * segment_m
    h = np.concatenate([[0.0], np.cumsum(np.sin(np.radians(theta)) * segment_m)])
    ok = np.isfinite(z) & np.isfinite(s)
    if ok.sum() < 50:
        return 1.0, 0.0
    hs = np.interp(s[ok], edges, h)
    if np.ptp(hs) < min_relief_m:
        return 1.0, 0.0
    if scale:
        design = np.stack([np.ones(ok.sum()), hs, s[ok]], axis=1)
        coef = np.linalg.lstsq(design, z[ok], rcond=None)[0]
        c, b = float(coef[1]), float(coef[2])
    else:  # z - H = h0 + b * s
        design = np.stack([np.ones(ok.sum()), s[ok]], axis=1)
        coef = np.linalg.lstsq(design, z[ok] - hs, rcond=None)[0]
        c, b = 1.0, float(coef[1])
    if not (0.5 < c < 1.5 and abs(b) < 0.05):  # implausible: leave the drive as it is
        return 1.0, 0.0
    return c, b


def fused(track: DriveTrack) -> bool:
    """Whether most of the drive's valid estimates come from the accelerometer (source
    FUSED or KINEMATIC): a kinematic gradient does not depend on the mass or the losses."""
    if track.source is None:
        return False
    src = track.source[track.valid]
    return bool(src.size) and float(np.mean(src > 0)) >= 0.5


def _rescale(deg: np.ndarray, c: float, b: float) -> np.ndarray:
    with np.errstate(invalid="ignore"):
        return np.degrees(np.arcsin(np.clip(c * np.sin(np.radians(deg)) + b, -1, 1)))


def build_map(
    tracks: Sequence[DriveTrack],
    line: CentreLine,
    projection: Projection,
    segment_m: float = 10.0,
    min_estimates: int = 3,
    altitude: bool = False,
    robust: bool = True,
) -> RoadMap:
    """Combine the (aligned) drives per segment; a drive counts in a segment where it has at
    least `min_estimates` valid estimates. With `robust` (gradientd.fleet.consensus), the
    drives that disagree with the others systematically are left out first (their verdicts
    in `verdicts`), and each segment's outliers are gated out of it; False: every drive and
    every segment mean as it is, the map before issue #25. With `altitude`, each drive's
    estimates are then corrected by its fit to its own GNSS altitude (`altitude_fit`):
    offset only for a fused drive (`fused`: method fusion with the accelerometer), scale
    and offset for a force balance (paper, robust: a mass or loss error scales the whole
    drive)."""
    n_seg = max(1, int(line.length_m // segment_m))
    means, sigmas, counts = [], [], []
    for t in tracks:
        m, s, c = drive_segment_means(t, n_seg, segment_m)
        m[c < min_estimates] = np.nan
        means.append(m)
        sigmas.append(s)
        counts.append(np.where(c >= min_estimates, c, 0.0))
    g = np.array(means).reshape(len(tracks), n_seg)  # (drives, segments)
    sg = np.array(sigmas).reshape(len(tracks), n_seg)
    gate = consensus.SEGMENT_GATE if robust else None
    verdicts = consensus.screen_drives(g, sg, [t.name for t in tracks]) if robust else None
    keep = np.array([not (verdicts and verdicts[i].excluded) for i in range(len(tracks))])
    comb = consensus.combine(g[keep], sg[keep], gate)
    fits = [(1.0, 0.0)] * len(tracks)
    if altitude:
        # a segment the gate left out is fitted with the map's grade there, not its own
        own = g.copy()
        own[np.flatnonzero(keep)] = np.where(comb.rejected, np.nan, g[keep])
        fits = [
            altitude_fit(t, own[i], comb.grade_deg, segment_m, scale=not fused(t))
            for i, t in enumerate(tracks)
        ]
        g = np.array([_rescale(g[i], c, b) for i, (c, b) in enumerate(fits)]).reshape(g.shape)
        comb = consensus.combine(g[keep], sg[keep], gate)
    rejected = np.zeros(g.shape, bool)
    rejected[keep] = comb.rejected
    count = np.array(counts).reshape(g.shape)[keep]
    rm = RoadMap(
        line,
        projection,
        segment_m,
        np.arange(n_seg) * segment_m,
        comb.grade_deg,
        comb.sigma_deg,
        comb.spread_deg,
        comb.n_drives.astype(int),
        np.where(comb.rejected, 0.0, count).sum(axis=0).astype(int),
        g,
        [t.name for t in tracks],
        fits,
        rejected,
        verdicts,
    )
    return rm


def _segment_points(rm: RoadMap, k: int) -> tuple[np.ndarray, np.ndarray]:
    line = rm.line
    s0, s1 = rm.s0_m[k], rm.s0_m[k] + rm.segment_m
    inner = (line.s_m > s0) & (line.s_m < s1)
    s = np.concatenate([[s0], line.s_m[inner], [s1]])
    east = np.interp(s, line.s_m, line.east_m)
    north = np.interp(s, line.s_m, line.north_m)
    return rm.projection.to_latlon(east, north)


def _num(x: float, nd: int = 4) -> float | None:
    return None if not math.isfinite(x) else round(float(x), nd)


def write_geojson(rm: RoadMap, path: Path) -> None:
    """One LineString feature per covered segment (RFC 7946: lon, lat order)."""
    features = []
    gated = _n_rejected(rm)
    for k in np.flatnonzero(rm.covered):
        lat, lon = _segment_points(rm, int(k))
        features.append(
            {
                "type": "Feature",
                "geometry": {
                    "type": "LineString",
                    "coordinates": [
                        [round(a, 7), round(b, 7)] for a, b in zip(lon, lat, strict=True)
                    ],
                },
                "properties": {
                    "segment": int(k),
                    "s_start_m": round(float(rm.s0_m[k]), 1),
                    "s_end_m": round(float(rm.s0_m[k] + rm.segment_m), 1),
                    "grade_deg": _num(rm.grade_deg[k]),
                    "sigma_deg": _num(rm.sigma_deg[k]),
                    "spread_deg": _num(rm.spread_deg[k]),
                    "n_drives": int(rm.n_drives[k]),
                    "n_estimates": int(rm.n_estimates[k]),
                    "n_rejected": int(gated[k]),
                },
            }
        )
    doc = {"type": "FeatureCollection", "features": features}
    from gradientd.fleet.table import atomic_write_bytes

    atomic_write_bytes(path, (json.dumps(doc, separators=(",", ":")) + "\n").encode())


def _n_rejected(rm: RoadMap) -> np.ndarray:
    """Per segment: how many drives' means the gate left out."""
    if rm.rejected is None:
        return np.zeros(rm.s0_m.size, int)
    return rm.rejected.sum(axis=0).astype(int)


def gate_line(rm: RoadMap) -> str:
    """One line: what the consensus left out (drives, segment means) of how many."""
    if rm.verdicts is None:
        return "consensus off: every drive and segment mean as it is"
    have = int(np.isfinite(rm.drive_means).sum())
    out = [v.name for v in rm.excluded]
    gated = int(_n_rejected(rm).sum())
    return (
        f"drives left out: {len(out)} of {len(rm.drive_names)}"
        + (f" ({', '.join(out)})" if out else "")
        + f"; segment means gated out: {gated} of {have} "
        f"(gate {consensus.SEGMENT_GATE:g} sigma, sigma floor {consensus.SIGMA_FLOOR_DEG} deg)"
    )


def write_summary(rm: RoadMap, path: Path) -> None:
    """The map's summary as JSON: its road, its drives (each one's verdict against the
    others, and whether it was left out), the segment means the gate left out."""
    from gradientd.fleet.table import atomic_write_bytes

    drives = []
    for i, name in enumerate(rm.drive_names):
        v = rm.verdicts[i] if rm.verdicts else None
        c, b = (rm.altitude_fits or [(1.0, 0.0)] * len(rm.drive_names))[i]
        gated = int(rm.rejected[i].sum()) if rm.rejected is not None else 0
        drives.append({
            "drive": name,
            "segments": int(np.isfinite(rm.drive_means[i]).sum()),
            "excluded": bool(v and v.excluded),
            "bias_deg": _num(v.bias_deg) if v else None,
            "bias_sigma_deg": _num(v.sigma_deg) if v else None,
            "bias_z": _num(v.z, 2) if v else None,
            "not_judged": (v.reason or None) if v else None,
            "segments_gated_out": gated,
            "altitude_fit": {"scale": _num(c, 5), "offset_deg": _num(math.degrees(b), 4)},
        })  # fmt: skip
    doc = {
        "road_km": round(rm.line.length_m / 1000, 3),
        "segment_m": rm.segment_m,
        "segments": int(rm.s0_m.size),
        "segments_with_data": int(rm.covered.sum()),
        "consensus": rm.verdicts is not None,
        "drive_bias_gate_sigma": consensus.DRIVE_BIAS_GATE,
        "segment_gate_sigma": consensus.SEGMENT_GATE,
        "sigma_floor_deg": consensus.SIGMA_FLOOR_DEG,
        "excluded": [v.name for v in rm.excluded],
        "segment_means": int(np.isfinite(rm.drive_means).sum()),
        "segment_means_gated_out": int(_n_rejected(rm).sum()),
        "drives": drives,
    }
    atomic_write_bytes(path, (json.dumps(doc, indent=1) + "\n").encode())


def write_parquet(rm: RoadMap, path: Path, truth_deg: np.ndarray | None = None) -> None:
    """One row per segment (covered or not): position, gradient, sigma, drives, spread."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from gradientd.fleet.table import atomic_write_bytes

    mid = rm.s0_m + rm.segment_m / 2
    east = np.interp(mid, rm.line.s_m, rm.line.east_m)
    north = np.interp(mid, rm.line.s_m, rm.line.north_m)
    lat, lon = rm.projection.to_latlon(east, north)
    cols = {
        "segment": pa.array(np.arange(rm.s0_m.size), pa.int32()),
        "s_start_m": pa.array(rm.s0_m),
        "s_end_m": pa.array(rm.s0_m + rm.segment_m),
        "latitude_deg": pa.array(lat),
        "longitude_deg": pa.array(lon),
        "grade_deg": pa.array(rm.grade_deg, from_pandas=True),
        "sigma_deg": pa.array(rm.sigma_deg, from_pandas=True),
        "spread_deg": pa.array(rm.spread_deg, from_pandas=True),
        "n_drives": pa.array(rm.n_drives, pa.int32()),
        "n_estimates": pa.array(rm.n_estimates, pa.int64()),
        "n_rejected": pa.array(_n_rejected(rm), pa.int32()),
    }
    if truth_deg is not None:
        cols["truth_grade_deg"] = pa.array(truth_deg, from_pandas=True)
    sink = pa.BufferOutputStream()
    pq.write_table(pa.table(cols), sink, compression="zstd")
    atomic_write_bytes(path, sink.getvalue().to_pybytes())


def truth_by_segment(truth_csv: Path, rm: RoadMap, max_offset_m: float = 15.0) -> np.ndarray:
    """The true gradient per segment, from a simulator truth CSV (latitude_deg,
    longitude_deg, grade_deg, distance_m): the truth's positions projected onto the map's
    centre line, its gradient averaged over each segment by distance driven."""
    data = np.genfromtxt(truth_csv, delimiter=",", names=True)
    dist = data["distance_m"]
    cell = np.floor(dist / 0.5)
    keep = np.concatenate([[True], np.diff(cell) > 0])  # one sample per 0.5 m driven
    lat, lon, grade = (
        data["latitude_deg"][keep],
        data["longitude_deg"][keep],
        data["grade_deg"][keep],
    )
    dist = dist[keep]
    east, north = rm.projection.to_en(lat, lon)
    s = place_on_line(rm.line, east, north, dist, max_offset_m)
    ok = np.isfinite(s)
    k = np.floor(s[ok] / rm.segment_m).astype(int)
    n = rm.s0_m.size
    inside = (k >= 0) & (k < n)
    w = np.gradient(dist)[ok][inside]
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.bincount(k[inside], weights=w * grade[ok][inside], minlength=n) / np.bincount(
            k[inside], weights=w, minlength=n
        )
    return out


def place_on_line(
    line: CentreLine, east: np.ndarray, north: np.ndarray, dist_m: np.ndarray, max_offset_m: float
) -> np.ndarray:
    """Arc length on the line of each true position (NaN farther than max_offset_m), searched
    near the previous one advanced by the distance driven (the truth needs no smoothing)."""
    s = np.full(east.size, np.nan)
    pred = math.nan
    for i in range(east.size):
        lo, hi = (-1.0, line.length_m + 1) if pred != pred else (pred - 30.0, pred + 30.0)
        si, r = line.project(east[i], north[i], lo, hi)
        step = dist_m[i + 1] - dist_m[i] if i + 1 < dist_m.size else 0.0
        if r <= max_offset_m:
            s[i] = si
            pred = si + step
        elif pred == pred:
            pred += step
    return s


def rms(err: np.ndarray) -> float:
    err = err[np.isfinite(err)]
    return float(np.sqrt(np.mean(err * err))) if err.size else math.nan


def plot(
    rm: RoadMap, truth: np.ndarray | None, path: Path, drive: int = 0, title: str = ""
) -> None:
    """The map's gradient vs the truth vs one drive along the road (matplotlib Agg)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    mid = (rm.s0_m + rm.segment_m / 2) / 1000.0
    fig, (ax1, ax2) = plt.subplots(
        2, 1, sharex=True, figsize=(11, 6), gridspec_kw={"height_ratios": [3, 1]}
    )
    if truth is not None:
        ax1.plot(mid, truth, color="black", lw=1.2, label="truth")
    ax1.plot(mid, rm.drive_means[drive], color="tab:orange", lw=0.8, alpha=0.8,
             label=f"one drive ({rm.drive_names[drive]})")  # fmt: skip
    ax1.plot(mid, rm.grade_deg, color="tab:blue", lw=1.2,
             label=f"map ({len(rm.drive_names)} drives)")  # fmt: skip
    ax1.set_ylabel("gradient (deg)")
    ax1.grid(True, alpha=0.3)
    ax1.legend(loc="upper right")
    ax1.set_title(title or f"road-gradient map, {rm.segment_m:g} m segments")
    if truth is not None:
        ax2.plot(
            mid,
            rm.drive_means[drive] - truth,
            color="tab:orange",
            lw=0.7,
            label="one drive - truth",
        )
        ax2.plot(mid, rm.grade_deg - truth, color="tab:blue", lw=0.9, label="map - truth")
        ax2.axhline(0.0, color="black", lw=0.5)
        ax2.set_ylabel("error (deg)")
        ax2.legend(loc="upper right", fontsize=8)
    ax2.set_xlabel("distance along the road (km)")
    ax2.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
