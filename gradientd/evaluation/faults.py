"""Single-signal faults injected into the simulated drives (issue #15 item 2's "must show").

Each fault corrupts one input of a drive's samples for a window (the middle of the
drive): the faults of the issue (one wheel-speed sensor at 0, gear 1 at motorway speed,
engine speed 0 while driving in gear, turbine speed 16,000 rpm, 3,000 N*m torque) and
similar ones (the gear one up or one down, a frozen wheel, a frozen turbine speed). The
faulty and the clean samples go through the same streaming estimator; a fault *escapes*
when an estimate inside the window (or the second after it) is VALID, more than 1 deg
from the truth, and more than 1 deg from the clean run's VALID estimate at that time (or
the clean run had none): an error the fault caused.

    .venv/bin/python scripts/inject-faults.py [--jobs 2]      # every evaluation and
                                                              # robustness scenario
"""

from __future__ import annotations

import dataclasses
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from gradientd.samples import Sample, Signal, Status

__all__ = ["FAULTS", "FaultResult", "inject", "run_fault", "with_wheel_values"]

WINDOW = (0.35, 0.65)  # the fault lasts from 35 % to 65 % of the drive
_KMH = 1.0 / 3.6
WHEELS = ("WheelSpeedFL", "WheelSpeedFR", "WheelSpeedRL", "WheelSpeedRR")


def with_wheel_values(samples: Sequence[Sample], drive: Any) -> list[Sample]:
    """vehicle_speed samples with the single wheels in Sample.values (m/s), as the codec
    gives them for a speed averaged over several wheel signals."""
    trace = drive.messages.get("WHEEL_SPEEDS")
    if trace is None:
        return list(samples)
    wheels = np.column_stack([np.asarray(trace.signals[w], float) * _KMH for w in WHEELS])
    index = {float(t): i for i, t in enumerate(np.asarray(trace.t_s, float))}
    out = []
    for s in samples:
        i = index.get(s.t_s) if s.signal is Signal.VEHICLE_SPEED else None
        out.append(s if i is None else dataclasses.replace(s, values=tuple(wheels[i].tolist())))
    return out


Transform = Callable[[Sample, dict[str, Any]], Sample]


def _wheel(k: int, frozen: bool) -> Transform:
    def f(s: Sample, state: dict[str, Any]) -> Sample:
        if s.signal is not Signal.VEHICLE_SPEED or not s.values:
            return s
        w = list(s.values)
        w[k] = state.setdefault("frozen", w[k]) if frozen else 0.0
        return dataclasses.replace(s, value=sum(w) / len(w), values=tuple(w))

    return f


def _set(signal: Signal, value: float) -> Transform:
    def f(s: Sample, state: dict[str, Any]) -> Sample:
        return dataclasses.replace(s, value=value) if s.signal is signal else s

    return f


def _freeze(signal: Signal) -> Transform:
    def f(s: Sample, state: dict[str, Any]) -> Sample:
        if s.signal is not signal:
            return s
        return dataclasses.replace(s, value=state.setdefault("frozen", s.value))

    return f


def _gear_shift(delta: int, n_gears: int) -> Transform:
    def f(s: Sample, state: dict[str, Any]) -> Sample:
        if s.signal is not Signal.GEAR or s.value < 1:
            return s
        return dataclasses.replace(s, value=float(min(max(s.value + delta, 1), n_gears)))

    return f


def _gear_first(s: Sample, state: dict[str, Any]) -> Sample:
    return dataclasses.replace(s, value=1.0) if s.signal is Signal.GEAR and s.value >= 1 else s


# name -> (what, transform factory given the vehicle's number of forward gears)
FAULTS: dict[str, tuple[str, Callable[[int], Transform]]] = {
    "wheel_zero": ("one wheel-speed sensor at 0 (front left)", lambda n: _wheel(0, False)),
    "wheel_frozen": ("one wheel-speed sensor frozen (rear right)", lambda n: _wheel(3, True)),
    "gear_first": ("gear says 1 whatever is engaged", lambda n: _gear_first),
    "gear_up": ("gear one higher than engaged", lambda n: _gear_shift(+1, n)),
    "gear_down": ("gear one lower than engaged", lambda n: _gear_shift(-1, n)),
    "engine_zero": ("engine speed 0 while driving", lambda n: _set(Signal.ENGINE_SPEED, 0.0)),
    "turbine_16000": ("turbine speed 16,000 rpm", lambda n: _set(Signal.TURBINE_SPEED, 16000.0)),
    "turbine_frozen": ("turbine speed frozen", lambda n: _freeze(Signal.TURBINE_SPEED)),
    "torque_3000": ("engine torque 3,000 N*m", lambda n: _set(Signal.ENGINE_TORQUE, 3000.0)),
}


