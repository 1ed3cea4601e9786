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

CALIBRATED = Path(__file__).resolve().parents[2] / "configs" / "sim-xkr-calibrated.yaml"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--scenario",
        metavar="NAME",
        action="append",
        help="scenario to score (repeatable); a kind ('evaluation', 'calibration', "
        "'robustness') selects all of that kind; default: the evaluation drives plus the "
        "level calibration drive (see `gradientd simulate --list`)",
    )
    parser.add_argument(
        "--config",
        metavar="FILE",
        type=Path,
        help=f"gradientd config to evaluate (default: {CALIBRATED.name} from configs/, "
        "made by scripts/sim-calibrate.sh)",
    )
    parser.add_argument("--seed", type=int, default=0, help="simulation seed (default 0)")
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
        help="write DIR/<scenario>.png: estimate vs truth vs benchmark, speed and gear",
    )


def run(args: argparse.Namespace) -> int:
    from gradientd.cli import EX_CONFIG
    from gradientd.commands.simulate import _names
    from gradientd.config import load_config
    from gradientd.evaluate import (
        default_scenarios,
        format_table,
        paper_check,
        plot_run,
        run_scenario,
        to_json,
    )

    path = args.config or CALIBRATED
    if not path.exists():
        print(
            f"gradientd: error: {path}: no such config (run scripts/sim-calibrate.sh or pass "
            "--config)",
            file=sys.stderr,
        )
        return EX_CONFIG
    config = load_config(path)
    names = _names(args.scenario) if args.scenario else default_scenarios()
    if args.plot:
        args.plot.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    scores = []
    for name in names:
        result = run_scenario(
            name,
            config,
            args.seed,
            args.duration,
            batch=args.batch,
            with_benchmark=not args.no_benchmark,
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
        "method": config.estimator.method,
        "path": "batch" if args.batch else "streaming",
        "elapsed_s": round(elapsed, 1),
    }
    if args.json:
        print(to_json(scores, meta))
    else:
        print(f"config {path}, method {config.estimator.method} ({meta['path']}), seed {args.seed}")
        print(format_table(scores))
        for line in paper_check(scores):
            print(line)
        print(f"({len(scores)} scenarios in {elapsed:.0f} s)")
    return 0
