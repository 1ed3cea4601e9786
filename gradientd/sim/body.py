"""Road, wind, resistances, brakes, engine and body pitch for the dual-clutch and CVT loops.

The same physics as the stepped automatic's loop in car.py (which keeps its own inline
copy, so that the XKR's drives stay bit-identical and fast), as small step objects that
dct.py and cvt.py call once per integration step.
"""

from __future__ import annotations

import math

import numpy as np

from gradientd.sim.powertrain import RPM, EngineParams, drag_torque, full_load_torque
from gradientd.sim.road import Road
from gradientd.sim.types import CarParams, Environment, G

# the columns every simulation loop records (types.Record.arrays), one row per step
COLUMNS = (
    "t_s",
    "v_mps",
    "a_mps2",
    "s_m",
    "we_rads",
    "wt_rads",
    "te_gross_nm",
    "te_net_nm",
    "gear_sig",
    "pedal",
    "brake_bar",
    "brake_force_n",
    "drive_force_n",
    "wind_mps",
    "mass_kg",
    "pitch_deg",
    "lockup",
    "gear_engaged",
    "grade_rad",
    "torque_cut",
    "gear_code",
    "input_rads",
    "ratio",
    "clutch",
)


class Surroundings:
    """Gradient along the road, wind with gusts, rolling/aero/mechanical drag and brakes.

    Draws its noise up front from `rng` in the same order as the automatic's loop: the
    gusts, then the A/C phase and the variable compressor's load.
    """

    def __init__(
        self, car: CarParams, road: Road, env: Environment, rng: np.random.Generator, n: int,
        dt_s: float,
    ) -> None:  # fmt: skip
        self.car = car
        self.env = env
        self.grade = road.grade_rad.tolist()
        self.step_m = road.step_m
        self.aero_k = 0.5 * car.air_density * car.drag_coefficient * car.frontal_area_m2
        self.gust_a = math.exp(-dt_s / env.gust_tau_s)
        sig = env.gust_sigma_mps * math.sqrt(1 - self.gust_a * self.gust_a)
        self.gust_w = (rng.standard_normal(n) * sig).tolist()
        self.ac_phase = float(rng.uniform(0, env.ac_period_s))
        self.ac_a = math.exp(-dt_s / env.ac_tau_s)
        sig_ac = env.ac_sigma_nm * math.sqrt(1 - self.ac_a * self.ac_a)
        self.ac_w = (rng.standard_normal(n) * sig_ac).tolist()
        self.gust = 0.0

    def theta(self, s: float) -> float:
        """Road gradient (rad) at arc length s, linear between grid points."""
        g = self.grade
        x = s / self.step_m
        i = int(x)
        if i < 0:
            return g[0]
        if i >= len(g) - 1:
            return g[-1]
        return g[i] + (x - i) * (g[i + 1] - g[i])

    def forces(
        self, k: int, v: float, sin_t: float, cos_t: float, heading: float, mass: float,
        p_brake: float,
    ) -> tuple[float, float, float, float, float, float, float]:  # fmt: skip
        """(f_other, f_fric, f_brake, f_aero, f_roll, f_visc, wind) at step k.

        f_other acts with its sign (air, gravity, viscous drag); f_fric is Coulomb-like
        (rolling resistance, brakes, fixed mechanical drag): it opposes motion and holds the
        car at rest up to its size.
        """
        car = self.car
        self.gust = self.gust * self.gust_a + self.gust_w[k]
        wind = heading * self.env.headwind_mps + self.gust
        v_air = v + wind
        f_aero = self.aero_k * v_air * abs(v_air)
        f_grade = mass * G * sin_t
        f_visc = car.mech_drag_n_per_mps * v
        pb = p_brake - car.brake_pushout_bar
        f_brake = 0.0
        if pb > 0:
            f_brake = (
                car.brake_gain_n_per_bar
                * pb
                * (1 + car.brake_progression_per_bar * pb)
                * (1 - car.brake_speed_fade_per_mps * min(abs(v), 60.0))
            )
        f_roll = mass * G * cos_t * (car.f0 + car.f2_s2pm2 * v * v)
        f_fric = f_brake + f_roll + car.mech_drag_n
        return -f_aero - f_grade - f_visc, f_fric, f_brake, f_aero, f_roll, f_visc, wind


