#!/usr/bin/env python3
"""Issue #27's "must show": an accelerometer offset wrong in the config is learned online.

    .venv/bin/python scripts/offset-learning.py [--seeds 0-2]
        [--scenarios long_mixed,loaded_300kg] [--error 0.05] [--config FILE] [--no-gnss]

Per scenario and seed the drive is streamed twice through the fusion method (the code the
daemon runs): once with the config as it is and once with its accel_offset_mps2 wrong by
--error. The reference offset is what the run with the right config has learned by the
end of the drive (the drive's own offset: mounting, turn-on bias, the load's pitch);
printed: the time (driving time at >= 1 m/s) after which the wrong run's learned offset
stays within 0.01 m/s^2 of it, the offset learned after 5 minutes of driving, and the
bias (mean difference, deg) of the wrong run's valid estimates against the right run's
over the last minute of driving. --no-gnss leaves the GNSS
altitude and fix out (the force balance alone teaches the offset).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from gradientd.config import load_config  # noqa: E402
from gradientd.estimation import make_estimator  # noqa: E402
from gradientd.samples import Signal  # noqa: E402
from gradientd.sim import build_drive  # noqa: E402

TOL_MPS2 = 0.01
SETTLE_S = 300.0  # "in at most 5 minutes of mixed driving"


def seeds_arg(text: str) -> list[int]:
    if "-" in text:
        a, b = text.split("-")
        return list(range(int(a), int(b) + 1))
    return [int(x) for x in text.split(",")]


def run(samples, vehicle, settings) -> dict[str, np.ndarray]:
    """Stream the samples; per estimate: time, grade, valid, speed, the learned offset."""
    est = make_estimator(vehicle, settings)
    method = est.method
    rows = []
    for s in samples:
        e = est.push(s)
        if e is not None:
            rows.append((e.t_s, e.grade_deg, e.valid, e.speed_mps, method.accel_offset_mps2))
    a = np.array(rows, dtype=float).reshape(-1, 5)
    return {"t": a[:, 0], "grade": a[:, 1], "valid": a[:, 2] > 0.5, "v": a[:, 3], "o": a[:, 4]}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=seeds_arg, default=seeds_arg("0-2"))
    p.add_argument("--scenarios", default="long_mixed,loaded_300kg,country")
    p.add_argument("--error", type=float, default=0.05, help="m/s^2 added to the config's")
    p.add_argument("--config", default=str(ROOT / "configs" / "sim-xkr-fusion.yaml"))
    p.add_argument("--no-gnss", action="store_true", help="without GNSS altitude and fix")
    args = p.parse_args(argv)
    cfg = load_config(args.config)
    opt = cfg.estimator.options
    wrong = dataclasses.replace(
        cfg.estimator,
        options=dataclasses.replace(opt, accel_offset_mps2=opt.accel_offset_mps2 + args.error),
    )
    drop = {Signal.ALTITUDE, Signal.GNSS_FIX} if args.no_gnss else set()
    gnss = ", no GNSS" if drop else ""
    print(f"config {Path(args.config).name}, offset {opt.accel_offset_mps2:+.4f} -> "
          f"{opt.accel_offset_mps2 + args.error:+.4f} m/s^2{gnss}")  # fmt: skip
    print("| scenario | seed | reference offset | learned at 5 min | within 0.01 after (s) "
          "| bias, last minute, wrong - right (deg) |")  # fmt: skip
    print("|---|---|---|---|---|---|")
    worst_t, worst_b = 0.0, 0.0
    for name in args.scenarios.split(","):
        for seed in args.seeds:
            drive = build_drive(name, seed)
            samples = [s for s in cfg.signals.samples_from_drive(drive) if s.signal not in drop]
            right = run(samples, cfg.vehicle, cfg.estimator)
            bad = run(samples, cfg.vehicle, wrong)
            ref = float(right["o"][-1])
            t = bad["t"]
            dt = np.diff(t, prepend=t[0])
            driving = np.cumsum(np.where(np.abs(bad["v"]) >= 1.0, dt, 0.0))
            off = np.abs(bad["o"] - ref) > TOL_MPS2
            last_off = int(np.flatnonzero(off)[-1]) if off.any() else -1
            t_in = float(driving[last_off + 1]) if last_off + 1 < len(t) else float("inf")
            at5 = float(np.interp(SETTLE_S, driving, bad["o"]))
            n = min(len(t), len(right["t"]))
            late = driving[:n] >= driving[-1] - 60.0
            both = bad["valid"][:n] & right["valid"][:n] & late
            bias = float(np.mean(bad["grade"][:n][both] - right["grade"][:n][both]))
            worst_t, worst_b = max(worst_t, t_in), max(worst_b, abs(bias))
            print(f"| {name} | {seed} | {ref:+.4f} | {at5:+.4f} | {t_in:.0f} | {bias:+.3f} |",
                  flush=True)  # fmt: skip
    ok = worst_t <= SETTLE_S and worst_b < 0.05
    print(f"worst: within {TOL_MPS2} after {worst_t:.0f} s of driving (target <= {SETTLE_S:.0f}),"
          f" bias {worst_b:.3f} deg (target < 0.05): {'PASS' if ok else 'FAIL'}")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
