"""The simulator's shared types: a car's parameters, its gearboxes', the environment, the record.

car.py (the loop), the gearboxes (automatic.py, dct.py, cvt.py), body.py and the sensors
all use these; they live here so that those import them and not each other.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from gradientd.sim.powertrain import ConverterParams, EngineParams, GearboxParams

G = 9.80665

# lock-up clutch states
LU_OPEN, LU_ENGAGING, LU_LOCKED = 0, 1, 2


@dataclass(frozen=True)
class CarParams:
    """Body, wheels, resistances, brakes and powertrain of a simulated car ("true" values).

    Defaults: the XKR.  `gearbox` is a GearboxParams (stepped automatic with the torque
    converter `converter`), a DctParams (dual clutch; `converter` unused) or a CvtParams
    (belt CVT behind `converter`); gradientd.sim.cars names the cars.
    """

    mass_kg: float = 1950.0
    wheel_inertia_kgm2: float = 4.6  # four wheels, tyres, discs
    propshaft_inertia_kgm2: float = 0.025  # at gearbox output speed
    rolling_radius_m: float = 0.3318  # effective dynamic radius (nominal tyre 0.335)
    abs_radius_m: float = 0.335  # radius the ABS module assumes for wheel speeds
    wheel_radius_dev: tuple[float, float, float, float] = (0.0012, -0.0009, 0.0021, -0.0016)
    # rolling resistance f = f0 + f2 v^2 (N per N of normal load)
    f0: float = 0.0102
    f2_s2pm2: float = 5.2e-6
    air_density: float = 1.19
    drag_coefficient: float = 0.378
    frontal_area_m2: float = 2.2
    # wheel-side mechanical drag: bearings, pad drag, final-drive churning
    mech_drag_n: float = 14.0
    mech_drag_n_per_mps: float = 2.05
    # brakes: F = k (p - p0) (1 + k2 (p - p0)) (1 - kv v) when p > p0
    brake_gain_n_per_bar: float = 262.0
    brake_pushout_bar: float = 0.35
    brake_progression_per_bar: float = 0.0025
    brake_speed_fade_per_mps: float = 0.0012
    brake_lag_s: float = 0.10
    brake_front_share: float = 0.68
    tyre_slip_stiffness_n: float = 115000.0  # per tyre, N per unit slip
    pitch_deg_per_mps2: float = 0.32  # body pitch under acceleration (squat / dive)
    pitch_freq_hz: float = 1.4
    pitch_damping: float = 0.45
    # a load's static pitch of the body (nose up): luggage or people behind the centre of
    # gravity squat the rear (0.25 deg for 300 kg: the accelerometer's offset moves by
    # g sin(0.25 deg) = 0.043 m/s^2)
    load_pitch_deg: float = 0.0
    wheelbase_m: float = 2.75  # the rough road's pitch: the slope between the axles
    driven_axle: str = "rear"  # which wheels carry the drive force (tyre slip per axle)
    # the TCM sends GearPosition in the paper's codes (the XKR); other cars send 15
    # (invalid) there and their gear only in GearEngaged
    paper_gear_position: bool = True
    engine: EngineParams = field(default_factory=EngineParams)
    converter: ConverterParams = field(default_factory=ConverterParams)
    gearbox: GearboxParams | DctParams | CvtParams = field(default_factory=GearboxParams)


@dataclass(frozen=True)
class Environment:
    """Wind and accessory use for one drive."""

    headwind_mps: float = 0.0  # mean wind component against the direction of travel
    gust_sigma_mps: float = 1.0
    gust_tau_s: float = 4.0
    # A/C compressor: "variable" (modern swash-plate compressor: a slowly varying load),
    # "cycling" (clutched fixed-displacement compressor: on/off), or "off"
    ac_mode: str = "variable"
    ac_torque_nm: float = 7.0  # mean load of the variable compressor
    ac_sigma_nm: float = 2.5
    ac_tau_s: float = 60.0
    ac_duty: float = 0.6
    ac_period_s: float = 35.0


@dataclass
class Record:
    """Per-step arrays of one simulation (physics rate)."""

    arrays: dict[str, np.ndarray]
    energy: dict[str, float]


@dataclass(frozen=True)
class CvtParams:
    """Ratio range, ratio control, efficiencies and lock-up of a belt CVT."""

    ratio_range: tuple[float, float]  # (top / overdrive, lowest / launch)
    final_drive: float
    reverse_gear: float = 1.0  # planetary reverse, times the pulley ratio
    # the primary speed aimed at: target_rpm[0] up to a pedal of target_pedal_deadband,
    # rising to target_rpm[1] at full pedal (power-based shift map: economy at light load),
    # plus a little with road speed
    target_rpm: tuple[float, float] = (1100.0, 5800.0)
    target_pedal_deadband: float = 0.3
    target_exponent: float = 1.6
    target_rpm_per_mps: float = 8.0
    ratio_tau_s: float = 0.35  # pulley response to the target
    ratio_rate_up_per_s: float = 0.6  # towards a lower ratio (a higher speed), per second
    ratio_rate_down_per_s: float = 2.2  # towards a higher ratio (kickdown, slowing down)
    pulley_inertia_kgm2: float = 0.035  # primary pulley and input shaft, at primary speed
    secondary_inertia_kgm2: float = 0.05  # secondary pulley, at secondary speed
    belt_eff_peak: float = 0.95  # belt efficiency at ratio 1, falling off to both ends
    belt_eff_curvature: float = 0.03  # eta = peak - c ln(ratio)^2
    final_drive_eff: float = 0.975
    reverse_eff: float = 0.93
    input_drag_a_nm: float = 1.0
    input_drag_b_nm_per_rads: float = 0.004
    turbine_inertia_kgm2: float = 0.05
    lockup_kph: float = 22.0  # lock-up on above this (pedal below lockup_max_pedal), off 8 below
    lockup_max_pedal: float = 0.8
    engage_s: float = 0.45  # N -> D/R: forward clutch / reverse brake pressure ramp
    fill_capacity_nm: float = 120.0


@dataclass(frozen=True)
class DctParams:
    """Ratios, clutches and shift behaviour of a dual-clutch gearbox.

    `ratios` are from the input shaft to the final drive's pinion; a gearbox with two
    output shafts and two final drives (every DSG) is folded onto one `final_drive`.
    """

    ratios: tuple[float, ...]
    reverse_ratio: float
    final_drive: float
    mesh_eff: tuple[float, ...]
    upshift_kph: tuple[tuple[float, float], ...]  # as GearboxParams (powertrain.rpm_schedule)
    downshift_gap_kph: tuple[float, ...]
    reverse_eff: float = 0.955
    final_drive_eff: float = 0.975
    shaft_inertia_kgm2: float = 0.011  # each input shaft with its gears, at shaft speed
    clutch_capacity_nm: float = 320.0
    input_drag_a_nm: float = 0.5  # bearings, churning, synchroniser drag at the input
    input_drag_b_nm_per_rads: float = 0.002
    launch_rpm: tuple[float, float] = (1100.0, 2600.0)  # engine speed held slipping, pedal 0/1
    creep_nm: float = 22.0  # clutch torque at zero pedal, brake released
    creep_brake_nm: float = 5.0  # ... with the brake pressed
    slip_gain_nm_per_rads: float = 1.5  # engine-speed control through the slipping clutch
    launch_rate_rads2: float = 80.0  # how fast the engine-speed target rises pulling away
    open_below_idle: float = 0.93  # a locked clutch opens when the engine falls below this
    engage_s: float = 0.25  # N -> D/R: preselecting the gear before the clutch acts
    torque_phase_s: float = 0.10
    inertia_phase_s: float = 0.22
    upshift_torque_cut: float = 0.6  # ECU torque reduction in the upshift inertia phase
    kickdown_pedal: float = 0.9
    min_dwell_s: float = 0.8
    skip_downshifts: bool = True
    shift_pedal_exponent: float = 1.6
    downshift_hysteresis: float = 0.3
    downshift_floor_kph: tuple[float, ...] = ()
    gear_signal: str = "engaged"  # engaged | target | flag

    @property
    def n_forward(self) -> int:
        return len(self.ratios)
