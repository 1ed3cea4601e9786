"""The front end's status decision and what its output says between rows.

- `input_status`: every input the model uses must be present, fresh and valid (the first
  one that is not, in reporting order, names the status and the signal);
- `StatusGates.decide`: the reason, first match wins: below the speed gate, reverse or
  neutral, shift in progress (a shifting code, or a forward-gear change without one, and
  the hold-off after either), brake pressed without pressure, implausible input, clutch
  open, warming up, outside the envelope;
- `current_estimate`: the latest estimate as of a later time, invalid if any input has
  gone stale since (the daemon's output between speed frames).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

from gradientd.estimation.frontend_inputs import _REVERSE, _SHIFTING, _SPEED, HELD_SIGNALS
from gradientd.model.params import EstimatorSettings
from gradientd.samples import Estimate, Signal, Status

__all__ = ["StatusGates", "current_estimate", "input_status"]

_NEG_INF = -math.inf
_VALID = Status.VALID
_INPUT_MISSING = Status.INPUT_MISSING
_INPUT_STALE = Status.INPUT_STALE
_INPUT_INVALID = Status.INPUT_INVALID
_BELOW_SPEED_GATE = Status.BELOW_SPEED_GATE
_REVERSE_OR_NEUTRAL = Status.REVERSE_OR_NEUTRAL
_SHIFT_IN_PROGRESS = Status.SHIFT_IN_PROGRESS
_BRAKE_NO_PRESSURE = Status.BRAKE_NO_PRESSURE
_IMPLAUSIBLE_INPUT = Status.IMPLAUSIBLE_INPUT
_CLUTCH_OPEN = Status.CLUTCH_OPEN
_WARMING_UP = Status.WARMING_UP
_OUTSIDE_ENVELOPE = Status.OUTSIDE_ENVELOPE


def input_status(
    t: float,
    checked: Sequence[int],
    times: Sequence[float],
    stale: Sequence[float],
    invalid: Sequence[bool],
) -> tuple[Status, Signal | None]:
    """(VALID, None), or the status and signal of the first checked input (by slot) that
    is missing, stale or flagged invalid at t."""
    for slot in checked:
        tr = times[slot]
        if tr == _NEG_INF:
            return _INPUT_MISSING, HELD_SIGNALS[slot]
        if t - tr > stale[slot]:
            return _INPUT_STALE, HELD_SIGNALS[slot]
        if invalid[slot]:
            return _INPUT_INVALID, HELD_SIGNALS[slot]
    return _VALID, None


class StatusGates:
    """The gates of the status decision (speed gate, shift hold-off, warm-up, envelope)."""

    __slots__ = ("env_hold", "gate", "shift_hold", "warmup")

    def __init__(self, settings: EstimatorSettings) -> None:
        self.gate = settings.speed_gate_mps
        self.shift_hold = settings.shift_holdoff_s
        self.warmup = settings.warmup_s
        self.env_hold = settings.envelope.holdoff_s

    def decide(
        self,
        t: float,
        v: float,
        gear: int,
        t_shift: float,
        pressed: bool,
        reason: str,
        clutch_open: bool,
        have: bool,
        seg_start: float,
        violation: bool,
        t_env: float,
    ) -> Status:
        """The row's status once every input is present and fresh: first match wins."""
        if v < self.gate:
            return _BELOW_SPEED_GATE
        if gear == 0 or gear == _REVERSE:
            return _REVERSE_OR_NEUTRAL
        if gear == _SHIFTING or t - t_shift < self.shift_hold:
            return _SHIFT_IN_PROGRESS
        if pressed:
            return _BRAKE_NO_PRESSURE
        if reason:
            return _IMPLAUSIBLE_INPUT
        if clutch_open:
            return _CLUTCH_OPEN
        if not have or t - seg_start < self.warmup:
            return _WARMING_UP
        if violation or t - t_env < self.env_hold:
            return _OUTSIDE_ENVELOPE
        return _VALID


def current_estimate(
    last: Estimate | None,
    t_s: float,
    checked: Sequence[int],
    times: Sequence[float],
    stale: Sequence[float],
    invalid: Sequence[bool],
) -> Estimate:
    """The latest estimate `last` as of t_s, invalid if any input has gone stale since;
    otherwise `last` itself with the time t_s (its source and lead kept: the output
    frame sent on a period tick says what made the gradient it carries)."""
    if last is None:
        return Estimate(
            t_s if math.isfinite(t_s) else 0.0,
            0.0,
            False,
            Status.INPUT_MISSING,
            stale_signal=Signal.VEHICLE_SPEED,
        )
    if not math.isfinite(t_s):
        t_s = last.t_s
    for slot in (_SPEED, *checked):
        tr = last.t_s if slot == _SPEED else times[slot]
        if tr == _NEG_INF:
            status = Status.INPUT_MISSING
        elif t_s - tr > stale[slot]:
            status = Status.INPUT_STALE
        elif invalid[slot]:
            status = Status.INPUT_INVALID
        else:
            continue
        return Estimate(
            t_s,
            0.0,
            False,
            status,
            last.speed_mps,
            last.accel_measured_mps2,
            last.accel_flat_mps2,
            stale_signal=HELD_SIGNALS[slot],
        )
    if t_s == last.t_s:
        return last
    # every field but the time as it was (source and lead_deg too: issue #27)
    return dataclasses.replace(last, t_s=t_s)
