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
   can be driven at, lock-up never seen, no braking runs, ...

Ordinary drives with GNSS (kind "gnss": the bus's GNSS or a track beside the log) stand
in for the references a user does not have (gradientd.calibration.gnss_steps): the GNSS
altitude over road distance is the gradient, and against it A, B, C (those no coastdown
fixed), kb (without braking runs), eta, the driveline and the accelerometer's offset
are fitted. A level road or a surveyed gradient is exact where GNSS is not: with level
or --drive logs, eta and the driveline come from those, and the GNSS drives count for
the coverage only.

The result is one config that runs the recommended method as it is: `method: fusion`
where the ESC accelerometer is mapped (the gradient from kinematics, the force balance
for what they do not tell), else `method: robust` with the fitted driveline, and the
paper's method without one (or the method asked for, `CalibrationOptions.method`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gradientd.calibration import gnss_steps
from gradientd.calibration import paper as cal
from gradientd.calibration.coverage import calibration_coverage
from gradientd.calibration.driveline import (
    DrivelineFit,
    DrivelineRows,
    driveline_rows_from_front,
    fit_driveline,
    gears_with_data,
)
from gradientd.calibration.drives import KINDS, RecordedDrive
from gradientd.estimation import FrontBatch, front_end_batch
from gradientd.estimation.benchmark import (
    BenchmarkParams,
    BenchmarkResult,
    benchmark_batch,
    calibrate_benchmark,
)
from gradientd.model.params import EstimatorSettings, VehicleParams
from gradientd.samples import Gear, Signal

__all__ = [
    "KINDS",
    "Calibration",
    "CalibrationOptions",
    "RecordedDrive",
    "calibrate_car",
]

METHODS = ("auto", "mangan2007", "robust", "fusion")  # what CalibrationOptions.method takes
# The robust method's shift hold-off with a fitted driveline: its rotating mass per gear
# explains most of a shift's transient, so it settles sooner than the paper's model (0.5 s).
DRIVELINE_SHIFT_HOLDOFF_S = 0.3


@dataclass(frozen=True)
class CalibrationOptions:
    eta_method: str = "exact"  # exact | ga | both (exact written)
    ga_seed: int = 0
    eta_window_s: float = 0.2  # short enough for the shifting code to have rows of its own
    min_speed_mps: float | None = None  # rows for eta at or above this; default the gate
    driveline: bool = True  # fit the driveline (and recommend the robust method)
    method: str = "auto"  # METHODS: auto recommends (fusion, robust); else that one


@dataclass
class Calibration:
    """What calibration found: the vehicle, the estimator keys to write, and the report."""

    vehicle: VehicleParams
    estimator: dict[str, Any] = field(default_factory=dict)  # keys of `estimator:` to set
    estimator_comments: dict[str, str] = field(default_factory=dict)  # why, above a key
    estimator_blocks: list[str] = field(default_factory=list)  # sub-sections (YAML text)
    fitted: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)  # for the vehicle section's comment
    lines: list[str] = field(default_factory=list)  # the fit report, one line each
    warnings: list[str] = field(default_factory=list)  # what the data did not cover
    report: dict[str, Any] = field(default_factory=dict)  # the same as data (--json)
    driveline: DrivelineFit | None = None


def _of(drives: Sequence[RecordedDrive], *kinds: str) -> list[RecordedDrive]:
    return [d for d in drives if d.kind in kinds]


def fitting_settings(settings: EstimatorSettings) -> EstimatorSettings:
    """The settings the fits see the drives through: without the envelopes that keep a
    published estimate out of states the model was not verified in (full load, the
    prediction jumping, a converter state not seen: issue #27). A calibration drive's
    runs to speed at full throttle are what the driveline fit is for."""
    env = dataclasses.replace(
        settings.envelope, max_torque_share=0.0, max_accel_change_mps2=0.0,
        converter_states=False,
    )  # fmt: skip
    return dataclasses.replace(settings, envelope=env)


