#!/usr/bin/env python3
"""How often a sound learned state is dropped (issue #25 item 2's false-alarm rate).

For each simulated car and config of the fault matrix (with and without the accelerometer)
and each method that learns (robust, fusion): the state learned over one whole clean drive
is restored, as the daemon restores it (gradientd.service.state with a real file), at the
start of every other clean drive of the same car (another scenario and seed), and the
check (gradientd.estimation.prior_check) runs its course. Prints one line per config and
method (restores, dropped, and the reasons) and a total; exit status 1 if any was dropped.

    .venv/bin/python scripts/prior-check-false-drops.py [--jobs 2] [--check-sigmas 3]
"""

from __future__ import annotations

import argparse
import logging
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

# (car, drives as (scenario, seed), configs as (label, path))
CARS = (
    ("xkr", (("a_road", 0), ("urban", 1), ("country", 2), ("hilly_urban", 3)),
     (("xkr-cal", "configs/sim-xkr-calibrated.yaml"), ("xkr-fus", "configs/sim-xkr-fusion.yaml"))),
    ("civic_cvt", (("country", 0), ("urban", 1), ("a_road", 2)),
     (("civic", "configs/sim-civic-cvt.yaml"),)),
    ("golf_dsg", (("hilly_urban", 0), ("a_road", 1), ("urban", 2)),
     (("golf", "configs/sim-golf-dsg.yaml"),)),
    ("bmw_330i", (("a_road", 0), ("country", 1), ("urban", 2)),
     (("bmw", "configs/sim-bmw330i.yaml"),)),
)  # fmt: skip
METHODS = ("robust", "fusion")


def _job(job: tuple) -> list[tuple[str, str, str, str]]:
    """(config label, method, pair, drop reason or '') for every ordered pair of drives."""
    from gradientd.config import load_config
    from gradientd.estimation import make_estimator
    from gradientd.evaluation.fault_matrix import settings_for
    from gradientd.samples import Signal
    from gradientd.service.state import StateStore
    from gradientd.settings import StateSettings
    from gradientd.sim import build_drive

    logging.getLogger("gradientd.service.state").setLevel(logging.ERROR)
    car, drives, label, path, accel, sigmas = job
    config = load_config(ROOT / path)
    streams = []
    for scenario, seed in drives:
        samples = config.signals.samples_from_drive(build_drive(scenario, seed, car=car))
        if not accel:
            samples = [s for s in samples if s.signal is not Signal.LONGITUDINAL_ACCEL]
        streams.append((f"{scenario}:{seed}", samples))
    out = []
    tag = label if accel else label + "-noacc"
    for method in METHODS:
        settings = settings_for(config, method)
        learned = []
        for _, samples in streams:
            est = make_estimator(config.vehicle, settings)
            for s in samples:
                est.push(s)
            learned.append(est)
        for i, (name_a, _) in enumerate(streams):
            for j, (name_b, samples) in enumerate(streams):
                if i == j:
                    continue
                with tempfile.TemporaryDirectory(prefix="gradientd-pc-") as d:
                    file = Path(d) / "state.json"
                    st = StateSettings(file=file, check_sigmas=sigmas)
                    now = time.time()
                    StateStore(st, config.vehicle, method).save(learned[i], now)
                    est = make_estimator(config.vehicle, settings)
                    store = StateStore(st, config.vehicle, method)
                    store.restore(est, now + 5.0)
                    check = getattr(est, "method", None)
                    for s in samples:
                        est.push(s)
                    why = ""
                    if store.dropped:
                        why = getattr(check, "reason", "dropped") or "dropped"
                out.append((tag, method, f"{name_a} -> {name_b}", why))
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--jobs", type=int, default=2, help="worker processes (default 2)")
    ap.add_argument("--check-sigmas", type=float, default=3.0,
                    help="state.check_sigmas to measure (default 3)")  # fmt: skip
    args = ap.parse_args()
    jobs = [
        (car, drives, label, path, accel, args.check_sigmas)
        for car, drives, configs in CARS
        for label, path in configs
        for accel in (True, False)
    ]
    with ProcessPoolExecutor(args.jobs) as pool:
        rows = [r for part in pool.map(_job, jobs) for r in part]
    total = dropped = 0
    by: dict[tuple[str, str], list[str]] = {}
    for tag, method, pair, why in rows:
        by.setdefault((tag, method), []).append(f"{pair}: {why}" if why else "")
    for (tag, method), whys in by.items():
        bad = [w for w in whys if w]
        total += len(whys)
        dropped += len(bad)
        print(f"{tag:16s} {method:7s} restores {len(whys):3d}  dropped {len(bad):3d}")
        for w in bad:
            print(f"    {w}")
    print(f"total: {dropped} of {total} sound states dropped (check_sigmas {args.check_sigmas:g})")
    return 1 if dropped else 0


if __name__ == "__main__":
    sys.exit(main())
