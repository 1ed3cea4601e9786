"""The accelerometer's calibration for the fusion method, from recorded drives (issue #13).

What the fusion method cannot tell apart online is a constant accelerometer offset o
(mounting angle g sin(d) plus the sensor's bias) from a constant resistance bias (a
steady headwind, a wet road): both are the same reading. On the calibration drives the
resistance is the calibrated one (the coastdown fit of `gradientd calibrate` was made on
such drives, in still air) and the mass is the weighed one, so there the force balance
pins the gradient and the offset becomes observable; so do the body's pitch gain, the
sensor's delay behind the wheel speeds and the tyres' slip compliance.

`calibrate_accelerometer` runs the fusion method itself over the drives, one after the
other with what it learned carried on (as gradientd.service.state would across drives), with
calibration priors: a wide offset, pitch, delay and slip; a tight resistance bias and
mass. On a drive on a road known to be level (`--level`, as for the inclinometer's
zero in `gradientd calibrate`) the gradient is 0, not estimated, so the offset comes from
the accelerometer and the wheel speeds alone; the level drives go last, and the offset
comes from them only (re-opened at the first of them: on a gradient it is seen only
through the force balance, with the resistance model's errors). Every level-road test
counts: the coastdown and braking runs are on the level too (`gradientd calibrate`
passes them as level drives). The offset is not forgotten during the calibration: it is
the mean over all the level drives (a sensor's turn-on bias differs from drive to drive;
one drive alone is off by that), not the last minute's. What it learned is the
`estimator.fusion:` block of the car's config:

    python -m gradientd.commands.calibrate_fusion --config CAR.yaml --level LOG \
        [--drive LOG ...]

prints it (logs: candump/ASC/BLF/TRC through the config's DBC and signal map, or sample
CSV, as `gradientd calibrate` reads them). Never the simulator's truth. A later
`gradientd calibrate` (issue #13 item 4) takes this in.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass

from gradientd.estimation.fusion import FusionMethod, FusionOptions
from gradientd.model.params import EstimatorSettings, VehicleParams
from gradientd.samples import Sample

__all__ = ["AccelCalibration", "calibrate_accelerometer"]


@dataclass(frozen=True)
class AccelCalibration:
    """The learned constants with their one-sigma, and how much data taught them."""

    accel_offset_mps2: float
    accel_offset_std_mps2: float
    pitch_deg_per_mps2: float
    pitch_std_deg_per_mps2: float
    accel_delay_s: float
    accel_delay_std_s: float
    tyre_slip_per_mps2: float
    tyre_slip_std_per_mps2: float
    updates: int  # kinematic updates (one per window)
    fused_updates: int  # of them with the force balance

    def yaml(self) -> str:
        """The `estimator.fusion:` keys (a floor on each one-sigma: what drifts between
        drives and what the calibration drives could not show)."""
        floor = {"accel_offset_std_mps2": 0.01, "pitch_std_deg_per_mps2": 0.03,
                 "accel_delay_std_s": 0.01, "tyre_slip_std_per_mps2": 0.001}  # fmt: skip
        lines = [
            f"  fusion:  # {self.updates} updates, {self.fused_updates} with the force balance"
        ]
        for f in dataclasses.fields(self):
            if f.name in ("updates", "fused_updates"):
                continue
            value = getattr(self, f.name)
            value = max(value, floor[f.name]) if f.name in floor else value
            lines.append(f"    {f.name}: {value:.4g}")
        return "\n".join(lines)


def _calibration_options(base: FusionOptions) -> FusionOptions:
    return dataclasses.replace(
        base,
        accel_offset_std_mps2=0.3,  # a mounting angle up to ~2 deg
        # No forgetting: the config wants the car's offset, the mean over every
        # calibration drive, not the last minute's. With the online filter's drift the
        # estimate follows a moving window of a minute or two, and there the residual
        # model errors of the manoeuvres (pitch under braking differs from squat under
        # traction on a real suspension, anti-dive vs anti-squat; tyre slip; the brake
        # model) do not average out: a braking test's last stops pulled it by 0.005 m/s^2.
        # Between drives the sensor's turn-on bias differs (a few mg on a MEMS part):
        # every level drive then counts, not only the last one.
        accel_offset_drift_mps2_per_sqrt_h=0.0,
        pitch_std_deg_per_mps2=0.5,
        accel_delay_std_s=0.08,
        tyre_slip_std_per_mps2=0.01,
        bias_std_mps2=0.005,  # the calibrated resistance, in still air
        bias_drift_mps2_per_sqrt_s=0.0002,
        bias_speed_std_per_s=0.0002,
        mass_std_kg=20.0,  # the weighed car
        mass_change_std_kg=0.0,
    )


def _ordinary_options(base: FusionOptions, offset: tuple[float, float]) -> FusionOptions:
    """Ordinary drives (gradientd.calibration.gnss_fit): the offset known from the GNSS
    gradient (value, one-sigma), the resistance as calibrated from such drives (wind on
    some days: the bias as wide as the method's own prior), the mass with people in it."""
    return dataclasses.replace(
        _calibration_options(base),
        accel_offset_mps2=offset[0],
        accel_offset_std_mps2=offset[1],
        bias_std_mps2=base.bias_std_mps2,
        bias_drift_mps2_per_sqrt_s=base.bias_drift_mps2_per_sqrt_s,
        bias_speed_std_per_s=base.bias_speed_std_per_s,
        mass_std_kg=base.mass_std_kg,
    )


def calibrate_accelerometer(
    drives: Sequence[Sequence[Sample]],
    vehicle: VehicleParams,
    settings: EstimatorSettings,
    level: Sequence[bool] | None = None,
    offset_prior: tuple[float, float] | None = None,
) -> AccelCalibration:
    """Learn the accelerometer's constants from calibration drives (see the module doc).

    level[i]: drive i is on a road known to be level (the gradient is then 0, not
    estimated: the offset needs no force balance at all); default: all of them.
    offset_prior: ordinary drives instead, the offset (value, one-sigma) known from
    elsewhere (the GNSS gradient): pitch, delay and slip are learned with it."""
    from gradientd.estimation.frontend import Estimator

    base = settings.options if isinstance(settings.options, FusionOptions) else FusionOptions()
    options = (
        _calibration_options(base)
        if offset_prior is None
        else _ordinary_options(base, offset_prior)
    )
    st = dataclasses.replace(settings, method="fusion", options=options)
    learned: dict[str, float] | None = None
    updates = fused = 0
    flags = [True] * len(drives) if level is None else [bool(x) for x in level]
    for k, samples in enumerate(drives):
        method = FusionMethod(vehicle, st)
        est = Estimator(vehicle, st, method)  # (it resets the method: restore after)
        if learned is not None:
            if flags[k] and not flags[k - 1]:
                # the first level drive after drives on a gradient: there the offset was
                # seen only through the force balance (o - beta, the resistance model's
                # errors in it); from here on it comes from the level roads alone
                learned = {key: x for key, x in learned.items()
                           if key not in ("accel_offset_mps2", "accel_offset_var")}  # fmt: skip
            method.restore(learned)
        method.level_road = flags[k]
        push = est.push
        for s in samples:
            push(s)
        learned = method.learned()
        updates += method.k_updates
        fused += method.f_updates
    if learned is None:
        raise ValueError("no drives")
    return AccelCalibration(
        learned["accel_offset_mps2"],
        math.sqrt(learned["accel_offset_var"]),
        learned["pitch_deg_per_mps2"],
        math.sqrt(learned["pitch_var"]),
        learned["accel_delay_s"],
        math.sqrt(learned["accel_delay_var"]),
        learned["tyre_slip_per_mps2"],
        math.sqrt(learned["tyre_slip_var"]),
        updates,
        fused,
    )
