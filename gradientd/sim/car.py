"""The true car: longitudinal dynamics of body, wheels, driveline and engine.

For a stepped automatic (the XKR's 5-speed, an 8-speed): three rotating bodies
(engine+pump, turbine+gear input, vehicle+wheels), coupled by the torque converter and
lock-up clutch, and by the gearbox (rigid in gear, slipping clutches during a shift).
Dual-clutch and CVT cars run their own loops (dct.py, cvt.py) over the same body, engine
and environment.  Explicit integration at a fixed step (5 ms by default); every power
flow is booked so tests can check the energy balance.
"""

from __future__ import annotations

import math

import numpy as np

from gradientd.sim.cvt import simulate_cvt
from gradientd.sim.dct import simulate_dct
from gradientd.sim.powertrain import (
    RPM,
    GearboxParams,
    choose_gear,
    converter_torques,
    drag_torque,
    full_load_torque,
    upshift_speed_kph,
)
from gradientd.sim.road import Road
from gradientd.sim.types import (
    LU_ENGAGING,
    LU_LOCKED,
    LU_OPEN,
    CarParams,
    CvtParams,
    DctParams,
    Environment,
    G,
    Record,
)

# transmission modes
GEAR, SHIFT, NEUTRAL, ENGAGE = 0, 1, 2, 3


def choose_gear_speed(gb: GearboxParams, gear: int) -> float:
    """Speed (km/h) above which a steady cruise leaves `gear` (light pedal)."""
    return upshift_speed_kph(gb, gear, 0.15)


def _smoothstep(u: float) -> float:
    if u <= 0.0:
        return 0.0
    if u >= 1.0:
        return 1.0
    return u * u * (3.0 - 2.0 * u)


def simulate(
    car: CarParams,
    road: Road,
    driver,
    env: Environment,
    duration_s: float,
    rng: np.random.Generator,
    dt_s: float = 0.005,
    initial_speed_mps: float = 0.0,
) -> Record:
    """Integrate the car along `road` under `driver` for `duration_s`; one row per step.

    Every gearbox records the same columns (see `_finish_automatic` for the ones that
    describe the transmission: gear_code, input_rads, ratio, clutch).
    """
    if isinstance(car.gearbox, DctParams):
        return simulate_dct(car, road, driver, env, duration_s, rng, dt_s, initial_speed_mps)
    if isinstance(car.gearbox, CvtParams):
        return simulate_cvt(car, road, driver, env, duration_s, rng, dt_s, initial_speed_mps)
    rec = _simulate_automatic(car, road, driver, env, duration_s, rng, dt_s, initial_speed_mps)
    return _finish_automatic(rec, car)


def _finish_automatic(rec: Record, car: CarParams) -> Record:
    """The transmission columns of a stepped automatic, from its recorded state.

    gear_code: the gear as the TCM reports it in the shared codes (-2 shift in progress,
    -1 reverse, 0 neutral, 1..N); input_rads: the gearbox input (turbine) speed; ratio: the
    true input/output ratio of the gear carrying the torque (the gear being left during a
    shift, 0 in neutral); clutch: the lock-up clutch, 0 open, 1 slipping, 2 locked.
    """
    a = rec.arrays
    gb = car.gearbox
    assert isinstance(gb, GearboxParams)  # simulate() sent the DCT and CVT elsewhere
    n = gb.n_forward
    sig = a["gear_sig"]
    code = np.where(sig == n + 2, -2, np.where(sig == n + 1, -1, sig))
    eng = a["gear_engaged"].astype(np.int64)
    table = np.array([0.0, *gb.ratios, gb.reverse_ratio])
    a["gear_code"] = code.astype(float)
    a["input_rads"] = a["wt_rads"]
    a["ratio"] = table[np.clip(eng, 0, n + 1)]
    a["clutch"] = a["lockup"]
    return rec


