#!/usr/bin/env python3
"""Issue #27's "must show": after every kickdown, no VALID estimate more than 1 deg off.

    .venv/bin/python scripts/kickdown-check.py [--seeds 0-4] [--scenarios kickdown,a_road]
        [--after 10]

A kickdown is found in the simulator's truth (never given to the estimator): the pedal at
or above the shift schedule's kickdown threshold (0.9) and a downshift while it is. Its
stretch runs from the pedal's crossing to --after seconds after the pedal is lifted (the
converter still slipping, the lock-up closing, the tyres and body settling). Per method
(the paper's on configs/sim-xkr-calibrated.yaml, robust on configs/sim-xkr-driveline.yaml,
fusion on configs/sim-xkr-fusion.yaml, each streaming, the daemon's code) printed: the
kickdowns, the VALID estimates in their stretches, how many are more than 1 deg off
and the largest error.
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
from gradientd.sim import build_drive  # noqa: E402

_spec = importlib.util.spec_from_file_location("compare", ROOT / "scripts" / "compare-methods.py")
compare = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(compare)  # type: ignore[union-attr]

RUNS = (
    ("mangan2007", "configs/sim-xkr-calibrated.yaml"),
    ("robust", "configs/sim-xkr-driveline.yaml"),
    ("fusion", "configs/sim-xkr-fusion.yaml"),
)
KICKDOWN_PEDAL = 0.9


def seeds_arg(text: str) -> list[int]:
    if "-" in text:
        a, b = text.split("-")
        return list(range(int(a), int(b) + 1))
    return [int(x) for x in text.split(",")]


def kickdowns(truth, after_s: float) -> list[tuple[float, float]]:
    """(start, end) of each kickdown's stretch, from the truth's pedal and gear."""
    t = truth.t_s
    pedal = truth.extra["pedal"]
    gear = truth.extra["gear_code"]
    full = pedal >= KICKDOWN_PEDAL
    edges = np.flatnonzero(np.diff(np.concatenate(([0], full.astype(np.int8), [0]))))
    out = []
    for a, b in zip(edges[::2], edges[1::2], strict=True):
        fwd = gear[max(a - 1, 0) : b]
        fwd = fwd[fwd > 0]
        if fwd.size and np.any(np.diff(fwd) < 0):  # a downshift at full throttle
            out.append((float(t[a]), float(t[b - 1]) + after_s))
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=seeds_arg, default=seeds_arg("0-4"))
    p.add_argument("--scenarios", default="kickdown")
    p.add_argument("--after", type=float, default=10.0, help="s after the pedal is lifted")
    args = p.parse_args(argv)
    configs = {}
    for method, path in RUNS:
        cfg = load_config(ROOT / path)
        if cfg.estimator.method != method:
            est = dataclasses.replace(cfg.estimator, method=method, options=None)
            cfg = dataclasses.replace(cfg, estimator=est)
        configs[method] = cfg
    totals = {m: [0, 0, 0, 0.0] for m, _ in RUNS}  # kickdowns, valid, > 1 deg, max error
    print("| scenario | seed | method | kickdowns | VALID in their stretches | > 1 deg "
          "| max error deg |")  # fmt: skip
    print("|---|---|---|---|---|---|---|")
    for name in args.scenarios.split(","):
        for seed in args.seeds:
            drive = build_drive(name, seed)
            spans = kickdowns(drive.truth, args.after)
            for method, cfg in configs.items():
                r = compare.run_method(cfg.signals.samples_from_drive(drive), cfg.vehicle,
                                       cfg.estimator)  # fmt: skip
                t = r["t_s"]
                err = r["grade_deg"] - np.interp(t, drive.truth.t_s, drive.truth.grade_deg)
                inside = np.zeros(t.size, dtype=bool)
                for a, b in spans:
                    inside |= (t >= a) & (t <= b)
                sel = inside & r["valid"]
                bad = int(np.sum(np.abs(err[sel]) > 1.0))
                worst = float(np.max(np.abs(err[sel]))) if sel.any() else 0.0
                tot = totals[method]
                tot[0] += len(spans)
                tot[1] += int(sel.sum())
                tot[2] += bad
                tot[3] = max(tot[3], worst)
                print(f"| {name} | {seed} | {method} | {len(spans)} | {int(sel.sum())} | {bad} "
                      f"| {worst:.2f} |", flush=True)  # fmt: skip
    for method, (n, valid, bad, worst) in totals.items():
        verdict = "PASS" if bad == 0 else "FAIL"
        print(f"{method}: {n} kickdowns, {valid} VALID estimates after them, {bad} > 1 deg, "
              f"max {worst:.2f} deg: {verdict}")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
