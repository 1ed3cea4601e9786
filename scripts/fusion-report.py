#!/usr/bin/env python3
"""Issue #13's "must show": the fusion method against robust + driveline on the suite.

    .venv/bin/python scripts/fusion-report.py [--seeds 0-4] [--jobs 2] [--scenarios a,b]
        [--json out.json] [--from-json a.json,b.json] [--runs fusion,robust]

For every scenario of the suite (evaluation and robustness drives, and the low-speed
ones) and every seed, three streaming runs (the code the daemon runs, on the same
samples `gradientd replay` gets from the CAN log of the drive):

  fusion          method fusion, configs/sim-xkr-fusion.yaml, with the ESC accelerometer
  fusion-no-accel the same config with the accelerometer's samples left out (its fallback)
  robust          method robust on configs/sim-xkr-driveline.yaml (issue #6's best: robust
                  + driveline; it does not use the accelerometer)

Scores (gradientd.evaluation.suite): MAE, % within +/-1 deg, recovery (longest stretch with
|error| > 1 deg) and coverage of the time at >= 8 m/s on the valid estimates at or above
the speed gate; the low-speed row (valid estimates below it, standstill included); the
share of errors within the reported 1 and 2 sigma; the mass error two minutes of
driving after the start or a change (scripts/compare-methods.py's definition); the share
of valid estimates by GradientSource. Printed: one table per run (mean over the seeds,
and the worst seed for the targets), then issue #13's targets, scenario by scenario.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib.util
import json
import math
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

RUNS = (  # label, method, config, with the accelerometer's samples
    ("fusion", "fusion", "configs/sim-xkr-fusion.yaml", True),
    ("fusion-no-accel", "fusion", "configs/sim-xkr-fusion.yaml", False),
    ("robust", "robust", "configs/sim-xkr-driveline.yaml", True),
)
LOW_SPEED = ("hill_starts", "stop_go_slopes")
# drives with too little acceleration to teach the mass (ACC, steady motorway)
NO_EXCITATION = ("motorway", "dual_carriageway_acc")


def stream(samples, config) -> dict[str, np.ndarray]:
    """The streaming estimator over the samples (scripts/compare-methods.py's run_method)."""
    return compare.run_method(samples, config.vehicle, config.estimator)


def run_job(job: tuple[str, int, tuple[str, ...]]) -> list[dict]:
    from gradientd.sim.scenarios import build_drive

    name, seed, runs = job
    drive = build_drive(name, seed)
    out = []
    for label, method, cfg_path, with_accel in RUNS:
        if label not in runs:
            continue
        cfg = load_config(ROOT / cfg_path)
        if cfg.estimator.method != method:
            options = cfg.estimator.options if cfg.estimator.method == method else None
            cfg = dataclasses.replace(
                cfg, estimator=dataclasses.replace(cfg.estimator, method=method, options=options)
            )
        samples = cfg.signals.samples_from_drive(drive)
        if not with_accel:
            samples = [s for s in samples if s.signal is not Signal.LONGITUDINAL_ACCEL]
        r = stream(samples, cfg)
        gate = cfg.estimator.speed_gate_mps
        sc = score_estimates(name, drive, r["t_s"], r["grade_deg"], r["valid"], None, gate,
                             r["speed_mps"], r["grade_std_deg"])  # fmt: skip
        row = {
            "scenario": name,
            "seed": seed,
            "run": label,
            "mae_deg": sc.mae_deg,
            "within_1_pct": sc.within_1deg_pct,
            "recovery_s": sc.recovery_s,
            "coverage_pct": sc.coverage_pct,
            "low_n": sc.low_speed_n,
            "low_mae_deg": sc.low_speed_mae_deg,
            "low_within_1_pct": sc.low_speed_within_1deg_pct,
            "sigma1_pct": sc.within_1sigma_pct,
            "sigma2_pct": sc.within_2sigma_pct,
        }
        row |= compare.mass_scores(r, drive.truth)
        v = r["valid"]
        n = max(int(v.sum()), 1)
        for code, key in ((0, "src_force_pct"), (1, "src_fused_pct"), (2, "src_kinematic_pct")):
            row[key] = 100.0 * float(np.sum(r["source"][v] == code)) / n
        out.append(row)
        print(f"{name:22s} seed {seed} {label:16s} MAE {row['mae_deg']:.3f} "
              f"low {row['low_mae_deg']:.3f}", file=sys.stderr, flush=True)  # fmt: skip
    return out


def fmt(x: float | None, nd: int = 2) -> str:
    return "-" if x is None or not math.isfinite(x) else f"{x:.{nd}f}"


def _agg(rows: list[dict], key: str, how: str) -> float:
    vals = [r[key] for r in rows if key in r and r[key] is not None and math.isfinite(r[key])]
    if not vals:
        return math.nan
    if how == "mean":
        return float(np.mean(vals))
    if how == "max":
        return float(np.max(vals))
    if how == "absmax":
        return float(np.max(np.abs(vals)))
    return float(np.min(vals))


COLUMNS = (  # header, key, aggregate, decimals
    ("MAE deg", "mae_deg", "mean", 3),
    ("worst MAE", "mae_deg", "max", 3),
    ("within 1 % (worst)", "within_1_pct", "min", 2),
    ("recovery s (worst)", "recovery_s", "max", 2),
    ("coverage % (worst)", "coverage_pct", "min", 1),
    ("1 sigma %", "sigma1_pct", "mean", 0),
    ("2 sigma %", "sigma2_pct", "mean", 0),
    ("mass 2 min+ % (worst)", "mass_settled_max_err_pct", "absmax", 1),
    ("low-speed MAE (worst)", "low_mae_deg", "max", 3),
    ("low-speed n", "low_n", "mean", 0),
    ("fused %", "src_fused_pct", "mean", 1),
    ("kinematic %", "src_kinematic_pct", "mean", 1),
)


def table(results: list[dict], run: str, names: list[str]) -> str:
    lines = ["| scenario | " + " | ".join(c[0] for c in COLUMNS) + " |",
             "|" + "---|" * (len(COLUMNS) + 1)]  # fmt: skip
    for name in names:
        rows = [r for r in results if r["run"] == run and r["scenario"] == name]
        cells = [fmt(_agg(rows, key, how), nd) for _, key, how, nd in COLUMNS]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def targets(results: list[dict], names: list[str]) -> list[str]:
    """Issue #13's targets per scenario, on the worst seed."""
    lines = []
    for name in names:
        f = [r for r in results if r["run"] == "fusion" and r["scenario"] == name]
        n = [r for r in results if r["run"] == "fusion-no-accel" and r["scenario"] == name]
        b = [r for r in results if r["run"] == "robust" and r["scenario"] == name]
        miss = []
        low_only = name in LOW_SPEED
        if not low_only:
            checks = (
                ("MAE <= 0.20", _agg(f, "mae_deg", "max"), lambda x: x <= 0.20, 3),
                ("within 1 deg >= 99 %", _agg(f, "within_1_pct", "min"), lambda x: x >= 99.0, 2),
                ("recovery <= 1 s", _agg(f, "recovery_s", "max"), lambda x: x <= 1.0, 2),
                ("coverage >= 98 %", _agg(f, "coverage_pct", "min"), lambda x: x >= 98.0, 1),
            )
            for label, value, ok, nd in checks:
                if math.isfinite(value) and not ok(value):
                    miss.append(f"{label} ({fmt(value, nd)})")
            mass = _agg(f, "mass_settled_max_err_pct", "absmax")
            if name not in NO_EXCITATION and math.isfinite(mass) and mass > 5.0:
                miss.append(f"mass within 5 % ({fmt(mass, 1)})")
            for rn, rb in zip(n, b, strict=True):
                if math.isfinite(rn["mae_deg"]) and rn["mae_deg"] > rb["mae_deg"] + 0.02:
                    miss.append(f"no-accel MAE > robust + 0.02 (seed {rn['seed']}: "
                                f"{fmt(rn['mae_deg'], 3)} vs {fmt(rb['mae_deg'], 3)})")  # fmt: skip
        low = _agg(f, "low_mae_deg", "max")
        if math.isfinite(low) and low > 0.3:
            miss.append(f"low-speed MAE <= 0.3 ({fmt(low, 3)})")
        lines.append(f"  {name:22s} " + ("all met" if not miss else "missed: " + ", ".join(miss)))
    return lines


def seeds_arg(text: str) -> list[int]:
    if "-" in text:
        a, b = text.split("-")
        return list(range(int(a), int(b) + 1))
    return [int(x) for x in text.split(",")]


def main(argv: list[str] | None = None) -> int:
    from gradientd.sim.scenarios import SCENARIOS

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=seeds_arg, default=seeds_arg("0-4"), help="e.g. 0-4 or 0,3")
    p.add_argument("--scenarios", help="comma-separated (default: the suite, low-speed included)")
    p.add_argument("--jobs", type=int, default=1, help="drives simulated in parallel")
    p.add_argument("--json", type=Path, help="also write every row as JSON here")
    p.add_argument(
        "--from-json", help="comma-separated --json files of earlier runs (e.g. the suite run "
        "in parts on several machines): print their tables, simulate nothing"
    )  # fmt: skip
    p.add_argument(
        "--runs", default=",".join(r[0] for r in RUNS),
        help="comma-separated runs to make (default: all; the targets need all three)",
    )  # fmt: skip
    args = p.parse_args(argv)
    runs = tuple(args.runs.split(","))
    if args.scenarios:
        names = args.scenarios.split(",")
    else:
        names = [n for n, s in SCENARIOS.items() if s.kind in ("evaluation", "robustness")]
        names += [n for n in LOW_SPEED if n in SCENARIOS]
    jobs = [(n, s, runs) for n in names for s in args.seeds]
    if args.from_json:
        loaded = [r for f in args.from_json.split(",") for r in json.loads(Path(f).read_text())]
        have = {(r["scenario"], r["seed"]) for r in loaded}
        names = [n for n in names if any((n, s) in have for s in args.seeds)]
        wanted = {(n, s) for n, s, _ in jobs}
        parts = [[r for r in loaded if (r["scenario"], r["seed"]) in wanted and r["run"] in runs]]
    elif args.jobs > 1:
        from multiprocessing import Pool

        with Pool(args.jobs) as pool:
            parts = pool.map(run_job, jobs, chunksize=1)
    else:
        parts = [run_job(j) for j in jobs]
    results = [r for part in parts for r in part]
    seeds = ",".join(str(s) for s in args.seeds)
    print(
        f"Seeds {seeds}. Command: `.venv/bin/python scripts/fusion-report.py --seeds {seeds}"
        + ("" if len(runs) == len(RUNS) else f" --runs {args.runs}")
        + (f" --scenarios {args.scenarios}" if args.scenarios else "")
        + "`."
        " Main columns: valid estimates at >= 8 m/s; low-speed: below it.\n"
    )
    for label, method, cfg_path, with_accel in RUNS:
        if label not in runs:
            continue
        acc = "with" if with_accel else "without"
        print(f"### {label}: method {method} on `{cfg_path}`, {acc} the accelerometer\n")
        print(table(results, label, names))
        print()
    if len(runs) == len(RUNS):
        print("Issue #13 targets (fusion, worst seed):")
        print("\n".join(targets(results, names)))
    if args.json:
        args.json.write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
