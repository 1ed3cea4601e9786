"""The car's model fitted against the GNSS gradient, bin by bin, with the same smoothing.

The GNSS gradient (gradientd.calibration.gnss) is the altitude's slope over a long
baseline: what the road does within it (a short crest, a sag, the steep bit of a hill)
is flattened. Compared row by row with the model, the flattening is an error that follows
the driving (uphill in a low gear, braking downhill) and goes into what is fitted: on the
simulated ordinary drives, row by row against a 50 m GNSS window, 2nd gear's eta came out
0.025 m/s^2 high and the driveline's efficiencies 3-6 % low, and the paper's method in
town 0.09 deg worse. Here each term of the model is smoothed over road distance with the
GNSS slope's own weights (`GradeProfile.smooth`), so that in

    smooth(a_flat0 - a_meas) - g sin(theta_gnss)
        = sum_c eta_c smooth(1[gear = c]) + smooth(dA + dB v + dC v^2 + dkb bp) / m

both sides carry the same smoothing and it cancels; what is left is the GNSS altitude's
own error, independent of the driving. a_flat0 is the front end's flat-road prediction
with eta = 0 (the paper's eq. (2) with the config's A, B, C, kb), a_meas its lag-matched
measured acceleration; bins where a tenth of the weight falls on rows the model does not
hold for (below the speed gate, reverse, stale inputs) are left out. One least squares
(`fit_paper_gnss`, Huber re-weighted, each bin weighted by the time the car spent in it:
the estimator is judged per row, not per metre), with priors on what the drives cannot
tell apart: A is one number with every gear's eta unless the car coasts in neutral (what
the estimator uses is their sum in each gear); B and C are told apart from the gears'
eta by speed within a gear only.

The same for the driveline (`driveline_design`: the columns of
gradientd.calibration.driveline's least squares, smoothed, the GNSS gradient's force in
the target) and the ESC accelerometer's offset (`accel_offset_fit`: its reading less the
wheels' acceleration, smoothed, is g sin(theta) + o + k a).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from gradientd.calibration.driveline import (
    Design,
    DrivelineRows,
    driveline_design_rows,
    driveline_rows_from_front,
)
from gradientd.calibration.gnss import GradeProfile, odometer_m
from gradientd.estimation import FrontBatch
from gradientd.model.params import GRAVITY_MPS2, VehicleParams
from gradientd.samples import Gear, Sample, Signal, Status

__all__ = [
    "AccelOffset",
    "DrivelineDrive",
    "PaperBins",
    "PaperFit",
    "accel_offset_fit",
    "apply_paper_fit",
    "driveline_design",
    "driveline_drive",
    "fit_paper_gnss",
    "paper_bins",
    "row_distance",
]

_USABLE = (int(Status.VALID), int(Status.SHIFT_IN_PROGRESS), int(Status.OUTSIDE_ENVELOPE))
SHIFTING = int(Gear.SHIFTING)
MIN_VALID_SHARE = 0.9  # of a bin's weight on rows the model is fitted on
# The GNSS slope's error per bin (0.47 deg RMS on the simulator's receiver: 0.08 m/s^2 as
# g sin) and the bins it is correlated over (the window's width): the data's weight
# against the priors.
BIN_NOISE_MPS2 = 0.08
BINS_PER_INDEPENDENT = 20
# Priors (one-sigma) on the changes to the config's values, and on eta (mean, sigma).
PRIOR_STD = {"A": 40.0, "B": 3.0, "C": 0.15, "kb": 60.0}
PRIOR_ETA = (0.1, 0.3)  # m/s^2: the paper's GA searches 0..0.6
FORCES = ("A", "B", "C", "kb")


def row_distance(front: FrontBatch, profile: GradeProfile, lag_s: float) -> np.ndarray:
    """Road distance of what each row describes: the lag-matched rows are about the road
    of lag_s ago."""
    odo = odometer_m(front.t_s, front.speed_mps) / profile.scale
    return np.interp(front.t_s - lag_s, front.t_s, odo)


def _gnss_part(profile: GradeProfile, d: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Per bin: the GNSS slope's part on the valid rows, sin(theta_gnss) less what the
    invalid rows stand for there (their own GNSS gradient put in: it is flattened as the
    window flattens, but on a tenth of the weight at most, MIN_VALID_SHARE)."""
    sin_pt = np.sin(np.radians(profile.grade_deg_at(d)))
    rest, _ = profile.smooth(d, np.where(np.isfinite(sin_pt), sin_pt, 0.0), ~valid)
    return profile.sin_grade - rest


