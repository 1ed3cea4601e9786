"""The fusion method's own checks on the accelerometer: frozen, and disagreeing with the
force balance (gradientd.estimation.fusion calls them once per row).

- frozen: a live accelerometer changes from sample to sample (road and engine vibration,
  quantisation noise); the same value for `frozen_s` while the car moves is a substitute
  value or a hung sensor, not a reading;
- disagreement: the kinematic and the force-balance gradient further apart than their
  one-sigmas allow (5 sigma, at least `max_disagreement_mps2`) for `disagreement_min_s`:
  the accelerometer reads nonsense its sender does not flag; it is then not used for
  `disagreement_hold_s`.
"""

from __future__ import annotations

import math

__all__ = ["DisagreementCheck", "FrozenCheck"]


class FrozenCheck:
    """The same accelerometer value for frozen_s while moving: not a live reading."""

    __slots__ = ("_prev", "_t_changed", "frozen_s", "min_speed_mps")

    def __init__(self, frozen_s: float, min_speed_mps: float) -> None:
        self.frozen_s = frozen_s
        self.min_speed_mps = min_speed_mps
        self.reset()

    def reset(self) -> None:
        self._prev = math.nan
        self._t_changed = -math.inf

    def fresh(self, t: float, f_x: float, fresh: bool, v: float) -> bool:
        """`fresh` (valid and not stale), less a reading frozen while the car moves."""
        if not fresh or f_x != self._prev or v < self.min_speed_mps:
            self._prev = f_x if fresh else math.nan
            self._t_changed = t
        elif t - self._t_changed >= self.frozen_s:
            return False
        return fresh


class DisagreementCheck:
    """The kinematic gradient s_k against the force balance's s_f (m/s^2), by their spread."""

    __slots__ = ("_t_apart", "count", "hold_s", "max_mps2", "min_s", "t_disagree")

    def __init__(self, max_mps2: float, min_s: float, hold_s: float) -> None:
        self.max_mps2 = max_mps2
        self.min_s = min_s
        self.hold_s = hold_s
        self.reset()

    def reset(self) -> None:
        self.count = 0  # disagreements seen (each one counted once)
        self.t_disagree = -math.inf  # the latest row the two disagreed on
        self._t_apart = math.inf  # since when they are apart (inf: they agree)

    def step(self, t: float, s_k: float, s_f: float, spread: float) -> None:
        """One row where both sides are valid; spread: the variance of s_k - s_f."""
        thr = max(self.max_mps2, 5.0 * math.sqrt(spread))
        if abs(s_k - s_f) > thr:
            if self._t_apart == math.inf:
                self._t_apart = t
            elif t - self._t_apart >= self.min_s:
                if self.t_disagree < self._t_apart:
                    self.count += 1
                self.t_disagree = t
        else:
            self._t_apart = math.inf

    def holding(self, t: float) -> bool:
        """The accelerometer is not used at t (within hold_s of the latest disagreement)."""
        return t - self.t_disagree < self.hold_s
