#!/usr/bin/env python3
"""Inject each single-signal fault into every evaluation and robustness drive (issue #15 #2).

    .venv/bin/python scripts/inject-faults.py [--jobs 2] [--scenarios a,b] [--method robust]
        [--config configs/sim-xkr-calibrated.yaml] [--json out.json]

Prints one row per scenario and fault: VALID estimates while the fault lasted, how many of
them (and of the second after it) are more than 1 deg off because of the fault (escaped:
> 1 deg from the truth and > 1 deg from the clean run's estimate), the largest such
error, the largest deviation from the clean run, the VALID rows > 1 deg off where the
clean run was within 1 deg, and the statuses in the window. The faults and the
scoring are gradientd.evaluation.faults'. Exit status 1 if any fault escaped.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from gradientd.config import load_config  # noqa: E402
from gradientd.evaluation.faults import FAULTS, _stream, run_fault, with_wheel_values  # noqa: E402


def _scenario(args: tuple[str, str, int, str | None]) -> list[dict]:
    from gradientd.sim import build_drive

    name, config_path, seed, method = args
    config = load_config(config_path)
    drive = build_drive(name, seed)
    samples = with_wheel_values(config.signals.samples_from_drive(drive), drive)
    clean = _stream(samples, config, method)
    return [
        dataclasses.asdict(
            run_fault(name, f, config, clean=clean, samples=samples, drive=drive, method=method)
        )
        for f in FAULTS
    ]


def main(argv: list[str] | None = None) -> int:
    from gradientd.sim import EVALUATION
    from gradientd.sim.scenarios import SCENARIOS

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--config", default=str(ROOT / "configs" / "sim-xkr-calibrated.yaml"))
    p.add_argument("--method", help="estimator method (default: the config's)")
    p.add_argument("--scenarios", help="comma-separated (default: evaluation + robustness)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--jobs", type=int, default=1)
    p.add_argument("--json", type=Path)
    args = p.parse_args(argv)
    robustness = [n for n, s in SCENARIOS.items() if s.kind == "robustness"]
    names = args.scenarios.split(",") if args.scenarios else [*EVALUATION, *robustness]
    jobs = [(n, args.config, args.seed, args.method) for n in names]
    with ProcessPoolExecutor(max_workers=max(1, args.jobs)) as pool:
        rows = [r for part in pool.map(_scenario, jobs) for r in part]
    print(f"config {args.config}, method {args.method or 'from the config'}, seed {args.seed}")
    print("| scenario | fault | VALID in fault | escaped (> 1 deg) | max escaped deg | "
          "max deviation from clean deg | > 1 deg where clean <= 1 | statuses in the fault "
          "window |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        top = ", ".join(f"{k} {v}" for k, v in sorted(r["statuses"].items(), key=lambda x: -x[1]))
        print(f"| {r['scenario']} | {r['fault']} | {r['valid_in_window']} | {r['escaped']} | "
              f"{r['max_escaped_err_deg']:.2f} | {r['max_fault_deviation_deg']:.2f} | "
              f"{r['worse_than_clean']} | {top} |")  # fmt: skip
    escaped = sum(r["escaped"] for r in rows)
    print(f"{len(rows)} runs ({len(names)} drives x {len(FAULTS)} faults): {escaped} escaped "
          "VALID estimates with |error| > 1 deg")  # fmt: skip
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2))
    return 1 if escaped else 0


if __name__ == "__main__":
    raise SystemExit(main())
