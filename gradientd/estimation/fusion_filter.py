"""The fusion method's filter step: prediction, the two lag-matched measurements (the
kinematic z_k and the force balance), their models and noise, and the Estimate a state
gives (gradientd.estimation.fusion explains the equations; FusionMethod holds the state).

`FusionFilter` is the part of FusionMethod below the per-row logic (the gates, the
fallback, the lead): what one filter update does with the measurements it is given.
"""

from __future__ import annotations

import math

from gradientd.estimation.fusion_gnss import GnssAltitude
from gradientd.estimation.fusion_noise import RoadNoise
from gradientd.estimation.fusion_options import FusionOptions
from gradientd.estimation.fusion_state import (
    _B,
    _B1,
    _BG,
    _O,
    _P,
    _S,
    _TAU,
    _TH,
    LearnedState,
)
from gradientd.estimation.kalman import Kalman
from gradientd.model.params import GRAVITY_MPS2
from gradientd.samples import Estimate, Status

__all__ = ["FusionFilter"]

_G = GRAVITY_MPS2
_VALID = Status.VALID


class FusionFilter(LearnedState):
    """FusionMethod's filter update and measurement models (a part of FusionMethod; the
    filter and the update's own bookkeeping are kept here, set by FusionMethod.reset)."""

    __slots__ = (
        "_dist_h",
        "_dist_kf",
        "_kf",
        "_kf_ready",
        "_phi_excited",
        "_phi_lp",
        "_t_phi",
        "_t_upd",
        "f_updates",
        "k_updates",
    )
    _dist_h: float  # distance since the last update, for the GNSS altitude's prediction
    _dist_kf: float  # ... for the gradient's random walk (per metre)
    _kf_ready: bool  # the gradient set from the first measurement
    _phi_excited: bool  # phi left its running mean since the last update (mass learnable)
    _phi_lp: float
    _t_phi: float
    _t_upd: float
    f_updates: int  # force-balance and kinematic measurements taken (not gated out)
    k_updates: int
    # FusionMethod's, used here
    _a0: float
    _gnss: GnssAltitude | None
    _gust_tau: float
    _kp: float
    _noise: RoadNoise
    _opt: FusionOptions
    _prior: tuple[tuple[float, float], ...]
    _q: tuple[float, ...]
    _r_corr: float
    level_road: bool

    def _new_filter(self) -> None:
        self._kf = Kalman([m for m, _ in self._prior], [v for _, v in self._prior])
        self._kf_ready = False
        self._kin.set_delay(self._kf.x[_TAU])
        if self._gnss is not None:
            self._gnss.reset()

    def _excite(self, t: float, phi: float) -> None:
        """Track phi's running mean (first order, mass_excitation_time_constant_s) over
        the rows the force balance holds; mark excitation when phi leaves it."""
        opt = self._opt
        dt = t - self._t_phi
        self._t_phi = t
        w = dt / opt.mass_excitation_time_constant_s if dt > 0.0 else 0.0
        self._phi_lp += (phi - self._phi_lp) * (w if w < 1.0 else 1.0)
        ex = opt.mass_excitation_mps2
        if abs(phi) >= ex or abs(phi - self._phi_lp) >= ex:
            self._phi_excited = True

    def _update(
        self,
        t: float,
        zk: float,
        h_k: tuple[tuple[int, float], ...],
        f_ok: bool,
        phi: float,
        var_f: float,
        am: float,
        v: float,
    ) -> None:
        """One filter step: prediction, the kinematic and (if valid) the force measurement."""
        opt = self._opt
        kf = self._kf
        dtu = t - self._t_upd
        dtu = opt.update_period_s if dtu > 1.0 else dtu
        self._t_upd = t
        q = self._q
        walk = opt.grade_walk_mps2_per_sqrt_m
        gnss = self._gnss
        if gnss is not None:
            # the altitude climbs by the gradient over the distance since the last update
            gnss.predict(kf, _S, self._dist_h, dtu)
        self._dist_h = 0.0
        kf.add_noise(_S, walk * walk * self._dist_upd(t))
        for i in (_O, _B, _TH, _B1, _P):
            kf.add_noise(i, q[i] * dtu)
        a_g = math.exp(-dtu / self._gust_tau)
        kf.decay(_BG, a_g, self._prior[_BG][1] * (1.0 - a_g * a_g))
        x = kf.x
        pred = x[_O]
        for i, hi in h_k[1:]:
            pred += hi * x[i]
        if not self._kf_ready:
            kf.set_state(_S, zk - pred, 0.25)
            self._kf_ready = True
        gate = opt.gate_sigma
        if self.level_road:  # calibration on a road known to be level: s = 0
            kf.update(((_S, 1.0),), -x[_S], 1e-8, math.inf)
        r_k = self._r_k(v) * self._r_corr
        if kf.update(((_S, 1.0), *h_k), zk - x[_S] - pred, r_k, gate):
            self.k_updates += 1
        if f_ok:
            phi_p = self._phi_p(phi)
            nu = am - (self._force_pred(phi_p, v) - x[_S])
            h_f = ((_S, -1.0), *self._h_bias(phi_p, v))
            # without excitation since the last update the mass is only considered
            # (Schmidt): the measurement teaches the gradient and the bias, not the mass
            hold = -1 if self._phi_excited else _TH
            lim = (_TH, opt.max_mass_step)
            if kf.update(h_f, nu, var_f * self._r_corr, gate, lim, hold):
                self.f_updates += 1
        self._phi_excited = False
        if gnss is not None:
            gnss.update(kf, gate)
        th = kf.x[_TH]
        if not kf.healthy() or not 0.4 < th < 2.5:
            self._new_filter()
        self._kin.set_delay(self._kf.x[_TAU])

    def _phi_p(self, phi: float) -> float:
        """phi less the learned accessory power's force (the row's, from `_force`)."""
        return phi + self._kp * self._kf.x[_P]

    def _force_pred(self, phi_p: float, v: float) -> float:
        """What the force balance says a_meas + s is, th phi_p - A / m0 - beta - beta1 v
        (phi_p from `_phi_p`): less a_meas, its gradient; less s, its a_meas."""
        x = self._kf.x
        return x[_TH] * phi_p - self._a0 - x[_B] - x[_BG] - x[_B1] * v

    def _h_bias(self, phi_p: float, v: float) -> tuple[tuple[int, float], ...]:
        """The force balance's sparse row in what it learns: bias, mass, accessory power
        (phi_p from `_phi_p`)."""
        return (
            (_B, -1.0),
            (_TH, phi_p),
            (_B1, -v),
            (_P, self._kf.x[_TH] * self._kp),
            (_BG, -1.0),
        )

    def _dist_upd(self, t: float) -> float:
        """Distance since the last filter update (the gradient's random walk is per metre)."""
        d = self._dist_kf
        self._dist_kf = 0.0
        return d + 0.1

    def _r_k_model(self, v: float) -> float:
        """The kinematic measurement's modelled noise variance (vibration rises with speed)."""
        opt = self._opt
        sd = opt.accel_noise_mps2 + opt.accel_noise_per_mps * abs(v)
        return sd * sd

    def _r_k(self, v: float) -> float:
        """... and what the road adds now (fusion_noise: a rough surface, bumps)."""
        return self._r_k_model(v) + self._noise.excess

    def _bias_prior_var(self, v: float) -> float:
        """What the resistance bias is not known better than without the accelerometer."""
        p = self._prior
        return p[_B][1] + p[_BG][1] + p[_B1][1] * v * v

    def _estimate(
        self,
        t: float,
        v: float,
        am: float,
        af: float,
        s: float,
        var: float,
        source: int,
        lead: float = 0.0,
    ) -> Estimate:
        """The Estimate of g sin(theta) = s (m/s^2), its variance, and the part of s that is
        the trend's lead (reported as lead_deg: s - lead is the lag-matched estimate)."""
        x = s / _G
        x = 1.0 if x > 1.0 else (-1.0 if x < -1.0 else x)
        rad = math.asin(x)
        cos = math.cos(rad)
        sd = math.sqrt(var if var > 0.0 else 0.0) / (_G * (cos if cos > 1e-3 else 1e-3))
        std = math.degrees(sd)
        grade = math.degrees(rad)
        mass = self.mass_kg
        if not (math.isfinite(grade) and math.isfinite(std)):
            return Estimate(t, 0.0, False, Status.OUTSIDE_ENVELOPE, v, am, af, 0.0, mass, None)
        lead_deg = 0.0
        if lead != 0.0:
            y = (s - lead) / _G
            y = 1.0 if y > 1.0 else (-1.0 if y < -1.0 else y)
            lead_deg = grade - math.degrees(math.asin(y))
        return Estimate(
            t, grade, True, _VALID, v, am, af, std, mass, None, source=source, lead_deg=lead_deg
        )
