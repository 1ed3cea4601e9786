"""Streaming estimator cost per sample: the paper's method and the robust method.

The sample stream is what the daemon feeds the estimator: every decoded sample of
seeded simulated drives (default: the A-road, urban and country scenarios, 5 minutes
each), in time order, straight from the simulator's arrays through the config's signal
map (`SignalMap.samples_from_drive`, the same Samples the CAN codec makes). For each
method a fresh estimator takes the whole stream; the best of --repeat runs is kept
(wall time; the best run is the one least disturbed by other load).

  baseline   a loop calling a no-op method per sample: the floor of any Python push()
  mangan2007 the paper method (gradientd.estimation.paper) on the shared front end
  robust     the robust method (gradientd.estimation.robust, issue #6), if registered
  fusion     the fusion method (gradientd.estimation.fusion, issue #13) as
             configs/sim-xkr-fusion.yaml runs it (driveline model, ESC accelerometer)
  batch      gradientd.estimation.estimate_batch (the numpy twin), per sample

Targets: paper method <= 20 us per sample (issue #7); robust <= 2x the paper's (#6);
fusion <= 3x the paper's (#13).

    .venv/bin/python benchmarks/bench_estimator.py [--scenarios a_road,urban,country]
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import load_default_config, machine, report

TARGET_US = 20.0
ROOT = Path(__file__).resolve().parents[1]


class _Null:
    def push(self, sample: object) -> None:
        return None


def _time_push(make, samples, repeat: int) -> tuple[float, int]:
    """Best wall seconds over `repeat` fresh estimators, and the estimates of the last."""
    best = float("inf")
    n_est = 0
    for _ in range(repeat):
        est = make()
        push = est.push
        n_est = 0
        t0 = time.perf_counter()
        for s in samples:
            if push(s) is not None:
                n_est += 1
        best = min(best, time.perf_counter() - t0)
    return best, n_est


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--scenarios", default="a_road,urban,country", help="comma-separated")
    p.add_argument("--duration", type=float, default=300.0, help="seconds per scenario (300)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--repeat", type=int, default=3, help="runs per method; the best is kept")
    args = p.parse_args(argv)

    from gradientd.config import load_config
    from gradientd.estimation import estimate_batch, make_estimator
    from gradientd.model.params import METHODS
    from gradientd.sim import build_drive

    config = load_default_config()
    streams = []
    for name in args.scenarios.split(","):
        drive = build_drive(name.strip(), args.seed, args.duration)
        streams.append(config.signals.samples_from_drive(drive))
    # drives follow one another in time order: shift each after the previous one
    t_off, joined = 0.0, []
    for stream in streams:
        if not stream:
            continue
        base = stream[0].t_s
        joined.extend(dataclasses.replace(s, t_s=s.t_s - base + t_off) for s in stream)
        t_off = joined[-1].t_s + 1.0
    samples = joined
    n = len(samples)
    print(f"# bench_estimator: {machine()}")
    print(
        f"# stream: {args.scenarios} x {args.duration:g} s, seed {args.seed}: {n:,} samples, "
        f"best of {args.repeat}, wall time"
    )

    vehicle, settings = config.vehicle, config.estimator
    t_null, _ = _time_push(_Null, samples, args.repeat)
    rows = [("baseline no-op push", f"{t_null / n * 1e6:7.3f} us/sample")]
    results = {}
    for method in ("mangan2007", "robust"):
        if method not in METHODS:
            rows.append((method, "not registered"))
            continue
        s = dataclasses.replace(settings, method=method)
        t, n_est = _time_push(lambda s=s: make_estimator(vehicle, s), samples, args.repeat)
        results[method] = t
        rows.append(
            (
                method,
                f"{t / n * 1e6:7.3f} us/sample  ({t / max(n_est, 1) * 1e6:.1f} us per estimate, "
                f"{n_est:,} estimates, {t:.3f} s)  {t / t_null:.1f}x the no-op loop",
            )
        )
    if "fusion" in METHODS:
        # its own config: the driveline model and the accelerometer's calibration
        fusion = load_config(ROOT / "configs" / "sim-xkr-fusion.yaml")
        t, n_est = _time_push(
            lambda: make_estimator(fusion.vehicle, fusion.estimator), samples, args.repeat
        )
        results["fusion"] = t
        rows.append(
            (
                "fusion",
                f"{t / n * 1e6:7.3f} us/sample  ({t / max(n_est, 1) * 1e6:.1f} us per estimate, "
                f"{n_est:,} estimates, {t:.3f} s)  {t / t_null:.1f}x the no-op loop",
            )
        )
    t_batch = float("inf")
    paper = dataclasses.replace(settings, method="mangan2007")
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        result = estimate_batch(samples, vehicle, paper)
        t_batch = min(t_batch, time.perf_counter() - t0)
    rows.append(
        (
            "batch (numpy, mangan2007)",
            f"{t_batch / n * 1e6:7.3f} us/sample  ({result.t_s.size:,} rows, {t_batch:.3f} s)",
        )
    )
    report(rows)
    paper_us = results["mangan2007"] / n * 1e6
    print(
        f"target: mangan2007 <= {TARGET_US:g} us/sample: "
        f"{'PASS' if paper_us <= TARGET_US else 'FAIL'} ({paper_us:.2f} us)"
    )
    if "robust" in results:
        r = results["robust"] / results["mangan2007"]
        print(f"target: robust <= 2x mangan2007: {'PASS' if r <= 2.0 else 'FAIL'} ({r:.2f}x)")
    if "fusion" in results:
        r = results["fusion"] / results["mangan2007"]
        print(f"target: fusion <= 3x mangan2007: {'PASS' if r <= 3.0 else 'FAIL'} ({r:.2f}x)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
