"""Calibrate the whole vehicle model from recorded drives: one config, ready to run.

Fits, in this order, from drives recorded on the car (CAN logs decoded through the
config's DBC and signal map, like `gradientd replay`; or sample CSVs t_s,signal,value)
and the references a user has, never from a simulator:

  --coastdown LOG  coastdowns in neutral on a level road, brakes off: A + B v + C v^2 by
                   least squares on the speed trace (no differentiation); f and cw are
                   re-derived as f = A/(m g), cw = 2 C/(rho A_front)
  --braking LOG    braking tests on the level (neutral, or in gear with the torque on the
                   bus): kb, net of the (new) coastdown resistance
  --level LOG      drives on a level road (with the inclinometer fitted, its gain and
                   zero are calibrated there: the paper's zero stretch); a known gradient
                   of 0 for eta, the driveline and the accelerometer's offset
  --drive LOG      drives with a reference gradient: the inclinometer benchmark, or
                   --reference CSV (one per --drive, columns t_s and grade_deg, e.g. a
                   surveyed road)
  --usage LOG      ordinary drives (no reference needed): the operating range the
                   calibration must cover; each gear's speed and torque range seen in the
                   calibration drives is checked against theirs
  --gnss LOG       ordinary drives with GNSS, instead of the tests and references above:
                   the GNSS on the bus (signals latitude, longitude, altitude, gnss_fix),
                   or a GPX / NMEA / CSV track (--track, one per --gnss in the same order,
                   or LOG's name with .gpx, .nmea or .track.csv beside it). The altitude
                   over road distance is the gradient's reference, the GNSS path against
                   the wheel speeds their scale (the effective tyre radius); against it A,
                   B, C (from coasting, and every other stretch, where no --coastdown),
                   kb (where no --braking), eta, the driveline and the accelerometer's
                   offset are fitted (docs/calibration.md)

Then eta per gear, the exact minimiser of the paper's mean absolute error (4): per gear
the median of a_flat - a_meas - g sin(theta_ref) (--eta-method ga: the paper's genetic
algorithm; both: side by side); the driveline of gradientd.model.driveline (rotating inertia,
efficiency and loss per gear, accessory power, the engine-side torque offset) on every
drive whose gradient is known (the level-road tests included); and, where
longitudinal_accel is mapped and a method of this build uses it, the accelerometer's
mounting offset. The written config runs the recommended method as it is (--method
auto): `method: fusion` where the ESC accelerometer is mapped, else `method: robust`,
both with the fitted driveline, a comment in the config saying why (--no-driveline: the
paper's model only, the method left as it is). Warnings say what the data did not cover
(a gear seen only in part of its speed range or never, speeds not driven, lock-up never
seen, no braking runs, ...).

The fit quality is printed (coastdown R^2 and residuals, kb residuals, AME per gear, the
driveline's acceleration error); the updated config (the --config file with its
vehicle: section and the estimator's method replaced) goes to --out, or the vehicle
section to stdout. Exit status: 0 done, 65 not enough data to fit, 66 a file cannot be
read, 78 config error.

Examples:
  gradientd calibrate --config car.yaml --coastdown cd.log --braking brakes.log \\
      --level level.log --drive hills.log --usage commute.log --out car-calibrated.yaml
  gradientd calibrate --config car.yaml --gnss commute-*.log --out car-calibrated.yaml
  gradientd calibrate --config car.yaml --gnss a.log b.log --track a.gpx b.nmea --out car.yaml
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from gradientd.commands.exits import EX_DATAERR, EX_NOINPUT, UsageError

METHOD_CHOICES = ("auto", "mangan2007", "robust", "fusion")  # calibration.car.METHODS


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--config",
        metavar="FILE",
        help="gradientd config to start from (its vehicle: values are the starting point "
        "and its DBC/signal map decode the logs); default: the bundled Jaguar XKR example; "
        "gradientd:NAME.yaml names a bundled config",
    )
    for flag, what in (
        ("--coastdown", "coastdown runs in neutral on a level road (fits A, B, C)"),
        ("--braking", "braking tests on a level road (fits kb)"),
        (
            "--level",
            "drives on a level road (gradient 0 for eta, the driveline and the "
            "accelerometer; the inclinometer's gain/zero where one is fitted)",
        ),
        (
            "--drive",
            "drives with a reference gradient (eta per gear; the driveline only "
            "where the level drives show fewer than two gears)",
        ),
        ("--usage", "ordinary drives, no reference: the operating range to cover (warnings)"),
        (
            "--gnss",
            "ordinary drives with GNSS (on the bus, or --track / a track beside the "
            "log): the reference for everything the other kinds of drive do not give",
        ),
    ):
        parser.add_argument(
            flag,
            metavar="LOG",
            nargs="+",
            action="extend",
            default=[],
            help=f"{what}: CAN logs (candump, .asc, .blf, .trc) or sample CSVs "
            "(t_s,signal,value); may be repeated",
        )
    parser.add_argument(
        "--reference",
        metavar="CSV",
        nargs="+",
        action="extend",
        default=[],
        help="reference gradient for each --drive, in the same order (CSV with columns t_s "
        "and grade_deg); without it the drives' inclinometer benchmark is the reference",
    )
    parser.add_argument(
        "--track",
        metavar="FILE",
        type=Path,
        nargs="+",
        action="extend",
        default=[],
        help="a GNSS track (GPX, NMEA 0183, or CSV with t_s or time, latitude_deg, "
        "longitude_deg, altitude_m [, fix]) for each --gnss, in the same order; without "
        "it the bus's GNSS, else LOG.gpx / .nmea / .track.csv beside the log",
    )
    parser.add_argument(
        "--method",
        choices=METHOD_CHOICES,
        default="auto",
        help="the method the config is to run: auto (default) recommends fusion where "
        "the ESC accelerometer is mapped, else robust (with the fitted driveline)",
    )
    parser.add_argument(
        "--eta-method",
        choices=("exact", "ga", "both"),
        default="exact",
        help="eta fit: exact (per-gear median, the minimiser of the mean absolute error), "
        "ga (the paper's genetic algorithm), or both (compare; exact is written); "
        "default exact",
    )
    parser.add_argument(
        "--ga-seed", type=int, default=0, metavar="N", help="seed of the genetic algorithm"
    )
    parser.add_argument(
        "--window-s",
        type=float,
        default=0.2,
        metavar="S",
        help="differentiator window for the eta fit (default 0.2 s: short enough for the "
        "shifting code to have rows of its own; eta does not depend on it otherwise)",
    )
    parser.add_argument(
        "--min-speed",
        type=float,
        metavar="MPS",
        help="use rows at or above this speed for eta (default: the estimator's speed gate)",
    )
    parser.add_argument(
        "--no-driveline",
        action="store_true",
        help="fit only the paper's model (A, B, C, kb, eta); leave the estimator's method "
        "as the config has it",
    )
    parser.add_argument(
        "--out",
        metavar="FILE",
        type=Path,
        help="write the calibrated config here (the --config file with its vehicle: section "
        "and the estimator's method replaced; any directory); default: print the vehicle: "
        "section to stdout",
    )
    parser.add_argument("--json", action="store_true", help="print the fit results as JSON")


def run(args: argparse.Namespace) -> int:
    from gradientd.calibration.car import CalibrationOptions, RecordedDrive, calibrate_car
    from gradientd.calibration.config_text import (
        replace_subsection,
        replace_vehicle_section,
        set_section_keys,
        vehicle_yaml,
    )
    from gradientd.calibration.driveline import driveline_yaml
    from gradientd.calibration.drives import drive_gnss, load_drive, read_reference
    from gradientd.commands import _checks
    from gradientd.config import ConfigError, default_config_path, load_config, parse_config
    from gradientd.files import describe

    # the arguments first (64), then the config (78), then the logs (66)
    if args.reference and len(args.reference) != len(args.drive):
        raise UsageError("give one --reference per --drive")
    if args.track and len(args.track) != len(args.gnss):
        raise UsageError("give one --track per --gnss (or none: the bus's GNSS, or a track "
                         "beside each log)")  # fmt: skip
    if not (args.coastdown or args.braking or args.level or args.drive or args.gnss):
        raise UsageError("nothing to fit: give --coastdown, --braking, --level, --drive or --gnss")
    config_path = _checks.config_path(args.config, default_config_path())
    config = load_config(config_path)
    options = CalibrationOptions(
        eta_method=args.eta_method,
        ga_seed=args.ga_seed,
        eta_window_s=args.window_s,
        min_speed_mps=args.min_speed,
        driveline=not args.no_driveline,
        method=args.method,
    )
    try:
        drives = []
        for kind in ("coastdown", "braking", "level", "drive", "usage"):
            for i, path in enumerate(getattr(args, kind)):
                ref = None
                if kind == "drive" and args.reference:
                    ref = read_reference(Path(args.reference[i]))
                drives.append(RecordedDrive(str(path), kind, load_drive(path, config), ref))
        for i, path in enumerate(args.gnss):
            samples = load_drive(path, config)
            track = args.track[i] if args.track else None
            fixes, source = drive_gnss(Path(path), samples, track)
            drives.append(RecordedDrive(str(path), "gnss", samples, gnss=fixes,
                                        gnss_source=source))  # fmt: skip
        result = calibrate_car(config.vehicle, config.estimator, drives, options)
    except ValueError as exc:
        print(f"gradientd: error: {exc}", file=sys.stderr)
        return EX_DATAERR
    except OSError as exc:  # a log, reference or track that cannot be read
        name = f"{exc.filename}: " if exc.filename else ""
        print(f"gradientd: error: {name}{describe(exc)}", file=sys.stderr)
        return EX_NOINPUT

    vehicle = result.vehicle
    lines = list(result.lines)
    lines += [f"warning: {w}" for w in result.warnings]
    note = "calibrated with gradientd calibrate: " + ", ".join(result.fitted)
    note = "\n  # ".join([note, *result.notes]) if result.fitted else ""
    if args.out:
        text = replace_vehicle_section(Path(config_path).read_text(), vehicle, note)
        if vehicle.driveline is not None and result.driveline is not None:
            text = replace_subsection(text, "vehicle", driveline_yaml(vehicle.driveline))
        if result.estimator:
            text = set_section_keys(
                text, "estimator", result.estimator, "set by gradientd calibrate",
                result.estimator_comments,
            )  # fmt: skip
        for block in result.estimator_blocks:
            text = replace_subsection(text, "estimator", block)
        try:  # what we write must load (paths as in --config)
            parse_config(text, config_path)
        except ConfigError as exc:  # a fitted value outside params' physical ranges
            print("\n".join(lines))
            print(f"gradientd: error: the calibrated config does not load, {args.out} not "
                  f"written (line numbers are the calibrated text's): {exc}",
                  file=sys.stderr)  # fmt: skip
            return EX_DATAERR
        args.out.write_text(text)
        lines.append(f"wrote {args.out}")
        try:
            load_config(args.out)
        except ConfigError as exc:
            lines.append(
                f"note: {args.out} does not load from where it is ({exc}); relative paths "
                "in a config resolve from its own directory"
            )
    report = dict(result.report)
    report["warnings"] = list(result.warnings)
    report["estimator"] = dict(result.estimator)
    if args.json:
        print(json.dumps(report, indent=2, default=_jsonable))
    else:
        print("\n".join(lines))
    if not args.out:
        print(vehicle_yaml(vehicle, note), end="")
        if vehicle.driveline is not None and result.driveline is not None:
            print(driveline_yaml(vehicle.driveline))
    return 0


def _jsonable(x: Any) -> Any:
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return str(x)
