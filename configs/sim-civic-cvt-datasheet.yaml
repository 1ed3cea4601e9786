# gradientd config for the simulator's Honda Civic (10th gen.) 2.0 i-VTEC with a belt CVT
# (torque converter and lock-up), as a user writes it from the published data before
# calibration: the input of `gradientd calibrate` (scripts/sim-calibrate.sh civic_cvt ->
# configs/sim-civic-cvt.yaml). Values from gradientd/sim/cars.py's sources
# (CARS["civic_cvt"].datasheet); A, B, C, kb and eta are placeholders that calibration
# fits. No converter chart is published: the generic one is used.

vehicle:
  mass_kg: 1369.0                 # US curb weight 1294 kg (LX CVT) + 75 kg driver
  coastdown_a_n: 130.0            # placeholders, fitted by gradientd calibrate --coastdown
  coastdown_b_n_per_mps: 0.0
  coastdown_c_n_per_mps2: 0.40
  rolling_resistance_f: 0.0097
  drag_coefficient_cw: 0.30
  frontal_area_m2: 2.12
  air_density_kg_per_m3: 1.202
  brake_coefficient_n_per_bar: 180.0   # placeholder, fitted by --braking
  transmission: cvt
  # ratio range 2.645-0.405, final drive 4.81; reverse at the lowest pulley ratio;
  # 215/55 R16 (0.3215 m)
  gear_ratios: {reverse: 2.645}
  cvt_ratio_range: [0.405, 2.645]
  final_drive_ratio: 4.81
  tyre_radius_m: 0.3215
  # K20C2: 187 N*m at 4200 rpm, 118 kW at 6500 rpm
  engine: {max_torque_nm: 187, max_power_kw: 118, max_rpm: 6800}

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
  gear_ratio: {message: CVT_DATA, signal: CvtRatio}
  brake_pressure: {message: BRAKE_DATA, signal: BrakePressure}
  longitudinal_accel: {message: ESC_DATA, signal: LongitudinalAccel}
  inclinometer: {message: INCLINOMETER, signal: InclinationAngle}   # calibration drives only
