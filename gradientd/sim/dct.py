"""The dual-clutch gearbox (VW DSG-class): two clutches, two input shafts, no converter.

Odd gears sit on input shaft 1 behind clutch K1, even gears and reverse on shaft 2
behind K2; the gear of the other shaft is preselected, so both shafts always turn with
the wheels through their gears (their inertia is part of the car's equivalent mass).

- Launch and creep: the active clutch slips under closed-loop control that holds the
  engine at a launch speed rising with the pedal, then closes onto the input shaft as
  the car catches up; creep torque at zero pedal, less with the brake pressed.  Coasting
  to a stop, the clutch opens before the engine would be pulled below idle.
- Locked: engine, clutch and active shaft turn as one (like a locked converter).
- Powershift up: a torque phase hands the engine torque from the offgoing to the oncoming
  clutch while the engine still turns at the old ratio (the wheel torque dips to the new
  gear's), then an inertia phase in which the oncoming clutch pulls the engine speed down
  to the new ratio, helped by an ECU torque cut.  Down: the inertia phase first (the
  offgoing clutch slips and the ECU blips the engine up to the new ratio's speed), then
  the torque phase.
- The gear signal (`gear_signal`): "engaged" reports the gear whose clutch carries the
  torque (it changes at the handover, no shift flag); "target" reports the gear being
  shifted to from the start of the shift; "flag" reports shift in progress during it.
"""

from __future__ import annotations

import math

import numpy as np

from gradientd.sim.body import COLUMNS, Engine, Pitch, Surroundings, friction_step, smoothstep
from gradientd.sim.powertrain import RPM, choose_gear, upshift_speed_kph
from gradientd.sim.road import Road
from gradientd.sim.types import CarParams, DctParams, Environment, Record

# modes of the dual-clutch gearbox
NEUTRAL, ENGAGE, SLIP, LOCKED, SHIFT = 0, 1, 2, 3, 4
# clutch states as recorded (same meaning as the converter lock-up's)
OPEN, SLIPPING, CLOSED = 0, 1, 2


def _other_gear(gear: int, n: int) -> int:
    """The gear preselected on the other shaft: the next one up (down from the top gear)."""
    if gear <= 0 or gear > n:  # neutral keeps 1 and 2; reverse (shaft 2) keeps 1
        return 1 if gear > n else 2
    return gear + 1 if gear < n else gear - 1