def calibrate_car(
    vehicle: VehicleParams,
    settings: EstimatorSettings,
    drives: Sequence[RecordedDrive],
    options: CalibrationOptions = CalibrationOptions(),
) -> Calibration:
    """Fit everything the drives allow (see the module docstring); ValueError when a
    step that was asked for has no usable data (e.g. coastdown logs without a run)."""
    settings = fitting_settings(settings)
    out = Calibration(vehicle)
    coast = _of(drives, "coastdown")
    brakes = _of(drives, "braking")
    level = _of(drives, "level")
    refd = _of(drives, "drive")
    gset = _step_gnss(out, _of(drives, "gnss"))
    if coast:
        _step_coastdown(out, coast)
    if brakes:
        _step_brakes(out, brakes)
    bench = _step_benchmark(out, level) if level else BenchmarkParams()
    if level or refd:
        _step_eta(out, settings, level, refd, bench, options)
    elif gset is not None:
        _step_paper_gnss(out, settings, gset, options)
    # the front end's rows of every drive with a known gradient, before the driveline
    known = [d for d in drives if d.kind not in ("usage", "gnss")]
    st = dataclasses.replace(settings, model="coastdown")
    plain = dataclasses.replace(out.vehicle, driveline=None)
    fronts = [front_end_batch(d.samples, plain, st) for d in known]
    gnss_fronts = gnss_steps.fronts(out.vehicle, settings, gset) if gset is not None else []
    by_gnss = gset is not None and not (level or refd)  # GNSS is the reference
    if options.driveline and by_gnss:
        assert gset is not None
        _step_driveline_gnss(out, settings, gset, gnss_fronts)
    elif options.driveline and known:
        _step_driveline(out, settings, known, fronts, bench)
    accel = Signal.LONGITUDINAL_ACCEL in settings.mapped_signals
    method = _choose_method(out, settings, options, accel)
    fusion = method == "fusion"
    if accel:
        # every level-road test shows the offset: the coastdown and braking runs as well
        # as the level drives (the sensor's turn-on bias differs from drive to drive, so
        # the more of them, the better the car's offset); else the GNSS gradient's
        flat = [*coast, *brakes, *level]
        if flat or gset is None:
            _step_accelerometer(out, settings, flat, refd, write_block=fusion)
        else:
            _step_accelerometer_gnss(out, settings, gset, gnss_fronts, write_block=fusion)
    # 7. what the drives did not cover (the GNSS drives are usage where not the reference)
    seen = [*fronts, *(gnss_fronts if by_gnss else [])]
    usage = [*_of(drives, "usage"), *(() if by_gnss else _of(drives, "gnss"))]
    warnings, out.report["coverage"] = calibration_coverage(
        out.vehicle, st, [d.samples for d in usage], seen, out.fitted, out.report,
        bool(level or refd or by_gnss),
        out.driveline.notes if out.driveline is not None else (),
    )  # fmt: skip
    out.warnings += warnings
    return out


def _choose_method(
    out: Calibration, settings: EstimatorSettings, options: CalibrationOptions, accel: bool
) -> str:
    """The method the config is to run, set in out.estimator with why (a comment above it).

    auto: fusion where the ESC accelerometer is mapped, robust with the fitted driveline
    otherwise; without a driveline (--no-driveline, or no data for it) the config's own
    method stays. Another method asked for is written as it is."""
    asked = options.method
    if asked not in METHODS:
        raise ValueError(f"unknown method {asked!r}; one of {', '.join(METHODS)}")
    dl = out.driveline is not None
    if asked == "auto":
        if not dl:
            return settings.method
        method = "fusion" if accel else "robust"
        why = (
            "fusion: the ESC accelerometer is mapped (signals.longitudinal_accel): the "
            "gradient from kinematics, immune to wind, load and resistance errors, with the "
            "force balance of the fitted driveline for its offset and as the fallback"
            if accel
            else "robust: no accelerometer mapped; the fitted driveline's force balance, "
            "with the mass (and optionally a lasting force) learned online"
        )
    else:
        method = asked
        why = f"{asked}: asked for (--method {asked})"
    out.estimator["method"] = method
    out.estimator_comments["method"] = "gradientd calibrate chose " + why
    if dl and method in ("robust", "fusion"):
        out.estimator["model"] = "coastdown"  # both take vehicle.driveline themselves
        out.estimator["shift_holdoff_s"] = DRIVELINE_SHIFT_HOLDOFF_S
    return method


