#!/usr/bin/env python3
"""The shipped real-car configs on simulated drives: mean |error| of the valid estimates
against the simulator's truth, the drive encoded through the car's opendbc DBC (its
counters and checksums, replayed strictly; the cars of issue #26 packed by opendbc's own
CANPacker) and through gradientd's own DBC with the same vehicle values: the numbers in
the table of docs/real-cars.md.

  .venv/bin/python scripts/realcars-mae.py [--seeds 1 2 3] [--duration 90] [--scenario country]
      [--cars honda-civic-2016-cvt ...]

The cars and the comparison are tests/realcars' (tests/realcars/test_realcars.py asserts
the real-DBC figure within 0.05 deg of the own-DBC one for seed 1).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from gradientd.sim import build_drive  # noqa: E402
from tests.realcars.helpers import (  # noqa: E402
    CONFIGS,
    load_config,
    own_dbc_config,
    replay_scored,
    write_both,
)
from tests.realcars.test_realcars import CARS  # noqa: E402


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    parser.add_argument("--duration", type=float, default=90.0)
    parser.add_argument("--scenario", default="country")
    parser.add_argument("--cars", nargs="+", metavar="CONFIG", help="only these (default: all)")
    args = parser.parse_args()
    print("| config | seed | MAE own DBC (deg) | MAE real DBC, strict (deg) | difference | "
          "frames rejected |")  # fmt: skip
    print("|---|---|---|---|---|---|")
    for key, car in CARS.items():
        if args.cars and key not in args.cars:
            continue
        path = CONFIGS / car.config
        config, own = load_config(path), own_dbc_config(path)
        for seed in args.seeds:
            drive = build_drive(args.scenario, seed, args.duration, car=car.sim_car)
            with tempfile.TemporaryDirectory() as tmp:
                real_log, own_log = write_both(drive, config, own, Path(tmp), packer=car.packer)
                _, own_mae, _ = replay_scored(own_log, own, drive.truth)
                summary, mae, _ = replay_scored(real_log, config, drive.truth)
            print(f"| {key} | {seed} | {own_mae:.3f} | {mae:.3f} | {mae - own_mae:+.3f} | "
                  f"{summary.frames_rejected} |", flush=True)  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
