#!/usr/bin/env python3
"""False findings of `check-config --log` (gradientd.commissioning) on drives where the
mapping is right: the four shipped real-car configs, each on simulated drives of its car
(scenarios x seeds), encoded through the car's DBC; every fault found is printed.

  .venv/bin/python scripts/commissioning-clean.py [--seeds 5 6] [--duration 180]

The last line counts the drives and the faults by check (0 faults is the goal;
tests/commissioning/test_clean.py keeps a short version of it).
"""

from __future__ import annotations

import argparse
import collections
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from gradientd.can.encode import write_config_log  # noqa: E402
from gradientd.can.logs import read_frames  # noqa: E402
from gradientd.commissioning import check_recording, from_frames  # noqa: E402
from gradientd.config import load_config  # noqa: E402
from gradientd.sim import build_drive  # noqa: E402
from tests.realcars.helpers import CONFIGS  # noqa: E402
from tests.realcars.test_realcars import CARS  # noqa: E402

SCENARIOS = ("urban", "a_road", "hilly_urban", "heavy_300kg", "headwind_10mps",
             "stop_go_slopes", "a_road_dropouts", "cal_braking")  # fmt: skip


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[5, 6])
    parser.add_argument("--duration", type=float, default=180.0)
    args = parser.parse_args()
    faults: collections.Counter[str] = collections.Counter()
    drives = 0
    with tempfile.TemporaryDirectory() as folder:
        log = Path(folder) / "bus.log"
        for name, car in CARS.items():
            path = CONFIGS / car.config
            config, text = load_config(path), path.read_text()
            for scenario in SCENARIOS:
                for seed in args.seeds:
                    drive = build_drive(scenario, seed, args.duration, car=car.sim_car)
                    write_config_log(drive, config, log)
                    rec = from_frames(read_frames(log), config.can.db)
                    findings, _ = check_recording(config, text, rec)
                    drives += 1
                    for f in findings.faults:
                        faults[f.check] += 1
                        print(f"{name} {scenario} seed {seed}: {f.line()}")
                    for n in findings.notes:
                        if n.check == "internal":
                            faults["internal"] += 1
                            print(f"{name} {scenario} seed {seed}: {n.line()}")
    print(f"{drives} drives, {sum(faults.values())} false findings {dict(faults)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
