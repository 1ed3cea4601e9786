# Honda Civic (10th generation, 2016-2018) 2.0 i-VTEC (K20C2) with the belt CVT (torque
# converter and lock-up), front-wheel drive, on opendbc's generated Civic DBC
# (honda_civic_touring_2016_can_generated: openpilot's HONDA_CIVIC, "Honda Civic 2016-18").
#
# Sources of the vehicle values (as gradientd/sim/cars.py's civic_cvt cites them):
#   engine: Honda's 2016 Civic press data for the K20C2: 158 hp (118 kW) at 6500 rpm,
#     138 lb-ft (187 N*m) at 4200 rpm.
#   gearbox: the CVT's ratio range 2.645-0.405 and the final drive 4.81 as published for
#     the 2.0 (quoted, not re-checked here against a Honda document); reverse at the lowest
#     pulley ratio.
#   mass: US curb weight 1294 kg (LX CVT) + 75 kg driver.
#   tyre: 215/55 R16 = 406.4 mm rim + 2 x 118.25 mm -> radius 0.3215 m.
# Estimated (replace with `gradientd calibrate` on logs of your car): coastdown A, B, C
#   (f0 0.0097, cd 0.30, A 2.12 m^2); eta 0.10 m/s^2; no brake pressure on this bus (the
#   brake switch: a braking row gives no prediction).
#
# Honda's checksum (4 bits, nibble sum with the ID) and 2-bit counter are on every mapped
# message but WHEEL_SPEEDS (checksum only), computed as opendbc's honda_checksum.
vehicle:
  mass_kg: 1369.0
  coastdown_a_n: 140.2                 # 1369 * 9.80665 * 0.0097 + 10
  coastdown_b_n_per_mps: 1.5
  coastdown_c_n_per_mps2: 0.382        # 0.5 * 1.202 * 0.30 * 2.12
  rolling_resistance_f: 0.0104
  drag_coefficient_cw: 0.30
  frontal_area_m2: 2.12
  air_density_kg_per_m3: 1.202
  brake_coefficient_n_per_bar: 180.0
  transmission: cvt
  gear_ratios: {reverse: 2.645}
  cvt_ratio_range: [0.405, 2.645]
  final_drive_ratio: 4.81
  tyre_radius_m: 0.3215
  engine: {max_torque_nm: 187, max_power_kw: 118, max_rpm: 6800}

estimator:
  method: mangan2007
  model: coastdown
  speed_gate_mps: 8.0
  filter: {window_s: 0.5, max_samples: 64}
  envelope: {max_brake_bar: 25.0, max_abs_accel_mps2: 3.0, max_abs_grade_deg: 25.0, holdoff_s: 0.5}
  shift_holdoff_s: 0.5
  warmup_s: 0.5

can:
  dbc: opendbc:honda_civic_touring_2016_can_generated.dbc
  output_dbc: gradientd:gradientd.dbc  # gradientd's own output frame, 0x3A0 (free here)
  output_message: GRADIENTD_OUTPUT
  interface: socketcan
  channel: can0                        # the powertrain bus (F-CAN)
  output_period_s: 0.02
  integrity: {scheme: honda}

signals:
  vehicle_speed:                       # the four wheels, each kept (Sample.values)
    message: WHEEL_SPEEDS
    signal: [WHEEL_SPEED_FL, WHEEL_SPEED_FR, WHEEL_SPEED_RL, WHEEL_SPEED_RR]
    unit: kph
    timeout_s: 0.1
  engine_torque:                       # the ECU's estimate of the engine's torque, N*m
    message: GAS_PEDAL_2
    signal: ENGINE_TORQUE_ESTIMATE
    timeout_s: 0.1
  engine_speed:                        # with the wheel speed it gives the CVT's ratio
    message: POWERTRAIN_DATA
    signal: ENGINE_RPM
    timeout_s: 0.1
  gear:                                # the shift lever: every forward range is the CVT's
    message: GEARBOX_CVT               # drive (its ratio is measured)
    signal: GEAR_SHIFTER
    gears: {P: park, R: reverse, N: neutral, D: drive, S: drive, L: drive}
    timeout_s: 0.1
  brake_switch:
    message: POWERTRAIN_DATA
    signal: BRAKE_PRESSED
    timeout_s: 0.1

daemon:
  listen_only: true                    # estimate and serve metrics, send no frame: check it on
                                       # your car first (README "Map your car", step 7)
