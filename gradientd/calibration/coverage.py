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
  with ordinary GNSS drives in their place, the resistance and kb are fitted from them
  (A only as one number with eta; kb only as well as the drives braked);
- what the calibration drives did not span, usage drives or not: per forward gear, the
  part of the speeds it can be driven at (from `SPAN_LOW_RPM` to `SPAN_HIGH_SHARE` of
  `SPAN_HIGH_RPM`, the top gear to `SPAN_HIGH_SHARE` of max_rpm, above the speed gate
  and up to `SPAN_TOP_MPS`) below or above what was seen, and the bands of speed
  (`BAND_MPS` wide) with less than `BAND_MIN_S` of data;
- the driveline fit's own notes (a gear with too little data keeps its prior).

`calibration_coverage` assembles it from what gradientd.calibration.car fitted.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from gradientd.estimation import FrontBatch, front_end_batch
from gradientd.model.params import EstimatorSettings, VehicleParams
from gradientd.samples import Sample, Signal, Status

__all__ = [
    "Coverage",
    "GearRange",
    "calibration_coverage",
    "coverage_warnings",
    "gear_span_mps",
    "operating_range",
]

LOCKED_SLIP_RPM = 50.0  # |engine - turbine speed| at or below this: the converter is locked
OUTSIDE_SHARE = 0.10  # a usage drive's rows of a gear outside the seen range, share that warns
SPEED_MARGIN_MPS = 1.0  # the seen range widened by this before a usage row counts as outside
TORQUE_MARGIN_NM = 20.0
MIN_ROWS = 50  # fewer valid rows of a gear than this (1 s at 50 Hz): not seen
LO_PCT, HI_PCT = 1.0, 99.0  # the range of a gear: these percentiles of its rows
SPAN_LOW_RPM = 1200.0  # ordinary driving runs the engine from about this speed ...
SPAN_HIGH_RPM = 3000.0  # ... to this in a gear the box shifts up from (beyond: kickdowns)
SPAN_HIGH_SHARE = 0.8  # the top gear to this share of max_rpm
SPAN_TOP_MPS = 36.0  # and no faster than this (130 km/h, a motorway's limit)
SPAN_GAP_MPS = 3.0  # a part of a gear's span this wide not seen: named
BAND_MPS = 5.0  # speed bands of the overall coverage
BAND_MIN_S = 10.0  # less valid data than this in a band: not spanned
ROW_S = 0.02  # the front end's rows: one per speed sample, 50 Hz on the example DBC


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
    resistance_from_gnss: bool = False  # A, B, C fitted on ordinary drives against GNSS
    brake_from_gnss_std: float | None = None  # kb so fitted: its one-sigma (N/bar)
    speed_gate_mps: float = 8.0

    def as_dict(self) -> dict[str, Any]:
        return {
            "seen": {str(g): r.as_dict() for g, r in self.seen.items()},
            "usage": None
            if self.usage is None
            else {str(g): r.as_dict() for g, r in self.usage.items()},
            "not_spanned": {
                "gears": {str(g): [list(p) for p in gaps] for g, gaps in self.gear_gaps().items()},
                "speed_bands_mps": [list(b) for b in self.band_gaps()],
            },
        }

    def gear_gaps(self) -> dict[int, list[tuple[float, float]]]:
        """Per forward gear, the parts of the speeds it can be driven at that the
        calibration drives did not show (wider than SPAN_GAP_MPS); {} without max_rpm."""
        out: dict[int, list[tuple[float, float]]] = {}
        for g in range(1, self.vehicle.forward_gears + 1):
            span = gear_span_mps(self.vehicle, g, self.speed_gate_mps)
            r = self.seen.get(g)
            if span is None or r is None or r.rows < MIN_ROWS:
                continue
            lo, hi = span
            gaps = [(lo, r.speed_mps[0]), (r.speed_mps[1], hi)]
            gaps = [(a, b) for a, b in gaps if b - a > SPAN_GAP_MPS]
            if gaps:
                out[g] = gaps
        return out

    def band_gaps(self) -> list[tuple[float, float]]:
        """The speed bands (from the gate to the fastest of SPAN_TOP_MPS and the usage
        drives) with less than BAND_MIN_S of valid calibration rows in any gear."""
        speeds = np.concatenate([r.speeds for r in self.seen.values()] or [np.zeros(0)])
        top = max(SPAN_TOP_MPS, self.usage_max_mps or 0.0)
        lo = math.floor(self.speed_gate_mps / BAND_MPS) * BAND_MPS
        out = []
        for a0 in np.arange(lo, top, BAND_MPS):
            a, b = max(float(a0), self.speed_gate_mps), min(float(a0) + BAND_MPS, top)
            if b - a < 0.5 * BAND_MPS:
                continue  # the last metre per second below the top: not worth a warning
            n = int(np.sum((speeds >= a) & (speeds < b)))
            if n * ROW_S < BAND_MIN_S * (b - a) / BAND_MPS:
                out.append((a, b))
        return out


def gear_span_mps(vehicle: VehicleParams, gear: int, gate_mps: float) -> tuple[float, float] | None:
    """The speeds a forward gear is driven at in ordinary driving: SPAN_LOW_RPM to
    SPAN_HIGH_RPM through the gear (the top gear to SPAN_HIGH_SHARE of max_rpm), within
    the speed gate and SPAN_TOP_MPS (None without a ratio, or for the top gear without
    an engine in the config)."""
    ratio = vehicle.gear_ratio(gear) * vehicle.final_drive_ratio
    top = gear == vehicle.forward_gears
    if ratio <= 0.0 or (top and vehicle.engine is None):
        return None
    per_rpm = 2.0 * math.pi / 60.0 * vehicle.tyre_radius_m / ratio  # m/s per engine rpm
    high = SPAN_HIGH_SHARE * vehicle.engine.max_rpm if top and vehicle.engine else SPAN_HIGH_RPM
    lo = max(gate_mps, SPAN_LOW_RPM * per_rpm)
    hi = min(SPAN_TOP_MPS, high * per_rpm)
    return (lo, hi) if hi > lo else None


