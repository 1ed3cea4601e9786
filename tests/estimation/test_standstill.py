"""The stop clock shared by the robust and fusion methods (gradientd.estimation.standstill)."""

from __future__ import annotations

import pytest

from gradientd.estimation.standstill import StopClock


def _stand(clock: StopClock, t0: float, t1: float, dt: float = 0.02) -> list[tuple[float, float]]:
    """Rows at rest from t0 to t1: (t, share newly due) where it is not 0."""
    due = []
    n = round((t1 - t0) / dt)
    for k in range(n + 1):
        t = t0 + k * dt
        d = clock.advance(t, 0.0)
        if d:
            due.append((t, d))
    return due


def test_all_at_once_at_stop_s_once_per_stop() -> None:
    clock = StopClock(stop_s=3.0, speed_mps=0.3)
    due = _stand(clock, 0.0, 20.0)
    assert len(due) == 1 and due[0][1] == 1.0 and due[0][0] == pytest.approx(3.0, abs=0.02)
    assert clock.standing_s() == pytest.approx(20.0)
    assert clock.advance(20.1, 5.0) == 0.0 and clock.standing_s() == 0.0
    assert len(_stand(clock, 30.0, 32.9)) == 0  # shorter than stop_s: nothing
    assert len(_stand(clock, 40.0, 45.0)) == 1  # the next stop re-opens again


def test_spread_over_full_s_sums_to_one() -> None:
    clock = StopClock(stop_s=3.0, speed_mps=0.3, full_s=60.0)
    due = _stand(clock, 0.0, 18.0)
    assert sum(d for _, d in due) == pytest.approx(15.0 / 60.0, abs=1e-3)
    assert due[0][0] >= 3.0
    due += _stand(clock, 18.02, 100.0)
    assert sum(d for _, d in due) == pytest.approx(1.0)
    assert max(t for t, _ in due) == pytest.approx(63.0, abs=0.02)


def test_a_restored_stop_continues_from_its_standing_time() -> None:
    clock = StopClock(stop_s=3.0, speed_mps=0.3, full_s=60.0)
    clock.restore(33.0)  # half of it was given before the restart
    due = _stand(clock, 100.0, 200.0)
    assert sum(d for _, d in due) == pytest.approx(0.5, abs=1e-3)
    assert clock.standing_s() == pytest.approx(133.0)
    moving = StopClock(stop_s=3.0, speed_mps=0.3)
    moving.restore(10.0)
    assert moving.advance(1.0, 8.0) == 0.0 and moving.standing_s() == 0.0
