#!/usr/bin/env python3
"""Compare the paper's method (mangan2007) and the robust method (issue #6) on every scenario.

    .venv/bin/python scripts/compare-methods.py [--run LABEL=METHOD@CONFIG ...]
        [--seed 0 | --seed 0-4] [--car xkr] [--scenarios a_road,heavy_300kg] [--jobs 2]
        [--against LABEL [--tolerance 0.03]] [--pair LABEL=AGAINST ...] [--json out.json]

Prints a markdown table: one row per scenario and method with the columns of issue #3's
table (MAE, RMSE, max error, std, % of valid estimates within +/-1 and +/-0.5 deg,
coverage of the time at >= 8 m/s, recovery = longest stretch with |error| > 1 deg) plus
the robust method's mass error (after two minutes of driving, and two minutes after a
mass change). Both methods run the same streaming code the daemon runs, on the
simulator's arrays (the same samples `gradientd replay` gets from the CAN log).
Scores come from gradientd.evaluation.suite when it provides `score_estimates`; otherwise the
minimal local scoring below (same definitions) is used.

`LABEL=@CONFIG` runs the config's own method. `--car` simulates another of the
simulator's cars (gradientd.sim.cars). With several seeds (`--seed 0-4`) the tables give
the mean over the seeds. `--against LABEL` adds a table of every other run's MAE minus
LABEL's, scenario by scenario, and says whether any scenario is worse than LABEL's by
more than `--tolerance` deg (e.g. the config `gradientd calibrate` wrote against a
hand-assembled one); `--pair A=B` the same table for run A against run B alone.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from gradientd.config import load_config  # noqa: E402
from gradientd.estimation import make_estimator  # noqa: E402

MASS_SETTLE_S = 120.0  # "mass within 5 % after two minutes of mixed driving"


def run_method(samples, vehicle, settings) -> dict[str, np.ndarray]:
    """Stream every sample through the method's estimator; arrays per estimate."""
    est = make_estimator(vehicle, settings)
    rows = []
    push = est.push
    for s in samples:
        e = push(s)
        if e is not None:
            rows.append((e.t_s, e.grade_deg, e.valid, e.speed_mps, e.mass_kg, e.grade_std_deg,
                         int(e.status), e.source))  # fmt: skip
    a = np.array(rows, dtype=float).reshape(-1, 8)
    return {
        "t_s": a[:, 0],
        "grade_deg": a[:, 1],
        "valid": a[:, 2] > 0.5,
        "speed_mps": a[:, 3],
        "mass_kg": a[:, 4],
        "grade_std_deg": a[:, 5],
        "status": a[:, 6].astype(int),
        "source": a[:, 7].astype(int),
    }


def longest_run_s(t: np.ndarray, bad: np.ndarray) -> float:
    """Longest time span of consecutive rows with bad == True."""
    best = 0.0
    start = None
    for i in range(len(t)):
        if bad[i]:
            if start is None:
                start = t[i]
            best = max(best, t[i] - start)
        else:
            start = None
    return float(best)


def score(name: str, out: dict[str, np.ndarray], drive, gate_mps: float = 8.0) -> dict:
    """Issue #3's scores of one run, by gradientd.evaluation.suite (a minimal local copy if
    absent)."""
    try:
        from gradientd.evaluation.suite import score_estimates
    except ImportError:
        return _score_local(out, drive.truth, gate_mps)
    s = score_estimates(name, drive, out["t_s"], out["grade_deg"], out["valid"], None, gate_mps)
    return {
        "n_valid": s.n_valid,
        "mae_deg": s.mae_deg,
        "rmse_deg": s.rmse_deg,
        "max_deg": s.max_err_deg,
        "std_deg": s.std_err_deg,
        "bias_deg": s.bias_deg,
        "within_1_pct": s.within_1deg_pct,
        "within_05_pct": s.within_05deg_pct,
        "coverage_pct": s.coverage_pct,
        "recovery_s": s.recovery_s,
    }


def _score_local(out: dict[str, np.ndarray], truth, gate_mps: float) -> dict[str, float]:
    """The same definitions as gradientd.evaluation.suite.score_result, for when it is missing."""
    t = out["t_s"]
    true_grade = np.interp(t, truth.t_s, truth.grade_deg)
    true_speed = np.abs(np.interp(t, truth.t_s, truth.speed_mps))
    v = out["valid"]
    err = out["grade_deg"][v] - true_grade[v]
    fast = true_speed >= gate_mps
    res: dict[str, float] = {
        "n_valid": int(v.sum()),
        "coverage_pct": 100.0 * float(np.mean(v[fast])) if fast.any() else math.nan,
    }
    if err.size:
        res |= {
            "mae_deg": float(np.mean(np.abs(err))),
            "rmse_deg": float(np.sqrt(np.mean(err**2))),
            "max_deg": float(np.max(np.abs(err))),
            "std_deg": float(np.std(err)),
            "bias_deg": float(np.mean(err)),
            "within_1_pct": 100.0 * float(np.mean(np.abs(err) <= 1.0)),
            "within_05_pct": 100.0 * float(np.mean(np.abs(err) <= 0.5)),
            "recovery_s": longest_run_s(t[v], np.abs(err) > 1.0),
        }
    return res


