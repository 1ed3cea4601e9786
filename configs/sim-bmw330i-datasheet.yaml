# gradientd config for the simulator's BMW 330i (G20, ZF 8HP 8-speed automatic) as a user
# writes it from the published data sheet, before calibration: the input of
# `gradientd calibrate` (scripts/sim-calibrate.sh bmw_330i -> configs/sim-bmw330i.yaml).
# Values from gradientd/sim/cars.py's sources (CARS["bmw_330i"].datasheet); A, B, C, kb and
# eta are placeholders that calibration fits. No converter chart is published: the
# generic one (stall torque ratio 2.0, coupling at 0.85) is used.

vehicle:
  mass_kg: 1545.0                 # EU unladen (DIN kerb + 75 kg driver, 90 % fuel)
  coastdown_a_n: 150.0            # placeholders, fitted by gradientd calibrate --coastdown
  coastdown_b_n_per_mps: 0.0
  coastdown_c_n_per_mps2: 0.40
  rolling_resistance_f: 0.0099
  drag_coefficient_cw: 0.30
  frontal_area_m2: 2.22
  air_density_kg_per_m3: 1.202
  brake_coefficient_n_per_bar: 200.0   # placeholder, fitted by --braking
  transmission: automatic
  # ZF 8HP50 ratios as BMW publishes them, axle 2.81, 225/45 R18 (0.330 m)
  gear_ratios: {1: 5.25, 2: 3.36, 3: 2.17, 4: 1.72, 5: 1.32, 6: 1.00, 7: 0.82, 8: 0.64, reverse: 3.71}
  final_drive_ratio: 2.81
  tyre_radius_m: 0.330
  # B48B20: 400 N*m at 1550-4400 rpm, 190 kW at 5000-6500 rpm
  engine: {max_torque_nm: 400, max_power_kw: 190, max_rpm: 7000}

estimator:
  method: mangan2007
  model: coastdown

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
