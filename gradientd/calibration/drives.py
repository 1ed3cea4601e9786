"""Recorded drives as the calibration reads them: a sample CSV or a CAN log, and references.

`RecordedDrive` is one drive as `calibrate_car` takes it. `load_drive` reads one: a
sample CSV (columns t_s,signal,value) or a CAN log (candump/ASC/BLF/TRC) decoded through
the config's DBC and signal map, as `gradientd replay` decodes it; `read_reference` a
reference gradient (t_s, grade_deg); `drive_gnss` a drive's GNSS fixes: from the bus, or
from a track (given, or beside the log by name: gradientd.calibration.tracks) put on the
log's clock. Used by `gradientd calibrate` and the accelerometer's calibration
(gradientd.calibration.fusion).
"""

from __future__ import annotations

import csv
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gradientd.calibration.gnss import GnssFixes, fixes_from_samples
from gradientd.calibration.tracks import align_track, read_track, sidecar_track
from gradientd.samples import Sample, Signal

__all__ = ["KINDS", "MIN_FIXES", "RecordedDrive", "drive_gnss", "load_drive", "read_reference"]

# what a recorded drive is for (the `gradientd calibrate` flag it was given with)
KINDS = ("coastdown", "braking", "level", "drive", "usage", "gnss")

MIN_FIXES = 10  # fewer GNSS fixes on the bus than this: look for a track


@dataclass(frozen=True)
class RecordedDrive:
    """One recorded drive: its samples, what it is for, and its reference gradient if any.

    kind: coastdown / braking (level-road tests), level (a drive on a level road),
    drive (a drive with a reference gradient: `reference`, else the inclinometer
    benchmark), usage (ordinary driving, no reference: the operating range to cover),
    gnss (ordinary driving with `gnss`, its fixes on the log's clock: the reference).
    """

    name: str
    kind: str
    samples: Sequence[Sample]
    reference: tuple[np.ndarray, np.ndarray] | None = None  # (t_s, grade_deg) surveyed
    gnss: GnssFixes | None = None
    gnss_source: str = "the bus"  # where the fixes came from (the report says)

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"unknown kind of drive {self.kind!r}; one of {', '.join(KINDS)}")
        if self.kind == "gnss" and self.gnss is None:
            raise ValueError(f"{self.name}: a GNSS drive without GNSS fixes")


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


def drive_gnss(
    path: Path, samples: Sequence[Sample], track: Path | None = None
) -> tuple[GnssFixes, str]:
    """(fixes on the log's clock, where they came from) of one drive: the given track;
    else the bus's GNSS (the config's latitude, longitude, altitude [, gnss_fix]); else a
    track beside the log by name (LOG's stem + .gpx, .nmea or .track.csv). ValueError
    when there is none or a track does not fit the drive."""
    if track is None:
        bus = fixes_from_samples(samples)
        if bus is not None and len(bus.good()) >= MIN_FIXES:
            return bus, "the bus"
        track = sidecar_track(path)
        if track is None:
            raise ValueError(
                f"{path}: no GNSS: none on the bus (map signals latitude, longitude, altitude "
                "and gnss_fix in the config) and no track (--track, or "
                f"{path.stem}.gpx, .nmea or .track.csv beside the log)"
            )
    fixes = read_track(track)
    speed = [(s.t_s, s.value) for s in samples if s.signal is Signal.VEHICLE_SPEED]
    t, v = (np.array(c, float) for c in zip(*speed, strict=True)) if speed else (np.zeros(0),) * 2
    try:
        where = align_track(fixes, t, v)
    except ValueError as exc:
        raise ValueError(f"{track}: {exc} ({path})") from None
    return fixes.shifted(where.offset_s), (
        f"track {track}, {where.offset_s:+.2f} s onto the log's clock ({where.how}, speed "
        f"correlation {where.correlation:.3f})"
    )
