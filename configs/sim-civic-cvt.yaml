# WRITTEN by scripts/sim-calibrate.sh civic_cvt: `gradientd calibrate` on the simulated
# calibration logs of the civic_cvt, from configs/sim-civic-cvt-datasheet.yaml
# (its data sheet); re-run the script rather than editing this file.
#
# gradientd config for the simulator's Honda Civic (10th gen.) 2.0 i-VTEC with a belt CVT
# (torque converter and lock-up), as a user writes it from the published data before
# calibration: the input of `gradientd calibrate` (scripts/sim-calibrate.sh civic_cvt ->
# configs/sim-civic-cvt.yaml). Values from gradientd/sim/cars.py's sources
# (CARS["civic_cvt"].datasheet); A, B, C, kb and eta are placeholders that calibration
# fits. No converter chart is published: the generic one is used.

vehicle:
  # calibrated with gradientd calibrate: coastdown, braking, eta_exact, driveline
  mass_kg: 1369.0
  coastdown_a_n: 175.03
  coastdown_b_n_per_mps: 0.0
  coastdown_c_n_per_mps2: 0.4219
  rolling_resistance_f: 0.01304  # A / (m g)
  drag_coefficient_cw: 0.3312  # 2 C / (rho A_front)
  frontal_area_m2: 2.12
  air_density_kg_per_m3: 1.202
  brake_coefficient_n_per_bar: 174.0
  transmission: cvt
  gear_ratios: {reverse: 2.645}
  cvt_ratio_range: [0.405, 2.645]
  final_drive_ratio: 4.81
  tyre_radius_m: 0.3215
  engine:
    max_torque_nm: 187.0
    max_power_kw: 118.0
    max_rpm: 6800
  eta_mps2: {1: 0.217, reverse: 0.0, shifting: 0.0}
  driveline:  # fitted by gradientd calibrate from the calibration drives
    engine_inertia_kgm2: 0.0000  # engine + gear input
    turbine_inertia_kgm2: 0.0000
    wheel_inertia_kgm2: 0.000
    efficiency: {1: 0.7269}
    loss_n: {1: 35.8}
    loss_n_per_mps: 0.000
    accessory_power_w: 0.0
    calibrated: true

estimator:
  shift_holdoff_s: 0.3  # set by gradientd calibrate
  method: robust  # set by gradientd calibrate
  model: coastdown  # set by gradientd calibrate

can:
  dbc: gradientd:gradientd.dbc
  interface: socketcan
  channel: can0
  output_message: GRADIENTD_OUTPUT
  output_period_s: 0.02
  integrity:
    scheme: gradientd
    # gradientd.dbc's messages without a counter or checksum (wheel speeds, inclinometer,
    # GNSS) are used unchecked, as declared here: a scheme refuses a mapped message it
    # cannot check unless the config says so
    messages: {WHEEL_SPEEDS: unprotected, INCLINOMETER: unprotected, GNSS_POSITION: unprotected, GNSS_STATUS: unprotected}

signals:
  vehicle_speed:
    message: WHEEL_SPEEDS
    signal: [WheelSpeedFL, WheelSpeedFR, WheelSpeedRL, WheelSpeedRR]
    unit: km/h
  engine_torque: {message: ENGINE_DATA, signal: EngineTorque}
  engine_speed: {message: ENGINE_DATA, signal: EngineSpeed}
  turbine_speed: {message: TRANSMISSION_DATA, signal: TurbineSpeed}
  gear: {message: TRANSMISSION_DATA, signal: GearEngaged, gears: gradientd}
  gear_ratio: {message: CVT_DATA, signal: CvtRatio}
  brake_pressure: {message: BRAKE_DATA, signal: BrakePressure}
  longitudinal_accel: {message: ESC_DATA, signal: LongitudinalAccel}
  inclinometer: {message: INCLINOMETER, signal: InclinationAngle}   # calibration drives only
