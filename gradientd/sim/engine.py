"""The engine and its ECU as the simulation loop steps them: torque demand from the pedal,
idle governor, rev limiter, manifold/boost lag, and the accessory loads the ECU torque does
not include (alternator, A/C compressor, the gearbox's oil pump).

Two models, one interface (`step` -> ECU-side torque, net crank torque, the share a shift
torque cut left): `Engine`, the dual-clutch and CVT cars', and `AutomaticEngine`, the
stepped automatic's, which the XKR's and 330i's drives were pinned with (it differs in
how the ECU adds the accessories to the demand, in unscaled idle-governor gains and in
no ceiling on the demand).  Both draw on the A/C load noise of `body.Surroundings`.
"""

from __future__ import annotations

from gradientd.sim.body import Surroundings
from gradientd.sim.powertrain import RPM, EngineParams, drag_torque, full_load_torque
from gradientd.sim.types import Environment


class Engine:
    """The dual-clutch and CVT cars' engine: with the pedal down the ECU asks for net
    torque (adds what the accessories take); governor gains scaled to the inertia."""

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
    ) -> tuple[float, float, float]:  # fmt: skip
        """(te_gross, te_net, kept) for step k: the ECU-side torque (after a shift torque
        cut `cut`, a share), the net torque the crank delivers after accessories, and
        1 - cut.  `floor_nm` raises the demand (a rev-matching blip on a downshift)."""
        p, dt = self.p, self.dt
        # accessories: alternator, A/C compressor, the gearbox's oil pump
        t_acc = self._alternator_and_ac(k, t, we)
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
        return te_gross, te_gross - t_acc, 1.0 - cut

    def _alternator_and_ac(self, k: int, t: float, we: float) -> float:
        """Torque (N*m) the alternator and the A/C compressor take from the crank at step k:
        the variable compressor's slowly varying load or the cycling one's on/off."""
        p, env, sur = self.p, self.env, self.sur
        w_acc = we if we > 40.0 else 40.0
        t_acc = p.alternator_w / p.alternator_eff / w_acc
        if env.ac_mode == "variable":
            self.ac_var = self.ac_var * sur.ac_a + sur.ac_w[k]
            t_acc += max(0.0, env.ac_torque_nm + self.ac_var)
        elif env.ac_mode == "cycling" and (t + sur.ac_phase) % env.ac_period_s < (
            env.ac_duty * env.ac_period_s
        ):
            t_acc += p.ac_w / max(w_acc, 100.0)
        return t_acc


class AutomaticEngine(Engine):
    """The stepped automatic cars' engine: the ECU adds the accessories to the demand only
    where `demand_includes_accessories` says so (the 330i, not the XKR), the idle governor
    has the XKR's gains, one torque lag; `floor_nm` is not used (no rev-matching blip)."""

    def step(
        self, k: int, t: float, pedal: float, we: float, floor_nm: float = -1e9,
        cut: float = 0.0,
    ) -> tuple[float, float, float]:  # fmt: skip
        """(te_gross, te_net, kept) for step k, as `Engine.step`; kept = te_gross / te."""
        eng, dt, env = self.p, self.dt, self.env
        rpm = we * RPM
        t_max = full_load_torque(eng, rpm)
        t_drag = drag_torque(eng, rpm)
        t_dem = t_drag + pedal * (t_max - t_drag)
        if eng.demand_includes_accessories and pedal > 0.0:
            # this ECU adds what the accessories take to the pedal's demand (not the XKR's)
            w_c = we if we > 40.0 else 40.0
            t_dem += eng.alternator_w / eng.alternator_eff / w_c
            t_dem += eng.trans_pump_a_nm + eng.trans_pump_b_nm_per_rads * we
            if env.ac_mode == "variable":
                t_dem += max(0.0, env.ac_torque_nm + self.ac_var)  # the last step's load
        err = self.idle_w - we
        self.idle_int = min(250.0, max(0.0, self.idle_int + 60.0 * err * dt))
        t_gov = min(250.0, max(0.0, 4.0 * err + self.idle_int))
        if t_gov > t_dem:
            t_dem = t_gov
        if rpm > eng.max_rpm:
            t_dem = t_drag
        te = self.te = self.te + (t_dem - self.te) * dt / eng.torque_lag_s
        te_gross = te * (1.0 - cut) if te > 0.0 else te
        # accessories the ECU torque does not include
        t_acc = self._alternator_and_ac(k, t, we)
        te_net = te_gross - t_acc - (eng.trans_pump_a_nm + eng.trans_pump_b_nm_per_rads * we)
        return te_gross, te_net, te_gross / te if te != 0.0 else 1.0
