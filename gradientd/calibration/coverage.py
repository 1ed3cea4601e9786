"""What a car's calibration data did not cover, said as warnings (`gradientd calibrate`).

A real user's logs are imperfect: a gear used on the motorway may appear in the
calibration drives only in a narrow band of speed, the converter may never have locked
up, nobody did braking runs. Each fitted value is only known where the data were, so
calibration says where they were not:

- per forward gear, the speed and engine-torque range of the rows the fits used (the
  estimator's valid rows on the drives with a known gradient), against the range of the
  usage drives (ordinary driving, `--usage`) where they are given: a gear the usage
  drives spend more than `OUTSIDE_SHARE` of their rows outside the seen range of, or a
  gear never seen at all;
- lock-up never seen (a converter whose slip is on the bus), or seen in no gear the usage
  drives lock up in;
- no coastdown runs, no braking runs, no drive on a known gradient, and speeds of the
  usage drives beyond those of the coastdown runs (the resistance is extrapolated there);
- the driveline fit's own notes (a gear with too little data keeps its prior).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from gradientd.estimation import FrontBatch
from gradientd.model.params import VehicleParams
from gradientd.samples import Status

__all__ = ["Coverage", "GearRange", "coverage_warnings", "operating_range"]

LOCKED_SLIP_RPM = 50.0  # |engine - turbine speed| at or below this: the converter is locked
OUTSIDE_SHARE = 0.10  # a usage drive's rows of a gear outside the seen range, share that warns
SPEED_MARGIN_MPS = 1.0  # the seen range widened by this before a usage row counts as outside
TORQUE_MARGIN_NM = 20.0
MIN_ROWS = 50  # fewer valid rows of a gear than this (1 s at 50 Hz): not seen
LO_PCT, HI_PCT = 1.0, 99.0  # the range of a gear: these percentiles of its rows


@dataclass(frozen=True)
class GearRange:
    """Where one forward gear was driven: valid rows, speed and torque range, locked rows."""

    gear: int
    rows: int
    speed_mps: tuple[float, float]
    torque_nm: tuple[float, float]
    locked_rows: int
    speeds: np.ndarray  # the rows' speeds and torques, for shares outside another range
    torques: np.ndarray

    def as_dict(self) -> dict[str, Any]:
        return {
            "rows": self.rows,
            "speed_mps": list(self.speed_mps),
            "torque_nm": list(self.torque_nm),
            "locked_rows": self.locked_rows,
        }


def operating_range(fronts: Sequence[FrontBatch], vehicle: VehicleParams) -> dict[int, GearRange]:
    """Per forward gear, the range of the front end's VALID rows over the given drives."""
    gear = np.concatenate([f.gear[f.status == int(Status.VALID)] for f in fronts] or [[]])
    pick = [f.status == int(Status.VALID) for f in fronts]
    speed = np.concatenate([f.speed_mps[p] for f, p in zip(fronts, pick, strict=True)] or [[]])
    torque = np.concatenate(
        [np.asarray(f.torque_nm)[p] for f, p in zip(fronts, pick, strict=True)] or [[]]
    )
    slip = np.concatenate(
        [np.asarray(f.slip_rpm)[p] for f, p in zip(fronts, pick, strict=True)] or [[]]
    )
    out = {}
    for g in range(1, vehicle.forward_gears + 1):
        sel = gear == g
        n = int(sel.sum())
        if n:
            v, tq = speed[sel], torque[sel]
            out[g] = GearRange(
                g,
                n,
                (float(np.percentile(v, LO_PCT)), float(np.percentile(v, HI_PCT))),
                (float(np.percentile(tq, LO_PCT)), float(np.percentile(tq, HI_PCT))),
                int(np.sum(np.abs(slip[sel]) <= LOCKED_SLIP_RPM)),
                v,
                tq,
            )
    return out


@dataclass(frozen=True)
class Coverage:
    """What the calibration saw, what the usage drives need, and what was fitted."""

    vehicle: VehicleParams
    seen: Mapping[int, GearRange]  # the drives with a known gradient
    usage: Mapping[int, GearRange] | None  # the usage drives, if any
    has_coastdown: bool
    has_braking: bool
    has_reference: bool  # any level drive or drive with a reference gradient
    lockup_checkable: bool  # a converter whose slip the bus shows
    coastdown_max_mps: float | None = None  # fastest coastdown row
    usage_max_mps: float | None = None
    driveline_notes: tuple[str, ...] = ()

    def as_dict(self) -> dict[str, Any]:
        return {
            "seen": {str(g): r.as_dict() for g, r in self.seen.items()},
            "usage": None
            if self.usage is None
            else {str(g): r.as_dict() for g, r in self.usage.items()},
        }


