"""The bus (BusConnection): open it with its doorbell, attach it to the loop, lose it,
reopen it.

python-can opens the bus with kernel receive filters for exactly the mapped IDs
(`open_bus`). On SocketCAN the daemon first opens a second socket, the doorbell
(gradientd.can.socket_reader.open_doorbell), that passes only the speed message and error
frames: the loop sleeps on it, and FrameIntake reads the bus socket when it rings. A
socket error that means the link went down or away (errors.LINK_ERRNOS) closes both, and
`_try_open` runs every `daemon.reconnect_interval_s` until the link is back. Why the bus
cannot be opened (no CAN in the kernel, no such interface, down) is logged with the fix
(`socketcan_problem`, `open_hint`) and shown in STATUS=; an interface python-can cannot
load at the first open is a config error (exit 78).
"""

from __future__ import annotations

import contextlib
import errno
import logging
import math
import socket
import time
from pathlib import Path

import can

from gradientd.can.socket_reader import (
    SocketcanReader,
    ThreadReader,
    bus_fileno,
    make_reader,
    open_doorbell,
)
from gradientd.samples import Signal
from gradientd.service.base import DaemonBase
from gradientd.service.errors import error_code, error_text
from gradientd.validate import ConfigError

log = logging.getLogger("gradientd")


def link_state(channel: str) -> bool | None:
    """True if the interface exists, is up and has carrier; None if sysfs cannot tell."""
    base = Path("/sys/class/net")
    if not base.is_dir():
        return None
    dev = base / channel
    try:
        flags = int((dev / "flags").read_text().strip(), 16)
    except FileNotFoundError:
        return False
    except (OSError, ValueError):
        return None
    if not flags & 0x1:  # IFF_UP
        return False
    try:
        return (dev / "carrier").read_text().strip() == "1"
    except OSError:  # EINVAL while down
        return False


def socketcan_problem(channel: str) -> str | None:
    """Why a SocketCAN `channel` cannot be opened now, with the fix; None if it can be tried.

    Checked before python-can tries (it only says "[Errno 97]" or "No such device"):
    the kernel has no CAN (EAFNOSUPPORT), the interface does not exist (ENODEV), or it
    exists but is down."""
    try:
        probe = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
    except AttributeError:
        return "this Python has no AF_CAN support (SocketCAN needs Linux)"
    except OSError as exc:
        return f"cannot create a CAN socket: {error_text(exc)}{open_hint(exc.errno, channel)}"
    probe.close()
    state = link_state(channel)
    if state is False:
        if not (Path("/sys/class/net") / channel).exists():
            return f"no such interface {channel} (ENODEV){open_hint(errno.ENODEV, channel)}"
        return (
            f"interface {channel} is down: bring it up with "
            f"`ip link set {channel} up type can bitrate 500000` (vcan: `ip link set {channel} up`)"
        )
    return None


def open_hint(code: int | None, channel: str) -> str:
    """The fix for an errno of opening a CAN socket, as '; ...' (empty if none is known)."""
    if code in (errno.EAFNOSUPPORT, errno.EPROTONOSUPPORT):
        return (
            "; this kernel has no CAN support: load it with `modprobe can-raw` and the "
            "controller's driver (`modprobe vcan` for a virtual bus)"
        )
    if code == errno.ENODEV:
        return (
            f"; bring it up with `ip link set {channel} up type can bitrate 500000` "
            f"(a USB adapter: plug it in), or for a virtual bus "
            f"`ip link add dev {channel} type vcan && ip link set {channel} up`"
        )
    if code in (errno.ENETDOWN, errno.ENXIO):
        return f"; bring it up with `ip link set {channel} up type can bitrate 500000`"
    if code in (errno.EPERM, errno.EACCES):
        return "; the sandbox forbids AF_CAN: the unit's RestrictAddressFamilies= must list it"
    return ""


def open_bus(interface: str, channel: str, filters: list[dict], error_frames: bool) -> can.BusABC:
    """Open the bus through python-can with kernel filters for exactly the mapped IDs."""
    return can.Bus(
        interface=interface,
        channel=channel,
        can_filters=filters,
        receive_own_messages=False,
        ignore_rx_error_frames=not error_frames,
    )