def mass_scores(out: dict[str, np.ndarray], truth) -> dict[str, float]:
    """Mass error 2 min of driving after the start and after each mass change."""
    t = out["t_s"]
    m = out["mass_kg"]
    if not np.any(m > 0):
        return {}
    true_m = np.interp(t, truth.t_s, truth.mass_kg)
    moving = np.interp(t, truth.t_s, np.abs(truth.speed_mps)) > 1.0
    # driving time since the start / since the last mass change
    dt = np.diff(t, prepend=t[0])
    changes = np.flatnonzero(np.abs(np.diff(truth.mass_kg)) > 1.0)
    change_t = truth.t_s[changes + 1] if changes.size else np.array([])
    since = np.zeros_like(t)
    acc = 0.0
    last_change = -1
    for i in range(len(t)):
        k = int(np.searchsorted(change_t, t[i], side="right")) - 1
        if k != last_change:
            acc, last_change = 0.0, k
        acc += dt[i] if moving[i] else 0.0
        since[i] = acc
    rel = (m - true_m) / true_m * 100.0
    settled = since >= MASS_SETTLE_S
    res = {"mass_final_err_pct": float(rel[-1])}
    if settled.any():
        res["mass_settled_max_err_pct"] = float(np.max(np.abs(rel[settled])))
    return res


def fmt(x: float | None, nd: int = 2) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    return f"{x:.{nd}f}"


def table(results: list[dict]) -> str:
    cols = [
        "scenario",
        "method",
        "MAE deg",
        "RMSE deg",
        "max deg",
        "std deg",
        "within 1 %",
        "within 0.5 %",
        "coverage %",
        "recovery s",
        "mass err 2 min+ %",
        "mass err end %",
    ]
    head = "| " + " | ".join(cols) + " |"
    lines = [head, "|" + "---|" * 12]
    for r in results:
        s = r["scores"]
        lines.append(
            f"| {r['scenario']} | {r['method']} | {fmt(s.get('mae_deg'))} | "
            f"{fmt(s.get('rmse_deg'))} | {fmt(s.get('max_deg'))} | {fmt(s.get('std_deg'))} | "
            f"{fmt(s.get('within_1_pct'), 1)} | {fmt(s.get('within_05_pct'), 1)} | "
            f"{fmt(s.get('coverage_pct'), 1)} | {fmt(s.get('recovery_s'))} | "
            f"{fmt(s.get('mass_settled_max_err_pct'), 1)} | {fmt(s.get('mass_final_err_pct'), 1)} |"
        )
    return "\n".join(lines)


TARGETS = (  # issue #6's "must show", per scenario
    ("MAE <= 0.3", "mae_deg", lambda x: x <= 0.3),
    ("within 1 deg >= 99 %", "within_1_pct", lambda x: x >= 99.0),
    ("recovery <= 1 s", "recovery_s", lambda x: x <= 1.0),
    ("coverage >= 90 %", "coverage_pct", lambda x: x >= 90.0),
    ("mass within 5 %", "mass_settled_max_err_pct", lambda x: abs(x) <= 5.0),
)


def target_report(results: list[dict], paper_label: str = "mangan2007") -> str:
    """Per run of the robust method: which of issue #6's targets each scenario misses."""
    lines = []
    paper = {r["scenario"]: r["scores"] for r in results if r["method"] == paper_label}
    for label in dict.fromkeys(r["method"] for r in results if r["method"] != paper_label):
        lines.append(f"Issue #6 targets, {label}:")
        for r in (r for r in results if r["method"] == label):
            s = r["scores"]
            missed = [
                f"{name} ({fmt(s[key], 2 if key in ('mae_deg', 'recovery_s') else 1)})"
                for name, key, ok in TARGETS
                if key in s and s[key] is not None and not ok(s[key])
            ]
            p = paper.get(r["scenario"])
            if p and s["mae_deg"] > p["mae_deg"] + 0.05:
                missed.append(f"MAE > paper + 0.05 ({fmt(s['mae_deg'])} vs {fmt(p['mae_deg'])})")
            lines.append(f"  {r['scenario']:22s} " + ("all met" if not missed else
                         "missed: " + ", ".join(missed)))  # fmt: skip
    return "\n".join(lines)


