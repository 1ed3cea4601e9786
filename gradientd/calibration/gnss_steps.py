"""The calibration's steps on ordinary drives with GNSS (`gradientd calibrate --gnss`).

No coastdown strip, surveyed route or inclinometer: the GNSS altitude over road
distance is the gradient's reference (gradientd.calibration.gnss), and against it, with
the same smoothing on both sides (gradientd.calibration.gnss_fit):

1. `prepare`: the wheel speeds' scale against the GNSS path (the road distance for the
   gradient; the effective rolling radius is reported), then each drive's GNSS
   gradient profile;
2. `fit_paper`: the paper's model, eta per gear and the changes of A, B, C and kb
   that no coastdown or braking runs fixed (coasting, braking and every other stretch);
3. `fit_driveline`: the driveline (gradientd.calibration.driveline's least squares);
4. `fit_accelerometer`: the ESC accelerometer's offset against the GNSS gradient, then
   its pitch gain, delay and the tyres' slip from the fusion filter run over the drives
   with that offset (gradientd.calibration.fusion).

`gradientd.calibration.car.calibrate_car` runs them, as the level-road and reference
steps, and reports them.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from gradientd.calibration import gnss_fit
from gradientd.calibration.driveline import (
    DrivelineFit,
    DrivelineRows,
    driveline_rows_from_front,
    fit_driveline,
)
from gradientd.calibration.fusion import AccelCalibration, calibrate_accelerometer
from gradientd.calibration.gnss import (
    GnssFixes,
    GradeProfile,
    GradeSettings,
    SpeedScale,
    grade_profile,
    odometer_m,
    speed_scale,
)
from gradientd.calibration.paper import previous_eta
from gradientd.estimation import FrontBatch, front_end_batch
from gradientd.model.params import EstimatorSettings, VehicleParams
from gradientd.samples import Gear, Sample, Signal

__all__ = ["GnssDrive", "GnssSet", "fit_accelerometer", "fit_driveline_gnss", "fit_paper",
           "prepare"]  # fmt: skip

MAX_SCALE_DEVIATION = 0.03  # wheel speeds this far off GNSS: the tyre size is wrong


@dataclass(frozen=True)
class GnssDrive:
    """One ordinary drive with its GNSS: samples, fixes, the gradient profile."""

    name: str
    samples: Sequence[Sample]
    fixes: GnssFixes
    source: str  # "the bus", "track FILE (+offset s)"
    t_s: np.ndarray  # the speed samples
    speed_mps: np.ndarray
    profile: GradeProfile


@dataclass(frozen=True)
class GnssSet:
    """The prepared drives, the wheel speeds' scale, and what to report."""

    drives: list[GnssDrive]
    scale: SpeedScale | None
    lines: list[str]
    warnings: list[str]

    @property
    def k(self) -> float:
        return self.scale.scale if self.scale is not None else 1.0


def _speed(samples: Sequence[Sample]) -> tuple[np.ndarray, np.ndarray]:
    rows = [(s.t_s, s.value) for s in samples if s.signal is Signal.VEHICLE_SPEED]
    a = np.array(rows, float).reshape(-1, 2)
    ok = np.isfinite(a).all(1)
    return a[ok, 0], a[ok, 1]


def prepare(
    drives: Sequence[tuple[str, Sequence[Sample], GnssFixes, str]],
    vehicle: VehicleParams,
    settings: GradeSettings | None = None,
) -> GnssSet:
    """Step 1: (name, samples, fixes on the log's clock, source) per drive -> the scale and
    the profiles. The scale twice: the road distance on a grade is the horizontal one over
    cos(grade), and the grade needs the road distance (a second pass is exact to 1e-5)."""
    settings = settings or GradeSettings()
    lines: list[str] = []
    warnings: list[str] = []
    speeds = [_speed(s) for _, s, _, _ in drives]
    pairs = list(zip(drives, speeds, strict=True))
    first = speed_scale([(f, t, v, None) for (_, _, f, _), (t, v) in pairs], settings)
    k = first.scale if first is not None else 1.0
    graded = []
    for (_, _, f, _), (t, v) in pairs:
        prof = grade_profile(f, t, v, k, settings)
        graded.append((f, t, v, prof.grade_deg_at(odometer_m(t, v) / k)))
    scale = speed_scale(graded, settings) if first is not None else None
    k = scale.scale if scale is not None else 1.0
    if scale is None:
        warnings.append(
            "GNSS: no fast, straight stretch with a fix to check the wheel speeds' scale "
            "against: road distances are the wheel odometer's"
        )
    else:
        radius = vehicle.tyre_radius_m / k
        lines.append(
            scale.format() + f": the effective rolling radius is {radius:.4f} m where "
            f"tyre_radius_m is {vehicle.tyre_radius_m:.4f} (kept: the wheel speeds, the "
            "resistance and eta all carry that scale alike)"
        )
        if abs(k - 1.0) > MAX_SCALE_DEVIATION:
            warnings.append(
                f"the wheel speeds read {100.0 * (k - 1.0):+.1f} % against GNSS: is "
                "tyre_radius_m the fitted tyres' (another size, winter tyres)?"
            )
    out = []
    for (name, samples, fixes, source), (t, v) in pairs:
        prof = grade_profile(fixes, t, v, k, settings)
        dist = float(odometer_m(t, v)[-1] / k) if len(t) else 0.0
        lines.append(
            f"{name}: GNSS from {source}: {prof.fixes} fixes, {dist / 1000.0:.1f} km, the "
            f"gradient on {100.0 * prof.covered_share:.0f} % of it (altitude "
            f"{prof.residual_rms_m:.1f} m RMS about its fit)"
        )
        if prof.covered_share < 0.5:
            warnings.append(f"{name}: a GNSS gradient on {100.0 * prof.covered_share:.0f} % "
                            "of the drive only (loss of fix, a short drive)")  # fmt: skip
        out.append(GnssDrive(name, samples, fixes, source, t, v, prof))
    return GnssSet(out, scale, lines, warnings)


