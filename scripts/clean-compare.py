#!/usr/bin/env python3
"""Clean drives before and after: a fault check must not cost coverage (issue #25).

    .venv/bin/python scripts/clean-compare.py --base /path/to/old/checkout [--seeds 0,1]
        [--jobs 2] [--json out.json] [--variants "xkr fusion;civic_cvt fusion"]

Runs `gradientd evaluate --json` on the evaluation and robustness scenarios for every
method on the XKR (configs/sim-xkr-calibrated.yaml as mangan2007 and as robust,
configs/sim-xkr-fusion.yaml, and the fusion config without its accelerometer) and on the
simulator's other cars (configs/sim-bmw330i.yaml, sim-civic-cvt.yaml, sim-golf-dsg.yaml,
with their own method, robust, and as fusion), once with this checkout and once with
--base (PYTHONPATH), and prints per config and scenario the coverage and MAE of both and
their difference; the last lines: the largest coverage loss and MAE change (issue #25:
within 0.5 % and 0.01 deg).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _variants(tmp: Path) -> list[tuple[str, Path, str]]:
    """(name, config file, car) of every method and car."""
    cal = (ROOT / "configs" / "sim-xkr-calibrated.yaml").read_text()
    robust = tmp / "sim-xkr-robust.yaml"
    robust.write_text(re.sub(r"(?m)^(\s*method:)\s*mangan2007", r"\1 robust", cal, count=1))
    fusion = (ROOT / "configs" / "sim-xkr-fusion.yaml").read_text()
    no_accel = tmp / "sim-xkr-fusion-no-accel.yaml"
    no_accel.write_text(
        re.sub(r"(?ms)^  longitudinal_accel:.*?(?=^  latitude:)", "", fusion, count=1)
    )
    out = []
    for car, name in (("bmw_330i", "sim-bmw330i"), ("civic_cvt", "sim-civic-cvt"),
                      ("golf_dsg", "sim-golf-dsg")):  # fmt: skip
        text = (ROOT / "configs" / f"{name}.yaml").read_text()
        path = tmp / f"{name}-fusion.yaml"
        path.write_text(re.sub(r"(?m)^(\s*method:)\s*robust", r"\1 fusion", text, count=1))
        out.append((f"{car} fusion", path, car))
    return [
        *out,
        ("xkr mangan2007", ROOT / "configs" / "sim-xkr-calibrated.yaml", "xkr"),
        ("xkr robust", robust, "xkr"),
        ("xkr fusion", ROOT / "configs" / "sim-xkr-fusion.yaml", "xkr"),
        ("xkr fusion, no accel", no_accel, "xkr"),
        ("bmw_330i robust", ROOT / "configs" / "sim-bmw330i.yaml", "bmw_330i"),
        ("civic_cvt robust", ROOT / "configs" / "sim-civic-cvt.yaml", "civic_cvt"),
        ("golf_dsg robust", ROOT / "configs" / "sim-golf-dsg.yaml", "golf_dsg"),
    ]


def _evaluate(tree: Path, config: Path, car: str, seed: int) -> dict[str, dict]:
    env = dict(os.environ, PYTHONPATH=str(tree))
    cmd = [sys.executable, "-m", "gradientd", "evaluate", "--json", "--no-benchmark",
           "--scenario", "evaluation", "--scenario", "robustness", "--config", str(config),
           "--car", car, "--seed", str(seed)]  # fmt: skip
    out = subprocess.run(cmd, env=env, cwd=tree, capture_output=True, text=True, check=True)
    return {s["scenario"]: s for s in json.loads(out.stdout)["scenarios"]}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--base", type=Path, required=True, help="the checkout to compare with")
    p.add_argument("--seeds", default="0")
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--json", type=Path)
    p.add_argument("--variants", help="names separated by ; (default: all)")
    args = p.parse_args(argv)
    seeds = [int(s) for s in args.seeds.split(",")]
    with tempfile.TemporaryDirectory() as tmp:
        variants = _variants(Path(tmp))
        if args.variants:
            keep = set(args.variants.split(";"))
            unknown = keep - {v[0] for v in variants}
            if unknown:
                p.error(f"unknown variants: {', '.join(sorted(unknown))}")
            variants = [v for v in variants if v[0] in keep]
        jobs = [(name, cfg, car, seed, tree) for name, cfg, car in variants for seed in seeds
                for tree in (ROOT, args.base.resolve())]  # fmt: skip
        with ThreadPoolExecutor(max_workers=max(1, args.jobs)) as pool:
            results = list(pool.map(lambda j: _evaluate(j[4], j[1], j[2], j[3]), jobs))
    table = {}
    for (name, _, _, seed, tree), res in zip(jobs, results, strict=True):
        table[(name, seed, tree == ROOT)] = res
    rows = []
    print("| config | seed | scenario | coverage before -> after (%) | MAE before -> after (deg) |")
    print("|---|---|---|---|---|")
    for name, _, _ in variants:
        for seed in seeds:
            new, old = table[(name, seed, True)], table[(name, seed, False)]
            for sc in old:
                o, n = old[sc], new[sc]
                dc = n["coverage_pct"] - o["coverage_pct"]
                dm = (n["mae_deg"] or 0.0) - (o["mae_deg"] or 0.0)
                rows.append({
                    "config": name, "seed": seed, "scenario": sc,
                    "coverage_before": o["coverage_pct"], "coverage_after": n["coverage_pct"],
                    "mae_before": o["mae_deg"], "mae_after": n["mae_deg"],
                })  # fmt: skip
                cov = f"{o['coverage_pct']:.2f} -> {n['coverage_pct']:.2f} ({dc:+.2f})"
                mae = f"{o['mae_deg']:.3f} -> {n['mae_deg']:.3f} ({dm:+.3f})"
                print(f"| {name} | {seed} | {sc} | {cov} | {mae} |")
    worst_c = min(rows, key=lambda r: r["coverage_after"] - r["coverage_before"])
    worst_m = max(rows, key=lambda r: abs(r["mae_after"] - r["mae_before"]))
    print(
        f"largest coverage change: {worst_c['coverage_after'] - worst_c['coverage_before']:+.2f} "
        f"% ({worst_c['config']}, {worst_c['scenario']}, seed {worst_c['seed']})"
    )
    print(
        f"largest MAE change: {worst_m['mae_after'] - worst_m['mae_before']:+.3f} deg "
        f"({worst_m['config']}, {worst_m['scenario']}, seed {worst_m['seed']})"
    )
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
