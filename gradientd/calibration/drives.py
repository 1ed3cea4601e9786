"""Recorded drives as the calibration reads them: a sample CSV or a CAN log, and references.

`load_drive` reads one drive: a sample CSV (columns t_s,signal,value) or a CAN log
(candump/ASC/BLF/TRC) decoded through the config's DBC and signal map, as `gradientd
replay` decodes it; `read_reference` a reference gradient (t_s, grade_deg). Used by
`gradientd calibrate` and the accelerometer's calibration (gradientd.calibration.fusion).
"""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any

import numpy as np

from gradientd.samples import Sample, Signal

__all__ = ["load_drive", "read_reference"]


def _read_sample_csv(path: Path) -> list[Sample]:
    """A sample CSV (t_s,signal,value), sorted by time; bad rows skipped like bad frames."""
    out = []
    with path.open(newline="") as fh:
        reader = csv.DictReader(fh)
        if not reader.fieldnames or not {"t_s", "signal", "value"} <= set(reader.fieldnames):
            raise ValueError(f"{path}: expected CSV columns t_s,signal,value")
        for row in reader:
            try:
                out.append(Sample(float(row["t_s"]), Signal(row["signal"]), float(row["value"])))
            except ValueError:
                continue  # an unknown signal name or a bad number: skipped like a bad frame
    out.sort(key=lambda s: s.t_s)
    return out


def load_drive(path: str | Path, config: Any) -> list[Sample]:
    """Samples of one recorded drive: a sample CSV, or a CAN log through the config."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such file")
    if path.suffix.lower() == ".csv":
        return _read_sample_csv(path)
    from gradientd.replay import load_samples

    return load_samples([path], config)


def read_reference(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """A reference gradient: a CSV with columns t_s and grade_deg (e.g. a surveyed road)."""
    with path.open(newline="") as fh:
        reader = csv.DictReader(fh)
        if not reader.fieldnames or not {"t_s", "grade_deg"} <= set(reader.fieldnames):
            raise ValueError(f"{path}: expected CSV columns t_s and grade_deg")
        rows = [(float(r["t_s"]), float(r["grade_deg"])) for r in reader]
    arr = np.array(rows, float).reshape(-1, 2)
    return arr[:, 0], arr[:, 1]
