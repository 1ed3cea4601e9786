#!/usr/bin/env python3
"""The fusion method on a few scenarios with options changed: what each part is worth.

    .venv/bin/python scripts/fusion-ablation.py hill_starts,rough_road 0,1 \
        "" "noise_time_constant_s=0" "env.max_torque_share=0;nognss" [--jobs 2]

Each variant is `;`-separated `key=value` on configs/sim-xkr-fusion.yaml: a fusion option
(estimator.fusion), `env.KEY` an estimator.envelope setting, `veh.KEY` a vehicle one, and
`nognss` leaves the GNSS altitude and fix out of the samples; "" is the config as it is.
Printed per variant and scenario: MAE (mean over the seeds), within 1 deg (worst seed),
the share of errors within the reported 1 sigma and the low-speed MAE, scored as
scripts/fusion-report.py scores them (valid estimates at >= the speed gate).
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib.util
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from gradientd.config import load_config  # noqa: E402
from gradientd.evaluation.suite import score_estimates  # noqa: E402
from gradientd.samples import Signal  # noqa: E402

_spec = importlib.util.spec_from_file_location("compare", ROOT / "scripts" / "compare-methods.py")
compare = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(compare)  # type: ignore[union-attr]
CONFIG = ROOT / "configs" / "sim-xkr-fusion.yaml"


def variant(cfg, spec: str):
    """(vehicle, estimator settings, GNSS left out) of a variant."""
    veh, est = cfg.vehicle, cfg.estimator
    opt = est.options
    nognss = False
    for kv in filter(None, spec.split(";")):
        if kv == "nognss":
            nognss = True
            continue
        key, text = kv.split("=")
        value: object = text == "True" if text in ("True", "False") else float(text)
        if key.startswith("veh."):
            veh = dataclasses.replace(veh, **{key[4:]: value})
        elif key.startswith("env."):
            env = dataclasses.replace(est.envelope, **{key[4:]: value})
            est = dataclasses.replace(est, envelope=env)
        else:
            opt = dataclasses.replace(opt, **{key: value})
    return veh, dataclasses.replace(est, options=opt), nognss


def job(args: tuple[str, int, str]) -> tuple[str, int, str, float, float, float, float]:
    from gradientd.sim import build_drive

    name, seed, spec = args
    cfg = load_config(CONFIG)
    veh, est, nognss = variant(cfg, spec)
    drive = build_drive(name, seed)
    samples = cfg.signals.samples_from_drive(drive)
    if nognss:
        samples = [s for s in samples if s.signal not in (Signal.ALTITUDE, Signal.GNSS_FIX)]
    r = compare.run_method(samples, veh, est)
    sc = score_estimates(name, drive, r["t_s"], r["grade_deg"], r["valid"], None,
                         est.speed_gate_mps, r["speed_mps"], r["grade_std_deg"])  # fmt: skip
    return (name, seed, spec, sc.mae_deg, sc.within_1deg_pct, sc.within_1sigma_pct,
            sc.low_speed_mae_deg)  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("scenarios")
    p.add_argument("seeds", help="comma-separated")
    p.add_argument("variants", nargs="*", default=[""])
    p.add_argument("--jobs", type=int, default=1)
    args = p.parse_args(argv)
    names = args.scenarios.split(",")
    seeds = [int(s) for s in args.seeds.split(",")]
    specs = args.variants or [""]
    jobs = [(n, s, sp) for sp in specs for n in names for s in seeds]
    if args.jobs > 1:
        from multiprocessing import Pool

        with Pool(args.jobs) as pool:
            res = pool.map(job, jobs, chunksize=1)
    else:
        res = [job(j) for j in jobs]
    for sp in specs:
        print(f"== {sp or 'as configured'}")
        for n in names:
            rows = [r for r in res if r[2] == sp and r[0] == n]
            print(f"  {n:20s} MAE {np.mean([r[3] for r in rows]):.3f}  "
                  f"within 1 deg {min(r[4] for r in rows):6.2f} %  "
                  f"1 sigma {np.mean([r[5] for r in rows]):3.0f} %  "
                  f"low-speed MAE {np.mean([r[6] for r in rows]):.3f}")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