DEFAULT_RUNS = (
    ("mangan2007", "mangan2007", "configs/sim-xkr-calibrated.yaml"),
    ("robust", "robust", "configs/sim-xkr-calibrated.yaml"),
    ("robust+driveline", "robust", "configs/sim-xkr-driveline.yaml"),
)


def _settings(cfg, method: str, overrides: dict[str, float] | None = None):
    settings = cfg.estimator
    method = method or settings.method  # LABEL=@CONFIG: the config's own method
    options = settings.options if settings.method == method else None
    if method == "robust":
        from gradientd.estimation.robust import RobustOptions

        options = dataclasses.replace(options or RobustOptions(), **(overrides or {}))
    return dataclasses.replace(settings, method=method, options=options)


def run_scenario(job: tuple) -> list[dict]:
    """Every run (label, method, config) on one scenario."""
    from gradientd.sim.scenarios import build_drive

    name, seed, runs, overrides, mass_kg, car = job
    drive = build_drive(name, seed, car=car)
    rows = []
    for label, method, cfg_path in runs:
        cfg = load_config(ROOT / cfg_path if not Path(cfg_path).is_absolute() else cfg_path)
        vehicle = cfg.vehicle
        if mass_kg:  # the config told the true mass: rolling resistance A scales with it
            k = mass_kg / vehicle.mass_kg
            vehicle = dataclasses.replace(
                vehicle, mass_kg=mass_kg, coastdown_a_n=vehicle.coastdown_a_n * k
            )
        samples = cfg.signals.samples_from_drive(drive)
        settings = _settings(cfg, method, overrides)
        out = run_method(samples, vehicle, settings)
        sc = score(name, out, drive, settings.speed_gate_mps)
        if settings.method in ("robust", "fusion"):  # the methods that learn the mass
            sc |= mass_scores(out, drive.truth)
        rows.append(
            {"scenario": name, "seed": seed, "method": label, "config": cfg_path, "scores": sc}
        )
        print(f"{name:22s} {label:16s} " + " ".join(
            f"{k}={fmt(v)}" for k, v in sc.items()), file=sys.stderr, flush=True)  # fmt: skip
    return rows


def main(argv: list[str] | None = None) -> int:
    from gradientd.sim.scenarios import SCENARIOS

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument(
        "--run",
        action="append",
        metavar="LABEL=METHOD@CONFIG",
        help="a column group to compare (repeatable); default: "
        + ", ".join(f"{a}={b}@{c}" for a, b, c in DEFAULT_RUNS),
    )
    p.add_argument(
        "--seed",
        type=_seeds,
        default=[0],
        help="scenario seed(s): N, N-M or N,M,... (default 0); several: means over them",
    )
    p.add_argument("--car", default="xkr", help="the simulated car (gradientd.sim.cars)")
    p.add_argument("--against", metavar="LABEL", help="MAE of every other run minus LABEL's")
    p.add_argument(
        "--tolerance", type=float, default=0.03, help="--against: allowed |MAE difference|"
    )
    p.add_argument(
        "--pair",
        action="append",
        default=[],
        metavar="LABEL=AGAINST",
        help="an --against table of LABEL's MAE minus AGAINST's alone (repeatable), e.g. "
        "gnss-fusion=ref-fusion",
    )
    p.add_argument("--scenarios", help="comma-separated names (default: all but calibration)")
    p.add_argument("--jobs", type=int, default=1, help="scenarios simulated in parallel")
    p.add_argument(
        "--robust-option",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override an estimator.robust option for the robust runs, e.g. "
        "bias_time_constant_s=300 (repeatable)",
    )
    p.add_argument(
        "--vehicle-mass-kg",
        type=float,
        help="tell every run this mass instead of the config's (A scaled with it), e.g. the "
        "heavy scenario's true 2250 with --robust-option mass_std_kg=1: the floor that perfect "
        "mass learning would reach",
    )
    p.add_argument("--json", type=Path, help="also write the scores as JSON here")
    args = p.parse_args(argv)

    runs = DEFAULT_RUNS
    if args.run:
        runs = []
        for spec in args.run:
            label, _, rest = spec.partition("=")
            method, _, cfg_path = rest.partition("@")
            runs.append((label, method, cfg_path))
    names = (
        args.scenarios.split(",")
        if args.scenarios
        else [n for n, s in SCENARIOS.items() if s.kind != "calibration"]
    )
    overrides = {}
    for item in args.robust_option:
        key, _, value = item.partition("=")
        from gradientd.estimation.robust import RobustOptions

        overrides[key] = type(getattr(RobustOptions(), key))(float(value))
    jobs = [
        (n, seed, tuple(runs), overrides, args.vehicle_mass_kg, args.car)
        for n in names
        for seed in args.seed
    ]
    if args.jobs > 1:
        from multiprocessing import Pool

        with Pool(args.jobs) as pool:
            parts = pool.map(run_scenario, jobs, chunksize=1)
    else:
        parts = [run_scenario(j) for j in jobs]
    results = [r for part in parts for r in part]
    seeds = ",".join(map(str, args.seed))
    print(
        "Runs: " + "; ".join(f"{a} = `{b or 'its own method'}` on `{c}`" for a, b, c in runs)
        + (f"; robust options {overrides}" if overrides else "")
        + f". Car {args.car}. Seed {seeds}"
        + (" (means over the seeds)" if len(args.seed) > 1 else "")
        + ". Command: `.venv/bin/python scripts/compare-methods.py`.\n"
    )  # fmt: skip
    merged = mean_over_seeds(results)
    print(table(merged))
    print()
    print(target_report(merged))
    if args.against:
        print()
        print(against_report(results, args.against, args.tolerance))
    for pair in args.pair:
        label, _, against = pair.partition("=")
        print()
        print(against_report([r for r in results if r["method"] in (label, against)],
                             against, args.tolerance))  # fmt: skip
    if args.json:
        args.json.write_text(json.dumps(results, indent=2))
    return 0


