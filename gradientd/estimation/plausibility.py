"""Cross-signal plausibility (issue #15 item 2): inputs that contradict each other.

Each input is range-checked alone when it is accepted; these checks hold them against each
other and against physics, at every speed sample where an estimate could be VALID
(forward gear, at or above the speed gate, outside a shift hold-off). A failed check
makes the row IMPLAUSIBLE_INPUT with the check's name as Estimate.reason, and the
flat-road prediction is not made (the lag-matched filter restarts, with warm-up, once the
inputs agree again): a contradicting input never gives a VALID estimate.

    wheel_speeds     the single wheels (Sample.values): the speed is their median (one
                     faulty sensor does not move it), a frozen wheel left out; fewer
                     than all but one within tolerance of the median (two of two, three
                     of four), or two frozen, is implausible
    engine_speed     engine speed below a running engine's, or above the engine's max_rpm,
                     while in gear at speed
    turbine_speed    gearbox input speed above what any engine can turn it
    converter_ratio  converter speed ratio turbine / engine above max_converter_speed_ratio
    gear_ratio       gearbox input speed (or, on an automatic without it, engine speed) not
                     what the wheel speed through the reported gear's ratio gives
    torque_envelope  engine torque outside the engine's envelope at its speed:
                     min(max_torque_nm, max_power_kw / omega) plus a margin; overrun drag
                     beyond -(0.35 max torque)
    brake_with_drive a brake pressure while the engine drives hard (issue #25: a pressure
                     stuck on); the front end keeps the brake suspect until it reads
                     released (gradientd.estimation.frontend_row, frontend_batch)
    cvt_ratio        (gradientd.estimation.frontend) a CVT's ratio outside cvt_ratio_range

Thresholds: ``estimator.plausibility:`` (gradientd.model.plausibility_settings); the
engine envelope: ``vehicle.engine`` (a generous default without it).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from gradientd.model.plausibility_settings import EngineEnvelope, PlausibilitySettings

__all__ = ["WheelCheck", "check_row", "max_torque_nm", "max_torque_nm_array", "torque_limits"]

_RPM_TO_RAD_S = 2.0 * math.pi / 60.0


class WheelCheck:
    """The single wheels' speeds (Sample.values) to one vehicle speed, and whether they agree.

    The speed is the wheels' median (the mean of the middle two of four): one faulty
    sensor, at 0 or drifting, does not move it, where it would move the plain mean by a
    quarter of its error and the measured acceleration with it. The wheels agree when
    all but at most one (of three or more) are within tolerance of the median (and not at
    the sample where a wheel leaves or rejoins them, which steps the median). A wheel
    whose value has not changed for `frozen_s` while the median moved, at some time, by
    more than `frozen_mps` is frozen (a stuck sensor repeats its last value): while it sits among
    the middle wheels (the car's speed passing its value) the median is not the car's
    and the wheels do not agree; two frozen wheels never agree.
    """

    __slots__ = (
        "_changed_s",
        "_last",
        "_med_at_change",
        "_outliers",
        "frozen_mps",
        "frozen_s",
        "p",
    )

    def __init__(self, p: PlausibilitySettings, frozen_s: float = 0.1, frozen_mps: float = 0.1):
        self.p = p
        self.frozen_s = frozen_s
        self.frozen_mps = frozen_mps
        self.reset()

    def reset(self) -> None:
        self._last: list[float] = []
        self._changed_s: list[float] = []
        self._med_at_change: list[float] = []
        self._outliers: tuple[int, ...] = ()

    def step(self, t_s: float, values: Sequence[float], value: float) -> tuple[float, bool]:
        """(speed to use, wheels agree) at t_s."""
        n = len(values)
        if n < 2:
            return value, True
        med = _median(values)
        if med != med:
            return value, False
        if len(self._last) != n:
            self._last = list(values)
            self._changed_s = [t_s] * n
            self._med_at_change = [med] * n
        frozen = []
        for i, w in enumerate(values):
            if w != self._last[i]:
                self._last[i] = w
                self._changed_s[i] = t_s
                self._med_at_change[i] = med
            else:
                # the median has moved away since (it may have come back: the car
                # returning to the speed the sensor froze at is the dangerous moment)
                if abs(med - self._med_at_change[i]) > self.frozen_mps:
                    self._med_at_change[i] = math.inf
                if t_s - self._changed_s[i] >= self.frozen_s and self._med_at_change[i] == math.inf:
                    frozen.append(w)
        tol = self.p.wheel_tolerance_rel * abs(med) + self.p.wheel_tolerance_mps
        outliers = tuple(i for i, w in enumerate(values) if abs(w - med) > tol)
        ok = len(outliers) == 0 or (n >= 3 and len(outliers) == 1)
        if outliers != self._outliers:
            # a wheel leaves or joins the agreeing ones: the median steps by up to half
            # the spread of the middle wheels; one row without an estimate restarts the
            # filter so the step does not enter its window
            self._outliers = outliers
            ok = False
        if frozen:
            # a frozen wheel among the middle ones (as the car's speed passes its value)
            # moves the median: no estimate until it is an outlier again
            s = sorted(values)
            middle = s[(n - 1) // 2 : n // 2 + 1]
            ok = ok and len(frozen) == 1 and frozen[0] not in middle
        return med, ok


def _median(values: Sequence[float]) -> float:
    s = sorted(values)
    n = len(s)
    return s[n // 2] if n % 2 else 0.5 * (s[n // 2 - 1] + s[n // 2])


def max_torque_nm(engine: EngineEnvelope, engine_rpm: float) -> float:
    """The most torque the engine gives at engine_rpm (its torque and its power limit),
    N*m; 0 rpm (not known): the torque limit alone."""
    omega = engine_rpm * _RPM_TO_RAD_S
    if omega > 1.0:
        return min(engine.max_torque_nm, engine.max_power_kw * 1000.0 / omega)
    return engine.max_torque_nm


def max_torque_nm_array(engine: EngineEnvelope, engine_rpm: np.ndarray) -> np.ndarray:
    """`max_torque_nm` on an array of engine speeds."""
    omega = np.asarray(engine_rpm, dtype=float) * _RPM_TO_RAD_S
    cap = engine.max_power_kw * 1000.0 / np.where(omega > 1.0, omega, 1.0)
    return np.where(omega > 1.0, np.minimum(engine.max_torque_nm, cap), engine.max_torque_nm)


def torque_limits(engine: EngineEnvelope, engine_rpm: float, margin: float) -> tuple[float, float]:
    """(lowest, highest) plausible ECU torque at engine_rpm, N*m."""
    hi = engine.max_torque_nm
    omega = engine_rpm * _RPM_TO_RAD_S
    if omega > 1.0:
        hi = min(hi, engine.max_power_kw * 1000.0 / omega)
    return -(0.35 * engine.max_torque_nm + 20.0), hi * (1.0 + margin) + 20.0


def check_row(
    p: PlausibilitySettings,
    engine: EngineEnvelope,
    checks: frozenset[str],
    expected_input_rpm: float,
    engine_rpm: float,
    input_rpm: float,
    torque_nm: float,
    converter: bool,
    brake_bar: float = 0.0,
) -> str:
    """The first failed check's name, "" when the inputs agree.

    expected_input_rpm: wheel speed through the gear's ratio and the final drive (NaN for
    a CVT, whose ratio is measured from these very speeds); engine_rpm / input_rpm: the
    mapped speeds (NaN when not mapped); converter: an automatic's converter between them;
    brake_bar: the brake pressure (0 where only a switch is mapped: never implausible).
    """
    running = p.min_running_rpm <= engine_rpm <= engine.max_rpm * 1.1
    if "engine_speed" in checks and engine_rpm == engine_rpm and not running:
        return "engine_speed"
    if "turbine_speed" in checks and input_rpm == input_rpm and input_rpm > engine.max_rpm * 1.2:
        return "turbine_speed"
    both = input_rpm == input_rpm and engine_rpm == engine_rpm
    if (
        converter
        and "converter_ratio" in checks
        and both
        and input_rpm > p.max_converter_speed_ratio * engine_rpm
    ):
        return "converter_ratio"
    if "gear_ratio" in checks and expected_input_rpm == expected_input_rpm:
        if input_rpm == input_rpm:
            tol = p.input_speed_tolerance_rel * expected_input_rpm + p.input_speed_tolerance_rpm
            if abs(input_rpm - expected_input_rpm) > tol:
                return "gear_ratio"
        elif converter and engine_rpm == engine_rpm:
            lo, hi = p.engine_speed_ratio
            if not lo * expected_input_rpm <= engine_rpm <= hi * expected_input_rpm + 300.0:
                return "gear_ratio"
    # the engine's speed for its envelope: mapped, else the wheels' through the gear
    rpm = engine_rpm if engine_rpm == engine_rpm else expected_input_rpm
    rpm = rpm if rpm == rpm else 0.0
    if "torque_envelope" in checks:
        lo, hi = torque_limits(engine, rpm, p.torque_margin)
        if not lo <= torque_nm <= hi:
            return "torque_envelope"
    if (
        "brake_with_drive" in checks
        and brake_bar > p.brake_drive_min_bar
        and torque_nm > p.brake_drive_torque_rel * max_torque_nm(engine, rpm)
    ):
        return "brake_with_drive"
    return ""