def _outside(values: np.ndarray, lo: float, hi: float, margin: float) -> float:
    """Share of values outside [lo - margin, hi + margin]."""
    if not len(values):
        return 0.0
    return float(np.mean((values < lo - margin) | (values > hi + margin)))


def coverage_warnings(c: Coverage) -> list[str]:
    """One line per gap in the calibration data (see the module docstring)."""
    out: list[str] = []
    if not c.has_coastdown:
        out.append("no coastdown runs: A, B, C are the config's, not fitted (--coastdown)")
    if not c.has_braking:
        out.append("no braking runs: the brake coefficient kb is the config's (--braking)")
    if not c.has_reference:
        out.append(
            "no drive on a known gradient (--level, --drive): eta and the driveline are not fitted"
        )
    usage = c.usage or {}
    total_usage = sum(r.rows for r in usage.values())
    unseen = set()
    for g in range(1, c.vehicle.forward_gears + 1):
        s = c.seen.get(g)
        u = usage.get(g)
        if s is None or s.rows < MIN_ROWS:
            unseen.add(g)
            if c.usage is None:
                out.append(f"gear {g} never seen in the calibration drives: its values are priors")
            elif u is not None and u.rows >= MIN_ROWS:
                share = 100.0 * u.rows / max(total_usage, 1)
                out.append(
                    f"gear {g} never seen in the calibration drives, but {share:.0f} % of the "
                    f"usage drives' estimates are in it ({u.speed_mps[0]:.0f}-"
                    f"{u.speed_mps[1]:.0f} m/s): its values are priors"
                )
            continue
        if u is None or u.rows < MIN_ROWS:
            continue
        out_v = _outside(u.speeds, *s.speed_mps, SPEED_MARGIN_MPS)
        if out_v > OUTSIDE_SHARE:
            out.append(
                f"gear {g} seen only at {s.speed_mps[0]:.1f}-{s.speed_mps[1]:.1f} m/s, driven "
                f"at {u.speed_mps[0]:.1f}-{u.speed_mps[1]:.1f} m/s in the usage drives "
                f"({100 * out_v:.0f} % of its rows outside)"
            )
        out_t = _outside(u.torques, *s.torque_nm, TORQUE_MARGIN_NM)
        if out_t > OUTSIDE_SHARE:
            out.append(
                f"gear {g} seen only at {s.torque_nm[0]:.0f}..{s.torque_nm[1]:.0f} N*m engine "
                f"torque, driven at {u.torque_nm[0]:.0f}..{u.torque_nm[1]:.0f} N*m in the "
                f"usage drives ({100 * out_t:.0f} % of its rows outside)"
            )
    if c.lockup_checkable and c.seen:
        if not any(r.locked_rows for r in c.seen.values()):
            out.append(
                "lock-up never seen in the calibration drives: the driveline is fitted with "
                "the converter open only (and the robust method learns the mass only locked)"
            )
        else:
            missing = [
                g
                for g, u in usage.items()
                if u.locked_rows >= MIN_ROWS and (g not in c.seen or not c.seen[g].locked_rows)
            ]
            if missing:
                out.append(
                    "lock-up never seen in gear " + ", ".join(map(str, missing)) + " in the "
                    "calibration drives, though the usage drives lock up there"
                )
    if (
        c.has_coastdown
        and c.coastdown_max_mps is not None
        and c.usage_max_mps is not None
        and c.usage_max_mps > c.coastdown_max_mps + 2.0
    ):
        out.append(
            f"the coastdown runs reach {c.coastdown_max_mps:.0f} m/s, the usage drives "
            f"{c.usage_max_mps:.0f} m/s: the resistance is extrapolated above"
        )
    # the driveline's notes, but for the gears already said to be unseen
    out += [
        f"driveline: {n}"
        for n in c.driveline_notes
        if not any(n.startswith(f"gear {g}:") for g in unseen)
    ]
    return out
