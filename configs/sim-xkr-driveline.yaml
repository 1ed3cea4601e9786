# gradientd config for the paper's test car, a Jaguar XKR (Mangan & Wang 2007),
# on the example powertrain database dbc/gradientd.dbc.
#
# Sections: vehicle, estimator (gradientd.model.params), can, signals (gradientd.can.mapping),
# daemon, metrics (gradientd.settings). Units are in the key names.
#
# = configs/sim-xkr-calibrated.yaml plus the vehicle.driveline block written by the old
#   simulator-only `python -m gradientd.calibrate_driveline` (gone: `gradientd calibrate`
#   now fits the driveline from logs, configs/sim-xkr.yaml) and estimator.shift_holdoff_s
#   0.3; the hand-assembled config of the robust method's comparison (issue #6), kept as
#   the reference the whole calibration is measured against (issue #13).

vehicle:
  # calibrated with gradientd calibrate: coastdown, braking, eta_exact
  mass_kg: 1950.0
  coastdown_a_n: 200.46
  coastdown_b_n_per_mps: 3.3436
  coastdown_c_n_per_mps2: 0.532
  rolling_resistance_f: 0.01048  # A / (m g)
  drag_coefficient_cw: 0.4024  # 2 C / (rho A_front)
  frontal_area_m2: 2.2
  air_density_kg_per_m3: 1.202
  brake_coefficient_n_per_bar: 254.1
  transmission: automatic        # automatic | dct | amt | manual | cvt
  gear_ratios: {1: 3.59, 2: 2.19, 3: 1.41, 4: 1.0, 5: 0.83, reverse: 3.16}
  final_drive_ratio: 3.06
  tyre_radius_m: 0.335
  # the tyres' slip per m/s^2 of traction (issue #27): the front end takes it out of the
  # measured acceleration; the accelerometer's calibration on the level drives
  # (estimator.fusion.tyre_slip_per_mps2 of configs/sim-xkr-fusion.yaml)
  tyre_slip_per_mps2: 0.0034
  torque_converter:
    speed_ratio: [0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.86]
    torque_ratio: [1.95, 1.824, 1.701, 1.58, 1.463, 1.349, 1.24, 1.137, 1.044, 1.0]
    coupling_speed_ratio: 0.86
  # Engine envelope, for the plausibility of the torque at its speed: the XKR's 4.2 l
  # supercharged V8, 298 kW at 6100 rpm, 541 N*m at 3500 rpm (Jaguar's published figures).
  engine: {max_torque_nm: 541, max_power_kw: 298, max_rpm: 6250}
  eta_mps2: {1: 0.1, 2: 0.2441, 3: 0.169, 4: 0.1286, 5: 0.1235, reverse: 0.1, shifting: 0.1043}
  driveline:  # fitted by gradientd.calibration.driveline from the calibration drives
    engine_inertia_kgm2: 0.2746  # engine + gear input
    turbine_inertia_kgm2: 0.0000
    wheel_inertia_kgm2: 2.015
    efficiency: {1: 0.9500, 2: 0.9551, 3: 0.9408, 4: 0.9274, 5: 0.8606}
    loss_n: {1: 642.7, 2: 360.1, 3: 202.6, 4: 119.8, 5: 85.5}
    loss_n_per_mps: 0.000
    accessory_power_w: 1168.4
    calibrated: true

estimator:
  method: mangan2007        # the paper's method
  model: coastdown          # coastdown (eq. 2) or standard (eq. 1)
  speed_gate_mps: 8.0       # no estimate below this (paper: ignored below 8 m/s)
  filter:
    window_s: 0.5           # least-squares differentiator window; lag about window_s / 2
    max_samples: 64
  envelope:
    max_brake_bar: 25.0
    max_abs_accel_mps2: 3.0
    max_abs_grade_deg: 25.0
    holdoff_s: 0.5
  shift_holdoff_s: 0.3       # after a shift; 0.5 for the paper model, the driveline model
                            # (rotating mass per gear) settles sooner: coverage >= 91 %
  warmup_s: 0.5
  # method: robust (issue #6) learns the mass (and optionally a force bias) online; its
  # tuning lives in a `robust:` sub-section, every key optional (gradientd/estimation/robust.py):
  # robust:
  #   mass_std_kg: 300.0            # prior one-sigma of the mass; re-opened after a stop
  #   stop_s: 3.0                   # standstill this long: people may have got in or out
  #   force_noise_n: 100.0          # error of the high-passed force balance
  #   excitation_mps2: 0.2          # |HP(a)| and |HP(F)|/m needed to learn mass
  #   excitation_time_constant_s: 1.0
  #   max_brake_for_learning_bar: 0.3
  #   brake_holdoff_s: 2.0
  #   max_slip_change_rpm: 100.0    # converter slip moving more: no mass learning
  #   max_slip_for_learning_rpm: 50 # converter slipping more (not locked): no mass learning
  #   shift_settle_s: 1.5           # no mass learning this long after a shift ends
  #   max_brake_rate_bar_per_s: 40  # brake pressure moving faster: invalid for a window
  #   bias_time_constant_s: 0.0     # > 0: learn a lasting force (headwind) over this time;
  #                                 #   a lasting climb is then learned as one too
  #   grade_noise_deg: 0.3          # floor of the reported one-sigma (GradientStdDev)