def _simulate_automatic(
    car: CarParams,
    road: Road,
    driver,
    env: Environment,
    duration_s: float,
    rng: np.random.Generator,
    dt_s: float,
    initial_speed_mps: float,
) -> Record:
    """The stepped automatic: converter, lock-up, clutch-to-clutch shifts."""
    eng, cv, gb = car.engine, car.converter, car.gearbox
    assert isinstance(gb, GearboxParams)  # simulate() sent the DCT and CVT elsewhere
    n_fwd = gb.n_forward
    rev_code, shift_code = n_fwd + 1, n_fwd + 2  # 6 and 7 for the XKR's five gears
    lu_from = cv.lockup_from_gear
    comp_acc = eng.demand_includes_accessories
    r = car.rolling_radius_m
    fd = gb.final_drive
    je, jt = eng.inertia_kgm2, gb.turbine_inertia_kgm2
    grade_list = road.grade_rad.tolist()
    n_grade = len(grade_list)
    step_m = road.step_m
    mass = car.mass_kg
    # wheel-side equivalent mass: wheels plus propshaft reflected through the final drive
    m_rot = (car.wheel_inertia_kgm2 + car.propshaft_inertia_kgm2 * fd * fd) / (r * r)
    aero_k = 0.5 * car.air_density * car.drag_coefficient * car.frontal_area_m2
    idle_w = eng.idle_rpm / RPM

    ratios = (0.0, *gb.ratios, -gb.reverse_ratio)  # index = gear code 1..N, N+1 = reverse
    effs = (
        1.0,
        *(e * gb.final_drive_eff for e in gb.mesh_eff),
        gb.reverse_eff * gb.final_drive_eff,
    )

    n = round(duration_s / dt_s) + 1
    # gust noise (Ornstein-Uhlenbeck), A/C cycle, all drawn up front
    gust_a = math.exp(-dt_s / env.gust_tau_s)
    gust_w = (rng.standard_normal(n) * env.gust_sigma_mps * math.sqrt(1 - gust_a * gust_a)).tolist()
    ac_phase = float(rng.uniform(0, env.ac_period_s))
    ac_a = math.exp(-dt_s / env.ac_tau_s)
    ac_w = (rng.standard_normal(n) * env.ac_sigma_nm * math.sqrt(1 - ac_a * ac_a)).tolist()
    ac_var = 0.0

    cols = (  # noqa: SIM905
        "t_s v_mps a_mps2 s_m we_rads wt_rads te_gross_nm te_net_nm gear_sig pedal brake_bar "
        "brake_force_n drive_force_n wind_mps mass_kg pitch_deg lockup gear_engaged grade_rad "
        "torque_cut"
    ).split()
    out = {c: np.empty(n) for c in cols}
    rec = [out[c] for c in cols]

    # state
    s = 0.0
    v = 0.0
    we = idle_w
    wt = 0.0
    te = 40.0
    idle_int = 40.0
    p_brake = 20.0
    mode = GEAR
    gear = 1
    g_from = g_to = 1
    t_shift0 = -10.0
    t_last_shift = -10.0
    engage_w0 = 0.0
    lu = LU_OPEN
    t_lu0 = 0.0
    if initial_speed_mps > 0.0:
        # start cruising (the paper's ACC and motorway runs): in the scheduled gear at
        # light load, converter locked where the TCM would lock it, engine at that speed
        v = initial_speed_mps
        p_brake = 0.0
        while gear < n_fwd and v * 3.6 > choose_gear_speed(gb, gear):
            gear += 1
        wt = ratios[gear] * fd / r * v
        if gear >= lu_from and v * 3.6 > cv.lockup_kph[gear - lu_from]:
            lu = LU_LOCKED
            we = wt
        else:
            we = max(wt * 1.03, idle_w)
        te = 60.0
    selector = "D"
    gust = 0.0
    pitch = 0.0
    pitch_rate = 0.0
    heading = 1.0
    a_prev = 0.0
    wn = 2 * math.pi * car.pitch_freq_hz
    driver_every = max(1, round(0.02 / dt_s))
    driver.set_step(driver_every * dt_s)
    # energy bookkeeping (J)
    e_engine = e_conv = e_lu = e_drag_in = e_mesh = e_brake = e_res = e_snap = 0.0
    e0 = None

    for k in range(n):
        t = k * dt_s
        # --- road
        x = s / step_m
        i = int(x)
        if i < 0:
            theta = grade_list[0]
        elif i >= n_grade - 1:
            theta = grade_list[-1]
        else:
            g0 = grade_list[i]
            theta = g0 + (x - i) * (grade_list[i + 1] - g0)
        sin_t = math.sin(theta)
        cos_t = math.cos(theta)
        # --- driver
        g_now = ratios[gear] * fd / r if mode == GEAR else 0.0
        if k % driver_every == 0:
            # the driver (or ACC) acts every 20 ms; pedal and brake hold in between
            pedal, brake_cmd, sel = driver.step(t, s, v, a_prev, theta, g_now, we)
            dm = driver.take_mass_change()
            if dm:
                mass += dm
            heading = driver.heading
        if e0 is None:
            e0 = 0.5 * (mass + m_rot) * v * v + 0.5 * je * we * we + 0.5 * jt * wt * wt
        p_brake += (brake_cmd - p_brake) * dt_s / car.brake_lag_s
        speed_kph = abs(v) * 3.6
        # --- selector
        if sel != selector:
            if sel == "N":
                mode = NEUTRAL
                lu = LU_OPEN
            elif sel in ("D", "R"):
                g_to = rev_code if sel == "R" else 1
                if sel == "D":
                    while (
                        g_to < n_fwd
                        and speed_kph
                        > 0.5 * (gb.upshift_kph[g_to - 1][0] + gb.upshift_kph[g_to - 1][1]) * 0.5
                    ):
                        g_to += 1
                mode = ENGAGE
                t_shift0 = t
                engage_w0 = wt
                lu = LU_OPEN
            selector = sel
        # --- TCM: shifts and lock-up
        if mode == GEAR and selector == "D" and t - t_last_shift > gb.min_dwell_s:
            want = choose_gear(gb, gear, speed_kph, pedal)
            if want != gear:
                mode = SHIFT
                g_from, g_to = gear, want
                t_shift0 = t
                lu = LU_OPEN
        if mode == GEAR and lu_from <= gear <= n_fwd:
            on_kph = cv.lockup_kph[gear - lu_from]
            if lu == LU_OPEN and speed_kph > on_kph and pedal < cv.lockup_max_pedal:
                lu = LU_ENGAGING
                t_lu0 = t
            elif lu != LU_OPEN and (speed_kph < on_kph - 6.0 or pedal > cv.lockup_max_pedal + 0.1):
                lu = LU_OPEN
        elif mode == GEAR and lu != LU_OPEN:
            lu = LU_OPEN
        # the gear signal the TCM reports for this step
        if mode in (SHIFT, ENGAGE):
            gsig = shift_code
        elif mode == NEUTRAL:
            gsig = 0
        else:
            gsig = gear
        g_engaged = gear if mode != NEUTRAL else 0
        # --- engine
        rpm = we * RPM
        t_max = full_load_torque(eng, rpm)
        t_drag = drag_torque(eng, rpm)
        t_dem = t_drag + pedal * (t_max - t_drag)
        if comp_acc and pedal > 0.0:
            # this ECU adds what the accessories take to the pedal's demand (not the XKR's)
            w_c = we if we > 40.0 else 40.0
            t_dem += eng.alternator_w / eng.alternator_eff / w_c
            t_dem += eng.trans_pump_a_nm + eng.trans_pump_b_nm_per_rads * we
            if env.ac_mode == "variable":
                t_dem += max(0.0, env.ac_torque_nm + ac_var)
        err = idle_w - we
        idle_int = min(250.0, max(0.0, idle_int + 60.0 * err * dt_s))
        t_gov = min(250.0, max(0.0, 4.0 * err + idle_int))
        if t_gov > t_dem:
            t_dem = t_gov
        if rpm > eng.max_rpm:
            t_dem = t_drag
        te += (t_dem - te) * dt_s / eng.torque_lag_s
        te_gross = te
        inertia_phase = mode == SHIFT and t - t_shift0 >= gb.fill_s
        if inertia_phase and g_to > g_from and te > 0.0:
            u = (t - t_shift0 - gb.fill_s) / gb.inertia_phase_s
            if u < 1.0:
                te_gross = te * (1.0 - gb.upshift_torque_cut * math.sin(math.pi * u))
        w_acc = we if we > 40.0 else 40.0
        t_acc = eng.alternator_w / eng.alternator_eff / w_acc
        if env.ac_mode == "variable":
            ac_var = ac_var * ac_a + ac_w[k]
            t_acc += max(0.0, env.ac_torque_nm + ac_var)
        elif env.ac_mode == "cycling" and (t + ac_phase) % env.ac_period_s < (
            env.ac_duty * env.ac_period_s
        ):
            t_acc += eng.ac_w / max(w_acc, 100.0)
        te_net = te_gross - t_acc - (eng.trans_pump_a_nm + eng.trans_pump_b_nm_per_rads * we)
        # --- external forces on the body
        gust = gust * gust_a + gust_w[k]
        wind = heading * env.headwind_mps + gust
        v_air = v + wind
        f_aero = aero_k * v_air * abs(v_air)
        f_grade = mass * G * sin_t
        f_visc = car.mech_drag_n_per_mps * v
        pb = p_brake - car.brake_pushout_bar
        if pb > 0:
            f_brake = (
                car.brake_gain_n_per_bar
                * pb
                * (1 + car.brake_progression_per_bar * pb)
                * (1 - car.brake_speed_fade_per_mps * min(abs(v), 60.0))
            )
        else:
            f_brake = 0.0
        f_roll = mass * G * cos_t * (car.f0 + car.f2_s2pm2 * v * v)
        f_fric = f_brake + f_roll + car.mech_drag_n  # Coulomb-like: opposes motion, holds at rest
        f_other = -f_aero - f_grade - f_visc
        t_drag_in = gb.input_drag_a_nm + gb.input_drag_b_nm_per_rads * abs(wt)
        if wt < 0:
            t_drag_in = -t_drag_in
        m_body = mass + m_rot
        # --- driveline
        t_lu = 0.0
        tp = tt = 0.0
        if mode == GEAR or (mode == SHIFT and t - t_shift0 < gb.fill_s):
            gcode = gear if mode == GEAR else g_from
            gk = ratios[gcode] * fd / r  # turbine rad/s per m/s
            eta = effs[gcode]
            if lu == LU_LOCKED:
                j_in = je + jt
                t_in = te_net - t_drag_in
            else:
                tp, tt = converter_torques(cv, we, wt)
                if lu == LU_ENGAGING:
                    cap = cv.lockup_capacity_nm * min(1.0, (t - t_lu0) / cv.lockup_ramp_s)
                    t_lu = cap if we > wt else -cap
                j_in = jt
                t_in = tt + t_lu - t_drag_in
            # torque phase of an upshift: the oncoming clutch takes the torque over while
            # the turbine still turns at the old ratio (its slip loss is booked as mesh loss)
            gt = gk
            if mode == SHIFT and g_to > g_from:
                lam_t = (t - t_shift0) / gb.fill_s
                gt = gk + lam_t * (ratios[g_to] * fd / r - gk)
            # solve body acceleration; efficiency depends on the direction of power flow
            ee = eta if t_in * gt >= 0 else 1.0 / eta
            f_static = t_in * gt * ee + f_other
            if v == 0.0 and abs(f_static) <= f_fric:
                acc = 0.0
            else:
                sgn = (1.0 if v > 0 else -1.0) if v != 0.0 else (1.0 if f_static > 0 else -1.0)
                m_eff = m_body + j_in * gk * gt * ee
                acc = (t_in * gt * ee + f_other - sgn * f_fric) / m_eff
                tg = t_in - j_in * gk * acc
                ee2 = eta if tg * gt >= 0 else 1.0 / eta
                if ee2 != ee:
                    ee = ee2
                    m_eff = m_body + j_in * gk * gt * ee
                    acc = (t_in * gt * ee + f_other - sgn * f_fric) / m_eff
            tg = t_in - j_in * gk * acc
            f_dl = tg * gt * ee
            v_new = v + acc * dt_s
            if v != 0.0 and v_new * v < 0.0:
                v_new = 0.0  # friction brought the car to rest within the step
            wt_new = gk * v_new
            # energy: mesh loss is what goes in at the input minus what reaches the wheels
            e_mesh += (tg * wt - f_dl * v) * dt_s
            e_drag_in += t_drag_in * wt * dt_s
            if lu == LU_LOCKED:
                e_engine += te_net * wt * dt_s
                we_new = wt_new
            else:
                e_engine += te_net * we * dt_s
                e_conv += (tp * we - tt * wt) * dt_s
                e_lu += t_lu * (we - wt) * dt_s
                we_new = we + (te_net - tp - t_lu) / je * dt_s
                if lu == LU_ENGAGING and (we_new - wt_new) * (we - wt) <= 0.0:
                    lu = LU_LOCKED
                    e_snap += 0.5 * je * (we_new * we_new - wt_new * wt_new)
                    we_new = wt_new
        else:
            # turbine free: neutral, garage engagement, or the inertia phase of a shift
            tp, tt = converter_torques(cv, we, wt)
            t_c = 0.0
            gk_c = 0.0
            eta_c = 1.0
            if mode != NEUTRAL:
                gk_to = ratios[g_to] * fd / r
                w_to = gk_to * v
                if mode == SHIFT:
                    gk_from = ratios[g_from] * fd / r
                    w_from = gk_from * v
                    u = (t - t_shift0 - gb.fill_s) / gb.inertia_phase_s
                    dur = gb.inertia_phase_s
                else:
                    gk_from = 0.0
                    w_from = engage_w0
                    u = (t - t_shift0) / 0.45
                    dur = 0.45
                lam = _smoothstep(u)
                w_star = w_from + lam * (w_to - w_from)
                dlam = 6.0 * u * (1.0 - u) / dur if 0.0 < u < 1.0 else 0.0
                wdot_star = dlam * (w_to - w_from)
                t_req = tt - t_drag_in - jt * (wdot_star + (w_star - wt) / 0.05)
                if mode == SHIFT and g_to < g_from and t_req > 0.0:
                    slip = wt - w_from  # offgoing clutch holds the turbine back
                    gk_c = gk_from
                    gcode = g_from
                else:
                    slip = wt - w_to
                    gk_c = gk_to
                    gcode = g_to
                eta_c = effs[gcode]
                if t_req * slip >= 0.0 or abs(slip) < 0.5:
                    t_c = max(-800.0, min(800.0, t_req))
            ee = eta_c if t_c * gk_c >= 0 else 1.0 / eta_c
            f_dl = t_c * gk_c * ee
            f_static = f_dl + f_other
            if v == 0.0 and abs(f_static) <= f_fric:
                acc = 0.0
            else:
                sgn = (1.0 if v > 0 else -1.0) if v != 0.0 else (1.0 if f_static > 0 else -1.0)
                acc = (f_static - sgn * f_fric) / m_body
            v_new = v + acc * dt_s
            if v != 0.0 and v_new * v < 0.0:
                v_new = 0.0
            wt_new = wt + (tt - t_drag_in - t_c) / jt * dt_s
            we_new = we + (te_net - tp) / je * dt_s
            e_engine += te_net * we * dt_s
            e_conv += (tp * we - tt * wt) * dt_s
            e_drag_in += t_drag_in * wt * dt_s
            e_mesh += (t_c * wt - f_dl * v) * dt_s  # clutch slip and mesh losses together
            if mode != NEUTRAL:
                w_to_new = gk_to * v_new
                done = (wt_new - w_to_new) * (wt - w_to) <= 0.0 and u > 0.3
                if done or u >= 3.0:
                    e_snap += 0.5 * jt * (wt_new * wt_new - w_to_new * w_to_new)
                    wt_new = w_to_new
                    mode = GEAR
                    gear = g_to
                    t_last_shift = t
        # friction and air work on the body (gravity is booked as potential energy)
        e_res += (f_aero + f_visc) * v * dt_s + (f_roll + car.mech_drag_n) * abs(v) * dt_s
        e_brake += f_brake * abs(v) * dt_s
        # body pitch (suspension squat/dive), a damped second-order response to acceleration
        pitch_rate += (
            wn * wn * (car.pitch_deg_per_mps2 * acc - pitch)
            - 2 * car.pitch_damping * wn * pitch_rate
        ) * dt_s
        pitch += pitch_rate * dt_s
        # record the state at t (before the update)
        rec[0][k] = t
        rec[1][k] = v
        rec[2][k] = acc
        rec[3][k] = s
        rec[4][k] = we
        rec[5][k] = wt
        rec[6][k] = te_gross
        rec[7][k] = te_net
        rec[8][k] = gsig
        rec[9][k] = pedal
        rec[10][k] = p_brake
        rec[11][k] = f_brake
        rec[12][k] = f_dl
        rec[13][k] = wind
        rec[14][k] = mass
        rec[15][k] = pitch
        rec[16][k] = lu
        rec[17][k] = g_engaged
        rec[18][k] = theta
        rec[19][k] = te_gross / te if te != 0.0 else 1.0
        # advance
        s += v_new * dt_s
        v = v_new
        we = max(we_new, 0.0)
        wt = wt_new
        a_prev = acc

    e_kin = 0.5 * (mass + m_rot) * v * v + 0.5 * je * we * we + 0.5 * jt * wt * wt
    energy = {
        "kinetic_start_j": float(e0 or 0.0),
        "kinetic_end_j": e_kin,
        "engine_j": e_engine,
        "converter_loss_j": e_conv,
        "lockup_loss_j": e_lu,
        "input_drag_j": e_drag_in,
        "mesh_clutch_loss_j": e_mesh,
        "brake_j": e_brake,
        "resistance_j": e_res,
        "snap_j": e_snap,
        "final_s_m": s,
    }
    return Record(out, energy)
