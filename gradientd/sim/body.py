"""Road, wind, resistances, brakes and body pitch: what every car's loop (car.py) steps
whatever its gearbox, as small step objects called once per integration step.
"""

from __future__ import annotations

import math

import numpy as np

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

    Draws its noise up front from `rng`, in this order: the gusts, the A/C phase, the
    variable compressor's load.  `stepwise_noise`: scale the unit draws by sigma and then
    by the Ornstein-Uhlenbeck factor (the stepped automatic's drives were pinned so)
    rather than by their product (the dual-clutch and CVT drives'); the two differ in the
    last bit.
    """

    def __init__(
        self, car: CarParams, road: Road, env: Environment, rng: np.random.Generator, n: int,
        dt_s: float, stepwise_noise: bool = False,
    ) -> None:  # fmt: skip
        self.car = car
        self.env = env
        self.grade = road.grade_rad.tolist()
        self.step_m = road.step_m
        self.aero_k = 0.5 * car.air_density * car.drag_coefficient * car.frontal_area_m2
        self.gust_a = gust_a = math.exp(-dt_s / env.gust_tau_s)
        ou = math.sqrt(1 - gust_a * gust_a)
        if stepwise_noise:
            self.gust_w = (rng.standard_normal(n) * env.gust_sigma_mps * ou).tolist()
        else:
            self.gust_w = (rng.standard_normal(n) * (env.gust_sigma_mps * ou)).tolist()
        self.ac_phase = float(rng.uniform(0, env.ac_period_s))
        self.ac_a = ac_a = math.exp(-dt_s / env.ac_tau_s)
        ou = math.sqrt(1 - ac_a * ac_a)
        if stepwise_noise:
            self.ac_w = (rng.standard_normal(n) * env.ac_sigma_nm * ou).tolist()
        else:
            self.ac_w = (rng.standard_normal(n) * (env.ac_sigma_nm * ou)).tolist()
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


def next_speed(v: float, acc: float, dt_s: float) -> float:
    """The speed one step on: friction that stops the car brings it to rest within the
    step, not through zero into the other direction."""
    v_new = v + acc * dt_s
    if v != 0.0 and v_new * v < 0.0:
        return 0.0
    return v_new


def smoothstep(u: float) -> float:
    if u <= 0.0:
        return 0.0
    if u >= 1.0:
        return 1.0
    return u * u * (3.0 - 2.0 * u)


def rough_road_pitch_deg(car: CarParams, road: Road, s_m: np.ndarray, dt_s: float) -> np.ndarray:
    """Body pitch (deg, nose up) from the road's unevenness: the body on its suspension
    follows the slope between the front and the rear wheels' contact points,
    (z(s) - z(s - wheelbase)) / wheelbase, through its pitch mode (base excitation:
    p'' = wn^2 (u - p) + 2 zeta wn (u' - p')); 0 on a road without roughness."""
    z = road.roughness_m
    if z is None:
        return np.zeros(s_m.size)
    grid = np.arange(z.size) * road.step_m
    wb = car.wheelbase_m
    u = (np.interp(s_m, grid, z) - np.interp(s_m - wb, grid, z)) / wb
    du = np.gradient(u, dt_s)
    wn = 2 * math.pi * car.pitch_freq_hz
    c = 2.0 * car.pitch_damping * wn
    p = pd = 0.0
    out = np.empty(s_m.size)
    for k, (x, dx) in enumerate(zip(u.tolist(), du.tolist(), strict=True)):
        pd += (wn * wn * (x - p) + c * (dx - pd)) * dt_s
        p += pd * dt_s
        out[k] = p
    return np.degrees(out)


def wheel_hop_noise(rng: np.random.Generator, n: int, dt_s: float) -> np.ndarray:
    """Unit-variance noise through a resonance near wheel hop (about 11 Hz): what a rough
    surface shakes into the wheels and the body (physics rate)."""
    f0, zeta = 11.0, 0.3
    t_k = np.arange(int(0.4 / dt_s)) * dt_s
    wd = 2 * math.pi * f0 * math.sqrt(1 - zeta * zeta)
    kern = np.exp(-zeta * 2 * math.pi * f0 * t_k) * np.sin(wd * t_k)
    kern /= np.sqrt(np.sum(kern * kern))
    return np.convolve(rng.standard_normal(n + kern.size), kern, mode="valid")[:n]
