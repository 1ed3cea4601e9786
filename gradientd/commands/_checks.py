"""Checks the commands make before any work starts, each failing with one line that says
what to do (gradientd.commands.exits: UsageError -> exit 64, Unavailable -> exit 69), and
the one way every command names a config (`gradientd:NAME.yaml` for a bundled one)."""

from __future__ import annotations

import difflib
import importlib.util
from pathlib import Path

from gradientd import bundled
from gradientd.commands.exits import Unavailable, UsageError, missing_extra_line
from gradientd.validate import ConfigError


def require(module: str, what: str) -> None:
    """Fail at once, not after the work, when an optional package is missing (exit 69)."""
    try:
        found = importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):  # a parent package missing, or a broken install
        found = False
    if not found:
        raise Unavailable(missing_extra_line(module, what) or f"{what} needs {module}")


def require_matplotlib(flag: str = "--plot") -> None:
    """Fail at once, not after the work, when plots are asked for without matplotlib."""
    require("matplotlib", flag)


def config_path(value: str | Path | None, default: Path | None = None) -> Path:
    """A command's config argument as a path: `gradientd:NAME.yaml` names a config bundled
    with gradientd (an unknown name is a ConfigError naming the close ones, exit 78), any
    other value is a path as given; None is `default`."""
    if value is None:
        if default is None:
            raise UsageError("no config given")
        return default
    text = str(value)
    if text.startswith(bundled.PREFIX):
        name = text[len(bundled.PREFIX) :]
        path = bundled.config_path(name)
        if not path.is_file():
            known = bundled.bundled_configs()
            close = difflib.get_close_matches(name, known, n=3)
            hint = f"did you mean {', '.join(close)}?" if close else f"bundled: {', '.join(known)}"
            raise ConfigError(f"{text}: gradientd bundles no config {name!r} ({hint})")
        return path
    return Path(text)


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
