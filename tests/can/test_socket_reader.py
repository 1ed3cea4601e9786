"""gradientd.can.socket_reader on this host (no AF_CAN): the recvmmsg reader on a real
AF_UNIX datagram pair carrying struct can_frame / canfd_frame, checked against the
recvmsg reader; tests/hil/test_socket_reader_vcan.py does the same on a kernel vcan."""

from __future__ import annotations

import errno
import socket
import struct
import time

import pytest

from gradientd.can import socket_reader as sr

SO_TIMESTAMPNS = 35


class PairBus:
    """A python-can-like bus: `socket` is one end of an AF_UNIX pair, `peer` the other."""

    def __init__(self) -> None:
        self.socket, self.peer = socket.socketpair(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.socket.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)  # as python-can does

    def fileno(self) -> int:
        return self.socket.fileno()

    def put(self, can_id: int, data: bytes) -> None:
        if len(data) <= 8:
            self.peer.send(struct.pack("=IB3x8s", can_id, len(data), data))
        else:  # struct canfd_frame
            self.peer.send(struct.pack("=IBB2x64s", can_id, len(data), 0, data))

    def close(self) -> None:
        self.socket.close()
        self.peer.close()


@pytest.fixture
def bus():
    b = PairBus()
    yield b
    b.close()


FRAMES = [
    (0x0B0, bytes(range(8))),
    (0x0A0 | sr.CAN_EFF_FLAG, b"\x01\x02\x03"),
    (0x0D0, b""),
    (0x0C0, bytes(range(12))),  # CAN FD length
    (0x123 | sr.CAN_RTR_FLAG, b""),
    (0x0E0, bytes(range(64))),
]


def test_recvmmsg_reads_what_recvmsg_reads(bus):
    t0 = time.time()
    for can_id, data in FRAMES:
        bus.put(can_id, data)
    mm = sr.MmsgReader(bus, 0).read(100)
    for can_id, data in FRAMES:
        bus.put(can_id, data)
    plain = sr.SocketcanReader(bus, 0).read(100)
    assert [(c, d) for _t, c, d in mm] == FRAMES
    assert [(c, d) for _t, c, d in plain] == FRAMES
    assert all(type(d) is bytes for _t, _c, d in mm)
    # kernel timestamps, in order, close to now (not the time.time() fallback of a reader
    # that lost its control messages: those would all be after the last put)
    times = [t for t, _c, _d in mm]
    assert times == sorted(times)
    assert t0 - 1.0 < times[0] <= times[-1] <= time.time()


def test_recvmmsg_batches_beyond_its_slots_and_honours_max_frames(bus):
    reader = sr.MmsgReader(bus, 0)
    n = 3 * reader.SLOTS + 5
    for i in range(n):
        bus.put(0x100 + (i & 0xFF), i.to_bytes(2, "big") + b"\0" * 6)
    first = reader.read(reader.SLOTS + 7)
    rest = reader.read(10_000)
    got = first + rest
    assert len(first) == reader.SLOTS + 7
    assert [int.from_bytes(d[:2], "big") for _t, _c, d in got] == list(range(n))
    assert reader.read(10) == []  # empty queue: EAGAIN, not an error
    # the control buffers were handed back whole: the second batch has timestamps too
    assert all(t == pytest.approx(time.time(), abs=5.0) for t, _c, _d in rest)


def test_recvmmsg_errors_are_raised_with_their_errno(bus):
    reader = sr.MmsgReader(bus, 0)
    bus.socket.close()  # the descriptor is gone (as after a failed reopen)
    with pytest.raises(OSError) as info:
        reader.read(10)
    assert info.value.errno == errno.EBADF


def test_drop_total_wraps_as_a_u32(bus):
    reader = sr.MmsgReader(bus, 0)
    reader._count_drops(5)
    reader._count_drops(0xFFFFFFFF)
    reader._count_drops(2)  # wrapped past 2**32
    assert reader.kernel_drops == 5 + (0xFFFFFFFF - 5) + 3


def test_make_reader_uses_recvmsg_off_af_can_and_threads_without_fd(bus):
    reader = sr.make_reader(bus, 0, lambda f: None, lambda e: None)
    assert type(reader) is sr.SocketcanReader  # AF_UNIX: the tests' fake stays on recvmsg

    class NoFd:
        def fileno(self) -> int:
            raise NotImplementedError

        def recv(self, timeout: float):
            time.sleep(timeout)

    threaded = sr.make_reader(NoFd(), 0, lambda f: None, lambda e: None)
    assert isinstance(threaded, sr.ThreadReader)
    threaded.stop()


def test_no_doorbell_where_there_is_no_af_can():
    if hasattr(socket, "AF_CAN"):
        try:
            socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW).close()
        except OSError:
            pass
        else:
            pytest.skip("this kernel has CAN: the HIL suite covers the doorbell")
    assert sr.open_doorbell("vcan0", [(0x0B0, False)], True) is None
    assert sr.open_doorbell("vcan0", [], True) is None


def test_make_reader_falls_back_to_recvmsg_where_recvmmsg_cannot_be_called(bus, monkeypatch):
    # make the AF_UNIX pair count as AF_CAN, as python-can's socket would be
    monkeypatch.setattr(socket, "AF_CAN", bus.socket.family, raising=False)
    assert type(sr.make_reader(bus, 0, print, print)) is sr.MmsgReader

    def missing():
        raise AttributeError("undefined symbol: recvmmsg")  # what ctypes says (odd libc)

    monkeypatch.setattr(sr, "_recvmmsg", missing)
    reader = sr.make_reader(bus, 0, print, print)
    assert type(reader) is sr.SocketcanReader
    bus.put(0x0B0, b"\1\2")
    assert [(c, d) for _t, c, d in reader.read(10)] == [(0x0B0, b"\1\2")]