def _huber_lstsq(
    x: np.ndarray, y: np.ndarray, w: np.ndarray, prior_mean: np.ndarray, prior_std: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Weighted least squares with ridge priors, Huber re-weighted (2 robust sigmas):
    coefficients, their covariance (scaled up where the residuals exceed BIN_NOISE_MPS2),
    and the residuals."""
    hub = np.ones(len(y))
    coef = prior_mean.copy()
    cov = np.diag(prior_std**2)
    for _ in range(5):
        wr = w * np.sqrt(hub)
        xa = np.vstack([x * wr[:, None], np.diag(1.0 / prior_std)])
        ya = np.concatenate([y * wr, prior_mean / prior_std])
        coef = np.linalg.lstsq(xa, ya, rcond=None)[0]
        cov = np.linalg.pinv(xa.T @ xa)
        r = y - x @ coef
        sd = max(1.4826 * float(np.median(np.abs(r))), 1e-6) if len(r) else 1.0
        a = np.abs(r) / (2.0 * sd)
        hub = np.where(a > 1.0, 1.0 / np.maximum(a, 1e-12), 1.0)
    r = y - x @ coef
    scale = max(1.0, float(np.mean(r * r)) / BIN_NOISE_MPS2**2) if len(r) else 1.0
    return coef, cov * scale, r


# -- the paper's model -----------------------------------------------------------------


@dataclass(frozen=True)
class PaperBins:
    """Per usable bin of one or more drives: the left-hand side, the smoothed columns and
    the time per metre (the bin's weight)."""

    lhs: np.ndarray  # smooth(a_flat0 - a_meas) - g sin(theta_gnss), m/s^2
    time_per_m: np.ndarray
    columns: dict[str, np.ndarray]

    def __len__(self) -> int:
        return len(self.lhs)

    @staticmethod
    def concat(parts: Sequence[PaperBins]) -> PaperBins:
        names = list(dict.fromkeys(n for p in parts for n in p.columns))
        return PaperBins(
            np.concatenate([p.lhs for p in parts] or [np.zeros(0)]),
            np.concatenate([p.time_per_m for p in parts] or [np.zeros(0)]),
            {n: np.concatenate([p.columns.get(n, np.zeros(len(p))) for p in parts]) for n in names},
        )


def paper_bins(
    front: FrontBatch,
    profile: GradeProfile,
    vehicle: VehicleParams,
    lag_s: float,
    min_speed_mps: float,
) -> PaperBins:
    """The bins of one drive; `front` from the vehicle with eta = 0 (the coastdown model).

    Rows the paper's model holds for: a forward gear or the shifting code (status valid,
    shifting, outside the envelope: the model is computed there), or neutral (coasting:
    the resistance alone), at or above min_speed_mps. (Rows just after a change of gear
    code stay in: their window mixes the codes' rows, but the flat-road prediction's
    window mixes them alike; leaving them out cost a drive that shifts every 10 s most of
    its bins.)"""
    gear = front.gear
    fwd = (gear >= 1) & (gear <= vehicle.forward_gears)
    neutral = (gear == 0) & (front.status == int(Status.REVERSE_OR_NEUTRAL))
    valid = (
        ((np.isin(front.status, _USABLE) & (fwd | (gear == SHIFTING))) | neutral)
        & (front.speed_mps >= min_speed_mps)
        & np.isfinite(front.accel_flat_mps2)
        & np.isfinite(front.accel_measured_mps2)
    )
    d = row_distance(front, profile, lag_s)
    lhs, share = profile.smooth(d, front.accel_flat_mps2 - front.accel_measured_mps2, valid)
    sin_valid = _gnss_part(profile, d, valid)
    use = np.isfinite(sin_valid) & np.isfinite(lhs) & (share >= MIN_VALID_SHARE)
    m = vehicle.mass_kg
    v = front.speed_mps
    bp = np.zeros(len(v)) if front.brake_bar is None else front.brake_bar
    bp = np.maximum(np.where(np.isfinite(bp), bp, 0.0), 0.0)
    raw = {"A": np.full(len(v), 1.0 / m), "B": v / m, "C": v * v / m, "kb": bp / m}
    for c in vehicle.eta_codes():
        raw[f"eta{c}"] = (gear == c).astype(float)
    cols = {name: profile.smooth(d, x, valid)[0][use] for name, x in raw.items()}
    tpm = profile.smooth(d, 1.0 / np.maximum(v, 1.0), valid)[0][use]
    return PaperBins(lhs[use] - GRAVITY_MPS2 * sin_valid[use], tpm / share[use], cols)


@dataclass(frozen=True)
class PaperFit:
    """The paper's model against the GNSS gradient: eta per gear code and the changes to
    A (N), B (N/(m/s)), C (N/(m/s)^2), kb (N/bar), with their one-sigma."""

    eta_mps2: dict[int, float]  # codes without data keep the config's
    eta_std_mps2: dict[int, float]
    delta: dict[str, float]
    delta_std: dict[str, float]
    fitted: tuple[str, ...]  # of A, B, C, kb
    bins: int
    residual_rms_mps2: float
    bins_per_code: dict[int, float]  # the bins' worth of each gear code

    def format(self) -> str:
        d, s = self.delta, self.delta_std
        units = {"A": ("N", 1), "B": ("N/(m/s)", 3), "C": ("N/(m/s)^2", 4), "kb": ("N/bar", 1)}
        parts = [f"{n} {d[n]:+.{units[n][1]}f} +/- {s[n]:.{units[n][1]}f} {units[n][0]}"
                 for n in self.fitted]  # fmt: skip
        lines = [
            f"paper model against the GNSS gradient ({self.bins} bins of 5 m, residual "
            f"{self.residual_rms_mps2:.3f} m/s^2 RMS): "
            + (", ".join(parts) + " against the config's" if parts else "eta only")
        ]
        for c, eta in self.eta_mps2.items():
            label = "shifting" if c == SHIFTING else f"gear {c}"
            n = self.bins_per_code.get(c, 0.0)
            if math.isfinite(self.eta_std_mps2[c]):
                lines.append(f"  {label}: eta = {eta:.4f} +/- {self.eta_std_mps2[c]:.4f} "
                             f"m/s^2 ({n:.0f} bins' worth)")  # fmt: skip
            else:
                lines.append(f"  {label}: no data, eta kept at {eta:.4f}")
        return "\n".join(lines)


def fit_paper_gnss(
    bins: PaperBins,
    previous_eta: dict[int, float],
    fit: Sequence[str] = FORCES,
) -> PaperFit:
    """eta per gear code and the changes of `fit` (some of A, B, C, kb) by one least
    squares over the bins (see the module docstring). A code with less than a bin's
    worth of data keeps its `previous_eta`."""
    fit = tuple(n for n in FORCES if n in fit)
    codes = [c for c in previous_eta if f"eta{c}" in bins.columns]
    names = [*fit, *(f"eta{c}" for c in codes)]
    x = (
        np.column_stack([bins.columns[n] for n in names])
        if len(bins)
        else np.zeros((0, len(names)))
    )
    prior_mean = np.array([0.0] * len(fit) + [PRIOR_ETA[0]] * len(codes))
    prior_std = np.array([PRIOR_STD[n] for n in fit] + [PRIOR_ETA[1]] * len(codes))
    tw = bins.time_per_m / np.mean(bins.time_per_m) if len(bins) else np.zeros(0)
    w = np.sqrt(tw) / (BIN_NOISE_MPS2 * math.sqrt(BINS_PER_INDEPENDENT))
    coef, cov, r = _huber_lstsq(x, bins.lhs, w, prior_mean, prior_std)
    se = np.sqrt(np.maximum(np.diag(cov), 0.0))
    delta: dict[str, float] = dict.fromkeys(FORCES, 0.0)
    delta_sd: dict[str, float] = dict.fromkeys(FORCES, 0.0)
    for i, n in enumerate(fit):
        delta[n], delta_sd[n] = float(coef[i]), float(se[i])
    eta = dict(previous_eta)
    eta_sd = dict.fromkeys(previous_eta, math.inf)
    worth: dict[int, float] = {}
    for j, c in enumerate(codes):
        worth[c] = float(bins.columns[f"eta{c}"].sum())
        if worth[c] >= 1.0:
            eta[c], eta_sd[c] = float(coef[len(fit) + j]), float(se[len(fit) + j])
    rms = float(np.sqrt(np.mean(r * r))) if len(r) else math.nan
    return PaperFit(eta, eta_sd, delta, delta_sd, fit, len(bins), rms, worth)


def apply_paper_fit(vehicle: VehicleParams, fit: PaperFit) -> VehicleParams:
    """The vehicle with the fitted A, B, C, kb and eta (f and cw re-derived from A and C;
    none of them below 0: a resistance does not push)."""
    d = fit.delta
    a = max(0.0, vehicle.coastdown_a_n + d["A"])
    c = max(0.0, vehicle.coastdown_c_n_per_mps2 + d["C"])
    out = dataclasses.replace(
        vehicle,
        coastdown_a_n=a,
        coastdown_b_n_per_mps=max(0.0, vehicle.coastdown_b_n_per_mps + d["B"]),
        coastdown_c_n_per_mps2=c,
        rolling_resistance_f=a / (vehicle.mass_kg * GRAVITY_MPS2),
        drag_coefficient_cw=2.0 * c / (vehicle.air_density_kg_per_m3 * vehicle.frontal_area_m2),
        brake_coefficient_n_per_bar=max(0.0, vehicle.brake_coefficient_n_per_bar + d["kb"]),
    )
    return out.with_eta(fit.eta_mps2)


# -- the driveline ---------------------------------------------------------------------


@dataclass(frozen=True)
class DrivelineDrive:
    """One drive's rows for the driveline fit: the road distance of every front-end row,
    which of them are driveline rows, and those rows (gradient 0: the GNSS gradient's
    force goes into the target bin by bin)."""

    distance_m: np.ndarray
    keep: np.ndarray
    rows: DrivelineRows
    profile: GradeProfile


def driveline_drive(
    front: FrontBatch, profile: GradeProfile, vehicle: VehicleParams, lag_s: float
) -> DrivelineDrive:
    """The driveline rows of one drive (`front`: the coastdown model, no driveline)."""
    rows = driveline_rows_from_front(front, vehicle, 0.0)
    keep = front.valid & (front.gear >= 1)  # driveline_rows_from_front's rows
    assert int(keep.sum()) == len(rows)
    return DrivelineDrive(row_distance(front, profile, lag_s), keep, rows, profile)


def driveline_design(drives: Sequence[DrivelineDrive], vehicle: VehicleParams) -> Design:
    """The driveline fit's least squares over GNSS bins (gradientd.calibration.driveline
    fit_driveline's `design`): its columns and target smoothed like the GNSS slope, the
    GNSS gradient's force m g sin(theta) added to the target. Rows of gears not fitted
    count as rows the model does not hold for."""
    m = vehicle.mass_kg

    def design(eff: np.ndarray, gears: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
        xs, ys = [], []
        for dd in drives:
            sel = np.isin(dd.rows.gear, list(gears))
            part = DrivelineRows(
                *(getattr(dd.rows, f.name)[sel] for f in dataclasses.fields(DrivelineRows))
            )
            x, y = driveline_design_rows(part, vehicle, eff, gears)
            idx = np.flatnonzero(dd.keep)[sel]
            valid = np.zeros(len(dd.distance_m), bool)
            valid[idx] = True

            def smooth(
                col: np.ndarray, dd: DrivelineDrive = dd, idx: np.ndarray = idx,
                valid: np.ndarray = valid,
            ) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
                full = np.zeros(len(dd.distance_m))
                full[idx] = col
                return dd.profile.smooth(dd.distance_m, full, valid)

            ys_d, share = smooth(y)
            sin_valid = _gnss_part(dd.profile, dd.distance_m, valid)
            use = np.isfinite(sin_valid) & np.isfinite(ys_d) & (share >= MIN_VALID_SHARE)
            xs.append(np.column_stack([smooth(x[:, j])[0][use] for j in range(x.shape[1])]))
            ys.append(ys_d[use] + m * GRAVITY_MPS2 * sin_valid[use])
        return np.vstack(xs), np.concatenate(ys)

    return design


# -- the accelerometer's offset -----------------------------------------------------------


def held_at(
    samples: Sequence[Sample], signal: Signal, t_s: np.ndarray, max_age_s: float
) -> np.ndarray:
    """The signal's latest value at each time (NaN before it, or older than max_age_s)."""
    ts = np.array([s.t_s for s in samples if s.signal is signal], float)
    xs = np.array([s.value for s in samples if s.signal is signal], float)
    if not len(ts):
        return np.full(len(t_s), np.nan)
    o = np.argsort(ts, kind="stable")
    ts, xs = ts[o], xs[o]
    k = np.searchsorted(ts, t_s, side="right") - 1
    ok = (k >= 0) & (t_s - ts[np.maximum(k, 0)] <= max_age_s)
    return np.where(ok, xs[np.maximum(k, 0)], np.nan)


@dataclass(frozen=True)
class AccelOffset:
    """The accelerometer's offset against the GNSS gradient (m/s^2), its one-sigma, the
    gain on the smoothed acceleration (pitch, the wheels' slip and scale), the bins."""

    offset_mps2: float
    std_mps2: float
    gain: float
    bins: int


def accel_offset_fit(
    drives: Sequence[tuple[Sequence[Sample], FrontBatch, GradeProfile]], lag_s: float
) -> AccelOffset | None:
    """The ESC accelerometer's offset o: its reading less the wheels' acceleration,
    smoothed like the GNSS slope, is g sin(theta) + o + k a (the pitch, the tyres' slip
    and the wheel speeds' scale all follow the acceleration, which a window of a hundred
    metres mostly averages away); least squares for o and k over the bins. None
    without bins (no accelerometer, no GNSS)."""
    ys, xs = [], []
    for samples, front, profile in drives:
        fx = held_at(samples, Signal.LONGITUDINAL_ACCEL, front.t_s - lag_s, 0.1)
        d = row_distance(front, profile, lag_s)
        a = front.accel_measured_mps2
        valid = np.isfinite(fx) & np.isfinite(a) & (front.speed_mps >= 3.0)
        q, share = profile.smooth(d, fx - a, valid)
        sa = profile.smooth(d, a, valid)[0]
        sin_valid = _gnss_part(profile, d, valid)
        use = np.isfinite(sin_valid) & np.isfinite(q) & (share >= MIN_VALID_SHARE)
        ys.append(q[use] - GRAVITY_MPS2 * sin_valid[use])
        xs.append(np.column_stack([share[use], sa[use]]))  # o on the valid rows' share
    y = np.concatenate(ys or [np.zeros(0)])
    if len(y) < BINS_PER_INDEPENDENT:
        return None
    x = np.vstack(xs)
    w = np.full(len(y), 1.0 / (BIN_NOISE_MPS2 * math.sqrt(BINS_PER_INDEPENDENT)))
    coef, cov, _ = _huber_lstsq(x, y, w, np.zeros(2), np.array([1.0, 1.0]))
    return AccelOffset(float(coef[0]), float(math.sqrt(cov[0, 0])), float(coef[1]), len(y))
