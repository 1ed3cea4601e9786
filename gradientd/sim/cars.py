"""Named simulated cars: the paper's XKR and production cars with other gearboxes.

Each car is the simulator's "true" car (CarParams: body, resistances, brakes, engine,
gearbox) plus what its driver believes about it (DriverModel) and the errors of its own
sensors (overrides of SensorSpec, e.g. the ESC accelerometer's mounting).  The values
come from the manufacturers' published data where such data exist (mass, ratios, final
drive, tyre size, engine power and torque); what no data sheet gives (inertias, losses,
converter and clutch behaviour, coastdown-like resistances) is engineering estimate of
the same class of car, said so next to the value.  `CarSpec.datasheet` lists what a
user would write into a gradientd config for that car.

Every scenario runs with every car: `build_drive(name, seed, car="golf_dsg")`,
`gradientd simulate --car golf_dsg`.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
from dataclasses import dataclass, field
from typing import Any

from gradientd.sim.driver import DriverModel
from gradientd.sim.powertrain import ConverterParams, EngineParams, GearboxParams, rpm_schedule
from gradientd.sim.types import CarParams, CvtParams, DctParams

DEFAULT_CAR = "xkr"


@dataclass(frozen=True)
class CarSpec:
    name: str
    description: str
    transmission: str  # automatic | dct | cvt
    params: CarParams
    driver: DriverModel
    source: str
    sensors: dict[str, Any] = field(default_factory=dict)  # SensorSpec fields of this car

    @property
    def datasheet(self) -> dict[str, Any]:
        """The published / nominal values a config for this car is written from."""
        p = self.params
        gb = p.gearbox
        out: dict[str, Any] = {
            "transmission": self.transmission,
            "mass_kg": p.mass_kg,
            "wheel_radius_m": p.abs_radius_m,
            "final_drive": gb.final_drive,
            "engine_max_torque_nm": max(t for _, t in p.engine.full_load),
            "engine_max_power_kw": round(
                max(rpm * t for rpm, t in p.engine.full_load) * math.pi / 30.0 / 1000.0, 1
            ),
            "engine_max_rpm": p.engine.max_rpm,
        }
        if isinstance(gb, CvtParams):
            out["cvt_ratio_range"] = gb.ratio_range
            out["reverse_ratio"] = gb.ratio_range[1] * gb.reverse_gear
        else:
            out["gear_ratios"] = gb.ratios
            out["reverse_ratio"] = gb.reverse_ratio
        return out


# ------------------------------------------------------------------ the paper's car

_XKR = CarSpec(
    "xkr",
    "Jaguar XKR (the paper's car): 4.2 l supercharged V8, ZF-style 5-speed automatic, RWD",
    "automatic",
    CarParams(),
    DriverModel(),
    "the simulator's original car (gradientd.sim.types.CarParams defaults, see docs/method.md)",
    {},
)

# ------------------------------------------------------------------ BMW 330i, ZF 8HP

# 225/45 R18: 457.2 mm rim + 2 x 101.25 mm sidewall -> 0.330 m; rolling radius ~1 % less
_BMW_R = 0.3265
_BMW_RATIOS = (5.25, 3.36, 2.17, 1.72, 1.32, 1.00, 0.82, 0.64)
_BMW_SCHEDULE: dict[str, Any] = rpm_schedule(_BMW_RATIOS, 2.81, _BMW_R, 1300.0, 6300.0)
_BMW = CarSpec(
    "bmw_330i",
    "BMW 330i (G20): 2.0 l turbo, ZF 8HP 8-speed automatic with converter, RWD",
    "automatic",
    CarParams(
        mass_kg=1545.0,  # EU unladen weight (DIN kerb weight + 75 kg driver, 90 % fuel)
        wheel_inertia_kgm2=4.2,  # estimate: four 18" wheels and discs
        propshaft_inertia_kgm2=0.02,
        rolling_radius_m=_BMW_R,
        abs_radius_m=0.330,
        wheel_radius_dev=(0.0010, -0.0012, 0.0017, -0.0008),
        f0=0.0095,  # estimate: low rolling-resistance tyres (EU label class B/C)
        f2_s2pm2=5.0e-6,
        drag_coefficient=0.26,  # BMW: cd 0.23-0.26 for the G20 range
        frontal_area_m2=2.22,
        mech_drag_n=12.0,
        mech_drag_n_per_mps=1.8,
        brake_gain_n_per_bar=215.0,  # estimate: same deceleration per bar as the XKR
        brake_pushout_bar=0.3,
        brake_front_share=0.65,
        tyre_slip_stiffness_n=105000.0,
        pitch_deg_per_mps2=0.30,
        pitch_freq_hz=1.5,
        driven_axle="rear",
        paper_gear_position=False,
        engine=EngineParams(
            inertia_kgm2=0.17,  # estimate: crank, drive plate, converter pump
            idle_rpm=650.0,
            max_rpm=7000.0,
            torque_lag_s=0.10,  # part-load torque build-up (boost lag not modelled apart)
            # B48B20: 400 N*m at 1550-4400 rpm, 190 kW at 5000-6500 rpm
            full_load=(
                (600.0, 180.0),
                (1000.0, 270.0),
                (1550.0, 400.0),
                (4400.0, 400.0),
                (5000.0, 363.0),
                (6500.0, 279.0),
                (7000.0, 230.0),
            ),
            drag_a_nm=14.0,
            drag_b_nm_per_rpm=0.0055,
            ac_w=2200.0,
            trans_pump_a_nm=2.5,
            trans_pump_b_nm_per_rads=0.010,
            cylinders=4,
            demand_includes_accessories=True,
        ),
        converter=ConverterParams(
            k_stall=0.0068,  # estimate: stall about 2300 rpm at 400 N*m
            mu_stall=1.85,
            coupling_sr=0.87,
            lockup_capacity_nm=800.0,
            lockup_ramp_s=0.6,
            # the 8HP locks up from 2nd gear at low speed
            lockup_kph=(16.0, 20.0, 26.0, 32.0, 38.0, 45.0, 52.0),
            lockup_max_pedal=0.85,
            lockup_from_gear=2,
        ),
        gearbox=GearboxParams(
            ratios=_BMW_RATIOS,  # ZF 8HP50/51 as BMW publishes them
            reverse_ratio=3.71,
            final_drive=2.81,
            mesh_eff=(0.962, 0.968, 0.972, 0.975, 0.978, 0.990, 0.980, 0.976),
            reverse_eff=0.95,
            turbine_inertia_kgm2=0.07,
            input_drag_a_nm=1.0,
            input_drag_b_nm_per_rads=0.004,
            fill_s=0.08,
            inertia_phase_s=0.22,
            upshift_torque_cut=0.40,
            **_BMW_SCHEDULE,
            downshift_hysteresis=0.3,
            min_dwell_s=0.9,
            skip_downshifts=True,
            shift_pedal_exponent=2.0,  # an eco calibration: early upshifts at part load
        ),
    ),
    DriverModel(
        mass_kg=1545.0,
        resist_a_n=160.0,
        resist_c=0.36,
        brake_n_per_bar=210.0,
        engine_peak_nm=400.0,
        idle_creep_n=1300.0,
        coast_a_nm=14.0,
        coast_b_nm_per_rpm=0.0055,
        launch_n_per_nm=45.0,
        hill_start_assist=True,
    ),
    "BMW G20 330i press and technical data (EU): 190 kW / 400 N*m, 1545 kg unladen EU, "
    "225/45 R18; ZF 8HP ratios 5.25/3.36/2.17/1.72/1.32/1.00/0.82/0.64, R 3.71, axle 2.81 "
    "(BMW's published 8HP50 ratios, e.g. MotorTrend's spec sheets of the 8-speed BMWs)",
    {"accel_mount_deg": -0.25, "accel_bias_mps2": -0.03},
)

# ------------------------------------------------------------------ VW Golf 7, DSG DQ200

# 225/45 R17: 431.8 mm rim + 2 x 101.25 mm -> 0.317 m
_GOLF_R = 0.3140
# DQ200 (0AM): gears 1-4 on the 4.800 final drive, 5-7 and reverse on 3.429; folded onto
# 4.800 (5th 1.176, 6th 0.951, 7th 0.795 times 3.429/4.800)
_GOLF_RATIOS = (3.765, 2.273, 1.531, 1.122, 0.840, 0.679, 0.568)
_GOLF_SCHEDULE: dict[str, Any] = rpm_schedule(_GOLF_RATIOS, 4.8, _GOLF_R, 1450.0, 6000.0)
_GOLF_PARAMS = CarParams(
    mass_kg=1320.0,  # EU unladen (with 75 kg driver), 1.4 TSI DSG
    wheel_inertia_kgm2=3.4,  # estimate: four 17" wheels and discs
    propshaft_inertia_kgm2=0.004,  # front drive: half shafts and differential only
    rolling_radius_m=_GOLF_R,
    abs_radius_m=0.317,
    wheel_radius_dev=(-0.0011, 0.0014, 0.0008, -0.0019),
    f0=0.0100,
    f2_s2pm2=5.0e-6,
    drag_coefficient=0.27,  # VW: Golf 7 cd 0.27-0.30
    frontal_area_m2=2.19,
    mech_drag_n=10.0,
    mech_drag_n_per_mps=1.6,
    brake_gain_n_per_bar=185.0,
    brake_pushout_bar=0.3,
    brake_front_share=0.70,
    tyre_slip_stiffness_n=95000.0,
    pitch_deg_per_mps2=0.34,
    pitch_freq_hz=1.45,
    pitch_damping=0.42,
    driven_axle="front",
    paper_gear_position=False,
    engine=EngineParams(
        inertia_kgm2=0.14,  # estimate: crank, dual-mass flywheel, dry double clutch
        idle_rpm=700.0,
        max_rpm=6500.0,
        torque_lag_s=0.18,  # turbo
        # 1.4 TSI 103 kW: 250 N*m at 1500-3500 rpm, 103 kW at 5000-6000 rpm
        full_load=(
            (650.0, 120.0),
            (1000.0, 165.0),
            (1500.0, 250.0),
            (3500.0, 250.0),
            (5000.0, 197.0),
            (6000.0, 164.0),
            (6500.0, 135.0),
        ),
        drag_a_nm=10.0,
        drag_b_nm_per_rpm=0.0045,
        alternator_w=800.0,
        ac_w=2000.0,
        trans_pump_a_nm=0.0,  # the DQ200's mechatronic has an electric oil pump
        trans_pump_b_nm_per_rads=0.0,
        cylinders=4,
    ),
    gearbox=DctParams(
        ratios=_GOLF_RATIOS,
        reverse_ratio=3.99,  # estimate (folded onto 4.800)
        final_drive=4.8,
        mesh_eff=(0.965, 0.970, 0.975, 0.978, 0.978, 0.978, 0.975),
        **_GOLF_SCHEDULE,
        clutch_capacity_nm=300.0,  # DQ200: rated 250 N*m
        launch_rpm=(1050.0, 2800.0),
    ),
)
_GOLF_DRIVER = DriverModel(
    mass_kg=1320.0, resist_a_n=140.0, resist_c=0.36, brake_n_per_bar=180.0,
    engine_peak_nm=250.0, idle_creep_n=1000.0, coast_a_nm=10.0, coast_b_nm_per_rpm=0.0045,
    launch_n_per_nm=57.0,
    hill_start_assist=True,
)  # fmt: skip
_GOLF_SOURCE = (
    "VW Golf 7 1.4 TSI 103 kW DSG press data: 250 N*m at 1500-3500 rpm, 103 kW, 1320 kg "
    "unladen EU, 225/45 R17; DQ200 (0AM) ratios 3.765/2.273/1.531/1.122/1.176/0.951/0.795 "
    "with final drives 4.800 and 3.429 as VW's self-study programme 390 gives them (quoted "
    "from the programme, not re-measured here); reverse and all inertias estimated"
)
_GOLF = CarSpec(
    "golf_dsg",
    "VW Golf 7 1.4 TSI: 7-speed dry dual-clutch DSG (DQ200), FWD; gear signal = engaged "
    "gear, no shift flag",
    "dct",
    _GOLF_PARAMS,
    _GOLF_DRIVER,
    _GOLF_SOURCE,
    {"accel_mount_deg": 0.45, "accel_bias_mps2": 0.04},
)
_GOLF_DCT = _GOLF_PARAMS.gearbox
assert isinstance(_GOLF_DCT, DctParams)
_GOLF_FLAG = CarSpec(
    "golf_dsg_flag",
    "the same Golf whose TCU reports 'shift in progress' during each shift",
    "dct",
    dataclasses.replace(_GOLF_PARAMS, gearbox=dataclasses.replace(_GOLF_DCT, gear_signal="flag")),
    _GOLF_DRIVER,
    _GOLF_SOURCE,
    {"accel_mount_deg": 0.45, "accel_bias_mps2": 0.04},
)

# ------------------------------------------------------------------ Honda Civic CVT

# 215/55 R16: 406.4 mm rim + 2 x 118.25 mm -> 0.3215 m
_CIVIC = CarSpec(
    "civic_cvt",
    "Honda Civic (10th gen.) 2.0 i-VTEC: belt CVT with converter and lock-up, FWD",
    "cvt",
    CarParams(
        mass_kg=1369.0,  # US curb weight 1294 kg (LX CVT) + 75 kg driver
        wheel_inertia_kgm2=3.2,
        propshaft_inertia_kgm2=0.004,
        rolling_radius_m=0.3180,
        abs_radius_m=0.3215,
        wheel_radius_dev=(0.0015, -0.0007, -0.0013, 0.0009),
        f0=0.0098,
        f2_s2pm2=5.0e-6,
        drag_coefficient=0.28,  # estimate for the 10th-generation sedan
        frontal_area_m2=2.12,
        mech_drag_n=10.0,
        mech_drag_n_per_mps=1.6,
        brake_gain_n_per_bar=180.0,
        brake_pushout_bar=0.3,
        brake_front_share=0.70,
        tyre_slip_stiffness_n=90000.0,
        pitch_deg_per_mps2=0.36,
        pitch_freq_hz=1.35,
        driven_axle="front",
        paper_gear_position=False,
        engine=EngineParams(
            inertia_kgm2=0.12,  # estimate: crank, drive plate, converter pump
            idle_rpm=700.0,
            max_rpm=6800.0,
            torque_lag_s=0.07,  # naturally aspirated
            # K20C2: 187 N*m (138 lb-ft) at 4200 rpm, 118 kW (158 hp) at 6500 rpm
            full_load=(
                (700.0, 135.0),
                (1500.0, 160.0),
                (2500.0, 170.0),
                (3500.0, 180.0),
                (4200.0, 187.0),
                (5500.0, 182.0),
                (6500.0, 173.0),
                (6800.0, 155.0),
            ),
            drag_a_nm=9.0,
            drag_b_nm_per_rpm=0.004,
            alternator_w=800.0,
            ac_w=2000.0,
            trans_pump_a_nm=5.0,  # the belt's clamping pressure: a large pump load
            trans_pump_b_nm_per_rads=0.02,
            cylinders=4,
        ),
        converter=ConverterParams(
            k_stall=0.0026,  # estimate: stall about 2500 rpm at 180 N*m
            mu_stall=1.9,
            coupling_sr=0.86,
            lockup_capacity_nm=400.0,
            lockup_ramp_s=0.6,
        ),
        gearbox=CvtParams(
            ratio_range=(0.405, 2.645),
            final_drive=4.81,
            target_rpm=(1100.0, 6000.0),
        ),
    ),
    DriverModel(
        mass_kg=1369.0,
        resist_a_n=140.0,
        resist_c=0.36,
        brake_n_per_bar=180.0,
        engine_peak_nm=187.0,
        idle_creep_n=900.0,
        coast_a_nm=9.0,
        coast_b_nm_per_rpm=0.004,
        driveline_eff=0.9,
        launch_n_per_nm=40.0,
        hill_start_assist=True,
    ),
    "2016 Honda Civic Sedan press information: K20C2 2.0 l, 158 hp at 6500 rpm, 138 lb-ft "
    "at 4200 rpm, 215/55 R16, curb weight about 2850 lb (LX CVT); CVT ratio range "
    "2.645-0.405 and final drive 4.81 as quoted for this transmission (not re-measured "
    "here); reverse through a planetary set at the lowest pulley ratio (assumed)",
    {"accel_mount_deg": -0.30, "accel_bias_mps2": 0.01},
)

CARS: dict[str, CarSpec] = {c.name: c for c in (_XKR, _BMW, _GOLF, _GOLF_FLAG, _CIVIC)}


def get_car(name: str) -> CarSpec:
    """The car called `name`; a KeyError that names the close matches otherwise."""
    try:
        return CARS[name]
    except KeyError:
        close = difflib.get_close_matches(name, list(CARS), n=3)
        hint = f" (did you mean {', '.join(close)}?)" if close else ""
        raise KeyError(f"unknown car {name!r}{hint}; known: {', '.join(CARS)}") from None
