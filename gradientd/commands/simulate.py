"""Simulate a drive of a car on a road of known gradient and write it as a CAN log.

Runs one named, seeded scenario of the simulator (gradientd/sim: cars richer than the
estimator's model, see `--list` for the scenarios and the cars) and writes

  DIR/NAME.log        the CAN traffic as a `candump -L` log, encoded through the DBC
                      (counters and checksums filled in); replay it with `gradientd replay`,
                      decode it with `cantools decode`, or play it with `canplayer`
  DIR/NAME.truth.csv  the truth at 100 Hz: time, speed, acceleration, gradient,
                      elevation, distance, mass, gear, brake force, wind, position, ...

Any scenario runs with any car (`--car`).  `--route-seed R --runs N` drives the route of
seed R N times (seeds SEED .. SEED+N-1: other traffic, drivers, loads, weather, sensors)
and writes DIR/NAME-runK.log and .truth.csv for each run (a fleet's drives of one road).
The same arguments always give byte-identical files.

Examples:
  gradientd simulate --scenario a_road --seed 1 --out drives/
  gradientd simulate --scenario country --car golf_dsg --out drives/
  gradientd simulate --scenario hilly_route --route-seed 3 --runs 10 --out fleet/
  gradientd simulate --scenario country --car golf_dsg \
      --config gradientd:vw-golf-mk7-dsg.yaml --out drives/   # on the Golf's own DBC
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from gradientd.commands.exits import EX_USAGE, UsageError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--scenario",
        metavar="NAME",
        action="append",
        help="scenario to simulate (repeat for several; see --list); a kind "
        "('calibration', 'evaluation', 'robustness', 'low_speed', 'fleet') selects every "
        "scenario of that kind",
    )
    parser.add_argument(
        "--seed", type=int, default=0, help="random seed of road, driver and sensors (default 0)"
    )
    parser.add_argument(
        "--car",
        metavar="NAME",
        default="xkr",
        help="the simulated car (default xkr, the paper's Jaguar; see --list)",
    )
    parser.add_argument(
        "--route-seed",
        type=int,
        metavar="R",
        help="drive the route (road, map, limits, junctions) of seed R, with traffic, "
        "driver, load, weather and sensors from --seed",
    )
    parser.add_argument(
        "--runs",
        type=int,
        default=1,
        metavar="N",
        help="with --route-seed: N runs of the route, seeds SEED..SEED+N-1 (default 1)",
    )
    parser.add_argument(
        "--duration",
        type=float,
        metavar="S",
        help="simulated seconds (default: the scenario's own length); a car whose route is "
        "done before then waits on the brake",
    )
    parser.add_argument("--out", metavar="DIR", type=Path, help="output directory (created)")
    parser.add_argument(
        "--dbc",
        metavar="FILE",
        type=Path,
        help="DBC to encode the frames with (default: the bundled dbc/gradientd.dbc)",
    )
    parser.add_argument(
        "--config",
        metavar="CFG",
        help="encode the frames through this config's mapping instead (its DBC, e.g. a "
        "real car's from opendbc, its signal forms, counters and checksums; "
        "gradientd:NAME.yaml for a bundled one): the log replays with that config",
    )
    parser.add_argument(
        "--background-fps",
        type=float,
        metavar="FPS",
        default=0.0,
        help="also mix in unrelated periodic traffic on IDs the DBC does not use, at this "
        "many frames/s (default 0: only the DBC's messages)",
    )
    parser.add_argument(
        "--no-inclinometer",
        action="store_true",
        help="leave the inclinometer (the benchmark sensor) off the bus",
    )
    parser.add_argument(
        "--no-accelerometer",
        action="store_true",
        help="leave the ESC accelerometer (ESC_DATA) off the bus",
    )
    parser.add_argument(
        "--no-gnss", action="store_true", help="leave GNSS_POSITION / GNSS_STATUS off the bus"
    )
    parser.add_argument("--list", action="store_true", help="list the scenarios and cars, exit")


def _names(requested: list[str]) -> list[str]:
    from gradientd.sim import SCENARIOS

    out: list[str] = []
    for name in requested:
        kinds = {s.kind for s in SCENARIOS.values()}
        if name in kinds:
            out += [n for n, s in SCENARIOS.items() if s.kind == name]
        elif name in SCENARIOS:
            out.append(name)
        else:
            import difflib

            close = difflib.get_close_matches(name, list(SCENARIOS), n=3)
            hint = f" (did you mean {', '.join(close)}?)" if close else ""
            raise UsageError(f"unknown scenario {name!r}{hint}; see --list")
    return out


# columns that need more digits than %.6g gives (a latitude to 1 cm)
_FINE_COLUMNS = {"latitude_deg": "%.8f", "longitude_deg": "%.8f", "altitude_m": "%.3f"}


def write_truth_csv(drive, path: Path) -> None:
    """The truth arrays as CSV with a header, one row per truth sample."""
    import numpy as np

    cols = drive.truth.columns()
    names = list(cols)
    data = np.column_stack([np.asarray(cols[n], dtype=float) for n in names])
    fmt = ["%.3f"] + [_FINE_COLUMNS.get(n, "%.6g") for n in names[1:]]
    np.savetxt(path, data, delimiter=",", header=",".join(names), comments="", fmt=fmt)


def _list() -> None:
    from gradientd.sim import CARS, SCENARIOS

    print("scenarios:")
    for name, sc in SCENARIOS.items():
        print(f"  {name:22s} {sc.kind:12s} {sc.duration_s:6.0f} s  {sc.description}")
    print("cars (--car):")
    for name, car in CARS.items():
        print(f"  {name:22s} {car.transmission:12s} {car.description}")


def run(args: argparse.Namespace) -> int:
    from gradientd.sim import CARS, SCENARIOS

    if args.list:
        _list()
        return 0
    if not args.scenario or args.out is None:
        print("gradientd: error: --scenario and --out are required (or --list)", file=sys.stderr)
        return EX_USAGE
    if args.car not in CARS:
        import difflib

        close = difflib.get_close_matches(args.car, list(CARS), n=3)
        hint = f" (did you mean {', '.join(close)}?)" if close else ""
        print(f"gradientd: error: unknown car {args.car!r}{hint}; see --list", file=sys.stderr)
        return EX_USAGE
    if args.runs < 1 or (args.runs > 1 and args.route_seed is None):
        print("gradientd: error: --runs N (N >= 1) needs --route-seed", file=sys.stderr)
        return EX_USAGE
    import dataclasses

    from gradientd.can.dbc import bundled_dbc_path, load_dbc
    from gradientd.can.logs import write_drive_log
    from gradientd.sim import build_drive

    config = None
    if args.config is not None:
        if args.dbc is not None:
            print("gradientd: error: give --dbc or --config, not both", file=sys.stderr)
            return EX_USAGE
        from gradientd.commands._checks import config_path
        from gradientd.config import load_config

        config = load_config(config_path(args.config))  # ConfigError: exit 78 (cli)
    names = _names(args.scenario)  # an unknown one: exit 64 before anything is written
    db = config.can.db if config is not None else load_dbc(args.dbc or bundled_dbc_path())
    args.out.mkdir(parents=True, exist_ok=True)
    off = {
        "inclinometer": not args.no_inclinometer,
        "accelerometer": not args.no_accelerometer,
        "gnss": not args.no_gnss,
    }
    for name in names:
        sensors = None
        if not all(off.values()):
            keep: dict[str, Any] = {k: v for k, v in off.items() if not v}
            sensors = dataclasses.replace(SCENARIOS[name].sensors, **keep)
        for run_k in range(args.runs):
            seed = args.seed + run_k
            drive = build_drive(
                name, seed, args.duration, sensors=sensors, car=args.car,
                route_seed=args.route_seed,
            )  # fmt: skip
            stem = f"{name}-run{run_k}" if args.route_seed is not None else name
            log = args.out / f"{stem}.log"
            background = args.background_fps or None
            if config is not None:
                from gradientd.can.encode import write_config_log

                n = write_config_log(drive, config, log, background=background)
            else:
                n = write_drive_log(drive, db, log, background=background)
            write_truth_csv(drive, args.out / f"{stem}.truth.csv")
            print(f"{stem}: {drive.duration_s:.0f} s, {n} frames -> {log}", file=sys.stderr)
    return 0
