"""Road profiles over distance: gradient on a fine grid, elevation integrated from it.

A road is built from segments (level, ramp, constant grade, smooth hill, crest,
speed bump); grade changes are smoothed over vertical curves as on real roads, and
elevation is the integral of sin(grade) over arc length, so the two always agree.
A rough surface (`roughness_profile`, ISO 8608) is an unevenness apart from the gradient:
it pitches the body and shakes wheels and sensors (body.py, sensors.py), while the
gradient a map or a survey gives, the truth, is the road's own.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gradientd.sim.geo import GeoTrace

GRID_M = 0.25  # profile resolution; a speed bump is ~4 m long


@dataclass(frozen=True)
class Road:
    """Gradient (rad, positive uphill) and elevation (m) sampled every `step_m` of arc length."""

    grade_rad: np.ndarray
    elevation_m: np.ndarray
    step_m: float = GRID_M
    bumps_m: tuple[float, ...] = ()  # arc length of each speed bump's start (drivers slow down)
    geo: GeoTrace | None = None  # where the road is on the earth (geo.py); None: nowhere
    # the surface's unevenness on the same grid (m, zero mean; not in grade_rad) and its
    # severity per grid point (ISO 8608 G_d(n0) / class C's 256e-6 m^3; 0 where smooth)
    roughness_m: np.ndarray | None = None
    roughness_class: np.ndarray | None = None

    @property
    def length_m(self) -> float:
        return (self.grade_rad.size - 1) * self.step_m

    def grade_at(self, s_m: np.ndarray | float) -> np.ndarray | float:
        """Gradient in rad at arc length s (held constant beyond the ends)."""
        x = np.arange(self.grade_rad.size) * self.step_m
        return np.interp(s_m, x, self.grade_rad)

    def elevation_at(self, s_m: np.ndarray | float) -> np.ndarray:
        """Elevation at s; beyond the ends it continues along the end gradient."""
        x = np.arange(self.elevation_m.size) * self.step_m
        s = np.asarray(s_m, dtype=float)
        h = np.interp(s, x, self.elevation_m)
        end = self.length_m
        over = s > end
        under = s < 0.0
        h = np.where(over, self.elevation_m[-1] + (s - end) * math.sin(self.grade_rad[-1]), h)
        return np.where(under, self.elevation_m[0] + s * math.sin(self.grade_rad[0]), h)


class RoadBuilder:
    """Appends segments to a gradient profile; `build()` smooths and integrates it.

    Grades are in degrees (what road signs and the paper use); every segment length in m.
    """

    def __init__(self, start_grade_deg: float = 0.0, vertical_curve_m: float = 40.0) -> None:
        self._grade: list[np.ndarray] = []
        self._bumps: list[tuple[float, float, float]] = []
        self._current = start_grade_deg
        self._length = 0.0
        self._vc = vertical_curve_m
        self._undulation: tuple[np.random.Generator, float, float] | None = None

    @property
    def length_m(self) -> float:
        return self._length

    def _append(self, grades_deg: np.ndarray) -> RoadBuilder:
        self._grade.append(grades_deg)
        self._length += grades_deg.size * GRID_M
        if grades_deg.size:
            self._current = float(grades_deg[-1])
        return self

    def _n(self, length_m: float) -> int:
        return max(1, round(length_m / GRID_M))

    def level(self, length_m: float) -> RoadBuilder:
        """A level stretch (grade ramps to 0 over the vertical curve first)."""
        return self.grade(0.0, length_m)

    def grade(self, grade_deg: float, length_m: float) -> RoadBuilder:
        """A constant grade; the change from the previous grade is a vertical curve."""
        n_vc = min(self._n(self._vc), self._n(length_m))
        n = self._n(length_m)
        u = np.linspace(0.0, 1.0, n_vc, endpoint=False) + 1.0 / n_vc
        ramp = self._current + (grade_deg - self._current) * (3 * u**2 - 2 * u**3)
        return self._append(np.concatenate([ramp, np.full(n - n_vc, float(grade_deg))]))

    def ramp(self, to_grade_deg: float, length_m: float) -> RoadBuilder:
        """Grade changing linearly over the whole segment."""
        n = self._n(length_m)
        u = (np.arange(n) + 1.0) / n
        return self._append(self._current + (to_grade_deg - self._current) * u)

    def hill(self, peak_grade_deg: float, length_m: float) -> RoadBuilder:
        """A smooth hill: grade rises from the current value to the peak and back (cosine)."""
        n = self._n(length_m)
        u = (np.arange(n) + 1.0) / n
        base = self._current
        return self._append(base + (peak_grade_deg - base) * 0.5 * (1 - np.cos(2 * np.pi * u)))

    def crest(self, grade_deg: float, length_m: float) -> RoadBuilder:
        """Over a crest: +grade to -grade through a smooth vertical curve of length_m."""
        third = length_m / 3.0
        return self.grade(grade_deg, third).ramp(-grade_deg, third).grade(-grade_deg, third)

    def speed_bump(self, height_m: float = 0.075, length_m: float = 3.7) -> RoadBuilder:
        """A round-top speed bump (cosine elevation), superposed on the current grade."""
        self._bumps.append((self._length, height_m, length_m))
        return self.grade(self._current, length_m + 2.0)

    def undulate(self, rng: np.random.Generator, sigma_deg: float, length_m: float) -> RoadBuilder:
        """Superpose small random undulation (a real road is never a perfect plane)."""
        self._undulation = (rng, sigma_deg, length_m)
        return self

    def build(self) -> Road:
        g = np.concatenate([[self._grade[0][0] if self._grade else 0.0], *self._grade])
        und = self._undulation
        if und is not None:
            rng, sigma, corr = und
            # smoothed white noise: a Gaussian kernel over the correlation length
            n_k = max(3, int(2 * corr / GRID_M))
            x = np.arange(-n_k, n_k + 1) * GRID_M
            kern = np.exp(-0.5 * (x / (corr / 2)) ** 2)
            w = rng.standard_normal(g.size + 2 * n_k)
            u = np.convolve(w, kern, mode="valid")[: g.size]
            g = g + sigma * u / np.std(u)
        grade_rad = np.radians(g)
        s = np.arange(grade_rad.size) * GRID_M
        for s0, h, length in self._bumps:
            # elevation h/2 (1 - cos 2 pi u) -> slope dh/ds = pi h / L sin(2 pi u)
            u = (s - (s0 + 1.0)) / length
            inside = (u > 0) & (u < 1)
            slope = np.where(inside, math.pi * h / length * np.sin(2 * math.pi * u), 0.0)
            grade_rad = np.arctan(np.tan(grade_rad) + slope)
        bumps = tuple(s0 + 1.0 for s0, _, _ in self._bumps)
        return Road(grade_rad, integrate_elevation(grade_rad, GRID_M), GRID_M, bumps)


# ISO 8608's G_d(n0) at n0 = 0.1 cycles/m (geometric mean of the class), m^3
ISO_8608_G0 = {"A": 16e-6, "B": 64e-6, "C": 256e-6, "D": 1024e-6, "E": 4096e-6}
_ROUGH_REF_G0 = ISO_8608_G0["C"]


def roughness_profile(
    rng: np.random.Generator,
    length_m: float,
    sections: list[tuple[float, float, float]],
    corner_m: float = 10.0,
) -> tuple[np.ndarray, np.ndarray]:
    """(unevenness m, severity) on the road grid for rough `sections` (start m, length m,
    G_d(n0) m^3): ISO 8608's displacement spectrum G_d(n) = G_d(n0) (n / n0)^-2, a random
    walk in distance, its wavelengths beyond `corner_m` taken out (longer ones are the
    road's gradient, which acts on the car as gradient: the undulation's, the truth's),
    faded in and out over 10 m at each end of a section."""
    n = round(length_m / GRID_M) + 1
    s = np.arange(n) * GRID_M
    # one-sided G_d(n) = G0 (n0/n)^2 is the random walk with increments of variance
    # 2 pi^2 G0 n0^2 per metre
    n0 = 0.1
    a = math.exp(-2.0 * math.pi * GRID_M / corner_m)
    z = np.zeros(n)
    sev = np.zeros(n)
    for start, length, g0 in sections:
        sigma = math.sqrt(2.0 * math.pi**2 * g0 * n0 * n0 * GRID_M)
        i0, i1 = int(start / GRID_M), min(n, int((start + length) / GRID_M))
        if i1 - i0 < 2:
            continue
        w = rng.standard_normal(i1 - i0) * sigma
        prof = np.empty(i1 - i0)
        acc = 0.0
        for k, x in enumerate(w.tolist()):  # the high-passed random walk (AR(1))
            acc = a * acc + x
            prof[k] = acc
        u = s[i0:i1] - start
        fade = np.clip(np.minimum(u, length - u) / 10.0, 0.0, 1.0)
        z[i0:i1] += (prof - prof.mean()) * fade
        sev[i0:i1] = np.maximum(sev[i0:i1], g0 / _ROUGH_REF_G0 * fade)
    return z, sev


def integrate_elevation(grade_rad: np.ndarray, step_m: float) -> np.ndarray:
    """Elevation from gradient: dh/ds = sin(theta), trapezoid rule on the grid."""
    sin = np.sin(grade_rad)
    inc = 0.5 * (sin[1:] + sin[:-1]) * step_m
    return np.concatenate([[0.0], np.cumsum(inc)])


def level_road(length_m: float) -> Road:
    """A level test track (coastdown and braking tests)."""
    return RoadBuilder().level(length_m).build()


def random_hilly_road(
    rng: np.random.Generator,
    length_m: float,
    grade_range_deg: tuple[float, float],
    segment_m: tuple[float, float] = (150.0, 600.0),
    vertical_curve_m: float = 60.0,
    level_share: float = 0.15,
    bumps_per_km: float = 0.0,
    undulation_deg: float = 0.12,
) -> Road:
    """Procedural hills: segments of random grade, hills and crests, with level stretches."""
    b = RoadBuilder(vertical_curve_m=vertical_curve_m)
    lo, hi = grade_range_deg
    b.level(100.0)
    while b.length_m < length_m:
        seg = float(rng.uniform(*segment_m))
        kind = rng.random()
        if kind < level_share:
            b.level(seg)
        elif kind < level_share + 0.45:
            b.grade(float(rng.uniform(lo, hi)), seg)
        elif kind < level_share + 0.75:
            b.hill(float(rng.uniform(lo, hi)), seg)
        else:
            b.crest(float(rng.uniform(0.3, 1.0) * max(abs(lo), abs(hi))), seg)
        if bumps_per_km > 0 and rng.random() < bumps_per_km * seg / 1000.0:
            b.speed_bump()
    if undulation_deg > 0:
        b.undulate(rng, undulation_deg, 30.0)
    return b.build()
