"""A restored learned state is a prior, not a truth (issue #25 item 2).

gradientd.service.state restores what the robust and fusion methods learned in an earlier
drive. A state that is wrong (tampered with, another car's under the same config, a car
loaded or repaired since) would otherwise be believed for the whole drive: a restored
accelerometer offset 0.3 m/s^2 off is 1.7 deg on every VALID row.

So the restored method is not run alone. `PriorCheck` steps it beside a fresh one, started
from the config's priors, on the very same front-end rows, and compares what each has
learned every `CHECK_EVERY_S`: for each kept quantity x with variance P

    z = |x_restored - x_fresh| / sqrt(P_restored + P_fresh)

(x_restored and P_restored as restored, P_restored floored, below; P_fresh is the
config's prior at the start and shrinks as the drive teaches it). z above `z_max` for any
quantity means the drive disagrees with the state: the restored method is dropped and the
fresh one, which has seen every row of the drive, carries on (one `on_drop` call saying
which quantity and by how much). After `check_s` of driving (speed at or above the front
end's speed gate) without a disagreement the state is confirmed and the fresh method let
go: the check costs a second method only for the first minutes.

The floors: a restored variance never below `FLOOR` squared (a learned value is never
certain to better than what one drive teaches: the accelerometer's turn-on bias differs
by ~0.005 m/s^2 from drive to drive, a mass by the passengers).

Pure: no clock, no I/O; the caller logs and counts in `on_drop`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from gradientd.estimation import make_estimator

__all__ = [
    "CHECK_EVERY_S",
    "FLOOR",
    "PriorCheck",
    "PriorCheckSettings",
    "floored",
    "restore_checked",
]

CHECK_EVERY_S = 0.5

# kept quantity -> (its variance's key, the variance's unit per the value's unit squared
# is 1 except for the masses, kept in kg^2 against a ratio), and the one-sigma floor in the
# value's unit
FLOOR: dict[str, tuple[str, float]] = {
    "accel_offset_mps2": ("accel_offset_var", 0.005),
    "pitch_deg_per_mps2": ("pitch_var", 0.01),
    # the delay and the tyres' slip are told from a drive only roughly (measured: learned
    # 0.001 and 0.0055 on two drives of one car; a delay of -0.027 and 0.052 s), so their
    # floors are wide
    "accel_delay_s": ("accel_delay_var", 0.03),
    "tyre_slip_per_mps2": ("tyre_slip_var", 0.002),
    "bias_mps2": ("bias_var", 0.02),
    "mass_ratio": ("mass_var_kg2", 0.02),
    "fallback_mass_ratio": ("fallback_mass_var_kg2", 0.02),
}
# tested together as well (PriorCheck._joint_disagreement)
JOINT = ("accel_offset_mps2", "bias_mps2")
_MASS_VARIANCES = frozenset({"mass_var_kg2", "fallback_mass_var_kg2"})


@dataclass(frozen=True)
class PriorCheckSettings:
    """How a restored state is checked (the ``state:`` section's check_s and check_sigmas)."""

    check_s: float = 300.0
    z_max: float = 3.0


def _sigma2(values: Mapping[str, float], var_key: str, mass_kg: float) -> float | None:
    """The variance in the value's unit (the masses' from kg^2 to the ratio's), or None."""
    var = values.get(var_key)
    if var is None or not math.isfinite(var):
        return None
    return var / (mass_kg * mass_kg) if var_key in _MASS_VARIANCES else var


def floored(values: Mapping[str, float], mass_kg: float) -> dict[str, float]:
    """The values with every variance at least its floor squared."""
    out = dict(values)
    for key, (var_key, floor) in FLOOR.items():
        if key in out and var_key in out:
            f2 = floor * floor * (mass_kg * mass_kg if var_key in _MASS_VARIANCES else 1.0)
            out[var_key] = max(out[var_key], f2)
    return out


class _ShadowFront:
    """The Estimator as the fresh method sees it while it is checked: everything but the
    envelope hold-off it would set."""

    __slots__ = ("_front",)

    def __init__(self, front: Any) -> None:
        self._front = front

    def mark_envelope(self, t_s: float) -> None:
        pass

    def __getattr__(self, name: str) -> Any:
        return getattr(self._front, name)


class PriorCheck:
    """A Method: the restored method, checked against a fresh one for the first minutes.

    It stands in for the restored method in the Estimator (`Estimator.set_method`) and hands
    the Estimator the method that won once the check is over. Attributes it does not have
    itself (learned, restore, kalman, ...) are the current method's."""

    def __init__(
        self,
        restored: Any,
        fresh: Any,
        restored_values: Mapping[str, float],
        mass_kg: float,
        speed_gate_mps: float,
        settings: PriorCheckSettings,
        on_drop: Callable[[str], None] | None = None,
    ) -> None:
        self._restored = restored
        self._fresh = fresh
        self._mass_kg = mass_kg
        self._gate = speed_gate_mps
        self._settings = settings
        self._on_drop = on_drop
        # what is compared: the restored values as they were restored (value, variance in
        # its unit), not as the restored method moves them since (it learns from the same
        # rows, and would follow the drive as slowly as its small variance lets it)
        self._prior: tuple[tuple[str, str, float, float], ...] = tuple(
            (k, v, restored_values[k], p)
            for k, (v, _) in FLOOR.items()
            if k in restored_values and (p := _sigma2(restored_values, v, mass_kg)) is not None
        )
        # the config's priors, as the fresh method starts from them: a restored value can
        # only have moved from its prior by what its variance says was learned
        self._moved = self._moved_without_learning(fresh.learned())
        self._front: Any = None
        self._t_prev = -math.inf
        self._t_next = -math.inf
        self.driving_s = 0.0
        self.verdict = "checking"  # then "confirmed" or "dropped"
        self.reason = ""

    @property
    def active(self) -> Any:
        """The method whose estimates are given out now."""
        return self._restored

    def bind(self, front: Any) -> None:
        self._front = front
        self._restored.bind(front)
        # the fresh method reads the same held inputs (the accelerometer) but its envelope
        # hold-offs change nothing of what is given out until it wins
        self._fresh.bind(_ShadowFront(front))

    def reset(self) -> None:
        """Forget everything: the check is over, the restored method (reset) carries on."""
        self._restored.reset()
        self._end("confirmed", self._restored)

    def step(self, row: Any) -> Any:
        est = self._restored.step(row)
        fresh_est = self._fresh.step(row)
        t = row.t_s
        if self._t_prev > -math.inf and row.speed_mps >= self._gate:
            self.driving_s += min(max(t - self._t_prev, 0.0), 1.0)
        self._t_prev = t
        if t >= self._t_next:
            self._t_next = t + CHECK_EVERY_S
            why = self._disagreement()
            if why:
                self.reason = why
                self._end("dropped", self._fresh)
                if self._on_drop is not None:
                    self._on_drop(why)
                return fresh_est  # this row's, from the method that carries on
            if self.driving_s >= self._settings.check_s:
                self._end("confirmed", self._restored)
        return est

    def _moved_without_learning(self, prior: Mapping[str, float]) -> str:
        """'' or the restored value that has moved from the config's prior further than
        its variance allows: learning from P0 to P moves a value by about sqrt(P0 - P) (the
        spread of a Kalman update's mean), so a state that claims to know little (P near
        P0) cannot be far from the prior (a value written into the file, not learned)."""
        m = self._mass_kg
        for key, var_key, x_r, p_r in self._prior:
            if key not in prior:
                continue
            p0 = _sigma2(prior, var_key, m)
            if p0 is None or p_r > p0:
                # a variance above the prior's: a quantity that drifts (the bias, re-opened
                # over time), whose value may wander; not stronger than the prior either
                continue
            floor = FLOOR[key][1]
            s = math.sqrt(max(p0 - p_r, floor * floor))
            if abs(x_r - prior[key]) > self._settings.z_max * s:
                return (
                    f"{key} restored {x_r:.4g} +/- {math.sqrt(p_r):.2g}: further from the "
                    f"config's {prior[key]:.4g} +/- {math.sqrt(p0):.2g} than learning moves it"
                )
        return ""

    def _disagreement(self) -> str:
        """'' or which learned quantity the drive contradicts, and by how much."""
        if self._moved:
            return self._moved
        f = self._fresh.learned()
        m = self._mass_kg
        for key, var_key, x_r, p_r in self._prior:
            if key not in f:
                continue
            p_f = _sigma2(f, var_key, m)
            if p_f is None:
                continue
            d = x_r - f[key]
            s = math.sqrt(p_r + p_f)
            if abs(d) > self._settings.z_max * s:
                return (
                    f"{key} restored {x_r:.4g}, the drive says {f[key]:.4g} "
                    f"(+/- {math.sqrt(p_f):.2g}; {abs(d) / s:.1f} sigma) after "
                    f"{self.driving_s:.0f} s of driving"
                )
        return self._joint_disagreement(f)

    def _joint_disagreement(self, f: Mapping[str, float]) -> str:
        """The values the drive sees together (JOINT), tested together: the fusion method
        sees the accelerometer's offset and the resistance bias mostly as their difference,
        so a restored offset 3 of its sigmas off, with the bias that does not go with it,
        passes each test alone and is plain against the two together."""
        cov = getattr(self._fresh, "learned_covariance", None)
        prior = {k: (x, p) for k, _, x, p in self._prior}
        if cov is None or any(k not in prior or k not in f for k in JOINT):
            return ""
        pf = cov(JOINT)
        if pf is None:
            return ""
        (a, b), (c, d) = pf
        a += prior[JOINT[0]][1]
        d += prior[JOINT[1]][1]
        det = a * d - b * c
        if det <= 0.0:
            return ""
        e0 = prior[JOINT[0]][0] - f[JOINT[0]]
        e1 = prior[JOINT[1]][0] - f[JOINT[1]]
        chi2 = (d * e0 * e0 - (b + c) * e0 * e1 + a * e1 * e1) / det
        # the same tail probability as z_max on one value: P(chi2_2 > q) = exp(-q / 2)
        q = -2.0 * math.log(math.erfc(self._settings.z_max / math.sqrt(2.0)))
        if chi2 > q:
            return (
                f"{JOINT[0]} and {JOINT[1]} restored {prior[JOINT[0]][0]:.4g} and "
                f"{prior[JOINT[1]][0]:.4g}, the drive says {f[JOINT[0]]:.4g} and "
                f"{f[JOINT[1]]:.4g} (chi-square {chi2:.1f} > {q:.1f}) after "
                f"{self.driving_s:.0f} s of driving"
            )
        return ""

    def _end(self, verdict: str, winner: Any) -> None:
        self.verdict = verdict
        if self._front is not None:
            self._front.set_method(winner)

    def __getattr__(self, name: str) -> Any:
        # only for what PriorCheck itself lacks (learned, restore, kalman, robust, ...)
        if name.startswith("__") or name in ("_restored", "_fresh"):
            raise AttributeError(name)
        return getattr(self._restored, name)


def restore_checked(
    estimator: Any,
    values: Mapping[str, float],
    *,
    reset_load: bool,
    settings: PriorCheckSettings,
    on_drop: Callable[[str], None] | None = None,
) -> PriorCheck | None:
    """Restore saved values into the estimator's method, floored, and check them against a
    fresh method for the first `settings.check_s` of driving (None: not checked, check_s 0)."""
    mass_kg = estimator.vehicle.mass_kg
    values = floored(values, mass_kg)
    restored = estimator.method
    restored.restore(values, reset_load=reset_load)
    if settings.check_s <= 0.0:
        return None
    # the same method from the config's priors (its own Estimator is never used)
    fresh = make_estimator(estimator.vehicle, estimator.settings).method
    check = PriorCheck(
        restored, fresh, restored.learned(), mass_kg, estimator.settings.speed_gate_mps,
        settings, on_drop,
    )  # fmt: skip
    estimator.set_method(check)
    return check
