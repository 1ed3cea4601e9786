"""The simulator's output: CAN message traces in DBC units plus the ground truth.

A `Drive` is what `gradientd simulate` writes (through the CAN engineer's encoder) and
what `gradientd evaluate` scores against; see docs/architecture.md.  `truth_from_record`
makes the Truth from the loop's per-step record (car.py).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from gradientd.sim.accelerometer import specific_force
from gradientd.sim.road import Road
from gradientd.sim.types import Record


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


def truth_from_record(rec: Record, road: Road, r: float, dt_s: float, truth_dt_s: float) -> Truth:
    """The ground truth on a `truth_dt_s` grid from the physics record at `dt_s` steps
    (`r`: the rolling radius, for the wheel torque)."""
    a = rec.arrays
    stride = max(1, round(truth_dt_s / dt_s))
    sl = slice(0, None, stride)
    s = a["s_m"][sl]
    extra = {
        "pedal": a["pedal"][sl].copy(),
        "brake_bar": a["brake_bar"][sl].copy(),
        "engine_speed_rpm": a["we_rads"][sl] * 60 / (2 * math.pi),
        "turbine_speed_rpm": a["wt_rads"][sl] * 60 / (2 * math.pi),
        "lockup": a["lockup"][sl].copy(),
        "pitch_deg": a["pitch_deg"][sl].copy(),
        "ecu_side_torque_nm": a["te_gross_nm"][sl].copy(),
        "gear_engaged": a["gear_engaged"][sl].copy(),
        # added with the new cars, the accelerometer and GNSS
        "gear_code": a["gear_code"][sl].copy(),
        "gear_ratio": a["ratio"][sl].copy(),
        "clutch_state": a["clutch"][sl].copy(),
        "input_speed_rpm": np.abs(a["input_rads"][sl]) * 60 / (2 * math.pi),
        "specific_force_mps2": specific_force(a, dt_s)[sl],
    }
    if road.geo is not None:
        lat, lon = road.geo.position_at(s)
        extra["latitude_deg"] = lat
        extra["longitude_deg"] = lon
        extra["altitude_m"] = road.geo.alt0_m + road.elevation_at(s)
        extra["heading_deg"] = np.degrees(road.geo.heading_at(s)) % 360.0
    return Truth(
        t_s=a["t_s"][sl].copy(),
        speed_mps=a["v_mps"][sl].copy(),
        accel_mps2=a["a_mps2"][sl].copy(),
        grade_deg=np.degrees(a["grade_rad"][sl]),
        elevation_m=road.elevation_at(s),
        distance_m=s.copy(),
        mass_kg=a["mass_kg"][sl].copy(),
        gear=a["gear_sig"][sl].astype(np.int64),
        brake_force_n=a["brake_force_n"][sl].copy(),
        engine_torque_nm=a["te_net_nm"][sl].copy(),
        wheel_torque_nm=a["drive_force_n"][sl] * r,
        wind_mps=a["wind_mps"][sl].copy(),
        extra=extra,
    )
