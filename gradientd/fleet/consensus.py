"""The drives' consensus per road segment: outliers gated out, bad drives found and left out.

One wrong drive must not move the map (issue #25): a drive whose accelerometer reads
+0.5 m/s^2 high (3 deg on every segment, VALID, sigma 0.12) or one that says 89 deg at a
sigma of 1e-9 took the inverse-variance mean with it. Two defences, both against the
other drives of the same road:

- **per segment** (`combine`): each drive's segment mean is tested against the median of
  all the drives there (robust: a minority cannot move it), normalised by the drive's own
  sigma (floored at SIGMA_FLOOR_DEG; without one, the paper's method, by the drives'
  robust spread) and the median's; a drive farther than SEGMENT_GATE sigmas is left out
  of that segment. The kept drives are combined by inverse variance as before, and the
  sigma is made honest: multiplied by the Birge ratio sqrt(chi^2 / (n-1)) when the kept
  drives scatter more than their sigmas say (without sigmas: their spread there, but
  never less than their spread over the road, over sqrt(n));
- **per drive** (`screen_drives`): each drive's residuals against the consensus of the
  others (leave-one-out), over every segment they share; their median is the drive's
  systematic bias. A bias beyond DRIVE_BIAS_GATE of its own sigma is one no estimate of
  that drive can be trusted for: the drive is reported and left out of the map, the worst
  first, then the others judged again without it.

Neither can judge with fewer than MIN_DRIVES_TO_JUDGE drives (two that disagree: which
one is wrong?); there the disagreement only widens the sigma.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

# The smallest one-sigma a drive's segment mean is believed to have. No drive knows a
# 10 m segment's gradient better than the map of ten fused drives does (0.044 deg RMS
# against the truth, scripts/fleet-map-accuracy.sh: the error that repeats at the same
# bends from run to run and does not average out); the clean drives of the simulated
# fleet report 0.098-0.27 deg (fusion) and 0.30-1.5 deg (robust) on 10 runs x 647
# segments, so the floor never binds on them, and a reported 1e-9 weighs at most as
# much as six clean fused drives.
SIGMA_FLOOR_DEG = 0.05
# Gate of a drive's segment mean against the segment's median, in sigmas (the drive's and
# the median's, in quadrature). A Gaussian error beyond 5 sigma is 6e-7; the drives'
# errors have heavier tails (hard braking at the same bends): on 10 clean fused runs it
# leaves out 0.14 % of the drives' segment means (docs/fleet-map.md), and the 5- and
# 10-drive maps are 0.004 and 0.003 deg better for it.
SEGMENT_GATE = 5.0
# Gate of a drive's systematic bias against its own sigma: 3 sigma of a single estimate
# (not of the mean of many: the errors are correlated along the road), 0.38 deg for a
# fused drive (an accelerometer 0.065 m/s^2 off). Clean drives, every map of the first
# 3..10 of 10 runs: |z| <= 0.34 (fusion), 0.29 (paper), 0.25 (robust) (docs/fleet-map.md).
DRIVE_BIAS_GATE = 3.0
MIN_DRIVES_TO_JUDGE = 3  # two that disagree cannot tell which one is wrong
MIN_COMMON_SEGMENTS = 20  # 200 m of road shared with the consensus: enough to call a bias
MAD_TO_SIGMA = 1.4826  # the median absolute deviation of a Gaussian is 0.6745 sigma
MEDIAN_EFFICIENCY = 1.2533  # the median's standard error is sqrt(pi/2) sigma / sqrt(n)


@dataclass(frozen=True)
class Combined:
    """Per segment across drives: grade, sigma, spread, drives kept, and (drives, segments)
    which drive's mean the gate left out."""

    grade_deg: np.ndarray
    sigma_deg: np.ndarray
    spread_deg: np.ndarray
    n_drives: np.ndarray
    rejected: np.ndarray


def drive_spreads(g: np.ndarray, sg: np.ndarray) -> np.ndarray:
    """Per drive, for the segments where not every drive reports a sigma (the paper's
    method): the robust spread (MAD) of its differences from the median of the other
    drives, over the whole road (a few drives per segment are too few for a spread of
    their own); NaN for a drive with sigmas everywhere."""
    have = np.isfinite(g)
    n = have.sum(axis=0)
    reports = have & np.isfinite(sg) & (sg > 0)
    no_sigma = (reports.sum(axis=0) < n) & (n >= MIN_DRIVES_TO_JUDGE)
    out = np.full(g.shape[0], np.nan)
    if not no_sigma.any():
        return out
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore", RuntimeWarning)  # segments with no other drive
        for i in range(g.shape[0]):
            others = np.nanmedian(np.delete(g[:, no_sigma], i, axis=0), axis=0)
            dev = np.abs(g[i, no_sigma] - others)
            if np.isfinite(dev).any():
                out[i] = MAD_TO_SIGMA * np.nanmedian(dev)
    return out


