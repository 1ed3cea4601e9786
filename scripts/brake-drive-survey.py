#!/usr/bin/env python3
"""The brake_with_drive check's false alarms on clean drives, and its margin (issue #25).

    .venv/bin/python scripts/brake-drive-survey.py [--seeds 0,1] [--scenarios a,b]

Every simulated car's config (the XKR's three methods' configs, the Civic CVT, the Golf
DSG, the BMW 330i) over every scenario of gradientd.sim.scenarios (none of them injects
a sensor fault), through the batch front end (the streaming one's twin). Printed per
config: the rows at or above the speed gate, the IMPLAUSIBLE_INPUT rows whose reason is
brake_with_drive (every one a false alarm here), and the margins: the largest engine
torque, as a fraction of what the engine can give at its speed, on a row with the brake
above brake_drive_min_bar (the check counts rows above brake_drive_torque_rel), and the
longest such coincidence above brake_drive_torque_rel (it trips at brake_drive_min_s).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from gradientd.config import load_config  # noqa: E402
from gradientd.estimation import front_end_batch  # noqa: E402
from gradientd.estimation.plausibility import max_torque_nm_array  # noqa: E402
from gradientd.samples import Signal  # noqa: E402
from gradientd.sim import build_drive  # noqa: E402
from gradientd.sim.scenarios import SCENARIOS  # noqa: E402

CONFIGS = (
    ("configs/sim-xkr-calibrated.yaml", "xkr"),
    ("configs/sim-xkr-driveline.yaml", "xkr"),
    ("configs/sim-xkr-fusion.yaml", "xkr"),
    ("configs/sim-civic-cvt.yaml", "civic_cvt"),
    ("configs/sim-golf-dsg.yaml", "golf_dsg"),
    ("configs/sim-bmw330i.yaml", "bmw_330i"),
)


def held_at(t_rows: np.ndarray, samples, signal: Signal) -> np.ndarray:
    """The latest value of `signal` at each row's time (NaN before the first)."""
    pts = [(s.t_s, s.value) for s in samples if s.signal is signal]
    if not pts:
        return np.full(t_rows.size, np.nan)
    t, x = np.array(pts).T
    i = np.searchsorted(t, t_rows, side="right") - 1
    return np.where(i >= 0, x[np.maximum(i, 0)], np.nan)


def longest_s(t: np.ndarray, on: np.ndarray) -> float:
    """The longest stretch of consecutive rows with `on`, first row to last, in s."""
    best, start = 0.0, None
    for i in np.flatnonzero(on | np.r_[on[1:], False] | np.r_[False, on[:-1]]).tolist():
        if on[i]:
            start = t[i] if start is None else start
            best = max(best, float(t[i] - start))
        else:
            start = None
    return best


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", default="0,1")
    p.add_argument("--scenarios", default=",".join(SCENARIOS))
    args = p.parse_args(argv)
    seeds = [int(s) for s in args.seeds.split(",")]
    print("| config | drives | rows at speed | brake_with_drive rows | largest torque fraction "
          "with the brake on (where) | longest coincidence s |")  # fmt: skip
    print("|---|---|---|---|---|---|")
    total = 0
    for path, car in CONFIGS:
        cfg = load_config(ROOT / path)
        est = cfg.estimator
        pl = est.plausibility
        engine = cfg.vehicle.engine or pl.default_engine
        rows = tripped = drives = 0
        worst, where = 0.0, "-"
        overlap_s = 0.0
        for name in args.scenarios.split(","):
            for seed in seeds:
                samples = cfg.signals.samples_from_drive(build_drive(name, seed, car=car))
                fb = front_end_batch(samples, cfg.vehicle, est)
                drives += 1
                at_speed = fb.speed_mps >= est.speed_gate_mps
                rows += int(at_speed.sum())
                tripped += sum(1 for r in fb.reason if r == "brake_with_drive")
                rpm = held_at(fb.t_s, samples, Signal.ENGINE_SPEED)
                cap = max_torque_nm_array(engine, np.where(np.isfinite(rpm), rpm, 0.0))
                assert fb.brake_bar is not None and fb.torque_nm is not None
                on = at_speed & (fb.brake_bar > pl.brake_drive_min_bar)
                if on.any():
                    both = on & (fb.torque_nm > pl.brake_drive_torque_rel * cap)
                    overlap_s = max(overlap_s, longest_s(fb.t_s, both))
                    frac = fb.torque_nm[on] / cap[on]
                    k = int(np.argmax(frac))
                    if frac[k] > worst:
                        worst, where = float(frac[k]), f"{name} seed {seed} t={fb.t_s[on][k]:.1f}"
        total += tripped
        print(f"| {path} | {drives} | {rows} | {tripped} | {worst:.3f} ({where}) "
              f"| {overlap_s:.2f} |", flush=True)  # fmt: skip
    print(f"brake_with_drive false alarms: {total} rows")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
