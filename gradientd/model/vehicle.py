"""The paper's flat-road vehicle models (1) and (2) with the per-gear offset eta of (3).

Each formula is written once with plain arithmetic, so the same function takes Python
floats (the streaming hot path) or numpy arrays (batch, calibration, evaluation).
Forward motion is assumed: resistances use |v|, the gradient term is left out
(theta = 0: the model predicts what the car would do on a level road).
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from gradientd.model.params import GRAVITY_MPS2, TorqueConverter, VehicleParams

__all__ = [
    "GRAVITY_MPS2",
    "MIN_ENGINE_RPM",
    "FlatRoadModel",
    "driveline_flat_road_accel_mps2",
    "driveline_force_n",
    "eta_table",
    "flat_road_accel_mps2",
    "gear_ratio_table",
    "gear_table",
    "ideal_force_n",
    "resistance_coefficients",
    "road_load_n",
    "speed_ratio",
    "torque_multiplication",
    "torque_multiplication_array",
    "turbine_rpm_from_speed",
    "wheel_rpm",
]

# Below this engine speed the engine is stalled or cranking: no converter model (mu = 1).
MIN_ENGINE_RPM = 200.0
_RAD_PER_S_TO_RPM = 60.0 / (2.0 * math.pi)


def resistance_coefficients(vehicle: VehicleParams, model: str) -> tuple[float, float, float]:
    """Road-load coefficients (N, N/(m/s), N/(m/s)^2) on the level for model (1) or (2).

    coastdown (2): A + B v + C v^2, as fitted from a coastdown in neutral.
    driveline: the coastdown resistance; gradientd.model.driveline adds its losses on top.
    standard (1): f m g cos(0) + 0.5 sigma cw A_front v^2.
    """
    if model == "coastdown" or model == "driveline":
        return (
            vehicle.coastdown_a_n,
            vehicle.coastdown_b_n_per_mps,
            vehicle.coastdown_c_n_per_mps2,
        )
    if model == "standard":
        return (
            vehicle.rolling_resistance_f * vehicle.mass_kg * GRAVITY_MPS2,
            0.0,
            0.5
            * vehicle.air_density_kg_per_m3
            * vehicle.drag_coefficient_cw
            * vehicle.frontal_area_m2,
        )
    raise ValueError(f"unknown vehicle model {model!r}")


def road_load_n(speed_mps: Any, coeffs: tuple[float, float, float]) -> Any:
    """Running resistance F_R(v) on the level, N (float or array)."""
    v = abs(speed_mps)
    return coeffs[0] + coeffs[1] * v + coeffs[2] * v * v


def driveline_force_n(
    torque_nm: Any, mu: Any, gear_ratio: Any, final_drive: float, tyre_radius_m: float
) -> Any:
    """Tractive force Te * mu * it * id / r of eqs. (1) and (2), N."""
    return torque_nm * mu * gear_ratio * final_drive / tyre_radius_m


def flat_road_accel_mps2(
    torque_nm: Any,
    mu: Any,
    gear_ratio: Any,
    brake_bar: Any,
    speed_mps: Any,
    eta_mps2: Any,
    vehicle: VehicleParams,
    coeffs: tuple[float, float, float],
) -> Any:
    """Eq. (3): a = (F_driveline - bp kb - F_R(v)) / m - eta, on a level road.

    gear_ratio is 0 in neutral (no driveline force); brake_bar should be >= 0.
    """
    drive = driveline_force_n(
        torque_nm, mu, gear_ratio, vehicle.final_drive_ratio, vehicle.tyre_radius_m
    )
    brake = brake_bar * vehicle.brake_coefficient_n_per_bar
    return (drive - brake - road_load_n(speed_mps, coeffs)) / vehicle.mass_kg - eta_mps2


def ideal_force_n(
    accel_flat_mps2: Any,
    eta_mps2: Any,
    brake_force_n: Any,
    speed_mps: Any,
    mass_kg: float,
    coeffs: tuple[float, float, float],
) -> Any:
    """The driveline force Te mu i_t i_d / r behind a flat-road prediction, N: eq. (3)
    solved for it, m (a_flat + eta) + bp kb + F_R(v). The robust and fusion methods and
    the driveline fit recover it from the front end's lag-matched a_flat (which carries
    the window's lag, as the measured acceleration does); floats or arrays."""
    return mass_kg * (accel_flat_mps2 + eta_mps2) + brake_force_n + road_load_n(speed_mps, coeffs)


def driveline_flat_road_accel_mps2(
    wheel_force: Any,
    brake_bar: Any,
    speed_mps: Any,
    extra_mass_kg: Any,
    eta_mps2: Any,
    vehicle: VehicleParams,
    coeffs: tuple[float, float, float],
) -> Any:
    """The ``driveline`` model: a = (F_wheel - bp kb - F_R(v)) / (m + dM_gear) - eta.

    wheel_force is the driving force after the driveline's losses and extra_mass_kg the
    rotating parts' equivalent mass (gradientd.model.driveline.DrivelineModel.wheel_force and
    .extra_mass_kg, or wheel_force_n / equivalent_mass_kg on arrays), the form
    gradientd.calibration.driveline fits; eta is 0 once the driveline is calibrated.
    """
    brake = brake_bar * vehicle.brake_coefficient_n_per_bar
    resist = road_load_n(speed_mps, coeffs)
    return (wheel_force - brake - resist) / (vehicle.mass_kg + extra_mass_kg) - eta_mps2


