"""The per-drive Parquet file: one row per estimate, written as it streams, committed atomically.

Columns (units in the names):

  t_s                  float64  log time of the estimate (the speed sample's time)
  grade_deg            float64  the estimate (0 unless valid, as on the bus)
  valid                bool
  status               dictionary<string>  Status name (VALID, BELOW_SPEED_GATE, ...)
  status_code          uint8    GradientStatus value of dbc/gradientd.dbc
  reason               dictionary<string>  why not VALID, in detail (may be empty)
  grade_std_deg        float64  one-sigma of the estimate (0 when the method gives none)
  source               uint8    GradientSource of dbc/gradientd.dbc: 0 force balance,
                                1 fused with the accelerometer, 2 kinematic (0 unless valid)
  lead_deg             float64  the part of grade_deg carried forward over the lag (method
                                fusion's trend lead): grade_deg - lead_deg is the lag-matched
                                estimate, about the road the filter's lag ago
  speed_mps            float64
  gear                 int8     gear code at the estimate (null before the first gear frame)
  accel_measured_mps2, accel_flat_mps2  float64  the two sides of the paper's balance
  mass_kg              float64  the mass the method used or learned (0: the method has none)
  inclinometer_deg, reference_deg  float64  only when the config maps an inclinometer
  latitude_deg, longitude_deg, altitude_m  float64, gnss_fix int8, gnss_age_s float32
                                only when the config maps latitude and longitude: the
                                latest GNSS values at the estimate and the fix's age

Rows are buffered `rows_per_group` at a time and written as one row group each, so
memory stays bounded on a drive of any length. The file is written to a hidden temporary
name beside the target (`.NAME.<host>.<pid>.tmp`) and renamed over the target only when
complete (after an fsync): a killed worker leaves a temporary file, never a half
Parquet file under the real name.
"""

from __future__ import annotations

import contextlib
import math
import os
import socket
from collections.abc import Mapping
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from gradientd.samples import Estimate, Sample, Signal, Status

STATUS_NAMES = [s.name for s in Status]
_STATUS_INDEX = {s: i for i, s in enumerate(Status)}
_STATUS_TYPE = pa.dictionary(pa.int8(), pa.string())

_BASE = [
    ("t_s", pa.float64()),
    ("grade_deg", pa.float64()),
    ("valid", pa.bool_()),
    ("status", _STATUS_TYPE),
    ("status_code", pa.uint8()),
    ("reason", pa.dictionary(pa.int32(), pa.string())),
    ("grade_std_deg", pa.float64()),
    ("source", pa.uint8()),
    ("lead_deg", pa.float64()),
    ("speed_mps", pa.float64()),
    ("gear", pa.int8()),
    ("accel_measured_mps2", pa.float64()),
    ("accel_flat_mps2", pa.float64()),
    ("mass_kg", pa.float64()),
]
_INCLINOMETER = [("inclinometer_deg", pa.float64()), ("reference_deg", pa.float64())]
_POSITION = [
    ("latitude_deg", pa.float64()),
    ("longitude_deg", pa.float64()),
    ("altitude_m", pa.float64()),
    ("gnss_fix", pa.int8()),
    ("gnss_age_s", pa.float32()),
]

# Signal members of issue #16 (seams.md section 1); absent until the samples module has them
POSITION_SIGNAL_NAMES = ("latitude", "longitude", "altitude", "gnss_fix")


def position_signals() -> dict[str, Signal]:
    """The position Signal members this gradientd has, by config key."""
    out = {}
    for name in POSITION_SIGNAL_NAMES:
        with contextlib.suppress(ValueError):
            out[name] = Signal(name)
    return out


def schema(inclinometer: bool, position: bool) -> pa.Schema:
    fields = list(_BASE)
    if inclinometer:
        fields += _INCLINOMETER
    if position:
        fields += _POSITION
    return pa.schema(fields)


def temp_name(target: Path) -> Path:
    """The hidden temporary file a writer fills before the rename onto `target`."""
    return target.with_name(f".{target.name}.{socket.gethostname()}.{os.getpid()}.tmp")


def stale_temps(target: Path) -> list[Path]:
    """Temporary files an earlier, interrupted attempt left for `target`."""
    return sorted(target.parent.glob(f".{glob_escape(target.name)}.*.tmp"))


def glob_escape(name: str) -> str:
    return "".join(f"[{c}]" if c in "*?[]" else c for c in name)


def atomic_write_bytes(target: Path, data: bytes) -> None:
    """Write `data` to `target` through a temporary file, fsync and rename."""
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = temp_name(target)
    with open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, target)


