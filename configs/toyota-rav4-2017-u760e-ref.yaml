# Toyota RAV4 (XA40, 2016-2018) 2.5 L (2AR-FE) with the Aisin U760E 6-speed automatic
# (torque converter), front-wheel drive, on Toyota's reference DBC
# (opendbc toyota_2017_ref_pt.dbc: Toyota's own message and signal names of 2017 cars).
# The same car on openpilot's names: toyota-rav4-2017-u760e.yaml (the vehicle values and
# their sources are the same; see there).
#
# Every checksum here is under a reference name (ENG01SUM, ENGF07SM, VSC03SUM, ECTF03SM,
# VSC07SUM: ...SUM or ...SM in the frame's last byte), which gradientd finds by Toyota's
# naming (gradientd/can/field_names.py); these frames carry no counter. The brake
# pressure VSC1F06.PMC (master cylinder, MPa) has neither. All ranges of this DBC are
# [0|0] (none given). Traps (issue #26): ECT1S92.B_GEAR reads 0 on a real bus; the gear is
# ECT1F03.SFTOUT, counted from 0; ECT1S10.VTORATIO is the gear ratio times the final drive;
# GVC reads positive rearward.
vehicle:
  mass_kg: 1635.0
  coastdown_a_n: 180.3                 # 1635 * 9.80665 * 0.0106 + 10
  coastdown_b_n_per_mps: 2.0
  coastdown_c_n_per_mps2: 0.516        # 0.5 * 1.202 * 0.33 * 2.60
  rolling_resistance_f: 0.0112
  drag_coefficient_cw: 0.33
  frontal_area_m2: 2.60
  air_density_kg_per_m3: 1.202
  brake_coefficient_n_per_bar: 230.0
  transmission: automatic
  gear_ratios: {1: 3.300, 2: 1.900, 3: 1.420, 4: 1.000, 5: 0.713, 6: 0.609, reverse: 4.148}
  final_drive_ratio: 3.815
  tyre_radius_m: 0.362
  torque_converter:
    speed_ratio:  [0.0, 0.2, 0.4, 0.6, 0.8, 0.87]
    torque_ratio: [1.9, 1.72, 1.52, 1.33, 1.11, 1.0]
    coupling_speed_ratio: 0.87
  engine: {max_torque_nm: 233, max_power_kw: 131, max_rpm: 6500}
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
  dbc: opendbc:toyota_2017_ref_pt.dbc
  output_dbc: gradientd:gradientd.dbc  # gradientd's own output frame, 0x3A0 (free here)
  output_message: GRADIENTD_OUTPUT
  interface: socketcan
  channel: can0
  output_period_s: 0.02
  integrity:
    scheme: toyota                     # (length + ID bytes + the other bytes) mod 256
    messages:
      VSC1F06: unprotected             # neither counter nor checksum in the DBC

signals:
  vehicle_speed:                       # the VSC's vehicle speed (openpilot: SPEED.SPEED)
    message: VSC1S03
    signal: SP1
    unit: km/h
    timeout_s: 0.1
  engine_torque:                       # the engine ECU's actual torque, N*m
    message: ENG1S01                   # (openpilot: GAS_PEDAL.ETQREAL)
    signal: ETQREAL
    timeout_s: 0.1
  engine_speed: {message: ENG1F07, signal: NE1, timeout_s: 0.1}
  turbine_speed: {message: ECT1F03, signal: NT, timeout_s: 0.1}
  gear:                                # the gear engaged, counted from 0; P/R/N codes are
    message: ECT1F03                   # not documented: no sample (check on a log)
    signal: SFTOUT
    gears: {0: 1, 1: 2, 2: 3, 3: 4, 4: 5, 5: 6}
    timeout_s: 0.1
  brake_pressure:                      # master cylinder pressure, MPa
    message: VSC1F06
    signal: PMC
    timeout_s: 0.1
  longitudinal_accel:                  # the VSC's acceleration (m/s^2), positive rearward:
    message: VSC1S07                   # negated
    signal: GVC
    scale: -1.0
    timeout_s: 0.1

daemon:
  listen_only: true                    # estimate and serve metrics, send no frame: check it on
                                       # your car first (README "Map your car", step 7)