def wheel_rpm(speed_mps: Any, vehicle: VehicleParams) -> Any:
    """Wheel speed implied by the vehicle speed, rpm (no slip)."""
    return abs(speed_mps) / vehicle.tyre_radius_m * _RAD_PER_S_TO_RPM


def turbine_rpm_from_speed(speed_mps: Any, gear_ratio: Any, vehicle: VehicleParams) -> Any:
    """Turbine (gearbox input) speed implied by the wheel speed in a gear, rpm."""
    wheel_rad_s = abs(speed_mps) / vehicle.tyre_radius_m
    return wheel_rad_s * gear_ratio * vehicle.final_drive_ratio * _RAD_PER_S_TO_RPM


def speed_ratio(turbine_rpm: float, engine_rpm: float) -> float:
    """Converter speed ratio nu = turbine / engine speed; 1.0 (coupled) if the engine is stopped."""
    if not engine_rpm >= MIN_ENGINE_RPM:
        return 1.0
    return turbine_rpm / engine_rpm


def torque_multiplication(sr: float, conv: TorqueConverter) -> float:
    """mu(nu) from the converter chart, linear between points; 1 at/above the coupling point."""
    if sr >= conv.coupling_speed_ratio:
        return 1.0
    xp, fp = conv.speed_ratio, conv.torque_ratio
    if sr <= xp[0]:
        return fp[0]
    if sr >= xp[-1]:
        return fp[-1]
    j = bisect.bisect_right(xp, sr) - 1
    slope = (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j])
    return slope * (sr - xp[j]) + fp[j]


def torque_multiplication_array(sr: np.ndarray, conv: TorqueConverter) -> np.ndarray:
    """Vectorised `torque_multiplication`, the same formula element by element."""
    sr = np.asarray(sr, dtype=float)
    xp = np.asarray(conv.speed_ratio)
    fp = np.asarray(conv.torque_ratio)
    j = np.clip(np.searchsorted(xp, sr, side="right") - 1, 0, len(xp) - 2)
    slope = (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j])
    mu = slope * (sr - xp[j]) + fp[j]
    mu = np.where(sr <= xp[0], fp[0], np.where(sr >= xp[-1], fp[-1], mu))
    return np.where(sr >= conv.coupling_speed_ratio, 1.0, mu)


def gear_table(
    neutral: float, forward: Sequence[float], shifting: float, reverse: float
) -> tuple[float, ...]:
    """A table by gear code: [neutral, gear 1 .. gear N, shifting, reverse].

    table[code] works for every code of gradientd.samples.Gear and the forward gears
    1..N: Python's and numpy's negative indexing give table[-1] = reverse and
    table[-2] = shifting. The only place such a table is laid out; codes above N must
    be refused before indexing (they would land on shifting and reverse).
    """
    return (float(neutral), *(float(x) for x in forward), float(shifting), float(reverse))


def gear_ratio_table(vehicle: VehicleParams) -> tuple[float, ...]:
    """Gear ratio by gear code (0 for neutral and shifting; a CVT's drive is measured: 0)."""
    fwd = vehicle.gear_ratios if vehicle.transmission != "cvt" else (0.0,)
    return gear_table(0.0, fwd, 0.0, vehicle.reverse_ratio)


def eta_table(vehicle: VehicleParams, model: str = "coastdown") -> tuple[float, ...]:
    """eta by gear code (0 for neutral).

    All 0 for the ``driveline`` model with a calibrated driveline (its losses replace eta).
    """
    dl = vehicle.driveline
    n = vehicle.forward_gears
    if model == "driveline" and dl is not None and dl.calibrated:
        return gear_table(0.0, (0.0,) * n, 0.0, 0.0)
    return gear_table(0.0, vehicle.eta_mps2, vehicle.eta_shifting_mps2, vehicle.eta_reverse_mps2)


@dataclass(frozen=True, slots=True)
class FlatRoadModel:
    """A vehicle and model choice with its lookup tables resolved once, for hot loops."""

    vehicle: VehicleParams
    model: str
    coeffs: tuple[float, float, float]
    ratios: tuple[float, ...]  # by gear code (gear_table layout)
    etas: tuple[float, ...]  # by gear code (gear_table layout)

    @classmethod
    def build(cls, vehicle: VehicleParams, model: str = "coastdown") -> FlatRoadModel:
        return cls(
            vehicle,
            model,
            resistance_coefficients(vehicle, model),
            gear_ratio_table(vehicle),
            eta_table(vehicle, model),
        )

    def accel(
        self, torque_nm: float, mu: float, gear: int, brake_bar: float, speed_mps: float
    ) -> float:
        """Flat-road acceleration in gear code `gear` (scalar; models (1) and (2))."""
        return flat_road_accel_mps2(
            torque_nm,
            mu,
            self.ratios[gear],
            brake_bar,
            speed_mps,
            self.etas[gear],
            self.vehicle,
            self.coeffs,
        )
