"""The accelerometer's calibration for method fusion on its own: prints `estimator.fusion:`.

    python -m gradientd.commands.calibrate_fusion --config CAR.yaml --level LOG \
        [--drive LOG ...]

Not a `gradientd` subcommand: `gradientd calibrate` runs the same calibration
(gradientd.calibration.fusion.calibrate_accelerometer) as one step of the whole car's;
this entry calibrates the accelerometer alone (scripts/sim-calibrate-fusion.sh). Exit
status: 0 done, 66 a drive cannot be read, 78 config error or no longitudinal_accel mapped.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from gradientd.calibration.drives import load_drive
from gradientd.calibration.fusion import calibrate_accelerometer
from gradientd.commands._checks import config_path
from gradientd.commands.exits import EX_CONFIG, EX_NOINPUT
from gradientd.config import ConfigError, load_config
from gradientd.samples import Signal


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m gradientd.commands.calibrate_fusion",
        description="Calibrate the ESC accelerometer's offset, the body's pitch gain, the "
        "sensor's delay and the tyres' slip for method fusion from calibration drives "
        "(still air, the weighed car); prints the estimator.fusion: block.",
    )
    p.add_argument("--config", required=True, help="the car's config (its DBC and signal map)")
    p.add_argument(
        "--level",
        nargs="+",
        default=[],
        metavar="LOG",
        help="drives on a road known to be level (the offset from these)",
    )
    p.add_argument(
        "--drive",
        nargs="*",
        default=[],
        metavar="LOG",
        help="other calibration drives: still air, the calibrated resistance",
    )
    args = p.parse_args(argv)
    try:
        config = load_config(config_path(args.config))
    except ConfigError as exc:
        print(f"gradientd: {exc}", file=sys.stderr)
        return EX_CONFIG
    if Signal.LONGITUDINAL_ACCEL not in config.signals.mapped:
        print(f"gradientd: {args.config}: signals.longitudinal_accel is not mapped",
              file=sys.stderr)  # fmt: skip
        return EX_CONFIG
    drives: list[Any] = []
    level: list[bool] = []
    for path, is_level in [(x, False) for x in args.drive] + [(x, True) for x in args.level]:
        try:
            drives.append(load_drive(path, config))
        except (OSError, ValueError) as exc:
            print(f"gradientd: {path}: {exc}", file=sys.stderr)
            return EX_NOINPUT
        level.append(is_level)
    cal = calibrate_accelerometer(drives, config.vehicle, config.estimator, level)
    print(cal.yaml())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
