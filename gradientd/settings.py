"""The service's settings: the `daemon:`, `metrics:` and `state:` config sections.

Each section may be empty or absent; every key has a default that suits a car.
Values are validated once here so the daemon never meets a bad number at run time.
They live here, below gradientd.config (which reads every section) and not in
gradientd.service (which runs on them), so that config does not import the service.
"""

from __future__ import annotations

import difflib
import ipaddress
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from gradientd.validate import ConfigError, Section

LOG_LEVELS = ("debug", "info", "warning", "error")
QUEUE_OVERFLOW = ("drop_oldest", "drop_newest")
# where the learned state lives when state.file is not given (gradientd.service.state)
STATE_FILE_NAME = "learned-state.json"
STATE_DIRECTORY_ENV = "STATE_DIRECTORY"  # set by systemd for the unit's StateDirectory=


@dataclass(frozen=True)
class DaemonSettings:
    """How `gradientd run` reads the bus, publishes, reconnects and talks to systemd."""

    rx_queue_frames: int = 4096  # bound of the receive queue between socket and estimator
    queue_overflow: str = "drop_oldest"  # which frame a full queue drops (counted either way)
    rx_batch_frames: int = 256  # frames read from the socket per event-loop wake-up, at most
    rcvbuf_bytes: int = 1_048_576  # SO_RCVBUF asked for (the kernel caps it at rmem_max); 0 = keep
    reconnect_interval_s: float = 0.25  # retry period for opening the bus while it is gone
    error_frames: bool = True  # subscribe to CAN error frames (CAN_RAW_ERR_FILTER) and count them
    bus_fault_hold_s: float = 1.0  # output says BUS_FAULT this long after bus-off / controller err
    send_error_log_interval_s: float = 10.0  # at most one log line per interval per error kind
    watchdog: bool = True  # send WATCHDOG=1 when systemd asks for it ($WATCHDOG_USEC)
    # Pings stop once the pipeline made no progress for this long; None = the watchdog
    # interval itself (WatchdogSec), so a hung pipeline is restarted after about 1.5x it.
    stall_timeout_s: float | None = None
    status_interval_s: float = 5.0  # STATUS= line period (systemctl status)
    log_level: str = "info"
    # Estimate and serve metrics, never transmit (bring-up on a new car); --listen-only.
    listen_only: bool = False
    # A SIGHUP reload (reading the config and DBC, building the pipeline) that takes longer
    # is abandoned and refused: a config on a hung file system cannot stall later reloads.
    reload_timeout_s: float = 10.0
    # Log the mapping's findings (gradientd.commissioning, as `check-config --log` makes
    # them) once, after this much driving on a config; 0 = never.
    commissioning_after_s: float = 120.0


@dataclass(frozen=True)
class MetricsSettings:
    """Where the Prometheus /metrics endpoint listens; localhost only unless configured."""

    enabled: bool = True
    address: str = "127.0.0.1"
    # 29108: outside the Prometheus exporter port allocations (docs/metrics.md); 0 = an
    # ephemeral port (tests); the bound port is logged
    port: int = 29108


def parse_daemon(section: Section) -> DaemonSettings:
    """Validate the `daemon:` section (may be empty) into DaemonSettings."""
    d = DaemonSettings()
    stall = section.raw("stall_timeout_s", None)
    out = DaemonSettings(
        rx_queue_frames=section.integer("rx_queue_frames", d.rx_queue_frames, ge=16, le=1_000_000),
        queue_overflow=section.string("queue_overflow", d.queue_overflow, choices=QUEUE_OVERFLOW),
        rx_batch_frames=section.integer("rx_batch_frames", d.rx_batch_frames, ge=1, le=65536),
        rcvbuf_bytes=section.integer("rcvbuf_bytes", d.rcvbuf_bytes, ge=0, le=1 << 30),
        reconnect_interval_s=section.number(
            "reconnect_interval_s", d.reconnect_interval_s, ge=0.01, le=60.0
        ),
        error_frames=section.boolean("error_frames", d.error_frames),
        bus_fault_hold_s=section.number("bus_fault_hold_s", d.bus_fault_hold_s, ge=0.0, le=60.0),
        send_error_log_interval_s=section.number(
            "send_error_log_interval_s", d.send_error_log_interval_s, ge=0.0, le=3600.0
        ),
        watchdog=section.boolean("watchdog", d.watchdog),
        stall_timeout_s=(
            None if stall is None else section.number("stall_timeout_s", gt=0.0, le=3600.0)
        ),
        status_interval_s=section.number(
            "status_interval_s", d.status_interval_s, ge=0.1, le=3600.0
        ),
        log_level=section.string("log_level", d.log_level, choices=LOG_LEVELS),
        listen_only=section.boolean("listen_only", d.listen_only),
        reload_timeout_s=section.number("reload_timeout_s", d.reload_timeout_s, ge=0.5, le=300.0),
        commissioning_after_s=section.number(
            "commissioning_after_s", d.commissioning_after_s, ge=0.0, le=86400.0
        ),
    )
    section.finish()
    return out


