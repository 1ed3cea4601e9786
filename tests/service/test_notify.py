"""sd_notify over a real AF_UNIX datagram socket, path and abstract namespace."""

from __future__ import annotations

import os
import socket

import pytest

from gradientd.service.notify import Notifier


def _listener(address):
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(address)
    sock.settimeout(2.0)
    return sock


def test_path_socket_receives_each_message(tmp_path):
    path = str(tmp_path / "notify")
    with _listener(path) as sock:
        n = Notifier({"NOTIFY_SOCKET": path})
        assert n.enabled
        assert n.ready("bus can0 open")
        assert sock.recv(4096) == b"READY=1\nSTATUS=bus can0 open"
        assert n.status("two\nlines")
        assert sock.recv(4096) == b"STATUS=two lines"
        assert n.watchdog()
        assert sock.recv(4096) == b"WATCHDOG=1"
        assert n.reloading()
        lines = sock.recv(4096).decode().split("\n")
        assert lines[0] == "RELOADING=1"
        assert lines[1].startswith("MONOTONIC_USEC=") and int(lines[1].split("=")[1]) > 0
        assert n.stopping()
        assert sock.recv(4096) == b"STOPPING=1"
        assert n.sent == 5
        n.close()


def test_abstract_socket_with_at_sign():
    name = f"gradientd-test-{os.getpid()}"
    with _listener("\0" + name) as sock:
        n = Notifier({"NOTIFY_SOCKET": "@" + name})
        assert n.watchdog()
        assert sock.recv(4096) == b"WATCHDOG=1"
        n.close()


def test_no_socket_is_a_quiet_no_op():
    n = Notifier({})
    assert not n.enabled
    assert n.watchdog_period_s is None
    assert n.ready() is False


def test_gone_supervisor_is_counted_not_raised(tmp_path):
    n = Notifier({"NOTIFY_SOCKET": str(tmp_path / "nobody")})
    assert n.enabled
    assert n.watchdog() is False
    assert n.failed == 1


@pytest.mark.parametrize(
    ("env", "period"),
    [
        ({"WATCHDOG_USEC": "4000000"}, 2.0),
        ({"WATCHDOG_USEC": "4000000", "WATCHDOG_PID": str(os.getpid())}, 2.0),
        ({"WATCHDOG_USEC": "4000000", "WATCHDOG_PID": "1"}, None),  # meant for another pid
        ({"WATCHDOG_USEC": "0"}, None),
        ({"WATCHDOG_USEC": "soon"}, None),
    ],
)
def test_watchdog_period_is_half_of_watchdog_usec(env, period):
    assert Notifier(env).watchdog_period_s == period
