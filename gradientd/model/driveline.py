"""A richer driveline than the paper's: rotating inertia per gear and load-dependent losses.

The paper's eq. (3) lumps every driveline effect into one acceleration offset eta per
gear. Two effects it cannot represent dominate real errors:

- Rotating inertia. Accelerating the car also spins up the wheels and, through the
  gear train, the engine, converter and gearbox input. Referred to the wheels this is
  an equivalent mass per gear (kinetic energy of a rotor J w^2 / 2 with w = v i / r):

      m_eq(gear) = m + J_wheels / r^2 + eff_g (J_turbine + J_engine*) (i_g i_d / r)^2

  J_engine* counts only when the converter is coupled (speed ratio >= its coupling
  point); while it slips the engine's speed is not tied to the wheels'. In first gear
  (i_g i_d / r ~ 33 /m) 0.2 kg m^2 of engine is ~ 220 kg, more than 10 % of the car.
- Losses that depend on load and speed: gear mesh efficiency (a share of the torque,
  transmitted in drive, taken from the wheels on overrun), spin losses growing with
  speed, and accessories (alternator, A/C) drawing roughly constant power, which at the
  wheels is a force P / v:

      F_wheel = eff_g F_ideal (drive) or F_ideal / eff_g (overrun)
                - loss_g - loss_speed v - P_acc / v

All parameters default to the paper's model (no inertia, eff = 1, no loss), so a config
without a ``vehicle.driveline:`` section behaves as before. `gradientd.calibration.driveline`
fits them from the calibration drives. Formulas take floats or numpy arrays.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from gradientd.model.vehicle import gear_ratio_table, gear_table
from gradientd.validate import Section

__all__ = [
    "MIN_SPEED_FOR_POWER_LOSS_MPS",
    "DrivelineModel",
    "DrivelineParams",
    "equivalent_mass_kg",
    "forward_values",
    "parse_driveline",
    "wheel_force_n",
]

# The constant-power accessory loss P / v is capped below this speed (and is 0 standing still).
MIN_SPEED_FOR_POWER_LOSS_MPS = 3.0


@dataclass(frozen=True)
class DrivelineParams:
    """Inertias, efficiencies and losses of the driveline, referred as noted (SI units)."""

    engine_inertia_kgm2: float = 0.0  # crankshaft, flywheel, converter pump (engine side)
    turbine_inertia_kgm2: float = 0.0  # turbine, gearbox input and planetary sets
    wheel_inertia_kgm2: float = 0.0  # all four wheels, discs, half shafts, about the axle
    # per forward gear 1..N; gears beyond the tuple take 1.0 and 0.0 (the paper's model)
    efficiency: tuple[float, ...] = ()
    loss_n: tuple[float, ...] = ()  # at the wheels
    loss_n_per_mps: float = 0.0  # spin losses growing with speed
    accessory_power_w: float = 0.0  # alternator/A/C drawn from the engine, not in the ECU torque
    # Replaces eta of eq. (3) when calibrated; False: the paper's eta is used for losses.
    calibrated: bool = False


def parse_driveline(section: Section, forward_gears: int) -> DrivelineParams:
    """Parse ``vehicle.driveline:`` (every key optional, defaults = the paper's model)."""

    def per_gear(key: str, default: float, **bounds: float) -> tuple[float, ...]:
        if key not in section:
            section.mark_used(key)
            return ()
        sub = section.section(key)
        for g in tuple(sub.keys()):
            if isinstance(g, bool) or not isinstance(g, int) or not 1 <= g <= forward_gears:
                raise sub.error(g, f"expected a forward gear 1..{forward_gears}, got {g!r}")
        out = tuple(sub.number(g, default, **bounds) for g in range(1, forward_gears + 1))
        sub.finish()
        return out

    p = DrivelineParams(
        engine_inertia_kgm2=section.number("engine_inertia_kgm2", 0.0, ge=0.0, le=10.0),
        turbine_inertia_kgm2=section.number("turbine_inertia_kgm2", 0.0, ge=0.0, le=10.0),
        wheel_inertia_kgm2=section.number("wheel_inertia_kgm2", 0.0, ge=0.0, le=100.0),
        efficiency=per_gear("efficiency", 1.0, gt=0.5, le=1.0),
        loss_n=per_gear("loss_n", 0.0, ge=-2000.0, le=2000.0),
        loss_n_per_mps=section.number("loss_n_per_mps", 0.0, ge=-100.0, le=100.0),
        accessory_power_w=section.number("accessory_power_w", 0.0, ge=0.0, le=20000.0),
        calibrated=section.boolean("calibrated", False),
    )
    section.finish()
    return p


def equivalent_mass_kg(
    mass_kg: Any,
    total_ratio: Any,
    tyre_radius_m: float,
    efficiency: Any,
    p: DrivelineParams,
    coupled: Any = True,
) -> Any:
    """m_eq = m + J_w/r^2 + eff (J_t + J_e [coupled]) (i_g i_d / r)^2, kg.

    total_ratio = i_g * i_d (0 in neutral: wheels only). `coupled` is a bool or bool array.
    """
    k2 = (total_ratio / tyre_radius_m) ** 2
    j_in = p.turbine_inertia_kgm2 + p.engine_inertia_kgm2 * coupled
    return mass_kg + p.wheel_inertia_kgm2 / tyre_radius_m**2 + efficiency * j_in * k2


def wheel_force_n(
    ideal_n: Any,
    speed_mps: Any,
    efficiency: Any,
    loss_n: Any,
    p: DrivelineParams,
    geared: Any = True,
):
    """Driving force at the wheels from the ideal Te mu i_g i_d / r, after the losses above.

    geared (bool or bool array): False in neutral, where the accessories draw nothing
    from the wheels (as `DrivelineModel.wheel_force` with a zero ratio).
    """
    if isinstance(ideal_n, np.ndarray):
        meshed = np.where(ideal_n >= 0.0, efficiency * ideal_n, ideal_n / efficiency)
        v = np.maximum(np.abs(speed_mps), MIN_SPEED_FOR_POWER_LOSS_MPS)
    else:
        meshed = efficiency * ideal_n if ideal_n >= 0.0 else ideal_n / efficiency
        v = max(abs(speed_mps), MIN_SPEED_FOR_POWER_LOSS_MPS)
    return meshed - loss_n - p.loss_n_per_mps * abs(speed_mps) - p.accessory_power_w * geared / v


@dataclass(frozen=True, slots=True)
class DrivelineModel:
    """Per-gear tables resolved once for hot loops, by gear code (vehicle.gear_table layout)."""

    params: DrivelineParams
    ratio: tuple[float, ...]  # i_g * i_d by gear code (0 for neutral/shifting)
    efficiency: tuple[float, ...]
    loss_n: tuple[float, ...]
    inertia_coupled_kg: tuple[float, ...]  # m_eq - m with the converter coupled
    inertia_slipping_kg: tuple[float, ...]  # m_eq - m with the converter slipping

    @classmethod
    def build(cls, vehicle: Any, params: DrivelineParams | None = None) -> DrivelineModel:
        """From VehicleParams (uses vehicle.driveline when params is None)."""
        p = params if params is not None else getattr(vehicle, "driveline", None)
        p = p if p is not None else DrivelineParams()
        r = vehicle.tyre_radius_m
        n = vehicle.forward_gears
        ratio = tuple(x * vehicle.final_drive_ratio for x in gear_ratio_table(vehicle))
        eff = gear_table(1.0, forward_values(p.efficiency, n, 1.0), 1.0, 1.0)
        loss = gear_table(0.0, forward_values(p.loss_n, n, 0.0), 0.0, 0.0)
        coupled = tuple(
            equivalent_mass_kg(0.0, k, r, e, p, True) for k, e in zip(ratio, eff, strict=True)
        )
        slipping = tuple(
            equivalent_mass_kg(0.0, k, r, e, p, False) for k, e in zip(ratio, eff, strict=True)
        )
        return cls(p, ratio, eff, loss, coupled, slipping)

    def extra_mass_kg(self, gear: int, coupled: bool) -> float:
        """m_eq - m in gear code `gear` (the rotating parts' equivalent mass)."""
        return (self.inertia_coupled_kg if coupled else self.inertia_slipping_kg)[gear]

    def wheel_force(self, ideal_n: float, speed_mps: float, gear: int) -> float:
        """Scalar `wheel_force_n` in gear code `gear`."""
        eff = self.efficiency[gear]
        meshed = eff * ideal_n if ideal_n >= 0.0 else ideal_n / eff
        v = abs(speed_mps)
        p = self.params
        power = (
            p.accessory_power_w / max(v, MIN_SPEED_FOR_POWER_LOSS_MPS) if self.ratio[gear] else 0.0
        )
        return meshed - self.loss_n[gear] - p.loss_n_per_mps * v - power

    def net_force(
        self,
        ideal_n: float,
        speed_mps: float,
        gear: int,
        brake_force_n: float,
        coeffs: tuple[float, float, float],
    ) -> float:
        """`wheel_force` less the brake force and the road load's speed terms B |v| + C v^2,
        N: the force the robust and fusion methods divide by the mass (A, which they take
        to scale with the mass, is theirs). At |v|, as F_ideal and the front end's a_flat."""
        v = abs(speed_mps)
        road = coeffs[1] * v + coeffs[2] * v * v
        return self.wheel_force(ideal_n, speed_mps, gear) - brake_force_n - road


def forward_values(values: tuple[float, ...], n: int, default: float) -> tuple[float, ...]:
    """`values` for forward gears 1..n, padded with `default` (or cut) to n."""
    return tuple(values[:n]) + (default,) * max(0, n - len(values))


def inertia_share(vehicle: Any, params: DrivelineParams, mass_kg: float) -> dict[int, float]:
    """(m_eq / m - 1) per forward gear with the converter coupled: how much inertia matters."""
    m = DrivelineModel.build(vehicle, params)
    return {g: m.inertia_coupled_kg[g] / mass_kg for g in range(1, vehicle.forward_gears + 1)}


def finite_or(value: float, fallback: float) -> float:
    """value if finite, else fallback (keeps NaN/inf out of the hot path)."""
    return value if math.isfinite(value) else fallback
