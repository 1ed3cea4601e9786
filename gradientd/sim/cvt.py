"""The belt CVT behind a torque converter with lock-up (Honda/Toyota/Jatco-class).

Engine -> converter (pump, turbine, lock-up clutch) -> forward clutch -> primary pulley
-> belt -> secondary pulley -> final drive.  The ratio (primary / secondary speed) varies
continuously between `ratio_range`: the TCM aims the primary speed at a target that rises
with the pedal (light pedal: low engine speed, full pedal: near peak power), and the
pulleys follow that target with a lag and a limited rate (faster down to a lower ratio
on a kickdown than up).  A changing ratio accelerates or brakes the input inertia, and
that torque reaches the wheels: the equation of motion has the ratio's rate in it.  Belt
efficiency falls away from the middle ratio; the oil pump that clamps the belt is a
large accessory load on the engine.

In neutral the forward clutch is open: the turbine turns freely with the converter while
the pulleys still turn with the wheels.  In reverse a planetary set reverses the
direction at the pulleys' ratio.  The reported gear is drive (1), neutral (0) or reverse.
"""

from __future__ import annotations

import math

import numpy as np

from gradientd.sim.body import COLUMNS, Engine, Pitch, Surroundings, friction_step
from gradientd.sim.powertrain import RPM, converter_torques
from gradientd.sim.road import Road
from gradientd.sim.types import (
    LU_ENGAGING,
    LU_LOCKED,
    LU_OPEN,
    CarParams,
    CvtParams,
    Environment,
    Record,
)

# forward clutch / reverse brake
OPEN, FILL, LOCK = 0, 1, 2


def _belt_eff(p: CvtParams, ratio: float) -> float:
    lr = math.log(ratio)
    return (p.belt_eff_peak - p.belt_eff_curvature * lr * lr) * p.final_drive_eff


