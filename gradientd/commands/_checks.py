"""Checks the commands make before any work starts, each failing with one line that says
what to do (gradientd.commands.exits: UsageError -> exit 64, Unavailable -> exit 69)."""

from __future__ import annotations

import difflib
import importlib.util

from gradientd.commands.exits import Unavailable, UsageError


def require_matplotlib(flag: str = "--plot") -> None:
    """Fail at once, not after the work, when plots are asked for without matplotlib."""
    if importlib.util.find_spec("matplotlib") is None:
        raise Unavailable(
            f"{flag} needs matplotlib, which is not installed: "
            "pip install 'gradientd[plot]' (or pip install matplotlib)"
        )


def scenario_names(requested: list[str]) -> list[str]:
    """Scenario names and kinds ('evaluation', ...) expanded to names, in order; an unknown
    one is a UsageError naming the close matches."""
    from gradientd.sim import SCENARIOS

    kinds = {s.kind for s in SCENARIOS.values()}
    out: list[str] = []
    for name in requested:
        if name in kinds:
            out += [n for n, s in SCENARIOS.items() if s.kind == name]
        elif name in SCENARIOS:
            out.append(name)
        else:
            close = difflib.get_close_matches(name, [*SCENARIOS, *kinds], n=3)
            hint = f" (did you mean {', '.join(close)}?)" if close else ""
            raise UsageError(f"unknown scenario {name!r}{hint}; see `gradientd simulate --list`")
    return out


def format_scenarios() -> str:
    """One line per scenario: name, kind, length, description (for --list)."""
    from gradientd.sim import SCENARIOS

    return "\n".join(
        f"{name:22s} {sc.kind:12s} {sc.duration_s:6.0f} s  {sc.description}"
        for name, sc in SCENARIOS.items()
    )
