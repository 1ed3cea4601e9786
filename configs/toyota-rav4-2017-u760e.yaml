# Toyota RAV4 (XA40, 2016-2018) 2.5 L (2AR-FE) with the Aisin U760E 6-speed automatic
# (torque converter), front-wheel drive, on openpilot's DBC of this car
# (opendbc toyota_new_mc_pt_generated: TOYOTA_RAV4, "Toyota RAV4 2017-18") and, for the
# gear and the turbine speed that DBC does not define, gradientd's toyota_ect1f03.dbc (the
# frame 0x1D0 from Toyota's reference DBC). The same car on Toyota's reference names only:
# toyota-rav4-2017-u760e-ref.yaml.
#
# Sources of the vehicle values (published data; nothing here is fitted to a drive):
#   engine: Toyota's 2017 RAV4 specifications: 2AR-FE, 176 hp (131 kW) at 6000 rpm,
#     172 lb-ft (233 N*m) at 4100 rpm.
#   gearbox: U760E ratios 3.300/1.900/1.420/1.000/0.713/0.609, reverse 4.148, final drive
#     3.815 (as published for the RAV4 2.5 with the U760E; quoted, not re-checked here
#     against a Toyota document: compare with your car's data, or read VTORATIO below).
#   mass: US curb weight 3435 lb (1558 kg, LE FWD) + 75 kg driver.
#   tyre: 225/65 R17 (LE, XLE) = 431.8 mm rim + 2 x 146.25 mm -> radius 0.362 m.
# Estimated (replace with `gradientd calibrate` on logs of your car):
#   coastdown A = m g f0 + 10 N with f0 = 0.0106; B = 2.0 N/(m/s); C = 1/2 rho cd A with
#   Toyota's cd 0.33 and A = 2.60 m^2 (a compact SUV's frontal area); eta 0.10 m/s^2 per
#   gear; the torque converter a typical 6-speed automatic's curve.
#
# Traps of this bus (issue #26): GEAR_PACKET.GEAR is the shift lever (P/R/N/D), not the
# gear; the gear is ECT1F03.SFTOUT, counted from 0. openpilot's DBC defines no checksum on
# ENGINE_RPM (0x1C4) and BRAKE_MODULE, though the frame 0x1C4 carries one (Toyota's
# reference DBC: ENGF07SM): used unchecked, declared below. ECT1S10.VTORATIO (reference
# DBC) is the gear ratio times the final drive. The ESC's longitudinal acceleration GVC
# reads positive rearward.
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
  # two files, one database: openpilot's powertrain DBC and the transmission frame it lacks
  dbc: [opendbc:toyota_new_mc_pt_generated.dbc, gradientd:toyota_ect1f03.dbc]
  output_dbc: gradientd:gradientd.dbc  # gradientd's own output frame, 0x3A0 (free here)
  output_message: GRADIENTD_OUTPUT
  interface: socketcan
  channel: can0                        # the powertrain bus (at the camera's or the OBD port)
  output_period_s: 0.02
  integrity:
    scheme: toyota                     # (length + ID bytes + the other bytes) mod 256
    messages:
      ENGINE_RPM: unprotected          # no checksum in openpilot's DBC (see the top)
      BRAKE_MODULE: unprotected        # neither counter nor checksum on the bus

signals:
  vehicle_speed:                       # the VSC's vehicle speed
    message: SPEED
    signal: SPEED
    unit: km/h
    timeout_s: 0.1
  engine_torque:                       # the engine ECU's actual torque, N*m
    message: GAS_PEDAL
    signal: ETQREAL
    timeout_s: 0.1
  engine_speed: {message: ENGINE_RPM, signal: RPM, timeout_s: 0.1}
  turbine_speed: {message: ECT1F03, signal: NT, timeout_s: 0.1}
  gear:                                # the gear engaged, counted from 0; P/R/N codes are
    message: ECT1F03                   # not documented: no sample (the gear goes stale;
    signal: SFTOUT                     # below the speed gate anyway): check on a log
    gears: {0: 1, 1: 2, 2: 3, 3: 4, 4: 5, 5: 6}
    timeout_s: 0.1
  brake_switch:                        # no brake pressure of known unit on this DBC
    message: BRAKE_MODULE
    signal: BRAKE_PRESSED
    timeout_s: 0.1
  longitudinal_accel:                  # the VSC's acceleration (m/s^2), positive rearward:
    message: VSC1S07                   # negated; its checksum VSC07SUM is found by
    signal: GVC                        # Toyota's reference name
    scale: -1.0
    timeout_s: 0.1

daemon:
  listen_only: true                    # estimate and serve metrics, send no frame: check it on
                                       # your car first (README "Map your car", step 7)