def simulate_cvt(
    car: CarParams,
    road: Road,
    driver,
    env: Environment,
    duration_s: float,
    rng: np.random.Generator,
    dt_s: float,
    initial_speed_mps: float = 0.0,
) -> Record:
    """Integrate a CVT car along `road` under `driver`; one row per step."""
    gb: CvtParams = car.gearbox  # type: ignore[assignment]
    cv = car.converter
    eng_p = car.engine
    r = car.rolling_radius_m
    fd = gb.final_drive
    i_min, i_max = gb.ratio_range
    je, jt, jp = eng_p.inertia_kgm2, gb.turbine_inertia_kgm2, gb.pulley_inertia_kgm2
    # wheel side: wheels, propshaft and the secondary pulley reflected through the final drive
    m_wheels = (
        car.wheel_inertia_kgm2 + (car.propshaft_inertia_kgm2 + gb.secondary_inertia_kgm2) * fd * fd
    ) / (r * r)
    lu_on = gb.lockup_kph

    n = round(duration_s / dt_s) + 1
    sur = Surroundings(car, road, env, rng, n, dt_s)
    engine = Engine(eng_p, env, sur, dt_s)
    pitch = Pitch(car)
    idle_w = engine.idle_w
    out = {c: np.empty(n) for c in COLUMNS}
    rec = [out[c] for c in COLUMNS]

    s = 0.0
    v = 0.0
    we = idle_w
    wt = 0.0
    ratio = i_max
    mass = car.mass_kg
    fclutch = LOCK  # forward clutch (D) / reverse brake (R): the car starts in D
    direction = 1.0
    fill_t0 = 0.0
    lu = LU_OPEN
    t_lu0 = 0.0
    p_brake = 20.0
    if initial_speed_mps > 0.0:
        v = initial_speed_mps
        p_brake = 0.0
        w_target = (gb.target_rpm[0] + gb.target_rpm_per_mps * v) / RPM
        ratio = min(i_max, max(i_min, w_target / (fd / r * v)))
        wt = ratio * fd / r * v
        lu = LU_LOCKED
        we = wt
        engine.te = 60.0
    selector = "D"
    heading = 1.0
    a_prev = 0.0
    pedal = brake_cmd = 0.0
    sel = "D"
    driver_every = max(1, round(0.02 / dt_s))
    driver.set_step(driver_every * dt_s)
    e_engine = e_conv = e_lu = e_drag_in = e_mesh = e_brake = e_res = e_snap = 0.0
    e0 = None
    gk = ratio * fd / r

    for k in range(n):
        t = k * dt_s
        theta = sur.theta(s)
        sin_t, cos_t = math.sin(theta), math.cos(theta)
        if k % driver_every == 0:
            pedal, brake_cmd, sel = driver.step(
                t, s, v, a_prev, theta, gk if fclutch == LOCK else 0.0, we
            )
            dm = driver.take_mass_change()
            if dm:
                mass += dm
            heading = driver.heading
        m_body = mass + m_wheels
        if e0 is None:
            e0 = 0.5 * (m_body + jp * gk * gk) * v * v + 0.5 * je * we * we + 0.5 * jt * wt * wt
        p_brake += (brake_cmd - p_brake) * dt_s / car.brake_lag_s
        speed_kph = abs(v) * 3.6
        if sel != selector:
            lu = LU_OPEN
            if sel == "N":
                fclutch = OPEN
            else:
                fclutch = FILL
                fill_t0 = t
                direction = -1.0 if sel == "R" else 1.0
            selector = sel
        # --- ratio control: aim the primary speed, follow with a lag and a rate limit
        w_out = fd / r * abs(v)  # secondary speed
        u = (min(1.0, max(0.0, pedal)) - gb.target_pedal_deadband) / (
            1.0 - gb.target_pedal_deadband
        )
        w_target = (
            gb.target_rpm[0]
            + (gb.target_rpm[1] - gb.target_rpm[0]) * max(0.0, u) ** gb.target_exponent
            + gb.target_rpm_per_mps * abs(v)
        ) / RPM
        i_target = i_max if w_out < 1e-3 or direction < 0 else w_target / w_out
        i_target = min(i_max, max(i_min, i_target))
        rate = (i_target - ratio) / gb.ratio_tau_s
        rate = max(-gb.ratio_rate_up_per_s, min(gb.ratio_rate_down_per_s, rate))
        rate *= min(1.0, abs(v) / 1.5)  # the pulleys need to turn to move the belt
        ratio_new = min(i_max, max(i_min, ratio + rate * dt_s))
        i_dot = (ratio_new - ratio) / dt_s
        # --- lock-up
        if fclutch == LOCK and direction > 0:
            if lu == LU_OPEN and speed_kph > lu_on and pedal < gb.lockup_max_pedal:
                lu = LU_ENGAGING
                t_lu0 = t
            elif lu != LU_OPEN and (speed_kph < lu_on - 8.0 or pedal > gb.lockup_max_pedal + 0.1):
                lu = LU_OPEN
        elif lu != LU_OPEN:
            lu = LU_OPEN
        te_gross, te_net = engine.step(k, t, pedal, we)
        f_other, f_fric, f_brake, f_aero, f_roll, f_visc, wind = sur.forces(
            k, v, sin_t, cos_t, heading, mass, p_brake
        )
        # primary pulley speed per m/s of road speed, and its rate (signed in reverse)
        sign_g = -gb.reverse_gear if direction < 0 else 1.0
        gk = sign_g * ratio * fd / r
        gk_dot = sign_g * i_dot * fd / r
        eta = _belt_eff(gb, ratio) * (gb.reverse_eff if direction < 0 else 1.0)
        w_p = gk * v  # primary pulley speed
        t_drag = gb.input_drag_a_nm + gb.input_drag_b_nm_per_rads * abs(w_p)
        if w_p < 0:
            t_drag = -t_drag
        tp = tt = t_lu = t_f = 0.0
        if fclutch == LOCK:
            # turbine, forward clutch and primary pulley turn together
            if lu == LU_LOCKED:
                j_in = je + jt + jp
                t_in = te_net - t_drag
            else:
                tp, tt = converter_torques(cv, we, wt)
                if lu == LU_ENGAGING:
                    cap = cv.lockup_capacity_nm * min(1.0, (t - t_lu0) / cv.lockup_ramp_s)
                    t_lu = cap if we > wt else -cap
                j_in = jt + jp
                t_in = tt + t_lu - t_drag
        else:
            # clutch open (N) or filling: the turbine turns on the converter, the pulleys
            # with the wheels; a filling clutch pulls the two together
            tp, tt = converter_torques(cv, we, wt)
            if fclutch == FILL:
                cap = gb.fill_capacity_nm * min(1.0, (t - fill_t0) / gb.engage_s)
                slip_f = wt - w_p
                t_f = cap if slip_f > 0 else (-cap if slip_f < 0 else 0.0)
            j_in = jp
            t_in = t_f - t_drag
        # J_in d(w_p)/dt = t_in - T_belt with d(w_p)/dt = gk a + gk_dot v, and
        # m a = T_belt gk eta + forces: the ratio's rate loads or unloads the input inertia
        t_pre = t_in - j_in * gk_dot * v
        ee = eta if t_pre * gk * direction >= 0 else 1.0 / eta
        m_eff = m_body + j_in * gk * gk * ee
        acc = friction_step(t_pre * gk * ee, f_other, f_fric, v, m_eff)
        t_belt = t_pre - j_in * gk * acc
        ee2 = eta if t_belt * gk * direction >= 0 else 1.0 / eta
        if ee2 != ee:
            ee = ee2
            m_eff = m_body + j_in * gk * gk * ee
            acc = friction_step(t_pre * gk * ee, f_other, f_fric, v, m_eff)
            t_belt = t_pre - j_in * gk * acc
        f_dl = t_belt * gk * ee
        v_new = v + acc * dt_s
        if v != 0.0 and v_new * v < 0.0:
            v_new = 0.0
        gk_new = sign_g * ratio_new * fd / r
        w_p_new = gk_new * v_new
        e_mesh += (t_belt * w_p - f_dl * v) * dt_s
        e_drag_in += t_drag * w_p * dt_s
        e_engine += te_net * we * dt_s
        if fclutch == LOCK and lu == LU_LOCKED:
            we_new = w_p_new
            wt_new = w_p_new
        elif fclutch == LOCK:
            e_conv += (tp * we - tt * wt) * dt_s
            e_lu += t_lu * (we - wt) * dt_s
            we_new = we + (te_net - tp - t_lu) / je * dt_s
            wt_new = w_p_new
            if lu == LU_ENGAGING and (we_new - wt_new) * (we - wt) <= 0.0:
                lu = LU_LOCKED
                e_snap += 0.5 * je * (we_new * we_new - wt_new * wt_new)
                we_new = wt_new
        else:
            e_conv += (tp * we - tt * wt) * dt_s
            e_mesh += t_f * (wt - w_p) * dt_s  # forward clutch slip while it fills
            we_new = we + (te_net - tp) / je * dt_s
            wt_new = wt + (tt - t_f) / jt * dt_s
            if fclutch == FILL and (wt_new - w_p_new) * (wt - w_p) <= 0.0:
                fclutch = LOCK  # the clutch has caught the turbine: drive (or reverse)
                e_snap += 0.5 * jt * (wt_new * wt_new - w_p_new * w_p_new)
                wt_new = w_p_new
        e_res += (f_aero + f_visc) * v * dt_s + (f_roll + car.mech_drag_n) * abs(v) * dt_s
        e_brake += f_brake * abs(v) * dt_s
        pitch_deg = pitch.step(acc, dt_s)
        # the gear reported: drive / reverse, neutral, or engagement in progress (filling)
        code = {LOCK: -1 if direction < 0 else 1, OPEN: 0, FILL: -2}[fclutch]
        gear_sig = {0: 0, 1: 1, -1: 2, -2: 3}[code]  # simulator codes: N, 1, N+1 = R, N+2
        row = (
            t, v, acc, s, we, wt, te_gross, te_net, gear_sig, pedal, p_brake, f_brake, f_dl,
            wind, mass, pitch_deg, lu, 0 if fclutch == OPEN else (2 if direction < 0 else 1),
            theta, 1.0, code, abs(w_p), ratio, lu,
        )  # fmt: skip
        for col, val in zip(rec, row, strict=True):
            col[k] = val
        s += v_new * dt_s
        v = v_new
        we = max(we_new, 0.0)
        wt = wt_new
        ratio = ratio_new
        gk = gk_new
        a_prev = acc

    e_kin = 0.5 * (mass + m_wheels + jp * gk * gk) * v * v + 0.5 * je * we * we + 0.5 * jt * wt * wt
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