def _lag(settings: EstimatorSettings) -> float:
    return settings.filter.window_s / 2.0


def fit_paper(
    vehicle: VehicleParams,
    settings: EstimatorSettings,
    gset: GnssSet,
    forces: Sequence[str],
    min_speed_mps: float | None = None,
) -> tuple[gnss_fit.PaperFit, VehicleParams]:
    """Step 2: eta per gear and the changes of `forces` (of A, B, C, kb); ValueError when
    no bin is usable."""
    zero = vehicle.with_eta({c: 0.0 for c in (*vehicle.eta_codes(), int(Gear.REVERSE))})
    st = dataclasses.replace(settings, model="coastdown")
    gate = settings.speed_gate_mps if min_speed_mps is None else min_speed_mps
    parts = [
        gnss_fit.paper_bins(front_end_batch(d.samples, zero, st), d.profile, zero, _lag(st), gate)
        for d in gset.drives
    ]
    bins = gnss_fit.PaperBins.concat(parts)
    if len(bins) < gnss_fit.BINS_PER_INDEPENDENT:
        raise ValueError(
            "no usable GNSS bins for the paper's model (too little driving above the speed "
            "gate with a fix, or inputs missing)"
        )
    fit = gnss_fit.fit_paper_gnss(bins, previous_eta(vehicle), forces)
    return fit, gnss_fit.apply_paper_fit(vehicle, fit)


def fronts(vehicle: VehicleParams, settings: EstimatorSettings, gset: GnssSet) -> list[FrontBatch]:
    """The front end's rows of each drive with the coastdown model, no driveline."""
    st = dataclasses.replace(settings, model="coastdown")
    plain = dataclasses.replace(vehicle, driveline=None)
    return [front_end_batch(d.samples, plain, st) for d in gset.drives]


def fit_driveline_gnss(
    vehicle: VehicleParams,
    settings: EstimatorSettings,
    gset: GnssSet,
    fronts_: Sequence[FrontBatch],
) -> DrivelineFit | None:
    """Step 3 (`fronts_` from `fronts`); None without a driveline row."""
    plain = dataclasses.replace(vehicle, driveline=None)
    lag = _lag(settings)
    drives, rows = [], []
    for d, front in zip(gset.drives, fronts_, strict=True):
        dd = gnss_fit.driveline_drive(front, d.profile, plain, lag)
        drives.append(dd)
        # the rows as the report sees them: each with its GNSS gradient (the fit itself
        # compares smoothed with smoothed)
        rows.append(driveline_rows_from_front(front, plain, d.profile.grade_deg_at(dd.distance_m)))
    all_rows = DrivelineRows.concat(rows)
    if not len(all_rows):
        return None
    fit = fit_driveline(all_rows, plain, gnss_fit.driveline_design(drives, plain))
    return fit if fit.gears_fitted else None


def fit_accelerometer(
    vehicle: VehicleParams,
    settings: EstimatorSettings,
    gset: GnssSet,
    fronts_: Sequence[FrontBatch],
) -> tuple[gnss_fit.AccelOffset, AccelCalibration] | None:
    """Step 4; None when no bin has the accelerometer and a GNSS gradient."""
    lag = _lag(settings)
    got = gnss_fit.accel_offset_fit(
        [(d.samples, f, d.profile) for d, f in zip(gset.drives, fronts_, strict=True)], lag
    )
    if got is None:
        return None
    prior = (got.offset_mps2, max(got.std_mps2, 0.002))
    acc = calibrate_accelerometer([d.samples for d in gset.drives], vehicle, settings,
                                  [False] * len(gset.drives), offset_prior=prior)  # fmt: skip
    acc = dataclasses.replace(acc, accel_offset_mps2=got.offset_mps2,
                              accel_offset_std_mps2=got.std_mps2)  # fmt: skip
    return got, acc
