"""Run the daemon: read the CAN bus, estimate the road gradient, publish it as a CAN frame.

The service as systemd starts it (systemd/gradientd.service): python-can on SocketCAN by
default, kernel filters for the mapped messages, the gradient frame after every estimate
and at least every output period (valid or with the reason it is not), Prometheus
metrics on 127.0.0.1:29108, sd_notify READY/STATUS/WATCHDOG when $NOTIFY_SOCKET is set.

READY=1 goes to systemd once the config is loaded and the bus is open (STATUS= says
"waiting for traffic" until the first frame is decoded); while the bus cannot be opened
the log says why and what fixes it. --listen-only estimates and serves metrics but never
transmits (bring-up on a new car).

Signals: SIGTERM or SIGINT end it within a second, under any traffic (exit 0), and no
frame is sent once the signal is handled; SIGHUP reloads the config file: a config that
does not validate, or a reload still loading after daemon.reload_timeout_s, is refused
with a log line while the running one goes on. Exit status: 0 stopped by a signal, 78
config error (one line naming the file, line and key; also an unknown --interface), 71
the metrics port cannot be bound, 70 an internal error.
"""

from __future__ import annotations

import argparse
import asyncio
import ipaddress
import logging
import os
import sys
from typing import ClassVar

from gradientd.commands.exits import EX_OSERR, EX_SOFTWARE
from gradientd.config import daemon_config_path, load_config
from gradientd.settings import LOG_LEVELS
from gradientd.validate import ConfigError

log = logging.getLogger("gradientd")


def _port(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a port number, got {text!r}") from None
    if not 0 <= value <= 65535:
        raise argparse.ArgumentTypeError(f"expected a port 0-65535, got {value}")
    return value


def _address(text: str) -> str:
    try:
        ipaddress.ip_address(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an IP address, got {text!r}") from None
    return text


def _period(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected seconds, got {text!r}") from None
    if not 0.001 <= value <= 10.0:
        raise argparse.ArgumentTypeError(f"expected 0.001-10 s, got {value:g}")
    return value


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--config",
        default=None,
        metavar="FILE",
        help="YAML config (vehicle, estimator, can, signals, daemon, metrics); default: "
        "$GRADIENTD_CONFIG, else /etc/gradientd/gradientd.yaml; without one it does not "
        "start (exit 78). Check one first with `gradientd check-config FILE`",
    )
    parser.add_argument("--channel", help="CAN channel, e.g. can0 or vcan0 (overrides can.channel)")
    parser.add_argument(
        "--interface",
        help="python-can interface, e.g. socketcan or virtual (overrides can.interface)",
    )
    parser.add_argument(
        "--output-period-s",
        type=_period,
        metavar="S",
        help="output cycle: a frame follows each estimate at once, and with no new "
        "estimate the current status goes out every S seconds (overrides can.output_period_s)",
    )
    parser.add_argument(
        "--metrics-address",
        type=_address,
        metavar="IP",
        help="address of the /metrics endpoint (overrides metrics.address; default 127.0.0.1)",
    )
    parser.add_argument(
        "--metrics-port",
        type=_port,
        metavar="N",
        help="port of the /metrics endpoint, 0 = any free port (overrides metrics.port)",
    )
    parser.add_argument("--no-metrics", action="store_true", help="do not serve /metrics at all")
    parser.add_argument(
        "--listen-only",
        action="store_true",
        help="estimate and serve metrics, never transmit a frame (bring-up on a new car; "
        "overrides daemon.listen_only)",
    )
    parser.add_argument(
        "--log-level", choices=LOG_LEVELS, help="log verbosity (overrides daemon.log_level)"
    )


class _JournalFormatter(logging.Formatter):
    """`<N>message` lines: journald reads the priority from the prefix (sd-daemon(3))."""

    PRIORITY: ClassVar[dict[str, int]] = {
        "DEBUG": 7,
        "INFO": 6,
        "WARNING": 4,
        "ERROR": 3,
        "CRITICAL": 2,
    }

    def format(self, record: logging.LogRecord) -> str:
        return f"<{self.PRIORITY.get(record.levelname, 6)}>{super().format(record)}"


def _under_journal() -> bool:
    """True when stderr is connected to the journal ($JOURNAL_STREAM = device:inode)."""
    stream = os.environ.get("JOURNAL_STREAM", "")
    try:
        dev, ino = (int(x) for x in stream.split(":"))
        st = os.fstat(sys.stderr.fileno())
    except (ValueError, OSError):
        return False
    return (st.st_dev, st.st_ino) == (dev, ino)


def setup_logging(level: str) -> None:
    """One handler on the root logger, so that every logger (gradientd's, python-can's
    `can`, `asyncio`, `py.warnings`, ...) goes through it: under systemd each line carries
    its journald priority prefix. gradientd logs at `level`; other libraries at WARNING
    and above (their INFO chatter is not the daemon's), or everything at debug."""
    handler = logging.StreamHandler(sys.stderr)
    if _under_journal():
        handler.setFormatter(_JournalFormatter("%(message)s"))
    else:
        handler.setFormatter(
            logging.Formatter("%(asctime)s %(levelname)s %(message)s", "%Y-%m-%dT%H:%M:%S")
        )
    root = logging.getLogger()
    for old in root.handlers[:]:
        root.removeHandler(old)
    root.addHandler(handler)
    root.setLevel(logging.DEBUG if level.lower() == "debug" else logging.WARNING)
    logging.captureWarnings(True)  # warnings.warn() -> `py.warnings` logger -> the journal
    own = logging.getLogger("gradientd")
    own.handlers[:] = []
    own.propagate = True
    own.setLevel(level.upper())


def run(args: argparse.Namespace) -> int:
    from gradientd.service.daemon import Daemon
    from gradientd.service.lifecycle import MetricsBindError
    from gradientd.service.pipeline import Overrides
    from gradientd.settings import check_interface_option

    if args.interface is not None:
        check_interface_option(args.interface)  # an unknown type: exit 78, never a retry loop

    from gradientd.commands._checks import config_path

    # never a bundled example by default
    path = daemon_config_path(config_path(args.config) if args.config else None)
    config = load_config(path)  # ConfigError -> one line, exit 78 (gradientd.commands.cli)
    setup_logging(args.log_level or config.daemon.log_level)
    overrides = Overrides(
        interface=args.interface,
        channel=args.channel,
        metrics_address=args.metrics_address,
        metrics_port=args.metrics_port,
        metrics_enabled=False if args.no_metrics else None,
        output_period_s=args.output_period_s,
        listen_only=True if getattr(args, "listen_only", False) else None,
    )
    daemon = Daemon(config, overrides=overrides)  # a config it cannot build: ConfigError
    log.info("gradientd starting with %s", path)
    try:
        code = asyncio.run(daemon.run())
        if daemon.reloading_in_background:
            # SIGTERM mid-reload: everything is stopped and saved; the thread still loading
            # the new config (a DBC's parse: seconds) must not hold the exit (issue #28:
            # 8.8 s): end now, the logs flushed
            log.info("exiting while a reload was still loading: it is dropped")
            logging.shutdown()
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(code)
        return code
    except ConfigError:  # e.g. an interface python-can cannot load: exit 78 (commands.cli)
        raise
    except MetricsBindError as exc:
        log.error("cannot serve metrics on %s", exc.strerror)
        return EX_OSERR
    except Exception as exc:
        if getattr(args, "debug", False):
            raise
        log.error("internal error: %s: %s", type(exc).__name__, exc)
        return EX_SOFTWARE
