"""The cross-signal plausibility checks' settings (``estimator.plausibility:``) and the
engine's envelope they use: typed, frozen, validated once at config load.

gradientd.estimation.plausibility runs the checks; gradientd.model.params holds the rest
of the estimator's settings and re-exports these.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from gradientd.validate import Section

__all__ = ["PLAUSIBILITY_CHECKS", "EngineEnvelope", "PlausibilitySettings", "parse_plausibility"]


@dataclass(frozen=True)
class EngineEnvelope:
    """The engine's physical limits (``vehicle.engine``): what torque at what speed is possible.

    Used by the cross-signal plausibility checks: a torque above what the engine can give
    at its speed (max_torque_nm, and the power limit max_power_kw / omega) is a fault.
    """

    max_torque_nm: float
    max_power_kw: float
    max_rpm: float


PLAUSIBILITY_CHECKS = (
    "wheel_speeds",
    "engine_speed",
    "turbine_speed",
    "converter_ratio",
    "gear_ratio",
    "torque_envelope",
    "brake_with_drive",
)


@dataclass(frozen=True)
class PlausibilitySettings:
    """Cross-signal plausibility thresholds (gradientd.estimation.plausibility).

    Defaults are wide enough for clean driving on any car (curves, tyre wear, converter
    slip, quantisation) and tight enough that a contradicting input cannot pass.
    """

    checks: frozenset[str] = frozenset(PLAUSIBILITY_CHECKS)
    wheel_tolerance_rel: float = 0.10  # a wheel this far from the median (plus ...)
    wheel_tolerance_mps: float = 1.0  # ... this) is an outlier
    # gearbox input speed vs wheel speed x ratio: within rel x expected + rpm (tyre slip,
    # quantisation; the simulated drives stay within 1.8 % / 30 rpm). Tight on purpose: a
    # frozen input speed 4 % off already moves a slipping converter's mu. Raise it if
    # vehicle.tyre_radius_m is not known to 2 %.
    input_speed_tolerance_rel: float = 0.03
    input_speed_tolerance_rpm: float = 50.0
    # an automatic without input speed: engine / (wheel x ratio) within these (converter)
    engine_speed_ratio: tuple[float, float] = (0.7, 3.0)
    min_running_rpm: float = 300.0  # below: the engine is not running (while in gear)
    max_converter_speed_ratio: float = 1.5  # turbine / engine; overrun stays near 1
    torque_margin: float = 0.10  # over the engine's envelope (ECU torque tolerance)
    # brake_with_drive: a brake pressure above brake_drive_min_bar while the engine gives
    # more than brake_drive_torque_rel of what it can at its speed, for brake_drive_min_s
    # on end. A driver does not brake on load for that long, and cars with a brake
    # override cut the torque when both pedals are pressed; a brake pressure stuck on (or
    # read from another signal) does. The pedals overlap only in a change from one to the
    # other: on the simulator's clean drives up to 0.26 of the envelope with the brake
    # above 2 bar, never for 0.5 s (scripts/brake-drive-survey.py). Once tripped the brake
    # stays suspect until it reads released (<= brake_drive_min_bar): a pressure stuck on
    # is not believed again when the throttle closes.
    brake_drive_min_bar: float = 2.0
    brake_drive_torque_rel: float = 0.2
    brake_drive_min_s: float = 0.5
    # the envelope of a car whose config has no vehicle.engine (generous: any car's)
    default_engine: EngineEnvelope = field(
        default_factory=lambda: EngineEnvelope(1500.0, 600.0, 9000.0)
    )


def parse_plausibility(sec: Section) -> PlausibilitySettings:
    """``estimator.plausibility:`` (every key optional)."""
    d = PlausibilitySettings()
    checks = d.checks
    if "checks" in sec:
        names = sec.strings("checks") if sec.raw("checks") != [] else ()
        for name in names:
            if name not in PLAUSIBILITY_CHECKS:
                raise sec.error(
                    "checks", f"unknown check {name!r} (known: {', '.join(PLAUSIBILITY_CHECKS)})"
                )
        checks = frozenset(names)
    lo_hi = sec.numbers("engine_speed_ratio", list(d.engine_speed_ratio), min_len=2)
    if len(lo_hi) != 2 or not 0.0 < lo_hi[0] < 1.0 < lo_hi[1] <= 10.0:
        raise sec.error("engine_speed_ratio", "expected [low, high] with 0 < low < 1 < high <= 10")
    out = PlausibilitySettings(
        checks=checks,
        wheel_tolerance_rel=sec.number(
            "wheel_tolerance_rel", d.wheel_tolerance_rel, gt=0.0, le=1.0
        ),
        wheel_tolerance_mps=sec.number(
            "wheel_tolerance_mps", d.wheel_tolerance_mps, gt=0.0, le=10.0
        ),
        input_speed_tolerance_rel=sec.number(
            "input_speed_tolerance_rel", d.input_speed_tolerance_rel, gt=0.0, le=0.5
        ),
        input_speed_tolerance_rpm=sec.number(
            "input_speed_tolerance_rpm", d.input_speed_tolerance_rpm, gt=0.0, le=2000.0
        ),
        engine_speed_ratio=(lo_hi[0], lo_hi[1]),
        min_running_rpm=sec.number("min_running_rpm", d.min_running_rpm, ge=0.0, le=2000.0),
        max_converter_speed_ratio=sec.number(
            "max_converter_speed_ratio", d.max_converter_speed_ratio, gt=1.0, le=5.0
        ),
        torque_margin=sec.number("torque_margin", d.torque_margin, ge=0.0, le=1.0),
        brake_drive_min_bar=sec.number(
            "brake_drive_min_bar", d.brake_drive_min_bar, gt=0.0, le=50.0
        ),
        brake_drive_torque_rel=sec.number(
            "brake_drive_torque_rel", d.brake_drive_torque_rel, gt=0.0, le=1.5
        ),
        brake_drive_min_s=sec.number("brake_drive_min_s", d.brake_drive_min_s, ge=0.0, le=60.0),
    )
    sec.finish()
    return out