class Engine:
    """Torque demand from the pedal, idle governor, rev limiter, manifold/boost lag, and
    the accessory loads the ECU torque does not include (alternator, A/C, gearbox pump)."""

    def __init__(self, eng: EngineParams, env: Environment, sur: Surroundings, dt_s: float):
        self.p = eng
        self.env = env
        self.sur = sur
        self.dt = dt_s
        self.idle_w = eng.idle_rpm / RPM
        self.te = 40.0
        self.idle_int = 40.0
        self.ac_var = 0.0

    def step(
        self, k: int, t: float, pedal: float, we: float, floor_nm: float = -1e9,
        cut: float = 0.0,
    ) -> tuple[float, float]:  # fmt: skip
        """(te_gross, te_net) for this step: the ECU-side torque (after a shift torque cut
        `cut`, a share) and the net torque the crank delivers after accessories.
        `floor_nm` raises the demand (a rev-matching blip on a dual-clutch downshift)."""
        p, dt = self.p, self.dt
        env = self.env
        # accessories: alternator, A/C compressor, the gearbox's oil pump
        w_acc = we if we > 40.0 else 40.0
        t_acc = p.alternator_w / p.alternator_eff / w_acc
        if env.ac_mode == "variable":
            self.ac_var = self.ac_var * self.sur.ac_a + self.sur.ac_w[k]
            t_acc += max(0.0, env.ac_torque_nm + self.ac_var)
        elif env.ac_mode == "cycling" and (t + self.sur.ac_phase) % env.ac_period_s < (
            env.ac_duty * env.ac_period_s
        ):
            t_acc += p.ac_w / max(w_acc, 100.0)
        t_acc += p.trans_pump_a_nm + p.trans_pump_b_nm_per_rads * we
        rpm = we * RPM
        t_max = full_load_torque(p, rpm)
        t_drag = drag_torque(p, rpm)
        # the pedal asks for a share of the torque range at this speed; with the pedal down
        # the ECU adds what the accessories take (a demand for net torque)
        t_dem = t_drag + pedal * (t_max - t_drag)
        if pedal > 0.0:
            t_dem += t_acc
        # idle governor: PI on engine speed with gains for this engine's inertia (those of
        # the XKR's loop for its 0.21 kg m^2); it acts through spark and throttle, faster
        # than the manifold/boost lag of a pedal demand
        err = self.idle_w - we
        scale = p.inertia_kgm2 / 0.21
        self.idle_int = min(250.0, max(0.0, self.idle_int + 60.0 * scale * err * dt))
        t_gov = min(250.0, max(0.0, 4.0 * scale * err + self.idle_int))
        lag = p.torque_lag_s if t_dem >= t_gov else min(p.torque_lag_s, 0.05)
        t_dem = min(max(t_dem, t_gov, floor_nm), max(t_max, t_gov))
        if rpm > p.max_rpm:
            t_dem = t_drag
        self.te += (t_dem - self.te) * dt / lag
        te_gross = self.te * (1.0 - cut) if self.te > 0.0 else self.te
        return te_gross, te_gross - t_acc


class Pitch:
    """Body pitch (suspension squat and dive): a damped second-order response to the
    longitudinal acceleration, positive nose up when accelerating."""

    def __init__(self, car: CarParams) -> None:
        self.gain = car.pitch_deg_per_mps2
        self.wn = 2 * math.pi * car.pitch_freq_hz
        self.zeta = car.pitch_damping
        self.pitch = 0.0
        self.rate = 0.0

    def step(self, acc: float, dt: float) -> float:
        wn = self.wn
        spring = wn * wn * (self.gain * acc - self.pitch)
        self.rate += (spring - 2 * self.zeta * wn * self.rate) * dt
        self.pitch += self.rate * dt
        return self.pitch


def friction_step(f_drive: float, f_other: float, f_fric: float, v: float, m_eff: float) -> float:
    """Body acceleration with Coulomb friction: at rest the car stays put while the net
    driving force is within the friction (brakes, rolling resistance) that can hold it."""
    f_static = f_drive + f_other
    if v == 0.0 and abs(f_static) <= f_fric:
        return 0.0
    sgn = (1.0 if v > 0 else -1.0) if v != 0.0 else (1.0 if f_static > 0 else -1.0)
    return (f_static - sgn * f_fric) / m_eff


def smoothstep(u: float) -> float:
    if u <= 0.0:
        return 0.0
    if u >= 1.0:
        return 1.0
    return u * u * (3.0 - 2.0 * u)