def combine(
    g: np.ndarray,
    sg: np.ndarray,
    gate: float | None = SEGMENT_GATE,
    floor: float = SIGMA_FLOOR_DEG,
    spreads: np.ndarray | None = None,
) -> Combined:
    """Per segment across drives (rows of g, its sigmas sg; NaN: no data): the gate, then
    the inverse-variance mean of the kept drives where every drive reports a sigma (the
    robust and fusion methods), else their plain mean (the paper's method: sigma = their
    spread / sqrt(n)). The gate's sigma of a drive: its own, floored, where every drive
    of the segment reports one; else the larger of its `drive_spreads` (given: those of a
    larger set of drives, computed once) and the drives' spread (MAD) in that segment,
    floored: without an altitude fit the paper's drives differ by their mass errors, in
    proportion to the grade, so a steep segment spreads them more than the road does.
    `gate` None: no gate, no floor, no Birge ratio (the map before issue #25:
    `build_map(robust=False)`)."""
    have = np.isfinite(g)
    n_all = have.sum(axis=0)
    reports = have & np.isfinite(sg) & (sg > 0)
    use_sigma = (reports.sum(axis=0) == n_all) & (n_all > 0)
    rejected = np.zeros_like(have)
    if gate is not None:
        if spreads is None:
            spreads = drive_spreads(g, sg)
        own = np.maximum(np.where(np.isfinite(sg), sg, 0.0), floor)
        with warnings.catch_warnings(), np.errstate(all="ignore"):
            warnings.simplefilter("ignore", RuntimeWarning)
            gm = np.where(have, g, np.nan)
            mad = MAD_TO_SIGMA * np.nanmedian(np.abs(gm - np.nanmedian(gm, axis=0)), axis=0)
        here = np.nan_to_num(mad)[None, :]
        spread = np.maximum(np.maximum(np.nan_to_num(spreads)[:, None], here), floor)
        s = np.where(use_sigma[None, :], own, spread)
        with warnings.catch_warnings(), np.errstate(all="ignore"):
            warnings.simplefilter("ignore", RuntimeWarning)
            med = np.nanmedian(np.where(have, g, np.nan), axis=0)
            s_med = MEDIAN_EFFICIENCY * np.nanmedian(np.where(have, s, np.nan), axis=0)
            s_med = s_med / np.sqrt(np.maximum(n_all, 1))
            z = (g - med[None, :]) / np.sqrt(s * s + s_med[None, :] ** 2)
        rejected = have & (n_all >= MIN_DRIVES_TO_JUDGE)[None, :] & (np.abs(z) > gate)
        sg = np.where(reports, np.maximum(sg, floor), sg)
    kept = have & ~rejected
    n = kept.sum(axis=0)
    w = np.where(kept, 1.0, 0.0)
    w = np.where(use_sigma[None, :] & kept, 1.0 / np.where(reports, sg, 1.0) ** 2, w)
    gz = np.where(kept, g, 0.0)
    with warnings.catch_warnings(), np.errstate(invalid="ignore", divide="ignore"):
        warnings.simplefilter("ignore", RuntimeWarning)  # no drive kept: NaN
        wsum = w.sum(axis=0)
        grade = (w * gz).sum(axis=0) / wsum
        dev2 = np.where(kept, (gz - grade[None, :]) ** 2, 0.0)
        var_between = (w * dev2).sum(axis=0) / wsum
        spread = np.where(n >= 2, np.sqrt(var_between * n / np.maximum(n - 1, 1)), np.nan)
        sigma = np.where(use_sigma, 1.0 / np.sqrt(wsum), spread / np.sqrt(n))
        if gate is not None:  # honest: as wide as the kept drives' scatter says
            chi2 = (w * dev2).sum(axis=0)
            birge = np.where(n >= 2, np.sqrt(chi2 / np.maximum(n - 1, 1)), 1.0)
            sigma = np.where(use_sigma, sigma * np.maximum(birge, 1.0), sigma)
            # without sigmas: two drives that happen to agree to 1e-4 deg do not know the
            # grade to 1e-4; the kept drives' spread over the road is the least it is
            assert spreads is not None
            road = np.sqrt(np.nanmean(np.where(kept, spreads[:, None] ** 2, np.nan), axis=0))
            least = np.fmax(np.fmax(np.nan_to_num(spread, nan=-1.0), road), floor)
            least = np.where(np.isfinite(road) | (n >= 2), least, np.nan)
            sigma = np.where(use_sigma, sigma, least / np.sqrt(n))
    grade = np.where(n > 0, grade, np.nan)
    sigma = np.where(n > 0, sigma, np.nan)
    return Combined(grade, sigma, spread, n, rejected)


