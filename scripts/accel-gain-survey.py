#!/usr/bin/env python3
"""The accelerometer gain check's margin and false alarms on clean drives (issue #25).

    .venv/bin/python scripts/accel-gain-survey.py [--seeds 0,1] [--scenarios a,b]

Every simulated car as the fusion method (configs/sim-xkr-fusion.yaml; the BMW, Civic and
Golf configs with `method: fusion`) over every scenario of gradientd.sim.scenarios (none
injects a sensor fault), through the streaming estimator. Printed per car: the gain
check's evaluations (moving rows with dv/dt's fast part excited), the lowest and highest
gain and the lowest correlation seen with their 0.1 and 99.9 percentiles, and the
failures (every one a false alarm here) with where they were; the thresholds are
estimator.fusion's gain_min, gain_max and gain_min_correlation.
"""

from __future__ import annotations

import argparse
import re
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from gradientd.config import load_config  # noqa: E402
from gradientd.estimation import make_estimator  # noqa: E402
from gradientd.estimation.fusion_checks import AccelGainCheck  # noqa: E402
from gradientd.sim import build_drive  # noqa: E402
from gradientd.sim.scenarios import SCENARIOS  # noqa: E402

CARS = (
    ("sim-xkr-fusion", "xkr"),
    ("sim-bmw330i", "bmw_330i"),
    ("sim-civic-cvt", "civic_cvt"),
    ("sim-golf-dsg", "golf_dsg"),
)


def _fusion_config(tmp: Path, name: str) -> Path:
    text = (ROOT / "configs" / f"{name}.yaml").read_text()
    path = tmp / f"{name}.yaml"
    path.write_text(re.sub(r"(?m)^(\s*method:)\s*\w+", r"\1 fusion", text, count=1))
    return path


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", default="0,1")
    p.add_argument("--scenarios", default=",".join(SCENARIOS))
    args = p.parse_args(argv)
    seeds = [int(s) for s in args.seeds.split(",")]
    seen: list[tuple[float, float]] = []
    original = AccelGainCheck.step

    def recording(self: AccelGainCheck, t: float, dvdt: float, accel: float) -> None:
        before = self.gain, self.corr
        original(self, t, dvdt, accel)
        if (self.gain, self.corr) != before:
            seen.append((self.gain, self.corr))

    AccelGainCheck.step = recording  # type: ignore[method-assign]
    print("| car | drives | evaluations | gain min / p0.1 / p99.9 / max | correlation min / "
          "p0.1 | failures (drive, seed, t s) | thresholds: gain, correlation |")  # fmt: skip
    print("|---|---|---|---|---|---|---|")
    total = 0
    with tempfile.TemporaryDirectory() as tmp:
        for name, car in CARS:
            cfg = load_config(_fusion_config(Path(tmp), name))
            opt = cfg.estimator.options
            seen.clear()
            fails: list[str] = []
            drives = 0
            for scenario in args.scenarios.split(","):
                for seed in seeds:
                    samples = cfg.signals.samples_from_drive(build_drive(scenario, seed, car=car))
                    est = make_estimator(cfg.vehicle, cfg.estimator)
                    method = est.method  # type: ignore[attr-defined]
                    for s in samples:
                        est.push(s)
                    drives += 1
                    check = method.accel_gain_check
                    if check.count:
                        fails.append(f"{scenario} {seed} {check.t_fail:.1f} (x{check.count})")
            total += len(fails)
            g = np.array([x[0] for x in seen]) if seen else np.array([np.nan])
            c = np.array([x[1] for x in seen]) if seen else np.array([np.nan])
            print(f"| {car} | {drives} | {len(seen)} | {g.min():.3f} / "
                  f"{np.percentile(g, 0.1):.3f} / {np.percentile(g, 99.9):.3f} / {g.max():.3f} | "
                  f"{c.min():.3f} / {np.percentile(c, 0.1):.3f} | {'; '.join(fails) or '0'} | "
                  f"[{opt.gain_min}, {opt.gain_max}], {opt.gain_min_correlation} |")  # fmt: skip
    return 1 if total else 0


if __name__ == "__main__":
    sys.exit(main())