def inject(
    samples: Sequence[Sample], fault: str, n_gears: int
) -> tuple[list[Sample], float, float]:
    """The samples with `fault` applied in WINDOW of the drive; (samples, t0, t1)."""
    t_first, t_last = samples[0].t_s, samples[-1].t_s
    t0 = t_first + WINDOW[0] * (t_last - t_first)
    t1 = t_first + WINDOW[1] * (t_last - t_first)
    transform = FAULTS[fault][1](n_gears)
    state: dict[str, Any] = {}
    out = [transform(s, state) if t0 <= s.t_s < t1 else s for s in samples]
    return out, t0, t1


@dataclass(frozen=True)
class FaultResult:
    scenario: str
    fault: str
    valid_in_window: int  # VALID estimates while the fault lasted
    # of which (and of the second after it) > 1 deg from the truth because of the fault:
    # > 1 deg from the clean run's VALID estimate (or, where it had none, the truth)
    escaped: int
    max_escaped_err_deg: float
    statuses: dict[str, int]  # statuses in the window (IMPLAUSIBLE_INPUT by reason)
    # VALID > 1 deg from the truth where the clean run was within 1 deg (the fault's
    # share may be small: a clean 0.9 deg error becoming 1.1)
    worse_than_clean: int = 0
    max_fault_deviation_deg: float = 0.0  # largest |faulty - clean| of VALID rows


def _stream(samples: Sequence[Sample], config: Any, method: str | None) -> dict[str, np.ndarray]:
    from gradientd.estimation import make_estimator

    settings = (
        config.estimator if method is None else dataclasses.replace(config.estimator, method=method)
    )
    est = make_estimator(config.vehicle, settings)
    rows = []
    labels = []
    for s in samples:
        e = est.push(s)
        if e is not None:
            rows.append((e.t_s, e.grade_deg, e.valid))
            labels.append(e.status.name + (f":{e.reason}" if e.reason else ""))
    a = np.array(rows, dtype=float).reshape(-1, 3)
    return {"t": a[:, 0], "grade": a[:, 1], "valid": a[:, 2] > 0.5, "label": np.array(labels)}


def run_fault(
    scenario: str,
    fault: str,
    config: Any,
    seed: int = 0,
    duration_s: float | None = None,
    method: str | None = None,
    clean: dict[str, np.ndarray] | None = None,
    samples: list[Sample] | None = None,
    drive: Any = None,
) -> FaultResult:
    """One scenario with one fault, scored against the truth and the clean run."""
    if drive is None:
        from gradientd.sim import build_drive

        drive = build_drive(scenario, seed, duration_s)
    if samples is None:
        samples = with_wheel_values(config.signals.samples_from_drive(drive), drive)
    if clean is None:
        clean = _stream(samples, config, method)
    faulty, t0, t1 = inject(samples, fault, config.vehicle.forward_gears)
    out = _stream(faulty, config, method)
    truth = np.interp(out["t"], drive.truth.t_s, drive.truth.grade_deg)
    err = np.abs(out["grade"] - truth)
    clean_err = np.abs(np.interp(out["t"], clean["t"], clean["grade"]) - truth)
    clean_valid = np.interp(out["t"], clean["t"], clean["valid"].astype(float)) > 0.5
    inside = (out["t"] >= t0) & (out["t"] < t1)
    # rows just past the window are the fault's too (its samples are in the filter window)
    span = inside | ((out["t"] >= t1) & (out["t"] < t1 + 1.0))
    clean_grade = np.interp(out["t"], clean["t"], clean["grade"])
    # the error the fault caused: against the clean run's estimate where it was VALID,
    # against the truth where it was not
    caused = np.where(clean_valid, np.abs(out["grade"] - clean_grade), err)
    esc = span & out["valid"] & (caused > 1.0) & (err > 1.0)
    worse = span & out["valid"] & (err > 1.0) & (clean_err <= 1.0)
    return FaultResult(
        scenario,
        fault,
        int(np.sum(inside & out["valid"])),
        int(np.sum(esc)),
        float(np.max(err[esc])) if esc.any() else 0.0,
        dict(Counter(out["label"][inside].tolist())),
        int(np.sum(worse)),
        float(np.max(np.where(span & out["valid"], caused, 0.0))) if span.any() else 0.0,
    )


def status_name(s: Status) -> str:
    return s.name
