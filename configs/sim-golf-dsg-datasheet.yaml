# gradientd config for the simulator's VW Golf 7 1.4 TSI with the 7-speed dry dual-clutch
# DSG (DQ200), gear signal = the engaged gear (no shift flag), as a user writes it from the
# published data before calibration: the input of `gradientd calibrate`
# (scripts/sim-calibrate.sh golf_dsg -> configs/sim-golf-dsg.yaml; the same file serves
# golf_dsg_flag, whose gearbox flags each shift). Values from gradientd/sim/cars.py's
# sources (CARS["golf_dsg"].datasheet); A, B, C, kb and eta are placeholders that
# calibration fits.

vehicle:
  mass_kg: 1320.0                 # EU unladen (with 75 kg driver)
  coastdown_a_n: 130.0            # placeholders, fitted by gradientd calibrate --coastdown
  coastdown_b_n_per_mps: 0.0
  coastdown_c_n_per_mps2: 0.40
  rolling_resistance_f: 0.0100
  drag_coefficient_cw: 0.30
  frontal_area_m2: 2.19
  air_density_kg_per_m3: 1.202
  brake_coefficient_n_per_bar: 180.0   # placeholder, fitted by --braking
  transmission: dct
  # DQ200 (0AM): 3.765/2.273/1.531/1.122 on the 4.800 final drive, 1.176/0.951/0.795 and
  # reverse on 3.429, folded onto 4.800 (x 3.429 / 4.800); 225/45 R17 (0.317 m)
  gear_ratios: {1: 3.765, 2: 2.273, 3: 1.531, 4: 1.122, 5: 0.840, 6: 0.679, 7: 0.568, reverse: 3.99}
  final_drive_ratio: 4.8
  tyre_radius_m: 0.317
  # 1.4 TSI 103 kW: 250 N*m at 1500-3500 rpm
  engine: {max_torque_nm: 250, max_power_kw: 103, max_rpm: 6500}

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