class DriveTable:
    """Collects one drive's estimates into a Parquet file at `target` (see module doc).

    `add(est, inclinometer_deg, gear, reference_deg)` has the signature of replay's
    `on_estimate`; `position(sample)` takes the position samples (latitude, longitude,
    altitude, gnss_fix) as they are decoded. `commit()` finishes and renames; `abort()`
    removes the temporary file.
    """

    def __init__(
        self,
        target: Path,
        *,
        inclinometer: bool,
        position: bool,
        metadata: Mapping[str, str] | None = None,
        rows_per_group: int = 32768,
    ) -> None:
        self.target = target
        self.tmp = temp_name(target)
        self.inclinometer = inclinometer
        self.with_position = position
        meta = {k.encode(): v.encode() for k, v in (metadata or {}).items()}
        self.schema = schema(inclinometer, position).with_metadata(meta)
        target.parent.mkdir(parents=True, exist_ok=True)
        self._writer: pq.ParquetWriter | None = pq.ParquetWriter(
            self.tmp, self.schema, compression="zstd"
        )
        self.rows_per_group = rows_per_group
        self.rows = 0
        self.fixed_rows = 0  # rows with a GNSS fix (gnss_fix > 0)
        self._cols: dict[str, list] = {f.name: [] for f in self.schema}
        self._lat = self._lon = self._alt = math.nan
        self._fix = -1
        self._t_fix = math.nan
        self._pos_signals = {s: n for n, s in position_signals().items()}

    # -- streaming in -------------------------------------------------------------------
    def position(self, sample: Sample) -> None:
        """Hold the latest GNSS value of each position signal."""
        name = self._pos_signals.get(sample.signal)
        if name == "latitude":
            self._lat = sample.value
            self._t_fix = sample.t_s
        elif name == "longitude":
            self._lon = sample.value
        elif name == "altitude":
            self._alt = sample.value
        elif name == "gnss_fix":
            self._fix = int(sample.value) if sample.value == sample.value else -1

    def add(self, est: Estimate, incl: float, gear: float, ref: float) -> None:
        c = self._cols
        c["t_s"].append(est.t_s)
        c["grade_deg"].append(est.grade_deg)
        c["valid"].append(est.valid)
        c["status"].append(_STATUS_INDEX[est.status])
        c["status_code"].append(int(est.status))
        c["reason"].append(getattr(est, "reason", "") or "")
        c["grade_std_deg"].append(est.grade_std_deg)
        c["source"].append(est.source)
        c["lead_deg"].append(est.lead_deg)
        c["speed_mps"].append(est.speed_mps)
        c["gear"].append(int(gear) if gear == gear else None)
        c["accel_measured_mps2"].append(est.accel_measured_mps2)
        c["accel_flat_mps2"].append(est.accel_flat_mps2)
        c["mass_kg"].append(est.mass_kg)
        if self.inclinometer:
            c["inclinometer_deg"].append(incl if incl == incl else None)
            c["reference_deg"].append(ref if ref == ref else None)
        if self.with_position:
            have = self._lat == self._lat and self._lon == self._lon
            c["latitude_deg"].append(self._lat if have else None)
            c["longitude_deg"].append(self._lon if have else None)
            c["altitude_m"].append(self._alt if self._alt == self._alt else None)
            c["gnss_fix"].append(self._fix if self._fix >= 0 else None)
            c["gnss_age_s"].append(est.t_s - self._t_fix if have else None)
            if self._fix > 0 and have:
                self.fixed_rows += 1
        self.rows += 1
        if len(c["t_s"]) >= self.rows_per_group:
            self._flush()

    # -- out ------------------------------------------------------------------------------
    def _flush(self) -> None:
        c = self._cols
        if not c["t_s"] or self._writer is None:
            return
        arrays = []
        for f in self.schema:
            values = c[f.name]
            if f.name == "status":
                indices = pa.array(values, pa.int8())
                arrays.append(pa.DictionaryArray.from_arrays(indices, STATUS_NAMES))
            elif f.name == "reason":
                arrays.append(pa.array(values, pa.string()).dictionary_encode())
            else:
                arrays.append(pa.array(values, f.type))
        self._writer.write_table(pa.Table.from_arrays(arrays, schema=self.schema))
        for values in c.values():
            values.clear()

    def commit(self) -> None:
        """Write what is left, close, fsync and rename onto the target."""
        self._flush()
        if self._writer is not None:
            self._writer.close()
            self._writer = None
        with open(self.tmp, "rb") as f:
            os.fsync(f.fileno())
        os.replace(self.tmp, self.target)

    def abort(self) -> None:
        """Drop the temporary file (a failed drive leaves no output)."""
        if self._writer is not None:
            with contextlib.suppress(Exception):
                self._writer.close()
            self._writer = None
        with contextlib.suppress(FileNotFoundError):
            self.tmp.unlink()