def interface_problem(name: str) -> str | None:
    """Why `name` is not a python-can interface type (with close matches), or None.

    An unknown type (a typo such as `socketcann`) can never open: it is a config error
    (exit 78), not something to retry for ever."""
    import can.interfaces

    valid = sorted(can.interfaces.VALID_INTERFACES)
    if name in valid:
        return None
    close = difflib.get_close_matches(name, valid, n=3)
    hint = f"did you mean {', '.join(close)}?" if close else f"known: {', '.join(valid)}"
    return f"unknown python-can interface {name!r} ({hint})"


def check_interface(section: Section, key: str = "interface", default: str = "socketcan") -> None:
    """Refuse `section[key]` unless it names an installed python-can interface type."""
    name = section.raw(key, default)
    problem = interface_problem(name) if isinstance(name, str) else None
    if problem is not None:
        raise section.error(key, problem)


def check_interface_option(name: str, option: str = "--interface") -> None:
    """The same for a command-line value: a ConfigError naming the option (exit 78)."""
    problem = interface_problem(name)
    if problem is not None:
        raise ConfigError(problem, key=option)


def parse_metrics(section: Section) -> MetricsSettings:
    """Validate the `metrics:` section (may be empty) into MetricsSettings."""
    d = MetricsSettings()
    enabled = section.boolean("enabled", d.enabled)
    address = section.string("address", d.address)
    try:
        ipaddress.ip_address(address)
    except ValueError:
        raise section.error(
            "address", f"expected an IP address such as 127.0.0.1 or ::1, got {address!r}"
        ) from None
    port = section.integer("port", d.port, ge=0, le=65535)
    section.finish()
    return MetricsSettings(enabled=enabled, address=address, port=port)


@dataclass(frozen=True)
class StateSettings:
    """The ``state:`` config section (every key optional)."""

    enabled: bool = True
    file: Path | None = None  # None: $STATE_DIRECTORY/learned-state.json, if set
    save_interval_s: float = 60.0
    resume_within_s: float = 30.0  # a longer gap re-opens the load and the bias
    max_age_s: float = 30 * 86400.0  # older than this: ignored
    # a restored state is checked against a fresh start for this long of driving (0: not
    # checked) and dropped where they differ by more than check_sigmas (issue #25 item 2)
    check_s: float = 300.0
    check_sigmas: float = 3.0

    def path(self, environ: Mapping[str, str] | None = None) -> Path | None:
        """Where the state lives, or None (not kept)."""
        if not self.enabled:
            return None
        if self.file is not None:
            return self.file
        env = os.environ if environ is None else environ
        d = env.get(STATE_DIRECTORY_ENV, "").split(":")[0].strip()
        return Path(d) / STATE_FILE_NAME if d else None


def parse_state(section: Section, config_dir: Path) -> StateSettings:
    """Parse ``state:`` (may be empty or absent); a relative file is from the config's dir."""
    d = StateSettings()
    enabled = section.boolean("enabled", d.enabled)
    raw = section.raw("file", None)
    file = None
    if raw is not None:
        text = section.string("file")
        if not text.strip():
            raise section.error("file", "expected a file path")
        file = Path(text) if Path(text).is_absolute() else config_dir / text
    out = StateSettings(
        enabled=enabled,
        file=file,
        save_interval_s=section.number("save_interval_s", d.save_interval_s, ge=1.0, le=86400.0),
        resume_within_s=section.number("resume_within_s", d.resume_within_s, ge=0.0, le=86400.0),
        max_age_s=section.number("max_age_s", d.max_age_s, gt=0.0, le=10 * 365 * 86400.0),
        check_s=section.number("check_s", d.check_s, ge=0.0, le=86400.0),
        check_sigmas=section.number("check_sigmas", d.check_sigmas, ge=2.0, le=100.0),
    )
    section.finish()
    return out
