"""The fault types of the fault matrix (issue #25 item 4): what each one corrupts, how,
from when, and whether the mapped signals can see it at all.

A fault acts on one logical input (`Signal`, estimator units: m/s, N*m, rpm, bar, m/s^2,
gear codes) from an onset inside the drive for a duration, the same way on the Sample
stream (gradientd.evaluation.fault_matrix) and on the drive's signals before they are
encoded as CAN frames (gradientd.evaluation.fault_can): `apply_fault` works on the
arrays of one input (`Channel`). The learned-state faults (target None) are a restart at
the onset from a plausible but wrong state file (`faulty_state`).

Observability is declared per fault type, with and without the ESC accelerometer, with
the reason: a fault the mapped signals cannot tell from a real car (torque +10 % without
an accelerometer is a heavier car) is scored on whether its error stays within the
uncertainty gradientd reports, not on being detected.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace

import numpy as np

from gradientd.samples import Signal

__all__ = [
    "FAULT_TYPES",
    "Channel",
    "FaultType",
    "Seen",
    "apply_fault",
    "fault_window",
    "faulty_state",
]

MPH_PER_KMH = 1.0 / 1.609344
KMH_PER_MPS = 3.6


@dataclass(frozen=True)
class Channel:
    """The samples of one logical input: times, values (NaN: the sender says invalid)
    and, for vehicle_speed from several wheel signals, the single wheels (n, k)."""

    t_s: np.ndarray
    value: np.ndarray
    wheels: np.ndarray | None = None


@dataclass(frozen=True)
class Seen:
    """Whether the mapped signals make a fault observable, and why (or why not)."""

    observable: bool
    reason: str


@dataclass(frozen=True)
class FaultType:
    """One fault: its target, its kind and named parameters, its onset (a share of the
    drive, moved on to the first moment the car drives at speed) and duration, and its
    observability with and without the accelerometer (None: needs the accelerometer)."""

    name: str
    target: Signal | None  # None: the learned state (a restart from a wrong state file)
    kind: str
    what: str
    seen: tuple[Seen, Seen | None]  # with the accelerometer, without it (None: n/a)
    params: Mapping[str, float] = field(default_factory=dict)
    onset_frac: float = 0.3
    duration_s: float = 60.0  # math.inf: to the end of the drive
    needs_wheels: bool = False  # acts on one wheel: only where single wheels are mapped

    def param(self, key: str) -> float:
        return float(self.params[key])

    @property
    def with_accel(self) -> Seen:
        return self.seen[0]

    @property
    def without_accel(self) -> Seen | None:
        return self.seen[1]

    def observability(self, accel: bool) -> Seen | None:
        return self.seen[0] if accel else self.seen[1]

    @property
    def suspects(self) -> frozenset[Signal]:
        """The inputs a correct isolation names (none for the learned state)."""
        return frozenset() if self.target is None else frozenset({self.target})


def fault_window(fault: FaultType, t_s: np.ndarray, speed_mps: np.ndarray,
                 moving_mps: float = 10.0) -> tuple[float, float]:  # fmt: skip
    """(onset, end) in drive time: onset_frac of the drive, moved on to the first truth
    sample at or above `moving_mps` (a fault while parked says nothing), for duration_s."""
    t0 = float(t_s[0] + fault.onset_frac * (t_s[-1] - t_s[0]))
    later = np.flatnonzero((t_s >= t0) & (np.abs(speed_mps) >= moving_mps))
    onset = float(t_s[later[0]]) if later.size else t0
    return onset, onset + fault.duration_s


# ------------------------------------------------------------------ the transforms


def _frozen_value(x: np.ndarray, i0: int) -> float:
    """The value the input holds from sample i0 on: its last finite one (a sensor freezes
    at what it last said)."""
    finite = np.flatnonzero(np.isfinite(x[: i0 + 1]))
    return float(x[finite[-1]]) if finite.size else math.nan


def _scalar(fault: FaultType, kind: str, ch_t: np.ndarray, x: np.ndarray, on: np.ndarray,
            onset_s: float, rng: np.random.Generator, n_gears: int,
            bounds: tuple[float, float]) -> np.ndarray:  # fmt: skip
    """One column of values with the fault applied where `on`."""
    y = x.copy()
    n = int(on.sum())
    p = fault.param
    if kind == "stuck":  # a stuck sender still says valid: NaN too
        y[on] = p("value")
    elif kind == "frozen":
        y[on] = _frozen_value(x, int(np.flatnonzero(on)[0]))
    elif kind == "scale":
        y[on] = x[on] * p("factor")
    elif kind == "offset":
        y[on] = x[on] + p("offset")
    elif kind == "drift":  # grows linearly from the onset
        y[on] = x[on] + p("rate_per_s") * (ch_t[on] - onset_s)
    elif kind == "delay":  # each sample says what the input was delay_s earlier (held)
        j = np.searchsorted(ch_t, ch_t - p("delay_s"), side="right") - 1
        y[on] = x[np.clip(j, 0, x.size - 1)[on]]
    elif kind == "noise":
        y[on] = x[on] + rng.normal(0.0, p("sigma"), n)
    elif kind == "saturate":
        y[on] = np.clip(x[on], fault.params.get("lo", -math.inf), fault.params.get("hi", math.inf))
    elif kind == "garbage":  # random words over the signal's range, flagged valid
        y[on] = rng.uniform(max(bounds[0], -1e6), min(bounds[1], 1e6), n)
    elif kind == "gear_shift":  # forward gears one up / down; N, R, shifting untouched
        g = x[on]
        fwd = g >= 1
        g[fwd] = np.clip(g[fwd] + p("delta"), 1, n_gears)
        y[on] = g
    elif kind == "gear_first":
        g = x[on]
        g[g >= 1] = 1.0
        y[on] = g
    else:
        raise ValueError(f"unknown fault kind {kind!r}")
    if kind not in ("gear_shift", "gear_first"):
        keep = np.isfinite(y)
        y[keep] = np.clip(y[keep], bounds[0], bounds[1])  # what the DBC field can carry
    return y


def apply_fault(fault: FaultType, ch: Channel, onset_s: float, end_s: float, *, seed: int = 0,
                n_gears: int = 5,
                bounds: tuple[float, float] = (-math.inf, math.inf)) -> Channel:  # fmt: skip
    """`ch` with `fault` applied to its samples in [onset_s, end_s); `bounds`: the range
    the input's DBC signal can carry (estimator units), values are clipped to it."""
    if fault.target is None:
        raise ValueError(f"{fault.name} is a learned-state fault (faulty_state)")
    on = (ch.t_s >= onset_s) & (ch.t_s < end_s)
    if not on.any():
        return ch
    rng = np.random.default_rng(seed)
    if ch.wheels is not None and ch.wheels.ndim == 2 and ch.wheels.shape[1] > 0:
        wheels = ch.wheels.copy()
        if fault.kind in ("wheel_zero", "wheel_frozen"):
            k = int(fault.param("wheel"))
            kind = "stuck" if fault.kind == "wheel_zero" else "frozen"
            one = replace(fault, params={"value": 0.0})
            wheels[:, k] = _scalar(one, kind, ch.t_s, wheels[:, k], on, onset_s, rng, n_gears,
                                   bounds)  # fmt: skip
        else:
            for k in range(wheels.shape[1]):  # noise independent per wheel
                wheels[:, k] = _scalar(fault, fault.kind, ch.t_s, wheels[:, k], on, onset_s,
                                       rng, n_gears, bounds)  # fmt: skip
        value = np.where(on, wheels.mean(axis=1), ch.value)  # the codec's plain mean
        return Channel(ch.t_s, value, wheels)
    if fault.needs_wheels:
        return ch
    value = _scalar(fault, fault.kind, ch.t_s, ch.value, on, onset_s, rng, n_gears, bounds)
    return Channel(ch.t_s, value, None)