# -- 0. GNSS ----------------------------------------------------------------------------


def _step_gnss(out: Calibration, drives: Sequence[RecordedDrive]) -> gnss_steps.GnssSet | None:
    """The wheel speeds' scale and each ordinary drive's GNSS gradient profile."""
    if not drives:
        return None
    given = [(d.name, d.samples, d.gnss, d.gnss_source) for d in drives if d.gnss is not None]
    gset = gnss_steps.prepare(given, out.vehicle)
    out.lines += gset.lines
    out.warnings += gset.warnings
    if gset.scale is not None:
        out.report["gnss_speed_scale"] = dataclasses.asdict(gset.scale)
        radius = out.vehicle.tyre_radius_m / gset.k
        out.report["effective_tyre_radius_m"] = radius
        out.notes.append(
            f"against GNSS the wheel speeds read {100.0 * (gset.k - 1.0):+.2f} %: the "
            f"effective rolling radius is {radius:.4f} m (tyre_radius_m kept, the fits "
            "carry the scale)"
        )
    out.report["gnss_drives"] = {
        d.name: {"source": d.source, "fixes": d.profile.fixes, "covered": d.profile.covered_share}
        for d in gset.drives
    }
    return gset


def _step_paper_gnss(
    out: Calibration,
    settings: EstimatorSettings,
    gset: gnss_steps.GnssSet,
    options: CalibrationOptions,
) -> None:
    """The paper's model against the GNSS gradient: eta, and A, B, C, kb where no
    coastdown or braking runs fitted them."""
    forces = [*(() if "coastdown" in out.fitted else ("A", "B", "C")),
              *(() if "braking" in out.fitted else ("kb",))]  # fmt: skip
    fit, out.vehicle = gnss_steps.fit_paper(
        out.vehicle, settings, gset, forces, options.min_speed_mps
    )
    out.lines += fit.format().splitlines()
    out.report["paper_gnss"] = dataclasses.asdict(fit)
    out.fitted += [f"{'resistance' if n in 'ABC' else n} (GNSS)" for n in dict.fromkeys(
        "ABC" if n in "ABC" else n for n in fit.fitted)]  # fmt: skip
    out.fitted.append("eta (GNSS)")


def _step_driveline_gnss(
    out: Calibration,
    settings: EstimatorSettings,
    gset: gnss_steps.GnssSet,
    fronts: Sequence[FrontBatch],
) -> None:
    fit = gnss_steps.fit_driveline_gnss(out.vehicle, settings, gset, fronts)
    if fit is None:
        out.lines.append("driveline: no gear with enough valid rows on the GNSS gradient")
        return
    out.vehicle = dataclasses.replace(out.vehicle, driveline=fit.params)
    out.driveline = fit
    out.lines += fit.format().splitlines()
    out.report["driveline"] = fit.as_dict()
    out.fitted.append("driveline (GNSS)")


def _step_accelerometer_gnss(
    out: Calibration,
    settings: EstimatorSettings,
    gset: gnss_steps.GnssSet,
    fronts: Sequence[FrontBatch],
    write_block: bool,
) -> None:
    got = gnss_steps.fit_accelerometer(out.vehicle, settings, gset, fronts)
    if got is None:
        out.warnings.append(
            "the accelerometer and the GNSS gradient are never there together: its offset "
            "is not calibrated"
        )
        return
    off, acc = got
    if write_block:
        out.estimator_blocks.append(acc.yaml())
    out.lines.append(
        f"accelerometer: offset {off.offset_mps2:+.4f} +/- {off.std_mps2:.4f} m/s^2 against "
        f"the GNSS gradient ({off.bins} bins); pitch {acc.pitch_deg_per_mps2:.3f} deg per "
        f"m/s^2, delay {1000.0 * acc.accel_delay_s:.0f} ms, tyre slip "
        f"{acc.tyre_slip_per_mps2:.4f} per m/s^2 from the fusion filter on the drives"
        + ("" if write_block else "; written with method: fusion only")
    )
    out.report["accelerometer"] = dataclasses.asdict(acc)
    out.fitted.append("accelerometer (GNSS)")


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
