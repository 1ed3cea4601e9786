#!/usr/bin/env python3
"""Inject faults into simulated drives: issue #15's single-signal faults, or the fault matrix.

    .venv/bin/python scripts/inject-faults.py [--jobs 2] [--scenarios a,b] [--method robust]
        [--config configs/sim-xkr-calibrated.yaml] [--json out.json]
    .venv/bin/python scripts/inject-faults.py --matrix [--jobs 2] [--json out.json]
        [--drives a_road,...] [--configs xkr-fus,...] [--methods fusion,...]
        [--faults accel_stuck_20,...] [--no-can] [--detail]

--matrix (issue #25 item 4): every fault type of gradientd.evaluation.fault_types x the
drives and configs of gradientd.evaluation.fault_matrix.UNITS x every method, on the
Sample stream, and CAN_SUBSET through CAN frames and `gradientd replay`; learned-state
faults go through the daemon's own state file checks (gradientd.service.state). Prints
the tables of gradientd.evaluation.fault_report and a summary line per method; exit
status 1 if an observable fault escaped (wrong-VALID rows after the detection window).

Without --matrix:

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


def restore_via_store(est, values, config, method: str) -> bool:
    """A learned state handed over as the daemon takes it: a state file written with this
    car's fingerprint 5 s before the restart, loaded and checked by StateStore."""
    import tempfile

    from gradientd.service.state import LearnedState, StateStore, car_fingerprint
    from gradientd.settings import StateSettings

    now = 1.9e9  # a fixed wall clock: the run is the same every time
    with tempfile.TemporaryDirectory(prefix="gradientd-fm-") as d:
        path = Path(d) / "learned-state.json"
        state = LearnedState(car_fingerprint(config.vehicle, method), method, now - 5.0,
                             {k: float(v) for k, v in values.items()})  # fmt: skip
        path.write_text(state.to_json())
        return StateStore(StateSettings(file=path), config.vehicle, method).restore(est, now)


def _load(spec, workdir: Path):
    """The config of a ConfigSpec (its text variant written to workdir) and its path."""
    from gradientd.evaluation.fault_matrix import VARIANTS

    path = ROOT / spec.path
    if spec.variant:
        text = VARIANTS[spec.variant](path.read_text())
        path = workdir / f"{spec.label}.yaml"
        path.write_text(text)
    return load_config(path), path


def _matrix_job(job: tuple) -> list[dict]:
    import logging
    import tempfile

    from gradientd.evaluation.fault_can import run_can
    from gradientd.evaluation.fault_matrix import run_unit

    logging.getLogger("gradientd.service.state").setLevel(logging.ERROR)
    kind, drive, spec, methods, faults = job
    with tempfile.TemporaryDirectory(prefix="gradientd-fm-") as d:
        config, path = _load(spec, Path(d))
        if kind == "can":
            runs = run_can(drive, spec, config, path, methods[0], faults, Path(d))
        else:
            runs = run_unit(drive, spec, config, methods, faults, restore=restore_via_store)
    return [dataclasses.asdict(r) for r in runs]


def faults_json() -> dict:
    """The fault types as declared (gradientd.evaluation.fault_types)."""
    from gradientd.evaluation.fault_types import FAULT_TYPES

    def seen(s):
        return None if s is None else {"observable": s.observable, "reason": s.reason}

    return {
        name: {"input": f.target.value if f.target else "learned_state", "kind": f.kind,
               "what": f.what, "params": dict(f.params), "onset_frac": f.onset_frac,
               "duration_s": None if f.duration_s == float("inf") else f.duration_s,
               "with_accel": seen(f.with_accel), "without_accel": seen(f.without_accel)}
        for name, f in FAULT_TYPES.items()
    }  # fmt: skip