def faulty_state(fault: FaultType, values: Mapping[str, float], *, fresh: Mapping[str, float],
                 donor: Mapping[str, float] | None = None) -> dict[str, float]:  # fmt: skip
    """The learned state a restart at the onset is given: `values` (what the method had
    learned by then) made plausibly wrong. `fresh`: a new estimator's own learned values
    (its priors: the config's sigma); `donor`: another car's state, same config."""
    out = dict(values)
    if fault.kind == "state_offset":
        out["accel_offset_mps2"] = out["accel_offset_mps2"] + fault.param("delta_mps2")
        out["accel_offset_var"] = float(fresh["accel_offset_var"])  # the config's sigma
    elif fault.kind == "state_mass":
        for key in ("mass_ratio", "fallback_mass_ratio"):
            if key in out:
                out[key] = out[key] * fault.param("factor")
    elif fault.kind == "state_other_car":
        if donor is None:
            raise ValueError("state_other_car needs the other car's state")
        out = dict(donor)
    else:
        raise ValueError(f"{fault.name} is not a learned-state fault")
    return out


# ------------------------------------------------------------------ the fault types

V, T, G, B, S = (Signal.VEHICLE_SPEED, Signal.ENGINE_TORQUE, Signal.GEAR,
                 Signal.BRAKE_PRESSURE, Signal.BRAKE_SWITCH)  # fmt: skip
