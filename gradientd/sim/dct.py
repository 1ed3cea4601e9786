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

from gradientd.sim.body import friction_step, next_speed, smoothstep
from gradientd.sim.engine import Engine
from gradientd.sim.powertrain import RPM, choose_gear, upshift_speed_kph
from gradientd.sim.types import CarParams, DctParams

# modes of the dual-clutch gearbox
NEUTRAL, ENGAGE, SLIP, LOCKED, SHIFT = 0, 1, 2, 3, 4
# clutch states as recorded (same meaning as the converter lock-up's)
OPEN, SLIPPING, CLOSED = 0, 1, 2


def _other_gear(gear: int, n: int) -> int:
    """The gear preselected on the other shaft: the next one up (down from the top gear)."""
    if gear <= 0 or gear > n:  # neutral keeps 1 and 2; reverse (shaft 2) keeps 1
        return 1 if gear > n else 2
    return gear + 1 if gear < n else gear - 1


class DualClutch:
    """Launch, creep, powershifts on two clutches; a `car.Transmission`."""

    engine_model = Engine
    stepwise_noise = False

    def __init__(self, car: CarParams, dt_s: float) -> None:
        gb = car.gearbox
        assert isinstance(gb, DctParams)  # car.TRANSMISSIONS chose by this type
        self.gb = gb
        self.dt = dt_s
        self.nf = nf = gb.n_forward
        self.rev = nf + 1
        r = car.rolling_radius_m
        fd = gb.final_drive
        # rad/s per m/s, by gear (0 neutral, N+1 reverse)
        self.gks = [0.0, *(i * fd / r for i in gb.ratios), -gb.reverse_ratio * fd / r]
        etas = [1.0, *(e * gb.final_drive_eff for e in gb.mesh_eff)]
        etas.append(gb.reverse_eff * gb.final_drive_eff)
        self.etas = etas
        self.js = gb.shaft_inertia_kgm2
        self.je = car.engine.inertia_kgm2
        self.m_wheels = (car.wheel_inertia_kgm2 + car.propshaft_inertia_kgm2 * fd * fd) / (r * r)
        self.cap = gb.clutch_capacity_nm
        self.kp = gb.slip_gain_nm_per_rads
        self.launch_lo, self.launch_hi = (x / RPM for x in gb.launch_rpm)
        self.rate = gb.launch_rate_rads2
        self.e_engine = self.e_clutch = self.e_drag_in = self.e_mesh = self.e_snap = 0.0

    def shafts_mass(self, gear: int) -> float:
        """Both input shafts turn with the wheels: active gear and the preselected one."""
        gks = self.gks
        g2 = _other_gear(gear, self.nf)
        ga = gks[gear] if gear else gks[1]
        return self.js * (ga * ga + gks[g2] * gks[g2])

    def eff(self, gear: int, torque: float, dirn: float) -> float:
        """Mesh efficiency by the direction of power flow (driving or overrun)."""
        e = self.etas[gear]
        return e if torque * dirn >= 0.0 else 1.0 / e

    def start(self, v_mps: float, idle_w: float) -> float:
        self.idle_w = idle_w
        self.mode = SLIP
        self.gear = 1
        self.g_to = 1
        self.phase = ""
        self.t0 = -10.0
        self.t_last_shift = -10.0
        self.t_ac = 0.0  # clutch torque at the start of a downshift's torque phase
        self.w_ref = idle_w  # engine-speed target of the slipping clutch, rate limited
        self.selector = "D"
        we = idle_w
        if v_mps > 0.0:
            while self.gear < self.nf and v_mps * 3.6 > upshift_speed_kph(self.gb, self.gear, 0.15):
                self.gear += 1
            self.mode = LOCKED
            we = max(self.gks[self.gear] * v_mps, idle_w)
        self.m_sh = self.shafts_mass(self.gear)
        return we

    def driver_gain(self) -> float:
        return self.gks[self.gear] if self.mode in (SLIP, LOCKED) else 0.0

    def body_mass(self, mass_kg: float) -> float:
        return mass_kg + self.m_wheels + self.m_sh

    def kinetic_j(self, m_body: float, v: float, we: float) -> float:
        return 0.5 * m_body * v * v + 0.5 * self.je * we * we

    def control(
        self, t: float, sel: str, v: float, speed_kph: float, pedal: float, we: float
    ) -> tuple[float, float]:
        gb, nf, rev = self.gb, self.nf, self.rev
        self.dirn = -1.0 if self.gear == rev else 1.0
        # --- selector: N opens both clutches; D/R preselect a gear, then the clutch acts
        if sel != self.selector:
            if sel == "N":
                self.mode = NEUTRAL
            else:
                g_new = rev if sel == "R" else 1
                if sel == "D":
                    while g_new < nf and speed_kph > upshift_speed_kph(gb, g_new, 0.3):
                        g_new += 1
                m_new = self.shafts_mass(g_new)
                self.e_snap += 0.5 * (self.m_sh - m_new) * v * v  # synchronisers: shafts round
                self.gear, self.m_sh = g_new, m_new
                self.mode = ENGAGE
                self.t0 = t
            self.selector = sel
        if self.mode == ENGAGE and t - self.t0 >= gb.engage_s:
            self.mode = SLIP
        mode, gear = self.mode, self.gear
        if mode != SLIP:
            self.w_ref = we  # a slipping phase starts from the engine's speed
        # --- TCU: shifts
        if mode == LOCKED and self.selector == "D" and t - self.t_last_shift > gb.min_dwell_s:
            want = choose_gear(gb, gear, speed_kph, pedal)
            if want != gear:
                self.mode, self.g_to, self.t0 = SHIFT, want, t
                self.phase = "torque" if want > gear else "inertia"
        elif (
            mode == SLIP and self.selector == "D" and gear != rev
            and t - self.t_last_shift > gb.min_dwell_s
        ):  # fmt: skip
            # slipping at low speed: the TCU may change gear under slip (no handover needed)
            want = choose_gear(gb, gear, speed_kph, pedal)
            if want < gear:
                m_new = self.shafts_mass(want)
                self.e_snap += 0.5 * (self.m_sh - m_new) * v * v
                self.gear, self.m_sh, self.t_last_shift = want, m_new, t
        # --- engine (torque cut in an upshift's inertia phase, blip in a downshift's)
        cut = 0.0
        floor = -1e9
        if self.mode == SHIFT and self.phase == "inertia":
            u = (t - self.t0) / gb.inertia_phase_s
            gks = self.gks
            if self.g_to > self.gear:
                if u < 1.0:
                    cut = gb.upshift_torque_cut * math.sin(math.pi * min(max(u, 0.0), 1.0))
            else:
                floor = self.je * (gks[self.g_to] - gks[self.gear]) * abs(v) / gb.inertia_phase_s
                floor += 30.0
        self.cut = cut
        return floor, cut

    def drive(
        self, t: float, v: float, we: float, pedal: float, brake_cmd: float, te_net: float,
        f_other: float, f_fric: float, m_body: float,
    ) -> tuple[float, float, float, float]:  # fmt: skip
        gb, gks, dt_s, je, idle_w = self.gb, self.gks, self.dt, self.je, self.idle_w
        cap, kp, rate, dirn, eff = self.cap, self.kp, self.rate, self.dirn, self.eff
        launch_lo, launch_hi, shafts_mass = self.launch_lo, self.launch_hi, self.shafts_mass
        mode, gear, g_to, phase, t0 = self.mode, self.gear, self.g_to, self.phase, self.t0
        t_ac, w_ref, m_sh, t_last_shift = self.t_ac, self.w_ref, self.m_sh, self.t_last_shift
        e_engine, e_clutch, e_mesh, e_snap = self.e_engine, self.e_clutch, self.e_mesh, self.e_snap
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
            v_new = next_speed(v, acc, dt_s)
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
            v_new = next_speed(v, acc, dt_s)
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
            v_new = next_speed(v, acc, dt_s)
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
                v_new = next_speed(v, acc, dt_s)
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
                v_new = next_speed(v, acc, dt_s)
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
        self.e_drag_in += t_drag * w_in * dt_s
        self.mode, self.gear, self.g_to, self.phase, self.t0 = mode, gear, g_to, phase, t0
        self.t_ac, self.w_ref, self.m_sh, self.t_last_shift = t_ac, w_ref, m_sh, t_last_shift
        self.e_engine, self.e_clutch, self.e_mesh, self.e_snap = e_engine, e_clutch, e_mesh, e_snap
        self.clutch, self.active = clutch, active
        return acc, v_new, we_new, f_dl

    def record(self, v: float) -> tuple[float, float, float, float, float, float, float, float]:
        gb, nf, rev = self.gb, self.nf, self.rev
        mode, active, g_to, clutch = self.mode, self.active, self.g_to, self.clutch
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
        w = self.gks[active] * v
        engaged = self.gear if mode != NEUTRAL else 0
        return w, gsig, clutch, engaged, code, w, ratio if mode != NEUTRAL else 0.0, clutch

    def energy(self) -> dict[str, float]:
        return {
            "engine_j": self.e_engine,
            "converter_loss_j": 0.0,
            "lockup_loss_j": 0.0,
            "clutch_loss_j": self.e_clutch,
            "input_drag_j": self.e_drag_in,
            "mesh_clutch_loss_j": self.e_mesh,
            "snap_j": self.e_snap,
        }
