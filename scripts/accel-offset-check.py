#!/usr/bin/env python3
"""How well the accelerometer's offset is calibrated on simulated level-road drives.

    .venv/bin/python scripts/accel-offset-check.py [--seeds 0-2] [--config FILE]

Per seed: the XKR's three level-road calibration drives (cal_coastdown, cal_braking,
cal_level_mixed) are simulated, and `calibration.fusion.calibrate_accelerometer` (what
`gradientd calibrate` runs) fits the offset on the level drive alone and on all three.
Printed against two truths: the SensorSpec's offset, g sin(mount) (1 + scale error) +
bias, which is the car's (every drive's turn-on bias is drawn around it, one-sigma
accel_bias_drift_mps2), and each drive's own mean true offset, from the same drive
simulated again with the mounting, bias and drift zeroed (every random draw the same:
the difference is the offset alone). The truth is never given to the calibration.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from gradientd.calibration.fusion import calibrate_accelerometer  # noqa: E402
from gradientd.config import load_config  # noqa: E402
from gradientd.model.params import GRAVITY_MPS2  # noqa: E402
from gradientd.sim import build_drive  # noqa: E402
from gradientd.sim.scenarios import SCENARIOS  # noqa: E402

LEVEL = ("cal_coastdown", "cal_braking", "cal_level_mixed")


def seeds_arg(text: str) -> list[int]:
    if "-" in text:
        a, b = text.split("-")
        return list(range(int(a), int(b) + 1))
    return [int(x) for x in text.split(",")]


def own_offset(scenario: str, seed: int, drive) -> float:
    spec = SCENARIOS[scenario].sensors
    zero = dataclasses.replace(spec, accel_mount_deg=0.0, accel_bias_mps2=0.0,
                               accel_bias_drift_mps2=0.0)  # fmt: skip
    ideal = build_drive(scenario, seed, sensors=zero).messages["ESC_DATA"].signals
    real = drive.messages["ESC_DATA"].signals
    ok = real["LongAccelValid"] > 0
    return float(np.mean((real["LongitudinalAccel"] - ideal["LongitudinalAccel"])[ok]))


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=seeds_arg, default=seeds_arg("0-2"))
    p.add_argument("--config", default=str(ROOT / "configs" / "sim-xkr-fusion.yaml"))
    args = p.parse_args()
    cfg = load_config(args.config)
    spec = SCENARIOS["cal_level_mixed"].sensors
    car = (
        GRAVITY_MPS2 * math.sin(math.radians(spec.accel_mount_deg)) * (1.0 + spec.accel_gain_error)
        + spec.accel_bias_mps2
    )
    print(f"SensorSpec offset {car:.5f} m/s^2 (turn-on bias one-sigma "
          f"{spec.accel_bias_drift_mps2:g}); errors in m/s^2 (x 5.84 = deg)")  # fmt: skip
    print("seed | drives' own offsets | level alone: fit, -spec, -own | all three: fit, "
          "-spec, -own(mean)")  # fmt: skip
    rows = []
    for seed in args.seeds:
        drives = {sc: build_drive(sc, seed) for sc in LEVEL}
        own = {sc: own_offset(sc, seed, d) for sc, d in drives.items()}
        samples = {sc: cfg.signals.samples_from_drive(d) for sc, d in drives.items()}
        one = calibrate_accelerometer([samples["cal_level_mixed"]], cfg.vehicle, cfg.estimator)
        three = calibrate_accelerometer([samples[sc] for sc in LEVEL], cfg.vehicle, cfg.estimator)
        o1, o3 = one.accel_offset_mps2, three.accel_offset_mps2
        mean_own = float(np.mean(list(own.values())))
        rows.append((o1 - car, o3 - car))
        print(f"{seed} | " + " ".join(f"{own[sc]:.5f}" for sc in LEVEL)
              + f" | {o1:.5f} {o1 - car:+.5f} {o1 - own['cal_level_mixed']:+.5f}"
              + f" | {o3:.5f} {o3 - car:+.5f} {o3 - mean_own:+.5f}", flush=True)  # fmt: skip
    e1, e3 = np.array(rows).T
    print(
        f"RMS error against the SensorSpec: level alone {math.sqrt(np.mean(e1**2)):.5f}, "
        f"all three {math.sqrt(np.mean(e3**2)):.5f} m/s^2 over {len(rows)} seeds"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
