"""Score the estimator on the simulated scenario suite against the true gradient.

Simulates each scenario (seeded, reproducible), feeds its CAN signals through the
config's signal map into the configured estimator, and compares the estimate with the
simulator's true gradient. One row per scenario: mean absolute error, RMSE, max error,
standard deviation and mean (bias) of the error, % of valid estimates within +/-1 deg
and +/-0.5 deg, coverage (share of time at or above the speed gate with a valid
estimate), recovery (longest stretch with |error| > 1 deg) and the flat-road model's
acceleration error. The vehicle config defaults to configs/sim-xkr-calibrated.yaml,
calibrated from the simulator's calibration drives (scripts/sim-calibrate.sh), never
from the truth.

Example:
  gradientd evaluate                       # the paper's drives plus a level drive
  gradientd evaluate --scenario robustness --json
  gradientd evaluate --plot plots/
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from gradientd import bundled

# configs/sim-xkr-calibrated.yaml, bundled with the package (gradientd.bundled)
CALIBRATED = bundled.config_path("sim-xkr-calibrated.yaml")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--scenario",
        metavar="NAME",
        action="append",
        help="scenario to score (repeatable); a kind ('evaluation', 'calibration', "
        "'robustness') selects all of that kind; default: the evaluation drives plus the "
        "level calibration drive (see --list)",
    )
    parser.add_argument("--list", action="store_true", help="list the scenarios and exit")
    parser.add_argument(
        "--config",
        metavar="FILE",
        help=f"gradientd config to evaluate (default: the bundled configs/{CALIBRATED.name}, "
        "made by scripts/sim-calibrate.sh; gradientd:NAME.yaml names a bundled config)",
    )
    parser.add_argument("--seed", type=int, default=0, help="simulation seed (default 0)")
    parser.add_argument(
        "--car",
        default="xkr",
        metavar="NAME",
        help="the simulated car (default xkr, the paper's Jaguar; see `gradientd simulate "
        "--list`); give its config with --config",
    )
    parser.add_argument(
        "--duration",
        type=float,
        metavar="S",
        help="simulated seconds per scenario (default: each scenario's own length)",
    )
    parser.add_argument("--json", action="store_true", help="print the scores as JSON")
    parser.add_argument(
        "--batch",
        action="store_true",
        help="run the estimator's numpy batch twin instead of the streaming estimator the "
        "daemon runs (faster; the paper's method only)",
    )
    parser.add_argument(
        "--no-benchmark",
        action="store_true",
        help="skip the inclinometer benchmark column and plot line (it needs the level "
        "calibration drive simulated once to calibrate its gain and zero)",
    )
    parser.add_argument(
        "--plot",
        metavar="DIR",
        type=Path,
        help="write DIR/<scenario>.png: estimate vs truth vs benchmark, speed and gear "
        "(needs matplotlib: pip install 'gradientd[plot]')",
    )


def run(args: argparse.Namespace) -> int:
    from gradientd.commands._checks import (
        config_path,
        format_scenarios,
        require_matplotlib,
        scenario_names,
    )
    from gradientd.commands.exits import UsageError

    if args.list:
        print(format_scenarios())
        return 0
    # Everything that can be wrong with the arguments is found before the first scenario.
    if args.duration is not None and not 1.0 <= args.duration <= 86_400.0:
        raise UsageError(f"--duration must be 1-86400 s, got {args.duration:g}")
    from gradientd.config import load_config
    from gradientd.evaluation.suite import (
        default_scenarios,
        format_table,
        paper_check,
        plot_run,
        run_scenario,
        to_json,
    )
    from gradientd.sim import CARS

    if args.car not in CARS:
        raise UsageError(f"unknown car {args.car!r}; known: {', '.join(CARS)}")
    names = scenario_names(args.scenario) if args.scenario else default_scenarios()
    if args.plot:
        require_matplotlib()
    path = config_path(args.config, CALIBRATED)
    config = load_config(path)  # a missing or bad file: one line, exit 78
    if args.plot:
        args.plot.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    scores = []
    for i, name in enumerate(names, 1):
        if not args.json:
            print(f"  [{i}/{len(names)}] simulating and scoring {name} ...", file=sys.stderr,
                  flush=True)  # fmt: skip
        result = run_scenario(
            name,
            config,
            args.seed,
            args.duration,
            batch=args.batch,
            with_benchmark=not args.no_benchmark,
            car=args.car,
        )
        scores.append(result.score)
        if args.plot:
            plot_run(result, args.plot / f"{name}.png")
        if not args.json:
            print(f"  {name}: {result.score.runtime_s:.1f} s", file=sys.stderr)
    elapsed = time.perf_counter() - t0
    meta = {
        "config": str(path),
        "seed": args.seed,
        "car": args.car,
        "method": config.estimator.method,
        "path": "batch" if args.batch else "streaming",
        "elapsed_s": round(elapsed, 1),
    }
    if args.json:
        print(to_json(scores, meta))
    else:
        print(f"config {path}, car {args.car}, method {config.estimator.method} "
              f"({meta['path']}), seed {args.seed}")  # fmt: skip
        print(format_table(scores))
        for line in paper_check(scores):
            print(line)
        print(f"({len(scores)} scenarios in {elapsed:.0f} s)")
    return 0
