"""The input a failed check stops trusting (issue #25): Estimate.suspect, which the output
frame's SuspectSignal, the metrics and replay's CSV name.

Only checks whose failure points at one input name one. The others relate several, and
naming one of them would be a guess: gear_ratio (the reported gear, the gearbox input
speed and the wheel speed: a halved turbine speed reads like the next gear up),
converter_ratio (turbine against engine speed), cvt_ratio (a ratio measured from two
speeds) and accel_force_balance (the accelerometer against the force balance's torque,
gear and brake, until the disagreement isolates the accelerometer: gradientd.estimation.
fusion_checks). Their reason is still counted in gradientd_implausible_estimates_total.
"""

from __future__ import annotations

from gradientd.samples import Signal

__all__ = ["SUSPECT_BY_REASON"]

SUSPECT_BY_REASON: dict[str, Signal] = {
    # the single wheels disagree (one frozen, at 0, far off): the vehicle speed from them
    "wheel_speeds": Signal.VEHICLE_SPEED,
    # below a running engine's or above its max_rpm while driving in gear
    "engine_speed": Signal.ENGINE_SPEED,
    # above what any engine can turn the gearbox input
    "turbine_speed": Signal.TURBINE_SPEED,
    # outside the engine's envelope at its speed
    "torque_envelope": Signal.ENGINE_TORQUE,
    # a pressure while the engine drives hard: the brake is held suspect until released
    "brake_with_drive": Signal.BRAKE_PRESSURE,
}
