"""The stepped automatic (the XKR's 5-speed, the 330i's 8-speed) as car.py's loop drives it.

Three rotating bodies (engine+pump, turbine+gear input, vehicle+wheels), coupled by the
torque converter and lock-up clutch, and by the gearbox: rigid in gear, slipping clutches
during a shift (clutch fill / torque phase, then an inertia phase under closed-loop clutch
control with an ECU torque cut on upshifts), garage shifts N -> D/R.
"""

from __future__ import annotations

import math

from gradientd.sim.body import friction_step, next_speed, smoothstep
from gradientd.sim.engine import AutomaticEngine
from gradientd.sim.powertrain import (
    GearboxParams,
    choose_gear,
    converter_torques,
    upshift_speed_kph,
)
from gradientd.sim.types import LU_ENGAGING, LU_LOCKED, LU_OPEN, CarParams

# transmission modes
GEAR, SHIFT, NEUTRAL, ENGAGE = 0, 1, 2, 3


class SteppedAutomatic:
    """Converter, lock-up, clutch-to-clutch shifts; a `car.Transmission`.

    Recorded: gear_sig in the simulator's codes (N+1 reverse, N+2 shift in progress),
    gear_code the shared codes (-2 shift in progress, -1 reverse, 0 neutral, 1..N),
    input_rads the turbine speed, ratio that of the gear carrying the torque (the gear
    being left during a shift, 0 in neutral), clutch the lock-up (0 open, 1 slipping,
    2 locked).
    """

    engine_model = AutomaticEngine
    stepwise_noise = True

    def __init__(self, car: CarParams, dt_s: float) -> None:
        gb = car.gearbox
        assert isinstance(gb, GearboxParams)  # car.TRANSMISSIONS chose by this type
        self.gb = gb
        self.cv = cv = car.converter
        self.dt = dt_s
        self.n_fwd = n_fwd = gb.n_forward
        self.rev_code, self.shift_code = n_fwd + 1, n_fwd + 2  # 6 and 7 for five gears
        self.lu_from = cv.lockup_from_gear
        r = car.rolling_radius_m
        self.r = r
        self.fd = fd = gb.final_drive
        self.je, self.jt = car.engine.inertia_kgm2, gb.turbine_inertia_kgm2
        # wheel-side equivalent mass: wheels plus propshaft reflected through the final drive
        self.m_rot = (car.wheel_inertia_kgm2 + car.propshaft_inertia_kgm2 * fd * fd) / (r * r)
        self.ratios = (0.0, *gb.ratios, -gb.reverse_ratio)  # index = gear 1..N, N+1 reverse
        self.effs = (
            1.0,
            *(e * gb.final_drive_eff for e in gb.mesh_eff),
            gb.reverse_eff * gb.final_drive_eff,
        )
        self.table = (0.0, *gb.ratios, gb.reverse_ratio)  # the ratio recorded, by gear
        self.e_engine = self.e_conv = self.e_lu = self.e_drag_in = 0.0
        self.e_mesh = self.e_snap = 0.0

    def start(self, v_mps: float, idle_w: float) -> float:
        gb, cv, fd, r = self.gb, self.cv, self.fd, self.r
        self.wt = 0.0
        self.mode = GEAR
        self.gear = 1
        self.g_from = self.g_to = 1
        self.t_shift0 = -10.0
        self.t_last_shift = -10.0
        self.engage_w0 = 0.0
        self.lu = LU_OPEN
        self.t_lu0 = 0.0
        self.selector = "D"
        we = idle_w
        if v_mps > 0.0:
            # cruising: in the scheduled gear at light load, converter locked where the TCM
            # would lock it, engine at that speed
            gear = 1
            while gear < self.n_fwd and v_mps * 3.6 > upshift_speed_kph(gb, gear, 0.15):
                gear += 1
            self.gear = gear
            self.wt = self.ratios[gear] * fd / r * v_mps
            if gear >= self.lu_from and v_mps * 3.6 > cv.lockup_kph[gear - self.lu_from]:
                self.lu = LU_LOCKED
                we = self.wt
            else:
                we = max(self.wt * 1.03, idle_w)
        return we

    def driver_gain(self) -> float:
        return self.ratios[self.gear] * self.fd / self.r if self.mode == GEAR else 0.0

    def body_mass(self, mass_kg: float) -> float:
        return mass_kg + self.m_rot

    def kinetic_j(self, m_body: float, v: float, we: float) -> float:
        return 0.5 * m_body * v * v + 0.5 * self.je * we * we + 0.5 * self.jt * self.wt * self.wt

    def control(
        self, t: float, sel: str, v: float, speed_kph: float, pedal: float, we: float
    ) -> tuple[float, float]:
        gb, cv = self.gb, self.cv
        n_fwd, lu_from = self.n_fwd, self.lu_from
        # --- selector
        if sel != self.selector:
            if sel == "N":
                self.mode = NEUTRAL
                self.lu = LU_OPEN
            elif sel in ("D", "R"):
                g_to = self.rev_code if sel == "R" else 1
                if sel == "D":
                    while (
                        g_to < n_fwd
                        and speed_kph
                        > 0.5 * (gb.upshift_kph[g_to - 1][0] + gb.upshift_kph[g_to - 1][1]) * 0.5
                    ):
                        g_to += 1
                self.g_to = g_to
                self.mode = ENGAGE
                self.t_shift0 = t
                self.engage_w0 = self.wt
                self.lu = LU_OPEN
            self.selector = sel
        mode, gear, lu = self.mode, self.gear, self.lu
        # --- TCM: shifts and lock-up
        if mode == GEAR and self.selector == "D" and t - self.t_last_shift > gb.min_dwell_s:
            want = choose_gear(gb, gear, speed_kph, pedal)
            if want != gear:
                mode = self.mode = SHIFT
                self.g_from, self.g_to = gear, want
                self.t_shift0 = t
                lu = LU_OPEN
        if mode == GEAR and lu_from <= gear <= n_fwd:
            on_kph = cv.lockup_kph[gear - lu_from]
            if lu == LU_OPEN and speed_kph > on_kph and pedal < cv.lockup_max_pedal:
                lu = LU_ENGAGING
                self.t_lu0 = t
            elif lu != LU_OPEN and (speed_kph < on_kph - 6.0 or pedal > cv.lockup_max_pedal + 0.1):
                lu = LU_OPEN
        elif mode == GEAR and lu != LU_OPEN:
            lu = LU_OPEN
        self.lu = lu
        # the gear signal the TCM reports for this step, and the gear engaged
        if mode in (SHIFT, ENGAGE):
            self.gsig = self.shift_code
        elif mode == NEUTRAL:
            self.gsig = 0
        else:
            self.gsig = gear
        self.g_engaged = gear if mode != NEUTRAL else 0
        # the ECU cuts torque in the inertia phase of an upshift
        cut = 0.0
        if mode == SHIFT and t - self.t_shift0 >= gb.fill_s and self.g_to > self.g_from:
            u = (t - self.t_shift0 - gb.fill_s) / gb.inertia_phase_s
            if u < 1.0:
                cut = gb.upshift_torque_cut * math.sin(math.pi * u)
        return -1e9, cut

    def drive(
        self, t: float, v: float, we: float, pedal: float, brake_cmd: float, te_net: float,
        f_other: float, f_fric: float, m_body: float,
    ) -> tuple[float, float, float, float]:  # fmt: skip
        gb, cv, dt_s = self.gb, self.cv, self.dt
        ratios, effs, fd, r = self.ratios, self.effs, self.fd, self.r
        je, jt = self.je, self.jt
        mode, gear, g_from, g_to = self.mode, self.gear, self.g_from, self.g_to
        t_shift0, lu, wt = self.t_shift0, self.lu, self.wt
        t_drag_in = gb.input_drag_a_nm + gb.input_drag_b_nm_per_rads * abs(wt)
        if wt < 0:
            t_drag_in = -t_drag_in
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
                    cap = cv.lockup_capacity_nm * min(1.0, (t - self.t_lu0) / cv.lockup_ramp_s)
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
            v_new = next_speed(v, acc, dt_s)
            wt_new = gk * v_new
            # energy: mesh loss is what goes in at the input minus what reaches the wheels
            self.e_mesh += (tg * wt - f_dl * v) * dt_s
            self.e_drag_in += t_drag_in * wt * dt_s
            if lu == LU_LOCKED:
                self.e_engine += te_net * wt * dt_s
                we_new = wt_new
            else:
                self.e_engine += te_net * we * dt_s
                self.e_conv += (tp * we - tt * wt) * dt_s
                self.e_lu += t_lu * (we - wt) * dt_s
                we_new = we + (te_net - tp - t_lu) / je * dt_s
                if lu == LU_ENGAGING and (we_new - wt_new) * (we - wt) <= 0.0:
                    self.lu = LU_LOCKED
                    self.e_snap += 0.5 * je * (we_new * we_new - wt_new * wt_new)
                    we_new = wt_new
        else:
            # turbine free: neutral, garage engagement, or the inertia phase of a shift
            tp, tt = converter_torques(cv, we, wt)
            t_c = 0.0
            gk_c = 0.0
            eta_c = 1.0
            gk_to = w_to = u = 0.0  # (set below for a shift or an engagement: mode != NEUTRAL)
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
                    w_from = self.engage_w0
                    u = (t - t_shift0) / 0.45
                    dur = 0.45
                lam = smoothstep(u)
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
            acc = friction_step(f_dl, f_other, f_fric, v, m_body)
            v_new = next_speed(v, acc, dt_s)
            wt_new = wt + (tt - t_drag_in - t_c) / jt * dt_s
            we_new = we + (te_net - tp) / je * dt_s
            self.e_engine += te_net * we * dt_s
            self.e_conv += (tp * we - tt * wt) * dt_s
            self.e_drag_in += t_drag_in * wt * dt_s
            self.e_mesh += (t_c * wt - f_dl * v) * dt_s  # clutch slip and mesh losses together
            if mode != NEUTRAL:
                w_to_new = gk_to * v_new
                done = (wt_new - w_to_new) * (wt - w_to) <= 0.0 and u > 0.3
                if done or u >= 3.0:
                    self.e_snap += 0.5 * jt * (wt_new * wt_new - w_to_new * w_to_new)
                    wt_new = w_to_new
                    self.mode = GEAR
                    self.gear = g_to
                    self.t_last_shift = t
        self.wt_new = wt_new
        return acc, v_new, we_new, f_dl

    def record(self, v: float) -> tuple[float, float, float, float, float, float, float, float]:
        gsig, lu, engaged, wt = self.gsig, self.lu, self.g_engaged, self.wt
        code = -2 if gsig == self.shift_code else (-1 if gsig == self.rev_code else gsig)
        self.wt = self.wt_new
        return wt, gsig, lu, engaged, code, wt, self.table[engaged], lu

    def energy(self) -> dict[str, float]:
        return {
            "engine_j": self.e_engine,
            "converter_loss_j": self.e_conv,
            "lockup_loss_j": self.e_lu,
            "input_drag_j": self.e_drag_in,
            "mesh_clutch_loss_j": self.e_mesh,
            "snap_j": self.e_snap,
        }
