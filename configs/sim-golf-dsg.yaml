# WRITTEN by scripts/sim-calibrate.sh golf_dsg: `gradientd calibrate` on the simulated
# calibration logs of the golf_dsg, from configs/sim-golf-dsg-datasheet.yaml
# (its data sheet); re-run the script rather than editing this file.
#
# gradientd config for the simulator's VW Golf 7 1.4 TSI with the 7-speed dry dual-clutch
# DSG (DQ200), gear signal = the engaged gear (no shift flag), as a user writes it from the
# published data before calibration: the input of `gradientd calibrate`
# (scripts/sim-calibrate.sh golf_dsg -> configs/sim-golf-dsg.yaml; the same file serves
# golf_dsg_flag, whose gearbox flags each shift). Values from gradientd/sim/cars.py's
# sources (CARS["golf_dsg"].datasheet); A, B, C, kb and eta are placeholders that
# calibration fits.

vehicle:
  # calibrated with gradientd calibrate: coastdown, braking, eta_exact, driveline
  mass_kg: 1320.0
  coastdown_a_n: 135.72
  coastdown_b_n_per_mps: 2.8423
  coastdown_c_n_per_mps2: 0.3643
  rolling_resistance_f: 0.01048  # A / (m g)
  drag_coefficient_cw: 0.2768  # 2 C / (rho A_front)
  frontal_area_m2: 2.19
  air_density_kg_per_m3: 1.202
  brake_coefficient_n_per_bar: 179.4
  transmission: dct
  gear_ratios: {1: 3.765, 2: 2.273, 3: 1.531, 4: 1.122, 5: 0.84, 6: 0.679, 7: 0.568, reverse: 3.99}
  final_drive_ratio: 4.8
  tyre_radius_m: 0.317
  engine:
    max_torque_nm: 250.0
    max_power_kw: 103.0
    max_rpm: 6500
  eta_mps2: {1: 0.0, 2: 0.0, 3: 0.4046, 4: 0.2731, 5: 0.1661, 6: 0.1505, 7: 0.1029, reverse: 0.0, shifting: 0.0}
  driveline:  # fitted by gradientd calibrate from the calibration drives
    engine_inertia_kgm2: 0.1269  # engine + gear input
    turbine_inertia_kgm2: 0.0000
    wheel_inertia_kgm2: 3.168
    efficiency: {1: 0.9500, 2: 0.9500, 3: 0.9500, 4: 0.9500, 5: 0.9558, 6: 0.9424, 7: 0.8941}
    loss_n: {1: 515.9, 2: 290.2, 3: 178.0, 4: 116.1, 5: 73.5, 6: 49.1, 7: 32.3}
    loss_n_per_mps: 0.000
    accessory_power_w: 1521.4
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
