"""The simulator's output: CAN message traces in DBC units plus the ground truth.

A `Drive` is what `gradientd simulate` writes (through the CAN engineer's encoder) and
what `gradientd evaluate` scores against; see docs/architecture.md.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class MessageTrace:
    """One DBC message as sent on the bus: send times and physical signal values."""

    name: str  # DBC message name, e.g. "ENGINE_DATA"
    t_s: np.ndarray  # send times, strictly increasing, with jitter
    signals: dict[str, np.ndarray]  # DBC signal name -> physical value, quantised to DBC scale

    def __len__(self) -> int:
        return int(self.t_s.size)


@dataclass(frozen=True)
class Truth:
    """What really happened, on a fixed time grid (100 Hz by default)."""

    t_s: np.ndarray
    speed_mps: np.ndarray  # signed: negative when reversing
    accel_mps2: np.ndarray
    grade_deg: np.ndarray  # positive uphill, in the direction of travel along the road
    elevation_m: np.ndarray
    distance_m: np.ndarray  # arc length along the road
    mass_kg: np.ndarray
    # the TCM's gear code in the simulator's numbering: 0 N, 1..N forward, N+1 reverse, N+2
    # shifting (the paper's 1-5, 6, 7 for the XKR); extra["gear_code"] has the shared codes
    gear: np.ndarray
    brake_force_n: np.ndarray
    engine_torque_nm: np.ndarray  # true net torque into the converter (after accessories)
    wheel_torque_nm: np.ndarray  # true driveline torque at the wheels
    wind_mps: np.ndarray  # wind speed along the direction of travel (positive = headwind)
    # more arrays by name: pedal, brake_bar, engine/turbine speeds, lockup, pitch_deg, ...;
    # for every car gear_code (-2 shifting, -1 reverse, 0 neutral, 1..N), gear_ratio (true
    # input/output ratio of the torque path, 0 in neutral), clutch_state (lock-up or
    # clutch: 0 open, 1 slipping, 2 locked), input_speed_rpm (turbine / clutch shaft /
    # primary pulley), specific_force_mps2 (what an ideal accelerometer on the body's x
    # axis reads), latitude_deg, longitude_deg, altitude_m, heading_deg (the road's)
    extra: dict[str, np.ndarray] = field(default_factory=dict)

    def columns(self) -> dict[str, np.ndarray]:
        """All arrays by name (for CSV output), extras last."""
        cols = {
            "t_s": self.t_s,
            "speed_mps": self.speed_mps,
            "accel_mps2": self.accel_mps2,
            "grade_deg": self.grade_deg,
            "elevation_m": self.elevation_m,
            "distance_m": self.distance_m,
            "mass_kg": self.mass_kg,
            "gear": self.gear,
            "brake_force_n": self.brake_force_n,
            "engine_torque_nm": self.engine_torque_nm,
            "wheel_torque_nm": self.wheel_torque_nm,
            "wind_mps": self.wind_mps,
        }
        cols.update(self.extra)
        return cols


@dataclass(frozen=True)
class Drive:
    """A simulated drive: every CAN message trace and the truth behind them."""

    name: str
    seed: int
    messages: dict[str, MessageTrace]
    truth: Truth
    description: str = ""
    params: dict[str, float] = field(default_factory=dict)  # scenario knobs used (for reports)
    car: str = "xkr"  # gradientd.sim.cars name

    @property
    def duration_s(self) -> float:
        return float(self.truth.t_s[-1]) if self.truth.t_s.size else 0.0
