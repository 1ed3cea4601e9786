"""The fusion method's batch twin: the numpy front end, then FusionMethod's recursion.

The recursion is sequential by nature (like the robust method's), so it walks the front
end's rows (`walk_rows`) with the accelerometer's held value and time at each row, as the
streaming front end holds them (`held_accel`). Agrees with streaming to the front end's
batch/streaming agreement.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from gradientd.estimation.frontend import SLOT, limits
from gradientd.estimation.frontend_batch import (
    MethodBatchResult,
    front_end_batch,
    sample_arrays,
    walk_rows,
)
from gradientd.estimation.fusion import FusionMethod
from gradientd.model.params import EstimatorSettings, VehicleParams
from gradientd.samples import Sample, Signal

__all__ = ["FusionBatchResult", "estimate_batch_fusion", "held", "held_accel"]

_ACCEL = Signal.LONGITUDINAL_ACCEL

FusionBatchResult = MethodBatchResult  # the fusion method's batch result


def held_accel(
    samples: Sequence[Sample], vehicle: VehicleParams, n_rows: int
) -> tuple[np.ndarray, np.ndarray]:
    """The accelerometer's held value and time at each front-end row (`held`)."""
    return held(samples, vehicle, n_rows, _ACCEL)


def held(
    samples: Sequence[Sample], vehicle: VehicleParams, n_rows: int, signal: Signal = _ACCEL
) -> tuple[np.ndarray, np.ndarray]:
    """An input's held value and time at each front-end row, as `step` sees them in the
    streaming front end: the latest accepted sample of `signal` at or before the row,
    NaN where that sample was not finite (flagged invalid), -inf before the first.
    Accepted = as the front end accepts (known input, finite time, within the physical
    limits or NaN, not older than the newest accepted sample of any input)."""
    t_all, code, value, _ = sample_arrays(samples)
    lims = limits(vehicle)
    lo_all = np.array([lim[0] for lim in lims])
    hi_all = np.array([lim[1] for lim in lims])
    known = code >= 0
    cc = np.where(known, code, 0)
    with np.errstate(invalid="ignore"):
        ok = (value >= lo_all[cc]) & (value <= hi_all[cc])
        ok &= (cc != SLOT[Signal.GEAR]) | (value == np.trunc(value))
        ok |= ~np.isfinite(value)
    ok &= known & np.isfinite(t_all)
    run_max = np.maximum.accumulate(np.where(ok, t_all, -np.inf)) if len(t_all) else t_all
    prev_max = np.concatenate(([-np.inf], run_max[:-1])) if len(t_all) else t_all
    accepted = ok & (t_all >= prev_max)
    mine = np.flatnonzero(accepted & (code == SLOT[signal]))
    rows = np.flatnonzero(accepted & (code == SLOT[Signal.VEHICLE_SPEED]))
    if len(rows) != n_rows:
        raise AssertionError(f"{len(rows)} speed rows, the front end has {n_rows}")
    # a sample later in the stream than the row (even at the same time) is not held yet
    k = np.searchsorted(mine, rows, side="right") - 1
    have = k >= 0
    idx = mine[np.where(have, k, 0)] if mine.size else np.zeros(len(rows), dtype=np.int64)
    ya = np.where(have, value[idx], math.nan) if mine.size else np.full(len(rows), math.nan)
    # any non-finite value is the sender's "invalid" (the streaming front end's NaN)
    ya[~np.isfinite(ya)] = math.nan
    ta = np.where(have, t_all[idx], -math.inf) if mine.size else np.full(len(rows), -math.inf)
    return ya, ta


def estimate_batch_fusion(
    samples: Sequence[Sample], vehicle: VehicleParams, settings: EstimatorSettings
) -> FusionBatchResult:
    """Batch twin: the numpy front end, then the same recursion over its rows with the
    accelerometer's held values (sequential by nature, like the robust method's). Agrees
    with streaming to the front end's batch/streaming agreement."""
    front = front_end_batch(samples, vehicle, settings)
    n = len(front)
    ya, ta = held(samples, vehicle, n, _ACCEL)
    step = FusionMethod(vehicle, settings).step_with_accel
    yl, tl = ya.tolist(), ta.tolist()
    if Signal.ALTITUDE not in settings.mapped_signals:
        return walk_rows(front, lambda i, row: step(row, yl[i], tl[i]))
    # GNSS altitude and fix as the streaming step reads them (fix: NaN if never sent,
    # 0 where flagged invalid)
    alt, t_alt = held(samples, vehicle, n, Signal.ALTITUDE)
    fix, t_fix = held(samples, vehicle, n, Signal.GNSS_FIX)
    fix = np.where(np.isinf(t_fix), math.nan, np.where(np.isnan(fix), 0.0, fix))
    al, atl, fl = alt.tolist(), t_alt.tolist(), fix.tolist()
    return walk_rows(front, lambda i, row: step(row, yl[i], tl[i], al[i], atl[i], fl[i]))