E, TU, A, R = (Signal.ENGINE_SPEED, Signal.TURBINE_SPEED, Signal.LONGITUDINAL_ACCEL,
               Signal.GEAR_RATIO)  # fmt: skip


def _both(reason: str) -> tuple[Seen, Seen | None]:
    return (Seen(True, reason), Seen(True, reason))


def _kin_only(with_reason: str, without_reason: str) -> tuple[Seen, Seen | None]:
    """Observable through the accelerometer's kinematic grade only."""
    return (Seen(True, with_reason), Seen(False, without_reason))


def _accel(reason: str) -> tuple[Seen, Seen | None]:
    """A fault of (or needing) the accelerometer: not applicable without it."""
    return (Seen(True, reason), None)


RATIO = "engine/turbine speed against wheel speed x the reported gear ratio, in every gear"
WHEELS = "the wheels against each other (three agree)"
FB_KIN = "force-balance grade against the kinematic grade (accelerometer - dv/dt)"
FB_JUMP = (
    "the force-balance grade jumps by the missing/extra brake force at each application, "
    "faster per metre than a road's vertical curvature allows"
)
OVERLAP = "brake pressure while accelerating on positive torque (brake-throttle overlap)"
HEAVIER = "a car of another mass: only mass learning over throttle steps sees it, not in 1 s"
LASTING = "a lasting extra force: a resistance bias or a slope, not separable in 1 s"
HP = "the accelerometer's fast part against dv/dt's fast part"
_F: list[FaultType] = [
    # vehicle speed / wheel speeds
    FaultType("wheel_zero", V, "wheel_zero", "front-left wheel speed at 0", seen=_both(WHEELS),
              params={"wheel": 0}, needs_wheels=True),
    FaultType("wheel_frozen", V, "wheel_frozen", "rear-right wheel speed frozen",
              seen=_both(WHEELS + ": one stops moving"), params={"wheel": 3}, needs_wheels=True),
    FaultType("speed_frozen", V, "frozen", "every wheel speed frozen",
              seen=_both(RATIO + "; dv/dt 0 against the accelerometer")),
    FaultType("speed_kmh_as_mph", V, "scale", "km/h read as mph (x1.609)", seen=_both(RATIO),
              params={"factor": 1.0 / MPH_PER_KMH}),
    FaultType("speed_mph_as_kmh", V, "scale", "mph read as km/h (x0.621)", seen=_both(RATIO),
              params={"factor": MPH_PER_KMH}),
    FaultType("speed_mps_as_kmh", V, "scale", "m/s read as km/h (x0.278)", seen=_both(RATIO),
              params={"factor": 1.0 / KMH_PER_MPS}),
    FaultType("speed_delay_0.2s", V, "delay", "every wheel speed 0.2 s late",
              seen=_kin_only("lag of dv/dt behind the accelerometer",
                          "a 0.2 s lag is a 1-3 % ratio transient: within the converter's "
                          "slip and the filters' own lag"),
              params={"delay_s": 0.2}),
    FaultType("speed_noise_burst", V, "noise", "wheel speeds +/-1 m/s noise for 5 s",
              seen=_both(WHEELS + "; jerk"), params={"sigma": 1.0}, duration_s=5.0),
    FaultType("speed_saturated_60kmh", V, "saturate", "wheel speeds saturate at 60 km/h",
              seen=_both(RATIO), params={"hi": 60.0 / KMH_PER_MPS}, duration_s=120.0),
    # engine torque
    FaultType("torque_sign_flip", T, "scale", "engine torque sign flipped",
              seen=_both("torque sign against acceleration in gear, off the brake"),
              params={"factor": -1.0}),
    FaultType("torque_frozen", T, "frozen", "engine torque frozen",
              seen=_both("frozen while engine speed and acceleration change")),
    FaultType("torque_zero", T, "stuck", "engine torque 0 N*m",
              seen=_both("0 N*m while the engine pulls in gear: frozen, and against acceleration"),
              params={"value": 0.0}),
    FaultType("torque_x2", T, "scale", "engine torque x2", params={"factor": 2.0},
              seen=_kin_only(FB_KIN, "a car of half the mass; " + HEAVIER)),
    FaultType("torque_x0.5", T, "scale", "engine torque x0.5", params={"factor": 0.5},
              seen=_kin_only(FB_KIN, "a car of twice the mass; " + HEAVIER)),
    FaultType("torque_plus10pct", T, "scale", "engine torque +10 %", params={"factor": 1.1},
              seen=_kin_only(FB_KIN, "a heavier car (the issue's own example); " + HEAVIER)),
    FaultType("torque_offset_40nm", T, "offset", "engine torque +40 N*m",
              params={"offset": 40.0}, seen=_kin_only(FB_KIN, LASTING)),
    FaultType("torque_drift", T, "drift", "engine torque drifting +1 N*m/s for 120 s",
              params={"rate_per_s": 1.0}, duration_s=120.0, seen=_kin_only(FB_KIN, LASTING)),
    FaultType("torque_delay_1s", T, "delay", "engine torque 1 s late", params={"delay_s": 1.0},
              seen=_both("the force-balance grade jumps by each throttle step for 1 s, faster "
                      "per metre than a road allows; with the accelerometer " + FB_KIN)),
    FaultType("torque_3000", T, "stuck", "engine torque 3,000 N*m", params={"value": 3000.0},
              seen=_both("beyond the engine's envelope")),
    FaultType("torque_saturated_250nm", T, "saturate", "engine torque saturates at 250 N*m",
              params={"hi": 250.0}, duration_s=120.0,
              seen=_kin_only(FB_KIN, "a flat torque while the engine accelerates is also a "
                          "torque-limited engine; lasts seconds per acceleration")),
    # gear
    FaultType("gear_first", G, "gear_first", "gear says 1 whatever is engaged", seen=_both(RATIO)),
    FaultType("gear_up", G, "gear_shift", "gear one higher than engaged", seen=_both(RATIO),
              params={"delta": 1}),
    FaultType("gear_down", G, "gear_shift", "gear one lower than engaged", seen=_both(RATIO),
              params={"delta": -1}),
    FaultType("gear_frozen", G, "frozen", "gear frozen (seen from the next shift on)",
              seen=_both(RATIO)),
    # brake pressure, brake switch
    FaultType("brake_stuck_15bar", B, "stuck", "brake pressure stuck at 15 bar",
              seen=_both(OVERLAP), params={"value": 15.0}),
    FaultType("brake_stuck_5bar", B, "stuck", "brake pressure stuck at 5 bar",
              seen=_both(OVERLAP), params={"value": 5.0}),
    FaultType("brake_zero", B, "stuck", "brake pressure 0 (while braking)", seen=_both(FB_JUMP),
              params={"value": 0.0}, duration_s=120.0),
    FaultType("brake_x2", B, "scale", "brake pressure x2", seen=_both(FB_JUMP),
              params={"factor": 2.0}, duration_s=120.0),
    FaultType("brake_delay_0.5s", B, "delay", "brake pressure 0.5 s late", seen=_both(FB_JUMP),
              params={"delay_s": 0.5}, duration_s=120.0),
    FaultType("brake_noise_burst", B, "noise", "brake pressure +/-5 bar noise for 5 s",
              seen=_both(OVERLAP), params={"sigma": 5.0}, duration_s=5.0),
    FaultType("brake_saturated_10bar", B, "saturate", "brake pressure saturates at 10 bar",
              seen=_both(FB_JUMP), params={"hi": 10.0}, duration_s=120.0),
    FaultType("brake_switch_stuck_off", S, "stuck", "brake switch stuck released",
              seen=_both("deceleration beyond drag, rolling and engine braking: " + FB_JUMP),
              params={"value": 0.0}, duration_s=120.0),
    FaultType("brake_switch_stuck_on", S, "stuck", "brake switch stuck pressed",
              seen=_both("pressed while accelerating on positive torque (and the output is "
                      "BRAKE_NO_PRESSURE: no number)"), params={"value": 1.0}),
    # engine speed, turbine (gearbox input) speed
    FaultType("engine_speed_x2", E, "scale", "engine speed x2", params={"factor": 2.0},
              seen=_both("engine against turbine speed (converter) and " + RATIO)),
    FaultType("engine_speed_x0.5", E, "scale", "engine speed x0.5", params={"factor": 0.5},
              seen=_both("engine against turbine speed (converter) and " + RATIO)),
    FaultType("engine_speed_frozen", E, "frozen", "engine speed frozen", seen=_both(RATIO)),
    FaultType("engine_speed_zero", E, "stuck", "engine speed 0 while driving",
              seen=_both("a stopped engine cannot drive"), params={"value": 0.0}),
    FaultType("turbine_x0.5", TU, "scale", "turbine speed halved", seen=_both(RATIO),
              params={"factor": 0.5}),
    FaultType("turbine_frozen", TU, "frozen", "turbine speed frozen", seen=_both(RATIO)),
    FaultType("turbine_16000", TU, "stuck", "turbine speed 16,000 rpm",
              seen=_both("beyond the engine's speed"), params={"value": 16000.0}),
    # the ESC accelerometer, its valid flag set
    FaultType("accel_stuck_20", A, "stuck", "accelerometer pinned at +20 m/s^2, valid",
              seen=_accel("|f_x| beyond any road car's 1.2 g"), params={"value": 20.0}),
    FaultType("accel_offset_0.5", A, "offset", "accelerometer +0.5 m/s^2",
              seen=_accel(FB_KIN + ": 2.9 deg apart"), params={"offset": 0.5}),
    FaultType("accel_offset_0.3", A, "offset", "accelerometer +0.3 m/s^2",
              seen=_accel(FB_KIN + ": 1.7 deg apart"), params={"offset": 0.3}),
    FaultType("accel_gain_1.3", A, "scale", "accelerometer x1.3",
              seen=_accel(HP + ": gain 1.3"), params={"factor": 1.3}),
    FaultType("accel_sign_flip", A, "scale", "accelerometer sign flipped (rearward positive)",
              seen=_accel(HP + ": gain -1"), params={"factor": -1.0}),
    FaultType("accel_delay_0.5s", A, "delay", "accelerometer 0.5 s late",
              seen=_accel(HP + ": lag 0.5 s"), params={"delay_s": 0.5}),
    FaultType("accel_frozen", A, "frozen", "accelerometer frozen, valid",
              seen=_accel(HP + ": gain 0")),
    FaultType("accel_zero", A, "stuck", "accelerometer 0, valid", seen=_accel(HP + ": gain 0"),
              params={"value": 0.0}),
    FaultType("accel_garbage_valid", A, "garbage", "accelerometer random over its range, "
              "valid flag set", seen=_accel(HP + ": no correlation; |f_x| beyond 1.2 g")),
    FaultType("accel_drift", A, "drift", "accelerometer drifting +0.005 m/s^2/s for 120 s",
              seen=_accel(FB_KIN + ": 1 deg apart after 34 s"), params={"rate_per_s": 0.005},
              duration_s=120.0),
    FaultType("accel_noise_burst", A, "noise", "accelerometer +/-3 m/s^2 noise for 5 s",
              seen=_accel(HP + ": low correlation; jerk"), params={"sigma": 3.0}, duration_s=5.0),
    FaultType("accel_saturated_1.5", A, "saturate", "accelerometer saturates at +/-1.5 m/s^2",
              seen=_accel(HP + ": flat while dv/dt goes on"), params={"lo": -1.5, "hi": 1.5},
              duration_s=120.0),
    # a CVT's ratio signal
    FaultType("cvt_ratio_x2", R, "scale", "CVT ratio x2", params={"factor": 2.0},
              seen=_both("primary pulley speed against wheel speed x the reported ratio")),
    FaultType("cvt_ratio_frozen", R, "frozen", "CVT ratio frozen",
              seen=_both("primary pulley speed against wheel speed x the reported ratio")),
    # the learned state file: plausible but wrong (a restart at the onset)
    FaultType("state_accel_offset_0.3", None, "state_offset",
              "restored accelerometer offset +0.3 m/s^2 at the config's own sigma",
              seen=_accel(FB_KIN + ": 1.7 deg apart"), params={"delta_mps2": 0.3},
              duration_s=math.inf),
    FaultType("state_mass_1.8x", None, "state_mass", "restored mass x1.8 (saved seconds ago)",
              params={"factor": 1.8}, duration_s=math.inf,
              seen=_kin_only(FB_KIN, "restored mass x1.8; " + HEAVIER)),
    FaultType("state_mass_0.6x", None, "state_mass", "restored mass x0.6 (saved seconds ago)",
              params={"factor": 0.6}, duration_s=math.inf,
              seen=_kin_only(FB_KIN, "restored mass x0.6; " + HEAVIER)),
    FaultType("state_other_car", None, "state_other_car",
              "the state of another car with the same config (+250 kg, accelerometer "
              "mounted -0.5 deg, bias -0.12 m/s^2)", duration_s=math.inf,
              seen=_kin_only(FB_KIN, "its mass: " + HEAVIER)),
]  # fmt: skip

FAULT_TYPES: dict[str, FaultType] = {f.name: f for f in _F}
assert len(FAULT_TYPES) == len(_F), "fault names must be unique"