def simulate_dct(
    car: CarParams,
    road: Road,
    driver,
    env: Environment,
    duration_s: float,
    rng: np.random.Generator,
    dt_s: float,
    initial_speed_mps: float = 0.0,
) -> Record:
    """Integrate a dual-clutch car along `road` under `driver`; one row per step."""
    gb: DctParams = car.gearbox  # type: ignore[assignment]
    eng_p = car.engine
    nf = gb.n_forward
    rev = nf + 1
    r = car.rolling_radius_m
    fd = gb.final_drive
    gks = [0.0, *(i * fd / r for i in gb.ratios), -gb.reverse_ratio * fd / r]  # rad/s per m/s
    etas = [1.0, *(e * gb.final_drive_eff for e in gb.mesh_eff)]
    etas.append(gb.reverse_eff * gb.final_drive_eff)
    js = gb.shaft_inertia_kgm2
    je = eng_p.inertia_kgm2
    m_wheels = (car.wheel_inertia_kgm2 + car.propshaft_inertia_kgm2 * fd * fd) / (r * r)
    cap = gb.clutch_capacity_nm
    kp = gb.slip_gain_nm_per_rads
    launch_lo, launch_hi = (x / RPM for x in gb.launch_rpm)
    rate = gb.launch_rate_rads2

    n = round(duration_s / dt_s) + 1
    sur = Surroundings(car, road, env, rng, n, dt_s)
    engine = Engine(eng_p, env, sur, dt_s)
    pitch = Pitch(car)
    idle_w = engine.idle_w
    out = {c: np.empty(n) for c in COLUMNS}
    rec = [out[c] for c in COLUMNS]

    def shafts_mass(gear: int) -> float:
        """Both input shafts turn with the wheels: active gear and the preselected one."""
        g2 = _other_gear(gear, nf)
        ga = gks[gear] if gear else gks[1]
        return js * (ga * ga + gks[g2] * gks[g2])

    def eff(gear: int, torque: float, dirn: float) -> float:
        """Mesh efficiency by the direction of power flow (driving or overrun)."""
        e = etas[gear]
        return e if torque * dirn >= 0.0 else 1.0 / e

    # state
    s = 0.0
    v = 0.0
    we = idle_w
    mass = car.mass_kg
    mode = SLIP
    gear = 1
    g_to = 1
    phase = ""
    t0 = -10.0
    t_last_shift = -10.0
    t_ac = 0.0  # clutch torque at the start of a downshift's torque phase
    w_ref = idle_w  # engine-speed target of the slipping clutch, rate limited
    engine.te = 40.0
    if initial_speed_mps > 0.0:
        v = initial_speed_mps
        while gear < nf and v * 3.6 > upshift_speed_kph(gb, gear, 0.15):
            gear += 1
        mode = LOCKED
        we = max(gks[gear] * v, idle_w)
        engine.te = 60.0
    p_brake = 0.0 if initial_speed_mps > 0.0 else 20.0
    m_sh = shafts_mass(gear)
    selector = "D"
    heading = 1.0
    a_prev = 0.0
    pedal = brake_cmd = 0.0
    sel = "D"
    driver_every = max(1, round(0.02 / dt_s))
    driver.set_step(driver_every * dt_s)
    e_engine = e_clutch = e_drag_in = e_mesh = e_brake = e_res = e_snap = 0.0
    e0 = None

    for k in range(n):
        t = k * dt_s
        theta = sur.theta(s)
        sin_t, cos_t = math.sin(theta), math.cos(theta)
        dirn = -1.0 if gear == rev else 1.0
        g_now = gks[gear] if mode in (SLIP, LOCKED) else 0.0
        if k % driver_every == 0:
            pedal, brake_cmd, sel = driver.step(t, s, v, a_prev, theta, g_now, we)
            dm = driver.take_mass_change()
            if dm:
                mass += dm
            heading = driver.heading
        m_body = mass + m_wheels + m_sh
        if e0 is None:
            e0 = 0.5 * m_body * v * v + 0.5 * je * we * we
        p_brake += (brake_cmd - p_brake) * dt_s / car.brake_lag_s
        speed_kph = abs(v) * 3.6
        # --- selector: N opens both clutches; D/R preselect a gear, then the clutch acts
        if sel != selector:
            if sel == "N":
                mode = NEUTRAL
            else:
                g_new = rev if sel == "R" else 1
                if sel == "D":
                    while g_new < nf and speed_kph > upshift_speed_kph(gb, g_new, 0.3):
                        g_new += 1
                m_new = shafts_mass(g_new)
                e_snap += 0.5 * (m_sh - m_new) * v * v  # synchronisers bring the shafts round
                gear, m_sh = g_new, m_new
                mode = ENGAGE
                t0 = t
            selector = sel
        if mode == ENGAGE and t - t0 >= gb.engage_s:
            mode = SLIP
        if mode != SLIP:
            w_ref = we  # a slipping phase starts from the engine's speed
        # --- TCU: shifts
        if mode == LOCKED and selector == "D" and t - t_last_shift > gb.min_dwell_s:
            want = choose_gear(gb, gear, speed_kph, pedal)
            if want != gear:
                mode, g_to, t0 = SHIFT, want, t
                phase = "torque" if want > gear else "inertia"
        elif mode == SLIP and selector == "D" and gear != rev and t - t_last_shift > gb.min_dwell_s:
            # slipping at low speed: the TCU may change gear under slip (no handover needed)
            want = choose_gear(gb, gear, speed_kph, pedal)
            if want < gear:
                m_new = shafts_mass(want)
                e_snap += 0.5 * (m_sh - m_new) * v * v
                gear, m_sh, t_last_shift = want, m_new, t
        # --- engine (torque cut in an upshift's inertia phase, blip in a downshift's)
        cut = 0.0
        floor = -1e9
        if mode == SHIFT and phase == "inertia":
            u = (t - t0) / gb.inertia_phase_s
            if g_to > gear:
                if u < 1.0:
                    cut = gb.upshift_torque_cut * math.sin(math.pi * min(max(u, 0.0), 1.0))
            else:
                floor = je * (gks[g_to] - gks[gear]) * abs(v) / gb.inertia_phase_s + 30.0
        te_gross, te_net = engine.step(k, t, pedal, we, floor, cut)
        f_other, f_fric, f_brake, f_aero, f_roll, f_visc, wind = sur.forces(
            k, v, sin_t, cos_t, heading, mass, p_brake
        )
        gk = gks[gear]
        w_in = gk * v
        t_drag = gb.input_drag_a_nm + gb.input_drag_b_nm_per_rads * abs(w_in)
        if w_in < 0:
            t_drag = -t_drag
        f_drag = -t_drag * gk  # shaft drag reaches the wheels through the active gear
        clutch = OPEN
        active = gear  # the gear whose clutch carries the torque (for the signals)
        f_dl = 0.0
        if mode in (NEUTRAL, ENGAGE):
            acc = friction_step(f_drag, f_other, f_fric, v, m_body)
            v_new = v + acc * dt_s
            if v != 0.0 and v_new * v < 0.0:
                v_new = 0.0
            we_new = we + te_net / je * dt_s
            e_engine += te_net * we * dt_s
            f_dl = f_drag
        elif mode == SLIP:
            slip = we - w_in
            # engine-speed target: the launch speed, closing onto the shaft as it catches up
            w_l = launch_lo + (launch_hi - launch_lo) * min(1.0, max(0.0, pedal)) ** 0.8
            w_l = max(w_l, idle_w)
            lam = smoothstep((w_in - 0.6 * w_l) / (0.4 * w_l)) if w_l > 0 else 1.0
            w_goal = w_l + lam * (w_in - w_l)
            # the target moves towards the goal at a limited rate, so that the clutch takes
            # up the engine's torque while the engine revs up instead of waiting for it
            step = max(-rate * dt_s, min(rate * dt_s, w_goal - w_ref))
            w_ref += step
            w_tgt = w_ref
            t_cmd = te_net - je * step / dt_s + kp * (we - w_tgt)
            # creep: at least this much torque while the engine drives the shaft (less with
            # the brake pressed); more only with the pedal down or rolling faster than creep
            # (half of it with the pedal down, so that the engine can rev up to launch)
            creep = gb.creep_brake_nm if brake_cmd > 1.0 else gb.creep_nm
            c_max = creep if pedal < 0.02 and w_in <= 0.97 * idle_w else cap
            if pedal >= 0.02:
                creep *= 0.5
            if slip > 0.0:
                t_c = min(max(t_cmd, creep), c_max)
            elif slip < 0.0:
                t_c = max(min(t_cmd, 0.0), -c_max)
            else:
                t_c = 0.0
            ee = eff(gear, t_c, dirn)
            f_dl = t_c * gk * ee + f_drag
            acc = friction_step(f_dl, f_other, f_fric, v, m_body)
            v_new = v + acc * dt_s
            if v != 0.0 and v_new * v < 0.0:
                v_new = 0.0
            we_new = we + (te_net - t_c) / je * dt_s
            e_engine += te_net * we * dt_s
            e_clutch += t_c * slip * dt_s
            e_mesh += (t_c * w_in - t_c * gk * ee * v) * dt_s
            clutch = SLIPPING if t_c != 0.0 else OPEN
            w_in_new = gk * v_new
            crossed = (we_new - w_in_new) * slip <= 0.0
            near = abs(we_new - w_in_new) < 3.0 and abs(w_tgt - w_in) < 5.0
            if (crossed or near) and w_in_new > 0.97 * idle_w:
                e_snap += 0.5 * je * (we_new * we_new - w_in_new * w_in_new)
                we_new = w_in_new
                mode = LOCKED
        elif mode == LOCKED:
            t_in = te_net
            ee = eff(gear, t_in, dirn)
            m_eff = m_body + je * gk * gk * ee
            acc = friction_step(t_in * gk * ee + f_drag, f_other, f_fric, v, m_eff)
            t_c = t_in - je * gk * acc
            ee2 = eff(gear, t_c, dirn)
            if ee2 != ee:
                ee = ee2
                m_eff = m_body + je * gk * gk * ee
                acc = friction_step(t_in * gk * ee + f_drag, f_other, f_fric, v, m_eff)
                t_c = t_in - je * gk * acc
            f_dl = t_c * gk * ee + f_drag
            v_new = v + acc * dt_s
            if v != 0.0 and v_new * v < 0.0:
                v_new = 0.0
            we_new = gk * v_new
            e_engine += te_net * we * dt_s
            e_mesh += (t_c * w_in - t_c * gk * ee * v) * dt_s
            clutch = CLOSED
            if abs(t_c) > cap or we_new < gb.open_below_idle * idle_w:
                mode = SLIP  # overloaded, or the engine would be dragged below idle
                if we_new < gb.open_below_idle * idle_w:
                    we_new = we  # the clutch lets go: the engine keeps its speed
        else:  # SHIFT between `gear` (offgoing, clutch A) and `g_to` (oncoming, clutch B)
            gk_a, gk_b = gk, gks[g_to]
            w_a, w_b = gk_a * v, gk_b * v
            up = g_to > gear
            if phase == "torque":
                # the engine turns with one shaft (A on an upshift, B on a downshift) while
                # the other clutch slips; the slipping clutch's torque ramps in (up) or out
                lam = min(1.0, (t - t0) / gb.torque_phase_s)
                g_lock, g_slip = (gear, g_to) if up else (g_to, gear)
                gk_l, gk_s = gks[g_lock], gks[g_slip]
                t_s = lam * max(te_net, 0.0) if up else (1.0 - lam) * t_ac
                t_s = max(t_s, 0.0)
                e_l = eff(g_lock, te_net - t_s, dirn)
                e_s = eff(g_slip, t_s, dirn)
                m_eff = m_body + je * gk_l * gk_l * e_l
                f_drive = (te_net - t_s) * gk_l * e_l + t_s * gk_s * e_s + f_drag
                acc = friction_step(f_drive, f_other, f_fric, v, m_eff)
                t_l = te_net - t_s - je * gk_l * acc
                f_dl = t_l * gk_l * e_l + t_s * gk_s * e_s + f_drag
                v_new = v + acc * dt_s
                if v != 0.0 and v_new * v < 0.0:
                    v_new = 0.0
                we_new = gk_l * v_new
                e_engine += te_net * we * dt_s
                e_clutch += t_s * (we - gk_s * v) * dt_s
                e_mesh += (t_l * gk_l * v + t_s * gk_s * v - (f_dl - f_drag) * v) * dt_s
                clutch = CLOSED
                active = gear if up else g_to
                if up and (lam >= 1.0 or t_l < 0.0):
                    phase = "inertia"  # the offgoing clutch is empty: let go of it
                    t0 = t + dt_s
                elif not up and lam >= 1.0:
                    m_new = shafts_mass(g_to)
                    e_snap += 0.5 * (m_sh - m_new) * v_new * v_new
                    gear, m_sh, mode, t_last_shift = g_to, m_new, LOCKED, t
            else:
                # inertia phase: the engine is free; the clutch of `g_clutch` slips and pulls
                # (up) or lets (down, with a blip) the engine speed to the new ratio's
                g_clutch = g_to if up else gear
                gk_c = gks[g_clutch]
                u = (t - t0) / gb.inertia_phase_s
                lam = smoothstep(u)
                dlam = 6.0 * u * (1.0 - u) / gb.inertia_phase_s if 0.0 < u < 1.0 else 0.0
                w_star = w_a + lam * (w_b - w_a)
                wdot = dlam * (w_b - w_a)
                t_cmd = te_net - je * (wdot + (w_star - we) / 0.05)
                slip = we - gk_c * v
                if slip > 0.0:
                    t_c = min(max(t_cmd, 0.0), cap)
                elif slip < 0.0:
                    t_c = max(min(t_cmd, 0.0), -cap)
                else:
                    t_c = 0.0
                ee = eff(g_clutch, t_c, dirn)
                f_dl = t_c * gk_c * ee + f_drag
                acc = friction_step(f_dl, f_other, f_fric, v, m_body)
                v_new = v + acc * dt_s
                if v != 0.0 and v_new * v < 0.0:
                    v_new = 0.0
                we_new = we + (te_net - t_c) / je * dt_s
                e_engine += te_net * we * dt_s
                e_clutch += t_c * slip * dt_s
                e_mesh += (t_c * gk_c * v - t_c * gk_c * ee * v) * dt_s
                clutch = SLIPPING
                active = g_to if up else gear
                w_b_new = gk_b * v_new
                synced = (we_new - w_b_new) * (we - w_b) <= 0.0 and u > 0.2
                if synced or u >= 3.0:
                    e_snap += 0.5 * je * (we_new * we_new - w_b_new * w_b_new)
                    we_new = w_b_new
                    if up:
                        m_new = shafts_mass(g_to)
                        e_snap += 0.5 * (m_sh - m_new) * v_new * v_new
                        gear, m_sh, mode, t_last_shift = g_to, m_new, LOCKED, t
                    else:
                        phase = "torque"  # the oncoming clutch closes; hand the torque over
                        t0 = t + dt_s
                        t_ac = max(t_c, 0.0)
        e_drag_in += t_drag * w_in * dt_s
        e_res += (f_aero + f_visc) * v * dt_s + (f_roll + car.mech_drag_n) * abs(v) * dt_s
        e_brake += f_brake * abs(v) * dt_s
        pitch_deg = pitch.step(acc, dt_s)
        # the gear the TCU reports and the input shaft speed it reports with it
        if mode == NEUTRAL:
            code = 0
            gsig = 0
        elif mode == SHIFT and gb.gear_signal == "flag":
            code = -2
            gsig = nf + 2
        elif mode == SHIFT and gb.gear_signal == "target":
            code = g_to
            gsig = g_to
        else:
            code = -1 if active == rev else active
            gsig = active
        if mode == ENGAGE:
            code, gsig = -2 if gb.gear_signal == "flag" else code, gsig
        ratio = (gb.reverse_ratio if active == rev else gb.ratios[active - 1]) if active else 0.0
        row = (
            t, v, acc, s, we, gks[active] * v, te_gross, te_net, gsig, pedal, p_brake,
            f_brake, f_dl, wind, mass, pitch_deg, clutch, gear if mode != NEUTRAL else 0,
            theta, (1.0 - cut), code, gks[active] * v, ratio if mode != NEUTRAL else 0.0,
            clutch,
        )  # fmt: skip
        for col, val in zip(rec, row, strict=True):
            col[k] = val
        s += v_new * dt_s
        v = v_new
        we = max(we_new, 0.0)
        a_prev = acc

    m_body = mass + m_wheels + m_sh
    e_kin = 0.5 * m_body * v * v + 0.5 * je * we * we
    energy = {
        "kinetic_start_j": float(e0 or 0.0),
        "kinetic_end_j": e_kin,
        "engine_j": e_engine,
        "converter_loss_j": 0.0,
        "lockup_loss_j": 0.0,
        "clutch_loss_j": e_clutch,
        "input_drag_j": e_drag_in,
        "mesh_clutch_loss_j": e_mesh,
        "brake_j": e_brake,
        "resistance_j": e_res,
        "snap_j": e_snap,
        "final_s_m": s,
    }
    return Record(out, energy)