def _seeds(text: str) -> list[int]:
    """'3' -> [3]; '0-4' -> [0..4]; '0,2' -> [0, 2]."""
    out: list[int] = []
    for part in text.split(","):
        lo, _, hi = part.partition("-")
        out += list(range(int(lo), int(hi or lo) + 1))
    if not out:
        raise argparse.ArgumentTypeError("no seed")
    return out


def mean_over_seeds(results: list[dict]) -> list[dict]:
    """One row per (scenario, method): each score averaged over the seeds."""
    groups: dict[tuple[str, str], list[dict]] = {}
    for r in results:
        groups.setdefault((r["scenario"], r["method"]), []).append(r)
    out = []
    for (scenario, method), rows in groups.items():
        keys = dict.fromkeys(k for r in rows for k in r["scores"])
        scores = {}
        for k in keys:
            xs = [r["scores"][k] for r in rows if r["scores"].get(k) is not None]
            xs = [x for x in xs if not (isinstance(x, float) and math.isnan(x))]
            scores[k] = float(np.mean(xs)) if xs else None
        out.append({"scenario": scenario, "method": method, "config": rows[0]["config"],
                    "seeds": [r.get("seed") for r in rows], "scores": scores})  # fmt: skip
    return out


def against_report(results: list[dict], label: str, tolerance: float) -> str:
    """MAE of each run minus `label`'s per scenario (mean over seeds, and the worst seed)."""
    by = {(r["scenario"], r["method"], r.get("seed")): r["scores"]["mae_deg"] for r in results}
    scenarios = list(dict.fromkeys(r["scenario"] for r in results))
    others = [m for m in dict.fromkeys(r["method"] for r in results) if m != label]
    seeds = sorted({r.get("seed") for r in results})
    lines = [
        f"MAE against {label} (deg; mean over seed {','.join(map(str, seeds))}, "
        f"worst seed in brackets; tolerance {tolerance:.2f}):",
        "",
        "| scenario | "
        + f"{label} MAE | "
        + " | ".join(f"{m} MAE | {m} - {label}" for m in others)
        + " |",
        "|" + "---|" * (2 + 2 * len(others)),
    ]
    worst = dict.fromkeys(others, -math.inf)  # the largest increase of the mean MAE
    best = dict.fromkeys(others, math.inf)
    for sc in scenarios:
        ref = [by[(sc, label, s)] for s in seeds if (sc, label, s) in by]
        cells = [f"{np.mean(ref):.3f}"]
        for m in others:
            diffs = [by[(sc, m, s)] - by[(sc, label, s)] for s in seeds if (sc, m, s) in by]
            mae = [by[(sc, m, s)] for s in seeds if (sc, m, s) in by]
            mean_d = float(np.mean(diffs))
            worst_d = max(diffs, key=abs)
            worst[m] = max(worst[m], mean_d)
            best[m] = min(best[m], mean_d)
            cell = f"{mean_d:+.3f}" + (f" ({worst_d:+.3f})" if len(diffs) > 1 else "")
            cells += [f"{np.mean(mae):.3f}", cell]
        lines.append(f"| {sc} | " + " | ".join(cells) + " |")
    lines.append("")
    for m in others:
        verdict = "no scenario" if worst[m] <= tolerance else "SOME scenario"
        lines.append(
            f"{m}: MAE - {label} from {best[m]:+.3f} to {worst[m]:+.3f} deg: {verdict} worse "
            f"than {label} by more than {tolerance:.2f} deg"
        )
    return "\n".join(lines)


if __name__ == "__main__":
    raise SystemExit(main())
