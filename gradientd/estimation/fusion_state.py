"""The fusion method's state vector and what of it is learned and kept across restarts.

    x = [s = g sin(theta), o, beta = b / m, th = m0 / m, kappa (pitch), tau (delay),
         eps (tyre slip), beta1 (bias per m/s), P (accessory power), beta_g (gusts),
         h (altitude), b_h (the GNSS altitude's error; h and b_h only where mapped)]

(gradientd.estimation.fusion explains each.) `LearnedState` is FusionMethod's part that
hands the learned values out as plain numbers and takes them back
(gradientd.service.state keeps them across restarts), with the properties naming them.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

from gradientd.estimation.kalman import Kalman
from gradientd.estimation.kinematics import KinematicPath
from gradientd.estimation.robust import RobustMethod
from gradientd.estimation.standstill import StopClock
from gradientd.model.params import GRAVITY_MPS2

__all__ = ["LearnedState"]

_G = GRAVITY_MPS2
_DEG = math.pi / 180.0

# state indices (the last two only with GNSS altitude mapped)
_S, _O, _B, _TH, _K, _TAU, _EPS, _B1, _P, _BG, _H, _BH = range(12)
N_STATES = 10  # without GNSS
N_STATES_GNSS = 12


class LearnedState:
    """What FusionMethod learned, out and back in (a part of FusionMethod, no state of its own)."""

    __slots__ = ()
    # FusionMethod's, used here
    _kf: Kalman
    _kin: KinematicPath
    _m0: float
    _robust: RobustMethod
    _stops: StopClock

    @property
    def mass_kg(self) -> float:
        th = self._kf.x[_TH]
        return self._m0 / th if th > 0.0 else self._m0

    @property
    def accel_offset_mps2(self) -> float:
        return self._kf.x[_O]

    @property
    def bias_mps2(self) -> float:
        return self._kf.x[_B]

    @property
    def pitch_deg_per_mps2(self) -> float:
        return self._kf.x[_K] / (_G * _DEG)

    @property
    def accel_delay_s(self) -> float:
        return self._kf.x[_TAU]

    @property
    def tyre_slip_per_mps2(self) -> float:
        return self._kf.x[_EPS]

    @property
    def accessory_power_w(self) -> float:
        return self._kf.x[_P]

    # what gradientd.service.state keeps: value and variance per learned quantity
    _KEPT = (
        ("accel_offset_mps2", "accel_offset_var", _O, 1.0),
        ("pitch_deg_per_mps2", "pitch_var", _K, 1.0 / (_G * _DEG)),
        ("accel_delay_s", "accel_delay_var", _TAU, 1.0),
        ("tyre_slip_per_mps2", "tyre_slip_var", _EPS, 1.0),
        ("bias_mps2", "bias_var", _B, 1.0),
        ("bias_speed_per_s", "bias_speed_var", _B1, 1.0),
        ("accessory_power_w", "accessory_power_var", _P, 1.0),
    )
    _LOAD = frozenset({_B, _B1, _P})  # what a long absence re-opens, with the mass

    def _mass_var_kg2(self) -> float:
        th = self._kf.x[_TH]
        d = self._m0 / (th * th)
        return d * d * self._kf.p[_TH][_TH]

    def learned(self) -> dict[str, float]:
        """The learned values and variances (plain numbers, for gradientd.service.state)."""
        kf = self._kf
        out: dict[str, float] = {}
        for name, var_name, i, scale in self._KEPT:
            out[name] = kf.x[i] * scale
            out[var_name] = kf.p[i][i] * scale * scale
        out["mass_ratio"] = 1.0 / kf.x[_TH]
        out["mass_var_kg2"] = self._mass_var_kg2()
        # the sensorless fallback's own (fallback_mass_ratio, fallback_mass_var_kg2,
        # fallback_bias_mps2); the standing time is this method's, it sees every row
        for key, value in self._robust.learned().items():
            if key != "standing_s":
                out["fallback_" + key] = value
        out["standing_s"] = self._stops.standing_s()
        return out

    def learned_covariance(self, keys: tuple[str, ...]) -> list[list[float]] | None:
        """The filter's joint covariance of kept values by name (as `learned` scales them),
        or None if one is not a kept value: what the data ties together (the offset and
        the bias are seen mostly as their difference)."""
        kept = {name: (i, scale) for name, _, i, scale in self._KEPT}
        if any(k not in kept for k in keys):
            return None
        p = self._kf.p
        return [[p[kept[a][0]][kept[b][0]] * kept[a][1] * kept[b][1] for b in keys] for a in keys]

    def restore(self, values: Mapping[str, float], *, reset_load: bool = False) -> None:
        """Start from saved values (gradientd.service.state checked them). reset_load: the car may
        have been loaded or moved elsewhere meanwhile: mass and bias from their priors."""
        kf = self._kf
        for name, var_name, i, scale in self._KEPT:
            if name in values and var_name in values and not (reset_load and i in self._LOAD):
                kf.set_state(i, values[name] / scale, values[var_name] / (scale * scale))
        self._kin.set_delay(kf.x[_TAU])
        # the fallback's own (its rows are only those without the accelerometer: the
        # standing time is this method's, not passed on)
        fallback = {k[9:]: x for k, x in values.items() if k.startswith("fallback_")}
        self._robust.restore(fallback, reset_load=reset_load)
        if not reset_load and "mass_ratio" in values and "mass_var_kg2" in values:
            th = 1.0 / values["mass_ratio"]
            d = self._m0 / (th * th)
            kf.set_state(_TH, th, values["mass_var_kg2"] / (d * d))
            self._stops.restore(values.get("standing_s", 0.0))

    @property
    def robust(self) -> RobustMethod:
        """The sensorless fallback (it learns on every row, accelerometer or not)."""
        return self._robust

    @property
    def kalman(self) -> Kalman:
        return self._kf