class BusConnection(DaemonBase):
    """The Daemon's bus: opened, attached to the loop, closed, lost and reopened."""

    def _open(self) -> can.BusABC:
        c = self.config
        if self._bus_factory is not None:
            return self._bus_factory(c)
        return open_bus(
            c.can.interface, c.can.channel, c.signals.receive_filters(), c.daemon.error_frames
        )

    def _try_open(self, first: bool = False) -> None:
        """Open the bus now or schedule another try; counts a reconnect after a loss.

        Why it cannot be opened is logged with the fix (a kernel without CAN, a missing
        or down interface), once and then every `send_error_log_interval_s`. An
        interface type python-can cannot load at the first open is a config error."""
        self._reconnect_handle = None
        if self._stopping:
            return
        c = self.config
        if c.can.interface == "socketcan":
            problem = socketcan_problem(c.can.channel)
            if problem is not None:
                self._cannot_open(problem, first)
                return
        bell = self._open_bell()  # before the bus socket: see open_doorbell
        try:
            bus = self._open()
        except Exception as exc:  # OSError, CanError, CanInterfaceNotImplementedError...
            if bell is not None:
                bell.close()
            if isinstance(exc, can.CanInterfaceNotImplementedError) and not self._ever_opened:
                # python-can knows the name but cannot load it (a vendor library missing):
                # retrying cannot help, and systemd must not restart it in a loop either
                self._fatal = ConfigError(
                    f"cannot use interface {c.can.interface!r}: {error_text(exc)}",
                    file=c.path,
                    key="can.interface",
                )
                self._begin_stop()
                return
            self._cannot_open(
                f"{error_text(exc)}{open_hint(error_code(exc), c.can.channel)}", first
            )
            return
        self._attach(bus, bell)
        self._link_problem = None
        if self._bus_state != "error_active" or self._bus_fault_until != -math.inf:
            # Opening again follows a link down/up, which resets the controller: a
            # bus-off that no restart frame ended must not latch BUS_FAULT for ever.
            log.info("bus %s: controller state %s cleared by the reopen", c.can.channel,
                     self._bus_state)  # fmt: skip
            self._bus_state = "error_active"
            self._bus_fault_until = -math.inf
            self.metrics.bus_state.state("error_active")
        if self._ever_opened:
            self.metrics.reconnects.inc()
            down_s = time.monotonic() - self._lost_at if self._lost_at is not None else 0.0
            log.info("bus %s reopened after %.2f s", c.can.channel, down_s)
        else:
            log.info("bus %s open (%s)", c.can.channel, c.can.interface)
        self._ever_opened = True
        self._lost_at = None
        if not self._ready:
            self._become_ready()

    def _cannot_open(self, problem: str, first: bool) -> None:
        c = self.config
        self._link_problem = problem
        self._limit(
            "open",
            logging.WARNING,
            "cannot open %s %s: %s; retrying every %g s",
            c.can.interface,
            c.can.channel,
            problem,
            c.daemon.reconnect_interval_s,
        )
        if first:
            self.notifier.status(f"waiting for {c.can.channel}: {problem}")
        self._schedule_reconnect()

    def _open_bell(self) -> socket.socket | None:
        """The doorbell for a socketcan bus opened by the daemon itself; else None (the
        loop then watches the bus's own file descriptor)."""
        c = self.config
        if self._bus_factory is not None or c.can.interface != "socketcan":
            return None
        speed = [
            (m.frame_id, m.is_extended)
            for m in c.signals.messages.values()
            if any(src.signal is Signal.VEHICLE_SPEED for src in m.sources)
        ]
        return open_doorbell(c.can.channel, speed, c.daemon.error_frames)

    def _attach(self, bus: can.BusABC, bell: socket.socket | None = None) -> None:
        assert self._loop is not None
        self.bus = bus
        reader = make_reader(
            bus, self.config.daemon.rcvbuf_bytes, self._deliver_from_thread, self._lost_from_thread
        )
        self._reader = reader
        if isinstance(reader, SocketcanReader):
            log.debug("%s, socket receive buffer %d bytes", type(reader).__name__, reader.rcvbuf)
            self._raw_tx = reader.sock
        if bell is not None and not isinstance(reader, SocketcanReader):
            bell.close()  # not a raw socket after all: nothing the bell could stand for
            bell = None
        if bell is not None:
            self._bell = bell
            self._fd = bell.fileno()
            self._loop.add_reader(self._fd, self._on_bell)
        elif not isinstance(reader, ThreadReader) and bus_fileno(bus) >= 0:
            self._fd = bus_fileno(bus)
            self._loop.add_reader(self._fd, self._on_readable)
        self.metrics.bus_up.set(1)

    def _close_bus(self) -> None:
        if self._fd is not None and self._loop is not None:
            with contextlib.suppress(Exception):
                self._loop.remove_reader(self._fd)
        self._fd = None
        if self._bell is not None:
            self._bell.close()
            self._bell = None
        if isinstance(self._reader, ThreadReader):
            self._reader.stop()
        self._reader = None
        self._raw_tx = None
        if self.bus is not None:
            with contextlib.suppress(Exception):
                self.bus.shutdown()
        self.bus = None
        self.metrics.bus_up.set(0)

    def _bus_lost(self, exc: BaseException) -> None:
        if self.bus is None:
            return
        log.warning(
            "bus %s lost: %s; reopening every %g s",
            self.config.can.channel,
            error_text(exc),
            self.config.daemon.reconnect_interval_s,
        )
        self._close_bus()
        self._lost_at = time.monotonic()
        self._schedule_reconnect()

    def _schedule_reconnect(self) -> None:
        assert self._loop is not None
        if self._reconnect_handle is None:
            self._reconnect_handle = self._loop.call_later(
                self.config.daemon.reconnect_interval_s, self._try_open
            )