@dataclass(frozen=True)
class DriveVerdict:
    """One drive against the consensus of the others: its bias (median residual over the
    segments they share), the sigma it is judged by, z = bias / sigma, and whether it was
    left out (`reason`: why it was not judged, when it was not)."""

    name: str
    bias_deg: float
    sigma_deg: float
    z: float
    segments: int
    excluded: bool = False
    reason: str = ""

    def line(self) -> str:
        """The one stderr line of a drive left out."""
        return (
            f"map: drive {self.name} left out: it reads {self.bias_deg:+.2f} deg against the "
            f"other drives on {self.segments} segments ({abs(self.z):.1f} sigma, gate "
            f"{DRIVE_BIAS_GATE:g}; sigma {self.sigma_deg:.3f} deg)"
        )


def _verdict(name: str, gi: np.ndarray, si: np.ndarray, ref: Combined) -> DriveVerdict:
    """Drive gi (its sigmas si) against the consensus ref of the others."""
    common = np.isfinite(gi) & np.isfinite(ref.grade_deg) & (ref.n_drives >= 2)
    k = int(common.sum())
    if k < MIN_COMMON_SEGMENTS:
        return DriveVerdict(name, math.nan, math.nan, math.nan, k,
                            reason=f"shares {k} segments with the others' consensus")  # fmt: skip
    r = gi[common] - ref.grade_deg[common]
    bias = float(np.median(r))
    own = si[common]
    if np.all(np.isfinite(own) & (own > 0)):  # its sigma, floored as the map floors it
        s_own = float(np.median(np.maximum(own, SIGMA_FLOOR_DEG)))
    else:  # no sigma (the paper's method): the spread of its residuals
        s_own = max(MAD_TO_SIGMA * float(np.median(np.abs(r - bias))), SIGMA_FLOOR_DEG)
    s_ref = float(np.median(ref.sigma_deg[common]))
    sigma = math.hypot(s_own, s_ref)
    return DriveVerdict(name, bias, sigma, bias / sigma, k)


def screen_drives(
    g: np.ndarray, sg: np.ndarray, names: Sequence[str], gate: float = DRIVE_BIAS_GATE
) -> list[DriveVerdict]:
    """Every drive judged against the leave-one-out consensus (`combine`) of the others
    still in; the worst beyond `gate` is left out and the rest judged again, until none is
    beyond it or fewer than MIN_DRIVES_TO_JUDGE are left. One verdict per drive, in order
    (the one left out keeps the verdict that left it out)."""
    active = list(range(len(names)))
    final: dict[int, DriveVerdict] = {}
    while True:
        current: dict[int, DriveVerdict] = {}
        if len(active) >= MIN_DRIVES_TO_JUDGE:
            spreads = drive_spreads(g[active], sg[active])
            for k, i in enumerate(active):
                others = [j for j in active if j != i]
                ref = combine(g[others], sg[others], spreads=np.delete(spreads, k))
                current[i] = _verdict(names[i], g[i], sg[i], ref)
        else:
            why = f"{len(active)} drives: too few to judge"
            for i in active:
                current[i] = DriveVerdict(names[i], math.nan, math.nan, math.nan, 0, reason=why)
        judged = [i for i in current if math.isfinite(current[i].z)]
        worst = max(judged, key=lambda i: abs(current[i].z), default=None)
        if worst is None or abs(current[worst].z) <= gate:
            final.update(current)
            break
        v = current[worst]
        final[worst] = DriveVerdict(v.name, v.bias_deg, v.sigma_deg, v.z, v.segments, True)
        active.remove(worst)
    return [final[i] for i in range(len(names))]