def matrix(args: argparse.Namespace) -> int:
    import resource
    import time

    from gradientd.evaluation import fault_report as rep
    from gradientd.evaluation.fault_matrix import CAN_SUBSET, METHODS, UNITS, FaultRun
    from gradientd.evaluation.fault_types import FAULT_TYPES

    def pick(value: str | None, known) -> set[str] | None:
        if value is None:
            return None
        chosen = set(value.split(","))
        unknown = chosen - set(known)
        if unknown:
            # 64 (EX_USAGE), not 1: exit 1 means an observable fault escaped
            print(f"inject-faults: error: unknown {', '.join(sorted(unknown))} "
                  f"(known: {', '.join(known)})", file=sys.stderr)  # fmt: skip
            raise SystemExit(64)
        return chosen

    drives = pick(args.drives, list(dict.fromkeys(d.label for d, _ in UNITS)))
    configs = pick(args.configs, list(dict.fromkeys(c.label for _, c in UNITS)))
    methods = pick(args.methods, METHODS)
    faults = pick(args.faults, list(FAULT_TYPES))
    ms = tuple(m for m in METHODS if methods is None or m in methods)
    fs = tuple(f for f in FAULT_TYPES if faults is None or f in faults)
    jobs = [
        ("samples", d, c, ms, fs)
        for d, c in UNITS
        if (drives is None or d.label in drives) and (configs is None or c.label in configs)
    ]
    if not args.no_can:
        jobs += [("can", d, c, (m,), tuple(f for f in fl if f in fs)) for d, c, m, fl in CAN_SUBSET
                 if (drives is None or d.label in drives)
                 and (configs is None or c.label in configs) and m in ms]  # fmt: skip
    # the longest first (the accelerometer's configs run fusion on the accelerometer)
    jobs.sort(key=lambda j: (j[0] != "can", j[2].accel, "fusion" in j[3]), reverse=True)
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=max(1, args.jobs)) as pool:
        parts = list(pool.map(_matrix_job, jobs))
    wall = time.perf_counter() - t0
    # the workers' and their replay subprocesses' CPU (reaped when the pool closed)
    cpu = sum(
        getattr(resource.getrusage(resource.RUSAGE_CHILDREN), k) for k in ("ru_utime", "ru_stime")
    )
    runs = [FaultRun(**r) for part in parts for r in part]
    sample_runs = [r for r in runs if r.path == "samples"]
    can_runs = [r for r in runs if r.path == "can"]
    print(f"# Fault matrix: {len(runs)} runs ({len(can_runs)} through CAN frames), "
          f"{len({r.fault for r in runs})} fault types, {len(jobs)} jobs on {args.jobs} "
          f"processes in {wall:.0f} s ({cpu:.0f} s of CPU)")  # fmt: skip
    print()
    print(rep.LEGEND)
    print()
    print("## The fault types\n")
    print(rep.declarations())
    print("\n## Per fault type (over drives and configs)\n")
    print(rep.per_fault(sample_runs))
    print("\n## Fault x config\n")
    print(rep.grid(sample_runs))
    if args.detail:
        print("\n## Per fault, config and method\n")
        print(rep.detail(sample_runs))
    if can_runs:
        print("\n## Through CAN frames and `gradientd replay` (the Sample path in brackets)\n")
        print(rep.can_table(can_runs, sample_runs))
    print("\n## Summary\n")
    for line in rep.summary(sample_runs):
        print("- " + line)
    for line in rep.summary(can_runs):
        print("- CAN path, " + line)
    if args.json:
        args.json.write_text(
            json.dumps(
                {
                    "wall_s": wall,
                    "cpu_s": cpu,
                    "faults": faults_json(),
                    "runs": [dataclasses.asdict(r) for r in runs],
                },
                indent=1,
            )
        )
    return 1 if any(r.escaped for r in runs) else 0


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
    p.add_argument("--matrix", action="store_true", help="the fault matrix (issue #25)")
    p.add_argument("--drives", help="--matrix: only these drives (comma-separated labels)")
    p.add_argument("--configs", help="--matrix: only these configs (labels)")
    p.add_argument("--methods", help="--matrix: only these methods")
    p.add_argument("--faults", help="--matrix: only these fault types")
    p.add_argument("--no-can", action="store_true", help="--matrix: no CAN-path runs")
    p.add_argument(
        "--detail",
        action="store_true",
        help="--matrix: also the table per fault, config and method",
    )
    args = p.parse_args(argv)
    if args.matrix:
        return matrix(args)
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
