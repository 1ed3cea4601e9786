# WRITTEN by scripts/sim-calibrate.sh bmw_330i: `gradientd calibrate` on the simulated
# calibration logs of the bmw_330i, from configs/sim-bmw330i-datasheet.yaml
# (its data sheet); re-run the script rather than editing this file.
#
# gradientd config for the simulator's BMW 330i (G20, ZF 8HP 8-speed automatic) as a user
# writes it from the published data sheet, before calibration: the input of
# `gradientd calibrate` (scripts/sim-calibrate.sh bmw_330i -> configs/sim-bmw330i.yaml).
# Values from gradientd/sim/cars.py's sources (CARS["bmw_330i"].datasheet); A, B, C, kb and
# eta are placeholders that calibration fits. No converter chart is published: the
# generic one (stall torque ratio 2.0, coupling at 0.85) is used.

vehicle:
  # calibrated with gradientd calibrate: coastdown, braking, eta_exact, driveline
  mass_kg: 1545.0
  coastdown_a_n: 148.49
  coastdown_b_n_per_mps: 2.9072
  coastdown_c_n_per_mps2: 0.364
  rolling_resistance_f: 0.0098  # A / (m g)
  drag_coefficient_cw: 0.2728  # 2 C / (rho A_front)
  frontal_area_m2: 2.22
  air_density_kg_per_m3: 1.202
  brake_coefficient_n_per_bar: 208.9
  transmission: automatic
  gear_ratios: {1: 5.25, 2: 3.36, 3: 2.17, 4: 1.72, 5: 1.32, 6: 1.0, 7: 0.82, 8: 0.64, reverse: 3.71}
  final_drive_ratio: 2.81
  tyre_radius_m: 0.33
  torque_converter:
    speed_ratio: [0.0, 0.85]
    torque_ratio: [2.0, 1.0]
    coupling_speed_ratio: 0.85
  engine:
    max_torque_nm: 400.0
    max_power_kw: 190.0
    max_rpm: 7000
  eta_mps2: {1: 0.0, 2: 0.0, 3: 0.4522, 4: 0.2195, 5: 0.1873, 6: 0.1524, 7: 0.1119, 8: 0.1158, reverse: 0.0, shifting: 0.2317}
  driveline:  # fitted by gradientd calibrate from the calibration drives
    engine_inertia_kgm2: 0.2284  # engine + gear input
    turbine_inertia_kgm2: 0.0000
    wheel_inertia_kgm2: 3.412
    efficiency: {1: 0.9500, 2: 0.9500, 3: 0.9500, 4: 0.9500, 5: 0.9555, 6: 0.9563, 7: 0.8893, 8: 0.9049}
    loss_n: {1: 751.0, 2: 480.9, 3: 310.8, 4: 246.5, 5: 189.4, 6: 143.6, 7: 117.9, 8: 92.2}
    loss_n_per_mps: 0.000
    accessory_power_w: 910.3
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
  brake_pressure: {message: BRAKE_DATA, signal: BrakePressure}
  longitudinal_accel: {message: ESC_DATA, signal: LongitudinalAccel}
  inclinometer: {message: INCLINOMETER, signal: InclinationAngle}   # calibration drives only
