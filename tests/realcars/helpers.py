"""Shared steps of the real-car tests: a simulated drive through a real car's config and
through gradientd's own DBC with the same vehicle, both replayed by `gradientd replay`'s
library function, and scored against the simulator's truth."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from gradientd.can.encode import SOURCE_MAPPING, write_config_log
from gradientd.can.logs import write_drive_log
from gradientd.config import Config, load_config, parse_config
from gradientd.replay import ReplaySummary, replay

ROOT = Path(__file__).resolve().parents[2]
CONFIGS = ROOT / "configs"


def own_dbc_config(config_path: Path) -> Config:
    """The same car (vehicle, estimator) on gradientd's own DBC: the comparison's baseline."""
    data = yaml.safe_load(config_path.read_text())
    own = yaml.safe_load(SOURCE_MAPPING)
    mapped = set(data["signals"])
    # the inputs the real car maps (alias: input_shaft_speed is turbine_speed)
    keep = {"turbine_speed" if k == "input_shaft_speed" else k for k in mapped}
    data["can"] = own["can"]
    data["signals"] = {k: v for k, v in own["signals"].items() if k in keep}
    return parse_config(yaml.safe_dump(data, sort_keys=False), config_path)


def replay_scored(log: Path, config: Config, truth: Any) -> tuple[ReplaySummary, float, int]:
    """Replay in strict integrity; (summary, MAE of valid estimates vs `truth` in deg, n)."""
    rows: list[tuple[float, float]] = []

    def on_estimate(est: Any, incl: float, gear: float, ref: float) -> None:
        if est.valid:
            rows.append((est.t_s, est.grade_deg))

    summary = replay([log], config, on_estimate=on_estimate, integrity="strict")
    return summary, *_mae(rows, truth)


def _mae(rows: list[tuple[float, float]], truth: Any) -> tuple[float, int]:
    if not rows:
        return math.nan, 0
    t = np.array([r[0] for r in rows])
    g = np.array([r[1] for r in rows])
    true = np.interp(t, truth.t_s, truth.grade_deg)
    return float(np.mean(np.abs(g - true))), len(rows)


def write_both(
    drive: Any, config: Config, own: Config, tmp: Path, packer: str = "gradientd", **kw: Any
) -> tuple[Path, Path]:
    """The drive as the real car's log and as a log on gradientd's own DBC. `packer`: who
    packs the real car's frames, gradientd.can.encode or "opendbc"'s CANPacker."""
    real_log, own_log = tmp / "real.log", tmp / "own.log"
    if packer == "opendbc":
        from .opendbc_pack import write_opendbc_log

        write_opendbc_log(drive, config, real_log, **kw)
    else:
        write_config_log(drive, config, real_log, **kw)
    write_drive_log(drive, own.can.db, own_log)
    return real_log, own_log


__all__ = ["CONFIGS", "load_config", "own_dbc_config", "replay_scored", "write_both"]
