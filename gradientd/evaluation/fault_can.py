"""The fault matrix through CAN frames: the faulted drive written as a candump log and
replayed by `gradientd replay`, the path the daemon's frames take (issue #25 item 4).

The fault acts on the drive's logical inputs (gradientd.can.encode.logical_series, the
simulator's own DBC decoded) with the same `apply_fault` as the Sample path; the inputs
are then encoded through the config's DBC and mapping with its counters and checksums
(`encode_drive`, `write_drive_log` with the config's protections), and the log replayed
by the command a user runs, in a subprocess. Without the accelerometer its message is
left out of the log (the config still maps it, as the Sample path keeps the mapping and
drops the samples). The replay's CSV is scored as the Sample path's rows are; a
`suspect` (or `suspect_signal`) and `grade_std_deg` column are read where replay writes
them.
"""

from __future__ import annotations

import csv
import dataclasses
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from gradientd.evaluation.fault_matrix import (
    ConfigSpec,
    DriveSpec,
    FaultRun,
    Rows,
    fault_seed,
    score,
    signal_bounds,
)
from gradientd.evaluation.fault_types import FAULT_TYPES, Channel, apply_fault, fault_window
from gradientd.samples import Signal

__all__ = ["read_replay_csv", "run_can", "write_faulted_log"]

REPLAY_TIMEOUT_S = 600.0


def _faulted_series(series: dict[Signal, Any], fault_name: str, drive_label: str,
                    onset_s: float, end_s: float, config: Any) -> dict[Signal, Any]:  # fmt: skip
    fault = FAULT_TYPES[fault_name]
    if fault.target is None or fault.target not in series:
        raise ValueError(f"{fault_name} cannot go through CAN frames on this drive")
    s = series[fault.target]
    ch = Channel(np.asarray(s.t_s), np.asarray(s.value, float), s.wheels)
    new = apply_fault(fault, ch, onset_s, end_s, seed=fault_seed(fault_name, drive_label),
                      n_gears=config.vehicle.forward_gears,
                      bounds=signal_bounds(config, fault.target))  # fmt: skip
    out = dict(series)
    out[fault.target] = dataclasses.replace(s, value=new.value, wheels=new.wheels)
    return out


def write_faulted_log(drive: Any, config: Any, series: dict[Signal, Any], path: Path,
                      accel: bool) -> int:  # fmt: skip
    """Encode `series` (the drive's logical inputs) through the config into a candump log."""
    from gradientd.can.encode import encode_drive, protections
    from gradientd.can.logs import write_drive_log

    encoded = encode_drive(drive, config.signals, series=series, db=config.can.db)
    if not accel:
        keep = {
            name: trace
            for name, trace in encoded.messages.items()
            if all(s.signal is not Signal.LONGITUDINAL_ACCEL
                   for s in config.signals.messages[name].sources)
        }  # fmt: skip
        encoded = dataclasses.replace(encoded, messages=keep)
    return write_drive_log(encoded, config.can.db, path, protections=protections(config))


def read_replay_csv(path: Path) -> Rows:
    """The estimates `gradientd replay --out` wrote."""
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))

    def col(*names: str, default: str = "") -> list[str]:
        for name in names:
            if rows and name in rows[0]:
                return [r[name] or default for r in rows]
        return [default] * len(rows)

    return Rows(
        np.array([float(r["t_s"]) for r in rows]),
        np.array([float(r["grade_deg"]) for r in rows]),
        np.array([r["valid"] == "1" for r in rows], bool),
        np.array([float(x) for x in col("grade_std_deg", "std_deg", default="nan")]),
        np.array([r["status"] for r in rows], dtype=object),
        np.array(col("suspect", "suspect_signal"), dtype=object),
    )


def _replay(log: Path, config_path: Path, out: Path) -> Rows:
    cmd = [sys.executable, "-m", "gradientd", "replay", str(log), "--config", str(config_path),
           "--out", str(out)]  # fmt: skip
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=REPLAY_TIMEOUT_S)
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)}: exit {done.returncode}: {done.stderr[-500:]}")
    return read_replay_csv(out)


def run_can(drive_spec: DriveSpec, spec: ConfigSpec, config: Any, config_path: Path,
            method: str, faults: Sequence[str], workdir: Path) -> list[FaultRun]:  # fmt: skip
    """The clean drive and each fault of `faults` through CAN frames and `gradientd
    replay` on `config_path` (whose own method must be `method`)."""
    from gradientd.can.encode import logical_series

    if config.estimator.method != method:
        raise ValueError(f"{config_path} runs {config.estimator.method}, not {method}")
    drive = drive_spec.build()
    series = logical_series(drive)
    workdir.mkdir(parents=True, exist_ok=True)
    tag = f"{drive_spec.label}-{spec.label}".replace(":", "_")

    def through_can(name: str, s: dict[Signal, Any]) -> Rows:
        log = workdir / f"{tag}-{name}.log"
        write_faulted_log(drive, config, s, log, spec.accel)
        rows = _replay(log, config_path, workdir / f"{tag}-{name}.csv")
        log.unlink()  # 4-5 MB each
        return rows

    clean = through_can("clean", series)
    tt, tg = drive.truth.t_s, drive.truth.grade_deg
    out = []
    for name in faults:
        fault = FAULT_TYPES[name]
        seen = fault.observability(spec.accel)
        if seen is None:
            continue
        onset, end = fault_window(fault, tt, drive.truth.speed_mps)
        rows = through_can(name, _faulted_series(series, name, drive_spec.label, onset, end,
                                                 config))  # fmt: skip
        out.append(score(rows, clean, tt, tg, fault, onset, end, seen.observable,
                         drive=drive_spec.label, config=spec.label, method=method,
                         path="can"))  # fmt: skip
    return out
