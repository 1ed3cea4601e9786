"""One vehicle_speed row of the front end: `FrontRow` (what a method gets) and
`FlatRoadPrediction` (gear, ratio, converter or clutch, plausibility, and a_flat).

The prediction resolves which gear's ratio and eta apply (during a shift the gear being
left), the converter's torque multiplication or the clutch's slip, a CVT's measured ratio,
runs the cross-signal plausibility checks (gradientd.estimation.plausibility) and makes
the flat-road prediction a_flat of eq. (3) with models (1), (2) or the driveline model.
"""

from __future__ import annotations

import math

from gradientd.estimation.frontend_inputs import (
    _BRAKE,
    _ENGINE,
    _RATIO,
    _SHIFTING,
    _SLIP,
    _TORQUE,
    _TURBINE,
    LOCKUP,
    NO_GEAR,
    RATIO_ENGINE,
    RATIO_INPUT,
    RATIO_SIGNAL,
    RATIO_TABLE,
    SLIP,
    TURBINE,
    Modes,
    modes,
)
from gradientd.estimation.plausibility import check_row
from gradientd.model.driveline import DrivelineModel
from gradientd.model.params import EstimatorSettings, VehicleParams
from gradientd.model.vehicle import (
    FlatRoadModel,
    driveline_flat_road_accel_mps2,
    driveline_force_n,
    flat_road_accel_mps2,
    speed_ratio,
    torque_multiplication,
    turbine_rpm_from_speed,
    wheel_rpm,
)
from gradientd.samples import Signal, Status

__all__ = ["FlatRoadPrediction", "FrontRow"]


class FrontRow:
    """What the front end knows at one vehicle_speed sample (reused: read it in `step`).

    status is the front end's decision (VALID when every gate passes) and reason its
    detail (the failed check for IMPLAUSIBLE_INPUT); grade_deg the force-balance
    gradient asin((a_flat - a_meas) / g), meaningful when have_slopes. model_gear is the
    gear code whose ratio the prediction used (the gear being left during a shift; -1
    when there was no prediction); gear the held gear code (NO_GEAR before the first);
    ratio the gear ratio used (a CVT's measured one). mu and slip_rpm describe the
    converter or clutch (mu = 1 and slip 0 when not known); brake_bar is the held brake
    pressure (not clamped).
    """

    __slots__ = (
        "accel_flat_mps2",
        "accel_measured_mps2",
        "brake_bar",
        "gear",
        "grade_deg",
        "have_slopes",
        "model_gear",
        "mu",
        "ratio",
        "reason",
        "slip_rpm",
        "speed_mps",
        "stale_signal",
        "status",
        "suspect",
        "t_s",
        "torque_nm",
    )

    def __init__(self) -> None:
        self.t_s = 0.0
        self.speed_mps = 0.0
        self.accel_measured_mps2 = 0.0
        self.accel_flat_mps2 = 0.0
        self.grade_deg = 0.0
        self.have_slopes = False
        self.status = Status.NOT_AVAILABLE
        self.stale_signal: Signal | None = None
        self.reason = ""
        # the input the front end no longer trusts (Estimate.suspect): named by a failed
        # check, or the brake for as long as it is held suspect
        self.suspect: Signal | None = None
        self.gear = NO_GEAR
        self.model_gear = -1
        self.ratio = 0.0
        self.brake_bar = 0.0
        self.torque_nm = 0.0
        self.mu = 1.0
        self.slip_rpm = 0.0


