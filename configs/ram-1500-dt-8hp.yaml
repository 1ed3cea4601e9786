# Ram 1500 (DT, 2019-2024) 5.7 HEMI V8 with the 8-speed TorqueFlite automatic (ZF 8HP,
# torque converter), rear-wheel drive, on opendbc's generated DBC of this truck
# (chrysler_ram_dt_generated: openpilot's RAM_1500_5TH_GEN, "Ram 1500 2019-24"; its shared
# part is made by opendbc's generator script from the Stellantis common DBC, with the
# Ram's own IDs).
#
# Sources of the vehicle values:
#   engine: Ram's 2019 specifications for the 5.7 HEMI: 395 hp (295 kW) at 5600 rpm,
#     410 lb-ft (556 N*m) at 3950 rpm.
#   gearbox: the ZF 8HP ratio set 4.714/3.143/2.106/1.667/1.285/1.000/0.839/0.667,
#     reverse 3.317 (ZF's published 8HP70 ratios, which the TorqueFlite 8HP75 shares);
#     rear axle 3.21, the standard ratio with the 5.7 (3.92 optional: check your truck).
#   mass: curb weight about 5100 lb (2320 kg, Crew Cab 4x2) + 75 kg driver.
#   tyre: 275/65 R18 = 457.2 mm rim + 2 x 178.75 mm -> radius 0.407 m.
# Estimated (replace with `gradientd calibrate` on logs of your truck):
#   coastdown A = m g f0 + 20 N with f0 = 0.011 (light-truck tyres); B = 3.0 N/(m/s);
#   C = 1/2 rho cd A with Ram's cd 0.357 and A = 3.40 m^2 (a full-size pickup); eta 0.10
#   m/s^2 per gear; the torque converter a typical 8-speed's curve.
#
# Chrysler's checksum (CRC-8 SAE J1850, opendbc's chrysler_checksum) and 4-bit counter on
# every mapped message but TCM_1 (counter only: gradientd checks the counter). Traps of
# this bus (issue #26): the wheel speeds ESP_6.WHEEL_SPEED_* are in wheel rpm (speed in m/s
# = rpm x 2 pi r / 60 = rpm x 0.04262 with r = 0.407 m) and carry neither counter nor
# checksum: ESP_8.Vehicle_Speed is mapped instead. ESP_8.BRK_PRESSURE and BRAKE_PEDAL have
# placeholder ranges [0|1] (mapping either would make every braking frame of ESP_8, speed
# and all, out of range): the brake is ESP_1's pedal switch (as openpilot reads it).
vehicle:
  mass_kg: 2395.0
  coastdown_a_n: 278.4                 # 2395 * 9.80665 * 0.011 + 20
  coastdown_b_n_per_mps: 3.0
  coastdown_c_n_per_mps2: 0.729        # 0.5 * 1.202 * 0.357 * 3.40
  rolling_resistance_f: 0.0118
  drag_coefficient_cw: 0.357
  frontal_area_m2: 3.40
  air_density_kg_per_m3: 1.202
  brake_coefficient_n_per_bar: 330.0
  transmission: automatic
  gear_ratios: {1: 4.714, 2: 3.143, 3: 2.106, 4: 1.667, 5: 1.285, 6: 1.000, 7: 0.839, 8: 0.667, reverse: 3.317}
  final_drive_ratio: 3.21
  tyre_radius_m: 0.407
  torque_converter:
    speed_ratio:  [0.0, 0.2, 0.4, 0.6, 0.8, 0.87]
    torque_ratio: [1.9, 1.72, 1.52, 1.33, 1.11, 1.0]
    coupling_speed_ratio: 0.87
  engine: {max_torque_nm: 556, max_power_kw: 295, max_rpm: 5800}
  eta_mps2: {1: 0.10, 2: 0.10, 3: 0.10, 4: 0.10, 5: 0.10, 6: 0.10, 7: 0.10, 8: 0.10, reverse: 0.10, shifting: 0.10}

estimator:
  method: mangan2007
  model: coastdown
  speed_gate_mps: 8.0
  filter: {window_s: 0.5, max_samples: 64}
  envelope: {max_brake_bar: 25.0, max_abs_accel_mps2: 3.0, max_abs_grade_deg: 25.0, holdoff_s: 0.5}
  shift_holdoff_s: 0.5
  warmup_s: 0.5

can:
  dbc: opendbc:chrysler_ram_dt_generated.dbc
  output_dbc: gradientd:gradientd.dbc  # gradientd's own output frame, 0x3A0 (free here)
  output_message: GRADIENTD_OUTPUT
  interface: socketcan
  channel: can0                        # the powertrain bus at the camera harness
  output_period_s: 0.02
  integrity: {scheme: chrysler}

signals:
  vehicle_speed:                       # the ESC's vehicle speed
    message: ESP_8
    signal: Vehicle_Speed
    unit: km/h
    timeout_s: 0.1
  engine_torque:                       # the engine's effective torque (DBC comment), N*m
    message: ECM_1
    signal: ENGINE_TORQUE
    timeout_s: 0.1
  engine_speed:                        # the DBC gives no unit: rpm
    message: ECM_1
    signal: ENGINE_RPM
    unit: rpm
    timeout_s: 0.1
  turbine_speed: {message: TCM_1, signal: INPUT_SPEED, timeout_s: 0.1}
  gear:                                # the gear engaged; P/R/N codes are not documented:
    message: TCM_1                     # no sample (the gear goes stale; below the speed gate
    signal: ACTUAL_GEAR                # anyway). SHIFT_PENDING taken as the shift in
    gears: {1: 1, 2: 2, 3: 3, 4: 4, 5: 5, 6: 6, 7: 7, 8: 8}   # progress: check on a log
    shifting_signal: SHIFT_PENDING
    timeout_s: 0.1
  brake_switch:                        # 1 = pedal pressed (openpilot's brakePressed)
    message: ESP_1
    signal: Brake_Pedal_State
    timeout_s: 0.1

daemon:
  listen_only: true                    # estimate and serve metrics, send no frame: check it on
                                       # your truck first (README "Map your car", step 7)