can:
  # The CAN database: gradientd:NAME.dbc for one bundled with gradientd (dbc/ of the
  # repository: this file works wherever it is copied to), a path relative to this file, or
  # opendbc:NAME.dbc for one of the opendbc package. Loaded with cantools in strict mode.
  # With a car's own DBC, `output_dbc: gradientd:gradientd.dbc` takes the output frame
  # from gradientd's DBC (see configs/opel-omega-2001.yaml).
  dbc: gradientd:gradientd.dbc
  interface: socketcan            # any python-can interface name
  channel: can0
  output_message: GRADIENTD_OUTPUT
  output_period_s: 0.02           # the output frame is sent on this grid
  # Rolling counters and checksums (can.integrity): a mapped message whose DBC has a
  # counter or checksum signal is checked from the first frame, always; the config says
  # how the car computes them, for the car and/or per message:
  #   integrity: {scheme: gradientd}          # gradientd's own DBC (algorithm in its comments)
  #   (a mapped message the scheme cannot check: refused unless declared unprotected)
  #   integrity: {scheme: toyota, messages: {SPEED: unprotected, GEAR_PACKET: toyota}}
  #   messages: {Motor_20: {scheme: vw_mqb, data_ids: [0xE9, ...16]}, ...}
  # Schemes: gradientd, toyota, honda, vw_mqb/vw_mlb/e2e_p2 (data_ids), e2e_p5 (data_id),
  # hyundai, subaru, chrysler, ... (gradientd/can/integrity.py). MESSAGE: unprotected is
  # the only way to use such a message unchecked (logged at start, a metric).
  integrity:
    scheme: gradientd
    # gradientd.dbc's messages without a counter or checksum (wheel speeds, inclinometer,
    # GNSS) are used unchecked, as declared here: a scheme refuses a mapped message it
    # cannot check unless the config says so
    messages: {WHEEL_SPEEDS: unprotected, INCLINOMETER: unprotected, GNSS_POSITION: unprotected, GNSS_STATUS: unprotected}
  # Staleness timeout of an input = max(staleness_min_s, staleness_cycles x the DBC
  # cycle time GenMsgCycleTime); staleness_default_s for messages without a cycle time.
  # signals.<input>.timeout_s overrides it.
  staleness_cycles: 5
  staleness_min_s: 0.1
  staleness_default_s: 1.0

signals:
  # Each estimator input: DBC message and signal, unit conversion to the estimator's
  # unit (m/s, N*m, rpm, bar, deg) from the DBC unit, or `unit:` to name it, or
  # `scale:`/`offset:` (estimator value = DBC value * scale + offset).
  vehicle_speed:
    message: WHEEL_SPEEDS
    signal: [WheelSpeedFL, WheelSpeedFR, WheelSpeedRL, WheelSpeedRR]  # averaged
    unit: km/h
  engine_torque:
    message: ENGINE_DATA
    signal: EngineTorque
  engine_speed:
    message: ENGINE_DATA
    signal: EngineSpeed
  turbine_speed:
    message: TRANSMISSION_DATA
    signal: TurbineSpeed
  gear:
    message: TRANSMISSION_DATA
    signal: GearPosition
    # DBC code (or value-table name) -> gear: 1..16 forward, neutral, park, reverse,
    # shifting, drive (a CVT's), ignore; unlisted codes (and `ignore`) give no sample, so
    # the gear goes stale. `gears: paper` is this mapping as a preset (the paper's codes).
    gears:
      NEUTRAL_PARK: 0
      GEAR_1: 1
      GEAR_2: 2
      GEAR_3: 3
      GEAR_4: 4
      GEAR_5: 5
      REVERSE: reverse
      SHIFT_IN_PROGRESS: shifting
      INVALID: ignore
  brake_pressure:
    message: BRAKE_DATA
    signal: BrakePressure
  inclinometer:                   # optional; the benchmark reference only
    message: INCLINOMETER
    signal: InclinationAngle
  longitudinal_accel:             # optional; the ESC accelerometer (method fusion, issue #13)
    message: ESC_DATA
    signal: LongitudinalAccel
    valid_signal: LongAccelValid  # 0: self-test, fault, saturated: invalid (the fallback)
    valid_values: [1]
  # optional: the GNSS position (issue #16). The estimator ignores it; `gradientd batch`
  # writes it beside each estimate and `gradientd map` matches the drives onto the road.
  latitude:
    message: GNSS_POSITION
    signal: Latitude
  longitude:
    message: GNSS_POSITION
    signal: Longitude
  altitude:
    message: GNSS_STATUS
    signal: Altitude
  gnss_fix:
    message: GNSS_STATUS
    signal: FixQuality

daemon:
  # `gradientd run` (gradientd.settings); every key is optional, these are the defaults.
  rx_queue_frames: 4096           # bound of the queue between socket and estimator
  queue_overflow: drop_oldest     # or drop_newest; drops are counted either way
  rx_batch_frames: 256            # frames read per wake-up, at most
  rcvbuf_bytes: 1048576           # SO_RCVBUF asked for (capped by net.core.rmem_max)
  reconnect_interval_s: 0.25      # reopen the bus this often while it is down or gone
  error_frames: true              # count CAN error frames by class, report bus-off
  bus_fault_hold_s: 1.0           # output says BUS_FAULT this long after a bus-off
  send_error_log_interval_s: 10   # at most one log line per error kind per interval
  watchdog: true                  # WATCHDOG=1 when systemd sets WatchdogSec=
  # stall_timeout_s: 4            # no pings after this long without progress (default WatchdogSec)
  status_interval_s: 5            # STATUS= line for `systemctl status`
  log_level: info                 # debug, info, warning, error

metrics:
  enabled: true
  address: 127.0.0.1              # Prometheus /metrics; localhost only unless changed
  port: 29108                     # 0 = any free port (logged); see README "Metrics"
