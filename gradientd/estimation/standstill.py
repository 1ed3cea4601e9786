"""How long the car has stood, and how much of a load change that allows (robust, fusion).

People get in or out only when the car stands: a stop of `stop_s` or longer re-opens the
learned mass. `full_s` spreads the re-opening over the time standing: the share grows
linearly beyond stop_s and is complete after full_s more (0: all of it at stop_s). The
standing time is kept across a restart (gradientd.service.state), so a stop that goes on while
the daemon restarts still counts from its start.
"""

from __future__ import annotations

import math


class StopClock:
    """Standing time (|v| below speed_mps) and the share of a stop's re-opening reached."""

    __slots__ = ("_carry", "_share", "_since", "_t", "full_s", "speed_mps", "stop_s")

    def __init__(self, stop_s: float, speed_mps: float, full_s: float = 0.0) -> None:
        self.stop_s, self.speed_mps, self.full_s = stop_s, speed_mps, full_s
        self.reset()

    def reset(self) -> None:
        self._since = math.inf  # when the current stop began (inf: moving)
        self._share = 0.0  # of the current stop's re-opening, already given
        self._carry = 0.0  # standing time a restored state brings, for the next row
        self._t = -math.inf  # the last row's time

    def share(self, standing_s: float) -> float:
        """The share a stop of standing_s has re-opened: 0 before stop_s, then linear to 1
        over full_s."""
        if standing_s < self.stop_s:
            return 0.0
        share = (standing_s - self.stop_s) / self.full_s if self.full_s > 0.0 else 1.0
        return share if share < 1.0 else 1.0

    def advance(self, t_s: float, speed_mps: float) -> float:
        """One row: the share of the re-opening newly due now (0 almost always)."""
        self._t = t_s
        due = 0.0
        if abs(speed_mps) < self.speed_mps:
            if self._since == math.inf:
                # (a restored state carries how long the car had been standing)
                self._since = t_s - self._carry
            else:
                share = self.share(t_s - self._since)
                if share > self._share:
                    due = share - self._share
                    self._share = share
        else:
            self._since = math.inf
            self._share = 0.0
        self._carry = 0.0
        return due

    def standing_s(self) -> float:
        """How long the car had stood at the last row (0 when moving), for learned()."""
        standing = self._t - self._since
        return standing if standing > 0.0 and math.isfinite(standing) else 0.0

    def restore(self, standing_s: float) -> None:
        """Continue a stop that had lasted standing_s when the state was saved."""
        self._carry = standing_s
        self._share = self.share(standing_s)
