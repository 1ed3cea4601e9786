# Subaru Outback (BS, 2015-2017) 2.5i (FB25) with the Lineartronic CVT (chain CVT behind a
# torque converter with lock-up), symmetrical all-wheel drive, on opendbc's generated DBC
# of the pre-global platform (subaru_outback_2015_generated: openpilot's
# SUBARU_OUTBACK_PREGLOBAL, "Subaru Outback 2015-17"). The global-platform DBC
# (subaru_global_2017_generated) carries no engine torque: a config cannot be made on it.
#
# Sources of the vehicle values:
#   engine: Subaru's 2015 Outback specifications for the FB25: 175 hp (130 kW) at 5800 rpm,
#     174 lb-ft (235 N*m) at 4000 rpm.
#   gearbox: the Lineartronic's ratio range 3.581-0.570 and the final drive 4.111 as
#     published for the 2.5i (quoted, not re-checked here against a Subaru document);
#     reverse 3.667.
#   mass: US curb weight 3593 lb (1630 kg, 2.5i) + 75 kg driver.
#   tyre: 225/65 R17 = 431.8 mm rim + 2 x 146.25 mm -> radius 0.362 m.
# Estimated (replace with `gradientd calibrate` on logs of your car): coastdown A, B, C
#   (f0 0.011 for AWD, cd 0.37 and A 2.60 m^2: an estate's); eta 0.10 m/s^2.
#
# NOT KNOWN, check before you trust a number: opendbc gives Engine.Engine_Torque no unit
# and a placeholder range [0|255] (15 bits, unsigned): taken here as N*m (scale 1), which
# makes every frame of a torque above 255 N*m out of range (this engine's peak is 235),
# and a drag torque below 0 unsendable. Compare it with the acceleration on a log of your
# car (the commissioning check of issue #26, gradientd check-config --log).
#
# This platform's powertrain frames carry a 4-bit counter and no checksum (opendbc's
# Subaru checksum is the global platform's): Throttle and Transmission are checked by
# their counters; Engine, Wheel_Speeds and CruiseControl carry neither and are used
# unchecked, declared below.
vehicle:
  mass_kg: 1705.0
  coastdown_a_n: 193.9                 # 1705 * 9.80665 * 0.011 + 10
  coastdown_b_n_per_mps: 2.0
  coastdown_c_n_per_mps2: 0.578        # 0.5 * 1.202 * 0.37 * 2.60
  rolling_resistance_f: 0.0116
  drag_coefficient_cw: 0.37
  frontal_area_m2: 2.60
  air_density_kg_per_m3: 1.202
  brake_coefficient_n_per_bar: 230.0
  transmission: cvt
  gear_ratios: {reverse: 3.667}
  cvt_ratio_range: [0.570, 3.581]
  final_drive_ratio: 4.111
  tyre_radius_m: 0.362
  engine: {max_torque_nm: 235, max_power_kw: 130, max_rpm: 6000}

estimator:
  method: mangan2007
  model: coastdown
  speed_gate_mps: 8.0
  filter: {window_s: 0.5, max_samples: 64}
  envelope: {max_brake_bar: 25.0, max_abs_accel_mps2: 3.0, max_abs_grade_deg: 25.0, holdoff_s: 0.5}
  shift_holdoff_s: 0.5
  warmup_s: 0.5

can:
  dbc: opendbc:subaru_outback_2015_generated.dbc
  output_dbc: gradientd:gradientd.dbc  # gradientd's own output frame, 0x3A0 (free here)
  output_message: GRADIENTD_OUTPUT
  interface: socketcan
  channel: can0
  output_period_s: 0.02
  integrity:
    messages:                          # counters only (no scheme: no checksum here)
      Engine: unprotected
      Wheel_Speeds: unprotected
      CruiseControl: unprotected

signals:
  vehicle_speed:                       # the four wheels, each kept (Sample.values)
    message: Wheel_Speeds
    signal: [FL, FR, RL, RR]
    unit: kph
    timeout_s: 0.1
  engine_torque:                       # NOT KNOWN: see the top of this file
    message: Engine
    signal: Engine_Torque
    scale: 1.0
    timeout_s: 0.1
  engine_speed:                        # with the wheel speed it gives the CVT's ratio
    message: Throttle
    signal: Engine_RPM
    unit: rpm
    timeout_s: 0.1
  gear:                                # the selector: 1-6 are the manual mode's steps of
    message: Transmission              # the drive range (the ratio is measured)
    signal: Gear
    gears: {0: neutral, 1: drive, 2: drive, 3: drive, 4: drive, 5: drive, 6: drive, 14: reverse, 15: park}
    timeout_s: 0.1
  brake_switch:
    message: CruiseControl
    signal: Brake_Pedal_On
    timeout_s: 0.1

daemon:
  listen_only: true                    # estimate and serve metrics, send no frame: check it on
                                       # your car first (README "Map your car", step 7)
