"""Load and validate a gradientd config once, at start-up, into frozen dataclasses.

A config file has these sections; each is parsed by the module that owns it:
``vehicle`` and ``estimator`` (gradientd.model.params), ``can`` and ``signals``
(gradientd.can.can_section), ``daemon``, ``metrics`` and ``state`` (gradientd.settings; the
state section says where gradientd.service.state keeps the learned mass and offsets).
Any error is a `ConfigError` naming the file, line and key.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from gradientd import bundled
from gradientd.can.can_section import parse_can
from gradientd.can.mapping import CanSettings, SignalMap
from gradientd.model.params import (
    EstimatorSettings,
    VehicleParams,
    missing_vehicle_keys,
    parse_estimator,
    parse_vehicle,
)
from gradientd.settings import (
    DaemonSettings,
    MetricsSettings,
    StateSettings,
    check_interface,
    parse_daemon,
    parse_metrics,
    parse_state,
)
from gradientd.validate import ConfigError, Section, load_yaml, parse_yaml

__all__ = [
    "SYSTEM_CONFIG_PATH",
    "Config",
    "ConfigError",
    "MappingCheck",
    "check_mapping",
    "daemon_config_path",
    "default_config_path",
    "demo_config_path",
    "load_config",
    "parse_config",
]


@dataclass(frozen=True)
class Config:
    """A whole, validated gradientd configuration."""

    path: Path
    vehicle: VehicleParams
    estimator: EstimatorSettings
    can: CanSettings
    signals: SignalMap
    daemon: DaemonSettings
    metrics: MetricsSettings
    state: StateSettings = field(default_factory=StateSettings)


# Where `gradientd run` and `gradientd check-config` look when not told (the Debian
# package installs a listen-only example there as a conffile).
SYSTEM_CONFIG_PATH = Path("/etc/gradientd/gradientd.yaml")
CONFIG_ENV = "GRADIENTD_CONFIG"


def daemon_config_path(explicit: str | Path | None = None) -> Path:
    """The config the daemon runs on: `explicit` (--config), else $GRADIENTD_CONFIG, else
    /etc/gradientd/gradientd.yaml. `gradientd:NAME.yaml` names a bundled config.

    There is deliberately no fallback to a bundled example: a daemon started without a
    config of its own must not transmit a made-up car's frames on a real bus. A missing
    file is a ConfigError that says what to do (exit 78).
    """
    import os

    if explicit is not None:
        return bundled.resolve(explicit)
    env = os.environ.get(CONFIG_ENV, "").strip()
    if env:
        return bundled.resolve(env)
    path = SYSTEM_CONFIG_PATH
    if not path.exists():
        # names only what every install has: the bundled examples, by gradientd:NAME
        raise ConfigError(
            f"no config: {path} does not exist: write your car's config there (start from "
            f"a bundled example, `gradientd check-config gradientd:jaguar-xkr.yaml` shows "
            f"one and where it is; check yours with `gradientd check-config {path}`), or "
            f"give --config FILE (or set {CONFIG_ENV})"
        )
    return path


def default_config_path() -> Path:
    """The bundled example config (configs/jaguar-xkr.yaml: the paper's Jaguar XKR on
    dbc/gradientd.dbc), the default of the offline commands (replay, calibrate)."""
    return bundled.config_path("jaguar-xkr.yaml")


def demo_config_path() -> Path:
    """The bundled config calibrated on the simulated XKR's calibration drives (the demo's
    and evaluate's car): configs/sim-xkr-calibrated.yaml, written by scripts/sim-calibrate.sh."""
    return bundled.config_path("sim-xkr-calibrated.yaml")


def _build(root: Section, path: Path) -> Config:
    vehicle = parse_vehicle(root.section("vehicle"))
    estimator = parse_estimator(root.section("estimator", None), vehicle)
    can, signals = parse_can(root.section("can"), root.section("signals"), path.parent)
    check_interface(root.section("can"))
    daemon = parse_daemon(root.section("daemon", None))
    metrics = parse_metrics(root.section("metrics", None))
    state = parse_state(root.section("state", None), path.parent)
    root.finish()
    # The CAN side knows which inputs exist and how fast they come; the estimator
    # needs both to tell "stale" from "not fitted" (e.g. no turbine speed: lock-up).
    estimator = dataclasses.replace(
        estimator,
        staleness_s=dict(signals.staleness_s),
        mapped_signals=frozenset(signals.mapped),
    )
    return Config(path, vehicle, estimator, can, signals, daemon, metrics, state)


@dataclass(frozen=True)
class MappingCheck:
    """A config's CAN side checked alone (its vehicle not complete yet): what check-config
    prints of a first mapping, and what the vehicle still lacks."""

    path: Path
    can: CanSettings
    signals: SignalMap
    daemon: DaemonSettings
    metrics: MetricsSettings
    vehicle_missing: tuple[str, ...]
    vehicle_error: ConfigError | None
    estimator: EstimatorSettings | None = None


def check_mapping(path: str | Path) -> MappingCheck:
    """The `can:`, `signals:`, `daemon:` and `metrics:` sections of the config at `path`,
    validated as `load_config` does, whatever its `vehicle:` section holds; ConfigError for
    a problem of those sections."""
    path = Path(path)

    def build() -> MappingCheck:
        root = load_yaml(path)
        can, signals = parse_can(root.section("can"), root.section("signals"), path.parent)
        check_interface(root.section("can"))
        daemon = parse_daemon(root.section("daemon", None))
        metrics = parse_metrics(root.section("metrics", None))
        vehicle_section = root.section("vehicle", None)
        missing = tuple(missing_vehicle_keys(vehicle_section))
        error = None
        try:
            parse_vehicle(root.section("vehicle", None))
        except ConfigError as exc:
            error = exc
        return MappingCheck(path, can, signals, daemon, metrics, missing, error)

    try:
        return build()
    except ConfigError:
        raise
    except (Exception, RecursionError) as exc:
        raise ConfigError(f"invalid config: {type(exc).__name__}: {exc}", file=path) from exc


def _guarded(path: Path, build: Callable[[], Config]) -> Config:
    """Every failure of loading a config is a ConfigError: a value no check foresaw must
    still end `gradientd run` with one line and exit 78 (which systemd does not restart),
    never a traceback and exit 1 (which Restart=on-failure restarts in a loop)."""
    try:
        return build()
    except ConfigError:
        raise
    except (Exception, RecursionError) as exc:
        raise ConfigError(f"invalid config: {type(exc).__name__}: {exc}", file=path) from exc


def load_config(path: str | Path) -> Config:
    """Read, validate and return the config at `path`; raises ConfigError (only).

    Bounded: only a regular file is read (a FIFO, device or directory is refused without
    blocking), YAML size, nesting, aliases and numbers are limited (gradientd.validate),
    and so is the DBC (gradientd.can.dbc_bounds)."""
    path = Path(path)
    return _guarded(path, lambda: _build(load_yaml(path), path))


def parse_config(text: str, path: str | Path) -> Config:
    """Validate config text as if read from `path` (relative DBC paths resolve from it)."""
    path = Path(path)
    return _guarded(path, lambda: _build(parse_yaml(text, path), path))