def _outside(values: np.ndarray, lo: float, hi: float, margin: float) -> float:
    """Share of values outside [lo - margin, hi + margin]."""
    if not len(values):
        return 0.0
    return float(np.mean((values < lo - margin) | (values > hi + margin)))


def coverage_warnings(c: Coverage) -> list[str]:
    """One line per gap in the calibration data (see the module docstring)."""
    out: list[str] = []
    if not c.has_coastdown and c.resistance_from_gnss:
        out.append(
            "no coastdown runs: A, B, C fitted on the ordinary drives (B and C by speed "
            "within the gears; A only with its prior unless the car coasted in neutral: "
            "one number with every gear's eta)"
        )
    elif not c.has_coastdown:
        out.append("no coastdown runs: A, B, C are the config's, not fitted (--coastdown)")
    if not c.has_braking and c.brake_from_gnss_std is not None:
        if c.brake_from_gnss_std > 0.1 * c.vehicle.brake_coefficient_n_per_bar:
            out.append(
                f"little braking on the ordinary drives: kb known to +/- "
                f"{c.brake_from_gnss_std:.0f} N/bar only (--braking, or drives with braking "
                "from speed)"
            )
    elif not c.has_braking:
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
    for g, gaps in c.gear_gaps().items():
        if g in unseen:
            continue
        parts = " and ".join(f"{a:.1f}-{b:.1f}" for a, b in gaps)
        spd = c.seen[g].speed_mps
        out.append(
            f"gear {g} driven at {spd[0]:.1f}-{spd[1]:.1f} m/s in the calibration drives, not at "
            f"{parts} m/s where it is driven ({SPAN_LOW_RPM:.0f}-{SPAN_HIGH_RPM:.0f} rpm; "
            f"up to {SPAN_TOP_MPS:.0f} m/s in the top gear): its values are extrapolated there"
        )
    bands = c.band_gaps()
    if bands and c.seen:
        text = ", ".join(f"{a:.0f}-{b:.0f}" for a, b in _merge(bands))
        out.append(
            f"speeds not spanned by the calibration drives: {text} m/s (less than "
            f"{BAND_MIN_S:.0f} s there: the resistance's speed terms and the gears' values "
            "are extrapolated)"
        )
    # the driveline's notes, but for the gears already said to be unseen
    out += [
        f"driveline: {n}"
        for n in c.driveline_notes
        if not any(n.startswith(f"gear {g}:") for g in unseen)
    ]
    return out


def _merge(bands: Sequence[tuple[float, float]]) -> list[tuple[float, float]]:
    """Adjacent bands as one."""
    out: list[tuple[float, float]] = []
    for a, b in bands:
        if out and abs(out[-1][1] - a) < 1e-9:
            out[-1] = (out[-1][0], b)
        else:
            out.append((a, b))
    return out


def calibration_coverage(
    vehicle: VehicleParams,
    settings: EstimatorSettings,
    usage: Sequence[Sequence[Sample]],
    fronts: Sequence[FrontBatch],
    fitted: Sequence[str],
    report: Mapping[str, Any],
    has_reference: bool,
    driveline_notes: tuple[str, ...] = (),
) -> tuple[list[str], dict[str, Any]]:
    """The warnings about what the calibration data did not cover and the same as data:
    `fronts` the front end's rows of the drives the fits used, `usage` the samples of the
    ordinary drives to compare them with, `fitted` and `report` gradientd.calibration.car's."""
    plain = dataclasses.replace(vehicle, driveline=None)
    used = [front_end_batch(u, plain, settings) for u in usage]
    coast = report.get("coastdown")
    gnss_fit = report.get("paper_gnss")
    cov = Coverage(
        vehicle=vehicle,
        seen=operating_range(fronts, vehicle),
        usage=operating_range(used, vehicle) if used else None,
        has_coastdown="coastdown" in fitted,
        has_braking="braking" in fitted,
        has_reference=has_reference,
        lockup_checkable=_lockup_checkable(vehicle, settings),
        coastdown_max_mps=coast["speed_range_mps"][1] if coast else None,
        usage_max_mps=max(
            (float(np.percentile(f.speed_mps, 99.5)) for f in used if len(f)), default=None
        ),
        driveline_notes=driveline_notes,
        resistance_from_gnss=bool(gnss_fit and "C" in gnss_fit["fitted"]),
        brake_from_gnss_std=gnss_fit["delta_std"]["kb"]
        if gnss_fit and "kb" in gnss_fit["fitted"]
        else None,
        speed_gate_mps=settings.speed_gate_mps,
    )
    return coverage_warnings(cov), cov.as_dict()


def _lockup_checkable(vehicle: VehicleParams, settings: EstimatorSettings) -> bool:
    """Is there a converter and a way to see its slip (engine and turbine speed or slip)?"""
    mapped = settings.mapped_signals
    return (
        vehicle.converter is not None
        and Signal.ENGINE_SPEED in mapped
        and (Signal.TURBINE_SPEED in mapped or Signal.TC_SLIP in mapped)
    )
