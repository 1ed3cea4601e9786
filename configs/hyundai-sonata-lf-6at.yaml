# Hyundai Sonata (LF, 2015-2019) 2.4 GDI with the 6-speed automatic (A6MF2, torque
# converter), front-wheel drive, on opendbc's Hyundai/Kia C-CAN DBC (hyundai_kia_generic.dbc).
#
# Sources of the vehicle values:
#   engine: Hyundai's 2015 Sonata press data: Theta II 2.4 GDI, 185 hp (138 kW) at
#     6000 rpm, 178 lb-ft (241 N*m) at 4000 rpm; cd 0.27.
#   gearbox: A6MF2 ratios 4.212/2.637/1.800/1.386/1.000/0.772, reverse 3.385, and the
#     final drive 3.648, as published for this gearbox behind the 2.4 GDI (quoted, not
#     re-checked here against a Hyundai document: compare with your car's workshop data).
#   mass: US curb weight about 3250 lb (1475 kg, SE) + 75 kg driver.
#   tyre: 215/55 R17 (Sport/Limited) = 431.8 mm rim + 2 x 118.25 mm -> radius 0.334 m.
# Estimated (replace with `gradientd calibrate` on logs of your car):
#   coastdown A = m g f0 + 10 N with f0 = 0.010; B = 1.8 N/(m/s); C = 1/2 rho cd A with
#   cd 0.27 and A = 2.25 m^2 (a mid-size sedan's frontal area); eta 0.10 m/s^2 per gear;
#   brake coefficient 200 N/bar; torque converter: a typical 6-speed automatic's curve.
vehicle:
  mass_kg: 1550.0
  coastdown_a_n: 162.0                 # 1550 * 9.80665 * 0.010 + 10
  coastdown_b_n_per_mps: 1.8
  coastdown_c_n_per_mps2: 0.365        # 0.5 * 1.202 * 0.27 * 2.25
  rolling_resistance_f: 0.0107
  drag_coefficient_cw: 0.27
  frontal_area_m2: 2.25
  air_density_kg_per_m3: 1.202
  brake_coefficient_n_per_bar: 200.0
  transmission: automatic
  gear_ratios: {1: 4.212, 2: 2.637, 3: 1.800, 4: 1.386, 5: 1.000, 6: 0.772, reverse: 3.385}
  final_drive_ratio: 3.648
  tyre_radius_m: 0.334
  torque_converter:
    speed_ratio:  [0.0, 0.2, 0.4, 0.6, 0.8, 0.87]
    torque_ratio: [1.9, 1.72, 1.52, 1.33, 1.11, 1.0]
    coupling_speed_ratio: 0.87
  engine: {max_torque_nm: 241, max_power_kw: 138, max_rpm: 6750}
  eta_mps2: {1: 0.10, 2: 0.10, 3: 0.10, 4: 0.10, 5: 0.10, 6: 0.10, reverse: 0.10, shifting: 0.10}

estimator:
  method: mangan2007
  model: coastdown
  speed_gate_mps: 8.0
  filter: {window_s: 0.5, max_samples: 64}
  envelope: {max_brake_bar: 25.0, max_abs_accel_mps2: 3.0, max_abs_grade_deg: 25.0, holdoff_s: 0.5}
  shift_holdoff_s: 0.5
  warmup_s: 0.5

can:
  dbc: opendbc:hyundai_kia_generic.dbc
  output_dbc: gradientd:gradientd.dbc  # gradientd's own output frame, 0x3A0
  output_message: GRADIENTD_OUTPUT
  interface: socketcan
  channel: can0                        # C-CAN (e.g. at the OBD port or the camera harness)
  output_period_s: 0.02
  integrity:
    scheme: hyundai                    # WHL_SPD11: bit count; TCS13: nibble sum
    messages:
      # Counters and checksums on these exist in the DBC, but how Hyundai computes them
      # is documented nowhere we know of (opendbc and the panda check none of the three): used unchecked.
      TCU11: unprotected
      TCU13: unprotected
      ESP12: unprotected
      EMS11: unprotected               # neither a counter nor a checksum in the DBC

signals:
  vehicle_speed:                       # four wheels, each kept (Sample.values)
    message: WHL_SPD11
    signal: [WHL_SPD_FL, WHL_SPD_FR, WHL_SPD_RL, WHL_SPD_RR]
    unit: km/h
    timeout_s: 0.1
  engine_torque:                       # indicated torque TQI_ACOR minus friction TQFR, both
    message: EMS11                     # in % of the standard torque EMS12.TQ_STND (another
    signal: TQI_ACOR                   # message: a constant here, 241 N*m / 100 %; read
    subtract: TQFR                     # TQ_STND off a log of your car)
    scale: 2.41
    valid_signal: F_SUB_TQI            # 1 = substitute torque value
    invalid_values: [1]
    timeout_s: 0.1
  engine_speed: {message: EMS11, signal: N, timeout_s: 0.1}
  turbine_speed: {message: TCU11, signal: N_TC, timeout_s: 0.1}
  gear:                                # the TCU's target gear: during a shift already the
    message: TCU13                     # gear being engaged (the shift hold-off covers it);
    signal: CF_Tcu_TarGr               # no value table: coded as TCU12.CUR_GR (P 0, D 1-8,
    gears: {0: park, 1: 1, 2: 2, 3: 3, 4: 4, 5: 5, 6: 6, 14: reverse}   # R 14): check on a log
    timeout_s: 0.1
  brake_pressure:
    message: ESP12
    signal: CYL_PRES                   # master cylinder pressure, bar
    valid_signal: CYL_PRESS_DIAG       # 1 = sensor fault
    invalid_values: [1]
    timeout_s: 0.1
  longitudinal_accel:
    message: ESP12
    signal: LONG_ACCEL
    valid_signal: LONG_ACCEL_DIAG
    invalid_values: [1]
    timeout_s: 0.1

daemon:
  listen_only: true                    # estimate and serve metrics, send no frame: check it on
                                       # your car first (README "Map your car", step 7)
