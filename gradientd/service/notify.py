"""sd_notify without a dependency: datagrams to $NOTIFY_SOCKET for systemd Type=notify.

READY=1, STATUS=..., WATCHDOG=1, RELOADING=1, STOPPING=1 (see sd_notify(3)). Sends never
block and never raise: a supervisor that is gone or busy must not stall the daemon.
"""

from __future__ import annotations

import logging
import os
import socket
import time
from collections.abc import Mapping

log = logging.getLogger(__name__)


class Notifier:
    """Talks to systemd's notify socket; every method is a no-op outside systemd."""

    def __init__(self, environ: Mapping[str, str] | None = None) -> None:
        env = os.environ if environ is None else environ
        self.address = _socket_address(env.get("NOTIFY_SOCKET", ""))
        self.watchdog_usec = _watchdog_usec(env)
        self._sock: socket.socket | None = None
        self.sent = 0
        self.failed = 0
        if self.address is not None:
            try:
                self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
                self._sock.setblocking(False)
            except OSError as exc:  # e.g. AF_UNIX filtered out by a sandbox
                log.warning("cannot create the notify socket: %s", exc.strerror)
                self._sock = None

    @property
    def enabled(self) -> bool:
        return self._sock is not None

    @property
    def watchdog_period_s(self) -> float | None:
        """How often to ping: half of WatchdogSec, as systemd recommends; None = no watchdog."""
        return None if self.watchdog_usec is None else self.watchdog_usec / 2e6

    def notify(self, *assignments: str) -> bool:
        """Send one datagram of VAR=value lines; False if it could not be sent."""
        if self._sock is None or self.address is None:
            return False
        payload = "\n".join(assignments).encode("utf-8", "replace")
        try:
            self._sock.sendto(payload, self.address)
        except OSError as exc:
            self.failed += 1
            if self.failed == 1 or self.failed % 1000 == 0:
                log.warning("sd_notify failed (%d so far): %s", self.failed, exc.strerror)
            return False
        self.sent += 1
        return True

    def ready(self, status: str | None = None) -> bool:
        return self.notify("READY=1", *_status(status))

    def status(self, text: str) -> bool:
        return self.notify(*_status(text))

    def watchdog(self) -> bool:
        return self.notify("WATCHDOG=1")

    def reloading(self, status: str | None = None) -> bool:
        # MONOTONIC_USEC lets systemd >= 253 (Type=notify-reload) match this reload.
        usec = time.clock_gettime_ns(time.CLOCK_MONOTONIC) // 1000
        return self.notify("RELOADING=1", f"MONOTONIC_USEC={usec}", *_status(status))

    def stopping(self, status: str | None = None) -> bool:
        return self.notify("STOPPING=1", *_status(status))

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None


def _status(text: str | None) -> tuple[str, ...]:
    if not text:
        return ()
    return ("STATUS=" + text.replace("\n", " "),)


def _socket_address(value: str) -> str | bytes | None:
    """'/run/systemd/notify' as is; '@name' is Linux's abstract namespace ('\\0name')."""
    if not value:
        return None
    if value.startswith("@"):
        return b"\0" + value[1:].encode()
    if value.startswith("/"):
        return value
    log.warning("ignoring NOTIFY_SOCKET=%r: not a path or an abstract socket name", value)
    return None


def _watchdog_usec(env: Mapping[str, str]) -> int | None:
    """$WATCHDOG_USEC if set, positive and meant for this process ($WATCHDOG_PID)."""
    pid = env.get("WATCHDOG_PID")
    if pid:
        try:
            if int(pid) != os.getpid():
                return None
        except ValueError:
            return None
    try:
        usec = int(env.get("WATCHDOG_USEC", ""))
    except ValueError:
        return None
    return usec if usec > 0 else None