class FlatRoadPrediction:
    """Gear, ratio, converter/clutch, plausibility and a_flat of one row (the config's
    constants, the held values passed in; its one state: a brake held suspect by the
    brake_with_drive check until it reads released)."""

    __slots__ = (
        "_brake_latched",
        "_brake_min_s",
        "_brake_release_bar",
        "_brake_t0",
        "_clutch_max",
        "_coeffs",
        "_conv",
        "_cvt_hi",
        "_cvt_lo",
        "_drv",
        "_etas",
        "_fd",
        "_gate",
        "_modes",
        "_plaus",
        "_plaus_checks",
        "_plaus_engine",
        "_plaus_on",
        "_ratios",
        "_shift_hold",
        "vehicle",
    )

    def __init__(self, vehicle: VehicleParams, settings: EstimatorSettings) -> None:
        self.vehicle = vehicle
        model = FlatRoadModel.build(vehicle, settings.model)
        self._coeffs = model.coeffs
        self._ratios = model.ratios
        self._etas = model.etas
        self._fd = vehicle.final_drive_ratio
        # the driveline model (issue #6): None for the paper's models (1) and (2)
        self._drv = DrivelineModel.build(vehicle) if settings.model == "driveline" else None
        self._conv = vehicle.converter
        self._modes = modes(vehicle, settings.mapped_signals)
        lo_hi = vehicle.cvt_ratio_range or (0.0, 0.0)
        self._cvt_lo, self._cvt_hi = lo_hi
        self._clutch_max = settings.max_clutch_slip_rpm
        pl = settings.plausibility
        self._plaus = pl
        self._plaus_checks = pl.checks
        self._plaus_on = bool(pl.checks - {"wheel_speeds"})
        self._plaus_engine = vehicle.engine or pl.default_engine
        self._gate = settings.speed_gate_mps
        self._shift_hold = settings.shift_holdoff_s
        self._brake_release_bar = pl.brake_drive_min_bar
        self._brake_min_s = pl.brake_drive_min_s
        self._brake_latched = False
        self._brake_t0 = math.nan  # since when the brake and the drive coincide

    @property
    def brake_latched(self) -> bool:
        """The brake is held suspect (brake_with_drive tripped, not read released since)."""
        return self._brake_latched

    def reset(self) -> None:
        """Forget the suspect brake (a new recording)."""
        self._brake_latched = False
        self._brake_t0 = math.nan

    def predict(
        self,
        t: float,
        v: float,
        val: list[float],
        gear: int,
        fwd_gear: int,
        t_shift: float,
        wheels_ok: bool,
        pressed: bool,
    ) -> tuple[float | None, int, float, float, float, str, bool, float, float]:
        """(a_flat or None, ratio_gear, ratio, mu, slip_rpm, reason, clutch_open, traction,
        sr) at t, from the held values `val` (by slot), the held gear and the last forward
        gear; traction is the ideal drive force less the brake force per unit mass (m/s^2,
        0 where there is no prediction), for the tyres' slip; sr the converter's speed
        ratio (NaN where it is not known).

        a_flat of eq. (3) with (2) or (1) (or the driveline model); during a shift the
        ratio of the gear being left and the shifting eta. None where there is no
        prediction: no gear, an implausible input (reason), an open clutch, or only a
        pressed brake switch (pressed)."""
        a: float | None = None
        ratio_gear = eta_gear = -1  # (eta_gear is set wherever ratio_gear >= 0)
        ratio = 0.0
        mu = 1.0
        slip = 0.0
        reason = ""
        clutch_open = False
        traction = 0.0
        sr = math.nan
        if not wheels_ok and v >= self._gate:
            reason = "wheel_speeds"
        both = False  # the brake and the drive coincide on this row
        if self._brake_latched and not val[_BRAKE] > self._brake_release_bar:
            self._brake_latched = False  # released: believed again
        if gear >= 0:
            ratio_gear = eta_gear = gear
        elif gear == _SHIFTING and fwd_gear > 0:
            ratio_gear, eta_gear = fwd_gear, _SHIFTING
        if ratio_gear >= 0:
            md = self._modes
            if md.ratio == RATIO_TABLE or ratio_gear == 0:
                ratio = self._ratios[ratio_gear]
            else:
                # a CVT: the ratio measured now (input / output speed of the gearbox)
                if md.ratio == RATIO_SIGNAL:
                    ratio = val[_RATIO]
                else:
                    out_rpm = wheel_rpm(v, self.vehicle) * self._fd
                    speed_in = val[_TURBINE] if md.ratio == RATIO_INPUT else val[_ENGINE]
                    ratio = speed_in / out_rpm if out_rpm > 0.0 else math.inf
                if not self._cvt_lo <= ratio <= self._cvt_hi:
                    reason = "cvt_ratio"
            mode = md.mu
            if mode == LOCKUP:
                mode = md.clutch
            if mode != LOCKUP:
                engine = val[_ENGINE]
                if mode == SLIP:
                    slip = val[_SLIP]
                    turbine = engine - slip
                else:
                    turbine = (
                        val[_TURBINE]
                        if mode == TURBINE
                        else turbine_rpm_from_speed(v, ratio, self.vehicle)
                    )
                    slip = engine - turbine
                if md.mu != LOCKUP:
                    # modes() gives a converter mode only to a car with a converter
                    assert self._conv is not None
                    sr = speed_ratio(turbine, engine)
                    mu = torque_multiplication(sr, self._conv)
                elif ratio_gear > 0 and abs(slip) > self._clutch_max:
                    clutch_open = True  # the clutch, not the engine, sets the torque
            if (
                self._plaus_on
                and not reason
                and v >= self._gate
                and ratio_gear > 0
                and gear != _SHIFTING
                and t - t_shift >= self._shift_hold
            ):
                reason = self._plausible(v, ratio, md, val)
                if reason == "brake_with_drive":
                    both = True
                    if self._brake_t0 != self._brake_t0:
                        self._brake_t0 = t
                    if t - self._brake_t0 >= self._brake_min_s:
                        self._brake_latched = True
                    elif not self._brake_latched:
                        reason = ""  # (a change of pedals, so far)
                if not reason and self._brake_latched:
                    reason = "brake_with_drive"
            if not reason and not clutch_open and not pressed:
                brake = val[_BRAKE]
                bp = brake if brake > 0.0 else 0.0
                vh = self.vehicle
                drive = driveline_force_n(
                    val[_TORQUE], mu, ratio, vh.final_drive_ratio, vh.tyre_radius_m
                )
                traction = (drive - bp * vh.brake_coefficient_n_per_bar) / vh.mass_kg
                drv = self._drv
                if drv is None:
                    a = flat_road_accel_mps2(
                        val[_TORQUE], mu, ratio, bp, v, self._etas[eta_gear], self.vehicle,
                        self._coeffs,
                    )  # fmt: skip
                else:
                    ideal = driveline_force_n(
                        val[_TORQUE], mu, ratio, vh.final_drive_ratio, vh.tyre_radius_m
                    )
                    a = driveline_flat_road_accel_mps2(
                        drv.wheel_force(ideal, v, ratio_gear), bp, v,
                        drv.extra_mass_kg(ratio_gear, True), self._etas[eta_gear], vh,
                        self._coeffs,
                    )  # fmt: skip

        if not both:
            self._brake_t0 = math.nan
        return a, ratio_gear, ratio, mu, slip, reason, clutch_open, traction, sr

    def _plausible(self, v: float, ratio: float, md: Modes, val: list[float]) -> str:
        """The cross-signal checks of gradientd.estimation.plausibility for this row."""
        mapped_engine = md.mu != LOCKUP or md.clutch != LOCKUP or md.ratio == RATIO_ENGINE
        engine = val[_ENGINE] if mapped_engine else math.nan
        mode = md.mu if md.mu != LOCKUP else md.clutch
        if mode == TURBINE or md.ratio == RATIO_INPUT:
            turbine = val[_TURBINE]
        elif mode == SLIP:
            turbine = val[_ENGINE] - val[_SLIP]
        else:
            turbine = math.nan
        expected = (
            turbine_rpm_from_speed(v, ratio, self.vehicle) if md.ratio == RATIO_TABLE else math.nan
        )
        return check_row(
            self._plaus, self._plaus_engine, self._plaus_checks, expected, engine, turbine,
            val[_TORQUE], md.mu != LOCKUP, val[_BRAKE],
        )  # fmt: skip
