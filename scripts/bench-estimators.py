#!/usr/bin/env python3
"""Per-sample cost of the paper's method and the robust method (issue #6: within 2x).

    .venv/bin/python scripts/bench-estimators.py [--scenario country] [--repeat 5]

Streams the same simulated drive's samples through each method's StreamingEstimator
(exactly what the daemon runs per received signal) and prints the best of --repeat runs
in microseconds per sample and per speed sample, and the ratio robust / paper (runs
interleaved, so a loaded machine slows both alike; run it on a quiet machine).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from gradientd.config import load_config  # noqa: E402
from gradientd.estimator import make_estimator  # noqa: E402
from gradientd.robust import RobustOptions  # noqa: E402
from gradientd.samples import Signal  # noqa: E402


def run_once(samples, vehicle, settings) -> float:
    est = make_estimator(vehicle, settings)
    push = est.push
    t0 = time.perf_counter()
    for s in samples:
        push(s)
    return time.perf_counter() - t0


def bench(samples, vehicle, runs: list, repeat: int) -> list[float]:
    """Best time of each setting; runs are interleaved so machine load hits both alike."""
    best = [float("inf")] * len(runs)
    for _ in range(repeat):
        for i, settings in enumerate(runs):
            best[i] = min(best[i], run_once(samples, vehicle, settings))
    return best


def main() -> int:
    from gradientd.sim.scenarios import build_drive

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--config", default="configs/jaguar-xkr.yaml", help="config file")
    p.add_argument("--scenario", default="country", help="simulated drive to stream")
    p.add_argument("--repeat", type=int, default=5, help="runs per method (best is kept)")
    args = p.parse_args()
    cfg = load_config(ROOT / args.config)
    samples = cfg.signals.samples_from_drive(build_drive(args.scenario, 0))
    n = len(samples)
    n_speed = sum(1 for s in samples if s.signal is Signal.VEHICLE_SPEED)
    paper = dataclasses.replace(cfg.estimator, method="mangan2007", options=None)
    opts = cfg.estimator.options if cfg.estimator.method == "robust" else RobustOptions()
    robust = dataclasses.replace(cfg.estimator, method="robust", options=opts)
    t_paper, t_robust = bench(samples, cfg.vehicle, [paper, robust], args.repeat)
    print(f"{args.scenario}: {n} samples ({n_speed} vehicle_speed), best of {args.repeat}")
    for name, t in (("mangan2007", t_paper), ("robust", t_robust)):
        print(
            f"  {name:10s} {t / n * 1e6:6.2f} us/sample  {t / n_speed * 1e6:6.2f} us/speed sample"
        )
    print(f"  ratio robust/paper: {t_robust / t_paper:.2f} (issue #6 requires <= 2)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
