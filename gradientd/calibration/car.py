"""The whole calibration of a car from its recorded logs: what `gradientd calibrate` runs.

From drives a user records on the car (CAN logs decoded through the car's config) and
the references a user has (a level test road, the inclinometer benchmark, a surveyed
gradient), never from a simulator, in this order:

1. coastdown A, B, C (runs in neutral on a level road; gradientd.calibration.paper.fit_coastdown);
2. the brake coefficient kb (braking runs, net of the new resistance; fit_brake);
3. the inclinometer benchmark's gain and zero on the level drives;
4. eta per gear of the paper's eq. (3) against the reference gradient (fit_eta);
5. the driveline (gradientd.calibration.driveline): rotating inertia, efficiencies,
   losses, the engine-side torque offset, from the level drives (gradient 0) and the
   drives with a reference;
6. the ESC accelerometer's mounting offset, where `longitudinal_accel` is mapped and
   the method that uses it is in this build (gradientd.calibration.fusion),
   from every level-road drive (coastdown, braking and level runs);
7. what the data did not cover (gradientd.calibration.coverage): each gear's speed and
   torque range seen against the range of the usage drives and against what the gear
   is driven at, lock-up never seen, no braking runs, ...

The result is one config that runs the recommended method as it is: `method: robust`
with the fitted driveline (the README's recommendation) once the driveline is fitted,
the paper's method otherwise.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gradientd.calibration import paper as cal
from gradientd.calibration.coverage import calibration_coverage
from gradientd.calibration.driveline import (
    DrivelineFit,
    DrivelineRows,
    driveline_rows_from_front,
    fit_driveline,
    gears_with_data,
)
from gradientd.estimation import FrontBatch, front_end_batch
from gradientd.estimation.benchmark import (
    BenchmarkParams,
    BenchmarkResult,
    benchmark_batch,
    calibrate_benchmark,
)
from gradientd.model.params import EstimatorSettings, VehicleParams
from gradientd.samples import Gear, Sample, Signal

__all__ = [
    "KINDS",
    "Calibration",
    "CalibrationOptions",
    "RecordedDrive",
    "calibrate_car",
]

# what a recorded drive is for (the `gradientd calibrate` flag it was given with)
KINDS = ("coastdown", "braking", "level", "drive", "usage")
# The robust method's shift hold-off with a fitted driveline: its rotating mass per gear
# explains most of a shift's transient, so it settles sooner than the paper's model (0.5 s).
DRIVELINE_SHIFT_HOLDOFF_S = 0.3


@dataclass(frozen=True)
class RecordedDrive:
    """One recorded drive: its samples, what it is for, and its reference gradient if any.

    kind: coastdown / braking (level-road tests), level (a drive on a level road),
    drive (a drive with a reference gradient: `reference`, else the inclinometer
    benchmark), usage (ordinary driving, no reference: the operating range to cover).
    """

    name: str
    kind: str
    samples: Sequence[Sample]
    reference: tuple[np.ndarray, np.ndarray] | None = None  # (t_s, grade_deg) surveyed

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"unknown kind of drive {self.kind!r}; one of {', '.join(KINDS)}")


@dataclass(frozen=True)
class CalibrationOptions:
    eta_method: str = "exact"  # exact | ga | both (exact written)
    ga_seed: int = 0
    eta_window_s: float = 0.2  # short enough for the shifting code to have rows of its own
    min_speed_mps: float | None = None  # rows for eta at or above this; default the gate
    driveline: bool = True  # fit the driveline (and recommend the robust method)


@dataclass
class Calibration:
    """What calibration found: the vehicle, the estimator keys to write, and the report."""

    vehicle: VehicleParams
    estimator: dict[str, Any] = field(default_factory=dict)  # keys of `estimator:` to set
    estimator_blocks: list[str] = field(default_factory=list)  # sub-sections (YAML text)
    fitted: list[str] = field(default_factory=list)
    lines: list[str] = field(default_factory=list)  # the fit report, one line each
    warnings: list[str] = field(default_factory=list)  # what the data did not cover
    report: dict[str, Any] = field(default_factory=dict)  # the same as data (--json)
    driveline: DrivelineFit | None = None


def _of(drives: Sequence[RecordedDrive], *kinds: str) -> list[RecordedDrive]:
    return [d for d in drives if d.kind in kinds]


def calibrate_car(
    vehicle: VehicleParams,
    settings: EstimatorSettings,
    drives: Sequence[RecordedDrive],
    options: CalibrationOptions = CalibrationOptions(),
) -> Calibration:
    """Fit everything the drives allow (see the module docstring); ValueError when a
    step that was asked for has no usable data (e.g. coastdown logs without a run)."""
    out = Calibration(vehicle)
    coast = _of(drives, "coastdown")
    brakes = _of(drives, "braking")
    level = _of(drives, "level")
    refd = _of(drives, "drive")
    if coast:
        _step_coastdown(out, coast)
    if brakes:
        _step_brakes(out, brakes)
    bench = _step_benchmark(out, level) if level else BenchmarkParams()
    if level or refd:
        _step_eta(out, settings, level, refd, bench, options)
    # the front end's rows of every drive with a known gradient, before the driveline
    known = [d for d in drives if d.kind != "usage"]
    st = dataclasses.replace(settings, model="coastdown")
    plain = dataclasses.replace(out.vehicle, driveline=None)
    fronts = [front_end_batch(d.samples, plain, st) for d in known]
    if options.driveline and known:
        _step_driveline(out, settings, known, fronts, bench)
    # the method written: a config that asks for the accelerometer's method keeps it (with
    # the accelerometer calibrated below); else robust once the driveline is fitted
    fusion = settings.method == "fusion"
    if out.driveline is not None:
        out.estimator["method"] = "fusion" if fusion else "robust"
        out.estimator["model"] = "coastdown"  # both take vehicle.driveline themselves
        out.estimator["shift_holdoff_s"] = DRIVELINE_SHIFT_HOLDOFF_S
    if Signal.LONGITUDINAL_ACCEL in settings.mapped_signals:
        # every level-road test shows the offset: the coastdown and braking runs as well
        # as the level drives (the sensor's turn-on bias differs from drive to drive, so
        # the more of them, the better the car's offset)
        flat = [*coast, *brakes, *level]
        _step_accelerometer(out, settings, flat, refd, write_block=fusion)
    warnings, out.report["coverage"] = calibration_coverage(
        out.vehicle, st, [d.samples for d in _of(drives, "usage")], fronts, out.fitted,
        out.report, bool(level or refd),
        out.driveline.notes if out.driveline is not None else (),
    )  # fmt: skip
    out.warnings += warnings
    return out


# -- 1., 2. coastdown and brakes ---------------------------------------------------


def _step_coastdown(out: Calibration, drives: Sequence[RecordedDrive]) -> None:
    runs = []
    for d in drives:
        s = cal.series_from_samples(d.samples)
        brake = np.where(np.isfinite(s.brake_bar), s.brake_bar, 0.0)
        mask = (s.gear == 0) & (brake <= 0.2) & (s.speed_mps >= 3.0)
        runs += cal.split_runs(s, mask, min_duration_s=10.0)
    fit = cal.fit_coastdown(runs, out.vehicle.mass_kg)
    out.vehicle = cal.update_vehicle(out.vehicle, coastdown=fit)
    out.lines.append(fit.format() + f" ({len(runs)} runs)")
    out.report["coastdown"] = dataclasses.asdict(fit)
    out.fitted.append("coastdown")


def _drive_force(series: cal.Series, vehicle: VehicleParams) -> np.ndarray:
    """Driveline force with lock-up (mu = 1) from the held torque and gear, 0 in neutral
    (and in a CVT's drive, whose ratio these fits do not know)."""
    from gradientd.model.vehicle import gear_ratio_table

    ratios = np.array(gear_ratio_table(vehicle))
    forward = (series.gear >= 1) & (series.gear <= vehicle.forward_gears)
    ratio = np.where(forward, ratios[np.where(forward, series.gear, 0)], 0.0)
    torque = np.where(np.isfinite(series.torque_nm), series.torque_nm, 0.0)
    return torque * ratio * vehicle.final_drive_ratio / vehicle.tyre_radius_m


def _step_brakes(out: Calibration, drives: Sequence[RecordedDrive]) -> None:
    vehicle = out.vehicle
    runs = []
    for d in drives:
        s = cal.series_from_samples(d.samples)
        force = _drive_force(s, vehicle)
        # neutral and the forward gears (a CVT's drive only in neutral: ratio unknown here)
        gears = [0] if vehicle.transmission == "cvt" else range(vehicle.forward_gears + 1)
        for g in gears:
            mask = (s.gear == g) & (s.speed_mps >= 3.0)
            for r in cal.split_runs(s, mask, min_duration_s=3.0):
                idx = np.searchsorted(s.t_s, r.t_s)
                runs.append(dataclasses.replace(r, drive_force_n=force[idx]))
    fit = cal.fit_brake(runs, vehicle)
    out.vehicle = cal.update_vehicle(vehicle, brake=fit)
    out.lines.append(fit.format() + f" ({len(runs)} runs)")
    out.report["braking"] = dataclasses.asdict(fit)
    out.fitted.append("braking")


# -- 3., references --------------------------------------------------------------------


def _merge_bench(results: Sequence[BenchmarkResult]) -> BenchmarkResult:
    return BenchmarkResult(
        *(
            np.concatenate([getattr(r, f.name) for r in results])
            for f in dataclasses.fields(BenchmarkResult)
        )
    )


def _step_benchmark(out: Calibration, level: Sequence[RecordedDrive]) -> BenchmarkParams:
    """The inclinometer benchmark's gain and zero on the level drives (if they have one)."""
    results = [benchmark_batch(d.samples) for d in level]
    merged = _merge_bench(results)
    if int(merged.ok.sum()) < 10:
        out.lines.append("benchmark: no inclinometer on the level drives (gain 1, zero 0)")
        return BenchmarkParams()
    bench = calibrate_benchmark(merged, np.ones(len(merged.t_s), bool))
    out.lines.append(
        f"benchmark: gain {bench.gain:.4f}, zero {bench.zero_deg:+.3f} deg "
        f"(on {int(merged.ok.sum())} level rows)"
    )
    out.report["benchmark"] = {"gain": bench.gain, "zero_deg": bench.zero_deg}
    return bench


def _interp(t_query: np.ndarray, t: np.ndarray, x: np.ndarray) -> np.ndarray:
    if len(t) < 2:
        return np.full(len(t_query), np.nan)
    y = np.interp(t_query, t, x)
    return np.where((t_query >= t[0]) & (t_query <= t[-1]), y, np.nan)


def reference_grade(
    drive: RecordedDrive, t_rows: np.ndarray, lag_s: float, bench: BenchmarkParams
) -> np.ndarray:
    """The reference gradient (deg) on estimator rows that lag the road by lag_s.

    Level kinds: 0. A drive: its surveyed reference, read lag_s earlier; else the
    inclinometer benchmark, which lags by its own half window: read it that much later.
    NaN where there is none.
    """
    if drive.kind in ("coastdown", "braking", "level"):
        return np.zeros(len(t_rows))
    if drive.reference is not None:
        t_ref, g_ref = drive.reference
        return _interp(t_rows - lag_s, t_ref, g_ref)
    b = benchmark_batch(drive.samples, bench)
    if not b.ok.any():
        raise ValueError(f"{drive.name}: no inclinometer for a reference: give --reference")
    shift = bench.window_s / 2.0 - lag_s
    return _interp(t_rows + shift, b.t_s[b.ok], b.grade_deg[b.ok])


# -- 4. eta ------------------------------------------------------------------------------


def _step_eta(
    out: Calibration,
    settings: EstimatorSettings,
    level: Sequence[RecordedDrive],
    refd: Sequence[RecordedDrive],
    bench: BenchmarkParams,
    options: CalibrationOptions,
) -> None:
    vehicle = out.vehicle
    zero_eta = vehicle.with_eta({c: 0.0 for c in (*vehicle.eta_codes(), int(Gear.REVERSE))})
    flt = dataclasses.replace(settings.filter, window_s=options.eta_window_s)
    st = dataclasses.replace(settings, filter=flt, model="coastdown")
    min_speed = settings.speed_gate_mps if options.min_speed_mps is None else options.min_speed_mps
    gears, resids = [], []
    for d in (*level, *refd):
        res = front_end_batch(d.samples, zero_eta, st)
        grade = reference_grade(d, res.t_s, options.eta_window_s / 2.0, bench)
        g, r = cal.eta_residuals(res, grade, window_s=options.eta_window_s, min_speed_mps=min_speed)
        gears.append(g)
        resids.append(r)
    gear = np.concatenate(gears)
    resid = np.concatenate(resids)
    if not len(resid):
        raise ValueError("no usable rows for eta (speed gate, gear, reference?)")
    previous = cal.previous_eta(vehicle)
    exact = cal.fit_eta(gear, resid, previous)
    chosen = exact
    out.report["eta_exact"] = eta_report(exact)
    if options.eta_method in ("ga", "both"):
        ga = cal.fit_eta_ga(gear, resid, previous, seed=options.ga_seed)
        out.report["eta_ga"] = eta_report(ga)
        if options.eta_method == "ga":
            chosen = ga
        else:
            out.lines.append(exact.format())
        out.lines.append(ga.format())
        if options.eta_method == "both":
            out.lines.append(f"eta: exact AME {exact.ame_mps2:.5f} vs GA {ga.ame_mps2:.5f} m/s^2")
    else:
        out.lines.append(exact.format())
    out.vehicle = cal.update_vehicle(vehicle, eta=chosen)
    out.fitted.append("eta_exact" if chosen is exact else "eta_ga")


def eta_label(code: int) -> str:
    """JSON key of a gear code: "1".."16", "shifting", "reverse"."""
    return str(code) if code >= 0 else Gear(code).name.lower()


def eta_report(fit: cal.EtaFit) -> dict[str, Any]:
    return {
        "eta_mps2": {eta_label(g): x for g, x in fit.eta_mps2.items()},
        "ame_mps2": fit.ame_mps2,
        "ame_before_mps2": fit.ame_before_mps2,
        "per_gear": {
            eta_label(g): {"ame_mps2": a, "samples": n} for g, (a, n) in fit.per_gear.items()
        },
        "method": fit.method,
    }


# -- 5. driveline ---------------------------------------------------------------------


LEVEL_KINDS = ("coastdown", "braking", "level")


def _step_driveline(
    out: Calibration,
    settings: EstimatorSettings,
    drives: Sequence[RecordedDrive],
    fronts: Sequence[FrontBatch],
    bench: BenchmarkParams,
) -> None:
    """Fit the driveline on the level-road drives (the level-road tests too: their runs up
    to speed in gear are level driving), where they show at least two gears (a CVT's one);
    else on every drive with a known gradient. A reference gradient (the inclinometer benchmark, a
    survey) carries errors of a few tenths of a degree that follow the acceleration (pitch,
    lag): they go into the inertias and losses; on a level road there are none. (On the
    simulated XKR adding the two benchmark-referenced drives to the level ones made hilly
    urban 0.04 deg worse.)"""
    vehicle = dataclasses.replace(out.vehicle, driveline=None)
    lag = settings.filter.window_s / 2.0
    parts = {}
    for d, front in zip(drives, fronts, strict=True):
        if d.kind in LEVEL_KINDS:
            parts[id(d)] = driveline_rows_from_front(front, vehicle, 0.0)
    level_rows = DrivelineRows.concat(list(parts.values())) if parts else None
    rows = level_rows
    # two gears tell the rotating inertia from the mass (one forward "gear" of a CVT never)
    enough = min(2, vehicle.forward_gears)
    if level_rows is None or len(gears_with_data(level_rows, vehicle)) < enough:
        for d, front in zip(drives, fronts, strict=True):
            if d.kind == "drive":
                ref = reference_grade(d, front.t_s, lag, bench)
                parts[id(d)] = driveline_rows_from_front(front, vehicle, ref)
        rows = DrivelineRows.concat(list(parts.values())) if parts else None
        if rows is not None and len(rows) and any(d.kind == "drive" for d in drives):
            out.warnings.append(
                "the level-road drives show fewer than two gears: the driveline is fitted "
                "against the reference gradient of the --drive logs too (its errors go into "
                "the inertias and losses; a drive on a level road is better)"
            )
    if rows is None or not len(rows):
        out.lines.append("driveline: no valid in-gear rows on a known gradient: not fitted")
        return
    fit = fit_driveline(rows, vehicle)
    if not fit.gears_fitted:
        out.lines.append("driveline: no gear had enough data: not fitted")
        return
    out.vehicle = dataclasses.replace(out.vehicle, driveline=fit.params)
    out.driveline = fit
    out.lines += fit.format().splitlines()
    out.report["driveline"] = fit.as_dict()
    out.fitted.append("driveline")


# -- 6. accelerometer -----------------------------------------------------------------


def _step_accelerometer(
    out: Calibration,
    settings: EstimatorSettings,
    level: Sequence[RecordedDrive],
    refd: Sequence[RecordedDrive],
    write_block: bool,
) -> None:
    """The ESC accelerometer's offset (and what comes with it) for the method that uses it,
    from the level-road drives (`level`: coastdown, braking and level runs; `refd`, the
    drives on a known gradient, teach pitch, delay and slip first);
    its `estimator.fusion:` block is written only with that method (`write_block`): another
    method's config refuses the sub-section."""
    import importlib

    try:  # the fusion method's calibration (issue #13), where this build has it
        fusion_cal: Any = importlib.import_module("gradientd.calibration.fusion")
    except ImportError:
        out.lines.append(
            "accelerometer: longitudinal_accel is mapped, but no method of this build uses "
            "it: its offset is not calibrated"
        )
        return
    if not level:
        out.warnings.append(
            "no level drive: the accelerometer's mounting offset cannot be told from a "
            "gradient (record a drive on a level road, --level)"
        )
        return
    drives = [d.samples for d in (*refd, *level)]
    acc = fusion_cal.calibrate_accelerometer(
        drives, out.vehicle, settings, [False] * len(refd) + [True] * len(level)
    )
    if write_block:
        out.estimator_blocks.append(acc.yaml())
    out.lines.append(
        f"accelerometer: offset {acc.accel_offset_mps2:+.4f} +/- "
        f"{acc.accel_offset_std_mps2:.4f} m/s^2 ({acc.updates} updates)"
        + ("" if write_block else "; written with method: fusion only (--config's method)")
    )
    out.report["accelerometer"] = dataclasses.asdict(acc)
    out.fitted.append("accelerometer")
