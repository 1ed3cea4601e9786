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

from gradientd.sim.body import friction_step, next_speed
from gradientd.sim.engine import Engine
from gradientd.sim.powertrain import RPM, converter_torques
from gradientd.sim.types import LU_ENGAGING, LU_LOCKED, LU_OPEN, CarParams, CvtParams

# forward clutch / reverse brake
OPEN, FILL, LOCK = 0, 1, 2


def _belt_eff(p: CvtParams, ratio: float) -> float:
    lr = math.log(ratio)
    return (p.belt_eff_peak - p.belt_eff_curvature * lr * lr) * p.final_drive_eff


class Cvt:
    """Converter, lock-up, forward clutch and a belt; a `car.Transmission`."""

    engine_model = Engine
    stepwise_noise = False

    def __init__(self, car: CarParams, dt_s: float) -> None:
        gb = car.gearbox
        assert isinstance(gb, CvtParams)  # car.TRANSMISSIONS chose by this type
        self.gb = gb
        self.cv = car.converter
        self.dt = dt_s
        self.r = r = car.rolling_radius_m
        self.fd = fd = gb.final_drive
        self.i_min, self.i_max = gb.ratio_range
        self.je, self.jt = car.engine.inertia_kgm2, gb.turbine_inertia_kgm2
        self.jp = gb.pulley_inertia_kgm2
        # wheel side: wheels, propshaft and the secondary pulley reflected through the final
        # drive
        self.m_wheels = (
            car.wheel_inertia_kgm2
            + (car.propshaft_inertia_kgm2 + gb.secondary_inertia_kgm2) * fd * fd
        ) / (r * r)
        self.e_engine = self.e_conv = self.e_lu = self.e_drag_in = 0.0
        self.e_mesh = self.e_snap = 0.0

    def start(self, v_mps: float, idle_w: float) -> float:
        gb, fd, r = self.gb, self.fd, self.r
        i_min, i_max = self.i_min, self.i_max
        self.wt = 0.0
        self.ratio = i_max
        self.fclutch = LOCK  # forward clutch (D) / reverse brake (R): the car starts in D
        self.direction = 1.0
        self.fill_t0 = 0.0
        self.lu = LU_OPEN
        self.t_lu0 = 0.0
        self.selector = "D"
        we = idle_w
        if v_mps > 0.0:
            w_target = (gb.target_rpm[0] + gb.target_rpm_per_mps * v_mps) / RPM
            self.ratio = min(i_max, max(i_min, w_target / (fd / r * v_mps)))
            self.wt = self.ratio * fd / r * v_mps
            self.lu = LU_LOCKED
            we = self.wt
        self.gk = self.ratio * fd / r
        return we

    def driver_gain(self) -> float:
        return self.gk if self.fclutch == LOCK else 0.0

    def body_mass(self, mass_kg: float) -> float:
        return mass_kg + self.m_wheels

    def kinetic_j(self, m_body: float, v: float, we: float) -> float:
        je, jt, gk, wt = self.je, self.jt, self.gk, self.wt
        return 0.5 * (m_body + self.jp * gk * gk) * v * v + 0.5 * je * we * we + 0.5 * jt * wt * wt

    def control(
        self, t: float, sel: str, v: float, speed_kph: float, pedal: float, we: float
    ) -> tuple[float, float]:
        gb, fd, r, dt_s = self.gb, self.fd, self.r, self.dt
        i_min, i_max, ratio = self.i_min, self.i_max, self.ratio
        if sel != self.selector:
            self.lu = LU_OPEN
            if sel == "N":
                self.fclutch = OPEN
            else:
                self.fclutch = FILL
                self.fill_t0 = t
                self.direction = -1.0 if sel == "R" else 1.0
            self.selector = sel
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
        i_target = i_max if w_out < 1e-3 or self.direction < 0 else w_target / w_out
        i_target = min(i_max, max(i_min, i_target))
        rate = (i_target - ratio) / gb.ratio_tau_s
        rate = max(-gb.ratio_rate_up_per_s, min(gb.ratio_rate_down_per_s, rate))
        rate *= min(1.0, abs(v) / 1.5)  # the pulleys need to turn to move the belt
        self.ratio_new = ratio_new = min(i_max, max(i_min, ratio + rate * dt_s))
        self.i_dot = (ratio_new - ratio) / dt_s
        # --- lock-up
        lu, lu_on = self.lu, gb.lockup_kph
        if self.fclutch == LOCK and self.direction > 0:
            if lu == LU_OPEN and speed_kph > lu_on and pedal < gb.lockup_max_pedal:
                lu = LU_ENGAGING
                self.t_lu0 = t
            elif lu != LU_OPEN and (speed_kph < lu_on - 8.0 or pedal > gb.lockup_max_pedal + 0.1):
                lu = LU_OPEN
        elif lu != LU_OPEN:
            lu = LU_OPEN
        self.lu = lu
        return -1e9, 0.0

    def drive(
        self, t: float, v: float, we: float, pedal: float, brake_cmd: float, te_net: float,
        f_other: float, f_fric: float, m_body: float,
    ) -> tuple[float, float, float, float]:  # fmt: skip
        gb, cv, fd, r, dt_s = self.gb, self.cv, self.fd, self.r, self.dt
        je, jt, jp = self.je, self.jt, self.jp
        ratio, ratio_new, i_dot, wt = self.ratio, self.ratio_new, self.i_dot, self.wt
        fclutch, direction, lu = self.fclutch, self.direction, self.lu
        t_lu0, fill_t0 = self.t_lu0, self.fill_t0
        e_engine, e_conv, e_lu, e_drag_in = self.e_engine, self.e_conv, self.e_lu, self.e_drag_in
        e_mesh, e_snap = self.e_mesh, self.e_snap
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
        v_new = next_speed(v, acc, dt_s)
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
        self.fclutch, self.lu = fclutch, lu
        self.e_engine, self.e_conv, self.e_lu, self.e_drag_in = e_engine, e_conv, e_lu, e_drag_in
        self.e_mesh, self.e_snap = e_mesh, e_snap
        self.w_p, self.wt_new, self.gk_new = w_p, wt_new, gk_new
        return acc, v_new, we_new, f_dl

    def record(self, v: float) -> tuple[float, float, float, float, float, float, float, float]:
        fclutch, direction, lu = self.fclutch, self.direction, self.lu
        # the gear reported: drive / reverse, neutral, or engagement in progress (filling)
        code = {LOCK: -1 if direction < 0 else 1, OPEN: 0, FILL: -2}[fclutch]
        gear_sig = {0: 0, 1: 1, -1: 2, -2: 3}[code]  # simulator codes: N, 1, N+1 = R, N+2
        engaged = 0 if fclutch == OPEN else (2 if direction < 0 else 1)
        row = (self.wt, gear_sig, lu, engaged, code, abs(self.w_p), self.ratio, lu)
        self.wt, self.ratio, self.gk = self.wt_new, self.ratio_new, self.gk_new
        return row

    def energy(self) -> dict[str, float]:
        return {
            "engine_j": self.e_engine,
            "converter_loss_j": self.e_conv,
            "lockup_loss_j": self.e_lu,
            "input_drag_j": self.e_drag_in,
            "mesh_clutch_loss_j": self.e_mesh,
            "snap_j": self.e_snap,
        }
