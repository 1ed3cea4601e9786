"""Simulate a drive of the car on a road of known gradient and write it as a CAN log.

Runs one named, seeded scenario of the simulator (gradientd/sim: a car richer than the
estimator's model, see `--list`) and writes

  DIR/NAME.log        the CAN traffic as a `candump -L` log, encoded through the DBC
                      (counters and checksums filled in); replay it with `gradientd replay`,
                      decode it with `cantools decode`, or play it with `canplayer`
  DIR/NAME.truth.csv  the truth at 100 Hz: time, speed, acceleration, gradient,
                      elevation, distance, mass, gear, brake force, wind, ...

The same scenario and seed always give byte-identical files.

Example:
  gradientd simulate --scenario a_road --seed 1 --out drives/
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from gradientd.cli import EX_USAGE


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--scenario",
        metavar="NAME",
        action="append",
        help="scenario to simulate (repeat for several; see --list); a kind "
        "('calibration', 'evaluation', 'robustness') selects every scenario of that kind",
    )
    parser.add_argument(
        "--seed", type=int, default=0, help="random seed of road, driver and sensors (default 0)"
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
    parser.add_argument("--list", action="store_true", help="list the scenarios and exit")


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
            raise SystemExit(f"gradientd: error: unknown scenario {name!r}{hint}; see --list")
    return out


def write_truth_csv(drive, path: Path) -> None:
    """The truth arrays as CSV with a header, one row per truth sample."""
    import numpy as np

    cols = drive.truth.columns()
    names = list(cols)
    data = np.column_stack([np.asarray(cols[n], dtype=float) for n in names])
    fmt = ["%.3f"] + ["%.6g"] * (len(names) - 1)
    np.savetxt(path, data, delimiter=",", header=",".join(names), comments="", fmt=fmt)


def run(args: argparse.Namespace) -> int:
    from gradientd.sim import SCENARIOS

    if args.list:
        for name, sc in SCENARIOS.items():
            print(f"{name:22s} {sc.kind:12s} {sc.duration_s:6.0f} s  {sc.description}")
        return 0
    if not args.scenario or args.out is None:
        print("gradientd: error: --scenario and --out are required (or --list)", file=sys.stderr)
        return EX_USAGE
    import dataclasses

    from gradientd.can.dbc import bundled_dbc_path, load_dbc
    from gradientd.can.logs import write_drive_log
    from gradientd.sim import build_drive

    db = load_dbc(args.dbc or bundled_dbc_path())
    args.out.mkdir(parents=True, exist_ok=True)
    for name in _names(args.scenario):
        sensors = None
        if args.no_inclinometer:
            sensors = dataclasses.replace(SCENARIOS[name].sensors, inclinometer=False)
        drive = build_drive(name, args.seed, args.duration, sensors=sensors)
        log = args.out / f"{name}.log"
        n = write_drive_log(drive, db, log, background=args.background_fps or None)
        write_truth_csv(drive, args.out / f"{name}.truth.csv")
        print(f"{name}: {drive.duration_s:.0f} s, {n} frames -> {log}", file=sys.stderr)
    return 0
