"""gradientd.can.socket_reader on a kernel vcan: recvmmsg reads exactly what recvmsg reads
(frames, kernel timestamps, SO_RXQ_OVFL drops), and the doorbell rings only for the
speed message and error frames, with the frame already queued on the bus socket."""

from __future__ import annotations

import select
import socket
import struct

import can
import pytest

from gradientd.can import socket_reader as sr
from gradientd.service.bus import open_bus

SPEED_ID = 0x0B0
MAPPED = [0x0A0, 0x0B0, 0x0C0]
FILTERS = [{"can_id": i, "can_mask": 0x7FF, "extended": False} for i in MAPPED]


def _sender(channel: str) -> socket.socket:
    s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
    s.setsockopt(socket.SOL_CAN_RAW, socket.CAN_RAW_FD_FRAMES, 1)
    s.bind((channel,))
    return s


def _send(s: socket.socket, can_id: int, data: bytes) -> None:
    s.send(struct.pack("=IB3x8s", can_id, len(data), data.ljust(8, b"\0")))


@pytest.fixture
def buses(vcan: str):
    opened = [open_bus("socketcan", vcan, FILTERS, True) for _ in range(2)]
    yield opened
    for b in opened:
        b.shutdown()


def test_recvmmsg_and_recvmsg_read_the_same_frames_and_timestamps(vcan, buses):
    mm, plain = sr.MmsgReader(buses[0], 1 << 20), sr.SocketcanReader(buses[1], 1 << 20)
    assert type(sr.make_reader(buses[0], 0, print, print)) is sr.MmsgReader
    tx = _sender(vcan)
    sent = []
    for i in range(300):  # more than MmsgReader.SLOTS, unmapped IDs in between
        can_id = MAPPED[i % 3] if i % 4 else 0x555
        data = bytes([i & 0xFF]) * (i % 9)
        _send(tx, can_id, data)
        if can_id != 0x555:
            sent.append((can_id, data))
    _send(tx, 0x20000004, bytes([0, 0x10, 0, 0, 0, 0, 0, 0]))  # error frame: controller
    tx.close()
    a, b = mm.read(1000), plain.read(1000)
    assert [(c, d) for _t, c, d in a[:-1]] == sent  # kernel filters, arrival order
    assert a[-1][1] == 0x20000004 and a[-1][2][1] == 0x10
    assert a == b  # the very same timestamps: the kernel stamps the frame once
    assert mm.kernel_drops == plain.kernel_drops == 0


def test_kernel_drops_are_counted_alike(vcan, buses):
    # the smallest receive buffers the kernel allows, then more frames than they hold
    mm, plain = sr.MmsgReader(buses[0], 1), sr.SocketcanReader(buses[1], 1)
    tx = _sender(vcan)
    n = 2000
    for i in range(n):
        _send(tx, 0x0A0, i.to_bytes(4, "big"))
    a, b = mm.read(n), plain.read(n)
    assert 0 < len(a) < n
    # a frame carries the drop total as of its own queueing: the next one tells the rest
    _send(tx, 0x0A0, b"last")
    tx.close()
    a += mm.read(n)
    b += plain.read(n)
    assert a[-1][2] == b"last"
    assert len(a) - 1 + mm.kernel_drops == n
    assert len(b) - 1 + plain.kernel_drops == n


def test_doorbell_rings_for_speed_and_error_frames_only(vcan):
    bell = sr.open_doorbell(vcan, [(SPEED_ID, False)], True)
    assert bell is not None
    bus = open_bus("socketcan", vcan, FILTERS, True)  # after the bell, as the daemon does
    try:
        reader = sr.make_reader(bus, 0, print, print)
        tx = _sender(vcan)
        for can_id in (0x0A0, 0x0C0, 0x555, SPEED_ID | 0x40000000):  # RTR of the speed ID
            _send(tx, can_id, b"\1\2")
        assert select.select([bell], [], [], 0.2)[0] == []
        _send(tx, SPEED_ID, b"\3" * 8)
        assert select.select([bell], [], [], 2.0)[0] == [bell]
        assert bell.recv(72)[:4] == struct.pack("=I", SPEED_ID)
        frames = reader.read(100)  # the speed frame is queued on the bus socket already
        assert [c for _t, c, _d in frames] == [0x0A0, 0x0C0, SPEED_ID | 0x40000000, SPEED_ID]
        _send(tx, 0x20000040, bytes(8))  # bus-off
        assert select.select([bell], [], [], 2.0)[0] == [bell]
        assert [c for _t, c, _d in reader.read(100)] == [0x20000040]
        tx.close()
    finally:
        bell.close()
        bus.shutdown()


def test_python_can_bus_socket_is_what_the_reader_expects(vcan, buses):
    """The reader relies on python-can's socket: AF_CAN raw, timestamps on."""
    sock = buses[0].socket
    assert sock.family == socket.AF_CAN
    assert sock.getsockopt(socket.SOL_SOCKET, 35) == 1  # SO_TIMESTAMPNS
    assert isinstance(buses[0], can.BusABC)
