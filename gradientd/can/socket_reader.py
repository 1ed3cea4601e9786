"""Frames off a CAN bus for the daemon, as (t_s, can_id | flags, data) tuples, cheaply.

On a small box the live receive path costs syscalls and wake-ups, not Python (inside
user-mode-linux a syscall costs ~30 us). So, for python-can's socketcan bus:

- `MmsgReader` takes every frame queued on the bus's raw socket with one recvmmsg(2),
  through ctypes, with the kernel's receive timestamp and SO_RXQ_OVFL drop counter parsed
  from the control messages. CPython's socket.recvmsg costs one syscall per frame plus an
  ioctl(SIOCGIFNAME) per AF_CAN frame, to name the interface in the address it returns.
- `SocketcanReader` does the same with socket.recvmsg, where recvmmsg cannot be called
  (not Linux, a libc without it): the fallback.
- `open_doorbell` opens a second raw socket that passes only the frames to be answered
  at once (the messages carrying vehicle_speed, and error frames). The daemon's loop
  sleeps on that one and reads the bus socket when it rings: one wake-up per speed frame
  instead of one per mapped frame, the frames still decoded in arrival order from the one
  bus socket.

`Reader` (a bus with a file descriptor, no raw socket) and `ThreadReader` (no file
descriptor: python-can's virtual bus) cover the other buses. `make_reader` picks one.
"""

from __future__ import annotations

import ctypes
import errno
import logging
import os
import socket
import struct
import sys
import threading
import time
from collections.abc import Callable, Iterable

import can

log = logging.getLogger("gradientd")

Frame = tuple[float, int, bytes]  # (kernel rx time, can_id | EFF/RTR/ERR flags, payload)

# <linux/can.h>, <linux/can/raw.h>, <asm-generic/socket.h>, <sys/socket.h>
CAN_EFF_FLAG = 0x80000000
CAN_RTR_FLAG = 0x40000000
CAN_ERR_FLAG = 0x20000000
CAN_EFF_MASK = 0x1FFFFFFF
CAN_SFF_MASK = 0x7FF
CAN_ERR_MASK = 0x1FFFFFFF
SOL_CAN_RAW = 101
CAN_RAW_FILTER = 1
CAN_RAW_ERR_FILTER = 2
SO_RCVBUFFORCE = 33
SO_TIMESTAMPNS = 35
SO_RXQ_OVFL = 40
MSG_DONTWAIT = 0x40
CANFD_MTU = 72

_HEADER = struct.Struct("=IB")  # struct can(fd)_frame: can_id, len (then pad, res, len8_dlc)
_CLASSIC = struct.Struct("=IB3x8s")  # struct can_frame: can_id, len, 3 bytes, data[8]
_TIMESPEC = struct.Struct("@ll")
_U32 = struct.Struct("=I")
_ANCILLARY_SIZE = socket.CMSG_SPACE(_TIMESPEC.size) + socket.CMSG_SPACE(_U32.size)
_CMSG = struct.Struct("@Nii")  # struct cmsghdr: cmsg_len (size_t), cmsg_level, cmsg_type
_CMSG_DATA = socket.CMSG_LEN(0)  # offset of the data after the (aligned) header
_CMSG_ALIGN = socket.CMSG_SPACE(1) - _CMSG_DATA  # cmsg records are aligned to this


class Reader:
    """Reads frames off a bus with python-can's recv (no raw socket to read directly)."""

    kernel_drops = 0  # SO_RXQ_OVFL total on the socket, where it is known

    def __init__(self, bus: can.BusABC) -> None:
        self.bus = bus

    def read(self, max_frames: int) -> list[Frame]:
        """Up to max_frames queued frames, oldest first, without blocking."""
        out = []
        for _ in range(max_frames):
            msg = self.bus.recv(0.0)
            if msg is None:
                break
            out.append(from_message(msg))
        return out


def from_message(msg: can.Message) -> Frame:
    cid = msg.arbitration_id
    if msg.is_extended_id:
        cid |= CAN_EFF_FLAG
    if msg.is_error_frame:
        cid |= CAN_ERR_FLAG
    if msg.is_remote_frame:
        cid |= CAN_RTR_FLAG
    return (msg.timestamp, cid, bytes(msg.data))


class SocketcanReader(Reader):
    """recvmsg straight off python-can's raw socket: no select, no Message objects."""

    def __init__(self, bus: can.BusABC, rcvbuf_bytes: int) -> None:
        super().__init__(bus)
        self.sock: socket.socket = bus.socket  # type: ignore[attr-defined]
        self.sock.setblocking(False)
        self.sock.setsockopt(socket.SOL_SOCKET, SO_RXQ_OVFL, 1)
        if rcvbuf_bytes:
            try:  # FORCE needs CAP_NET_ADMIN; unprivileged, the kernel caps at rmem_max
                self.sock.setsockopt(socket.SOL_SOCKET, SO_RCVBUFFORCE, rcvbuf_bytes)
            except OSError:
                self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf_bytes)
        self.rcvbuf = self.sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
        self._ovfl = 0

    def _count_drops(self, total: int) -> None:
        """SO_RXQ_OVFL carries the socket's running drop total (a u32 that wraps)."""
        self.kernel_drops += (total - self._ovfl) & 0xFFFFFFFF
        self._ovfl = total

    def read(self, max_frames: int) -> list[Frame]:
        out = []
        recvmsg = self.sock.recvmsg
        unpack = _HEADER.unpack_from
        for _ in range(max_frames):
            try:
                cf, ancdata, _flags, _addr = recvmsg(CANFD_MTU, _ANCILLARY_SIZE)
            except BlockingIOError:
                break
            except InterruptedError:
                continue
            can_id, length = unpack(cf)
            t_s = 0.0
            for _level, kind, payload in ancdata:
                if kind == SO_TIMESTAMPNS:
                    sec, nsec = _TIMESPEC.unpack_from(payload)
                    t_s = sec + nsec * 1e-9
                elif kind == SO_RXQ_OVFL:
                    self._count_drops(_U32.unpack_from(payload)[0])
            out.append((t_s or time.time(), can_id, cf[8 : 8 + length]))
        return out


# struct iovec, struct msghdr, struct mmsghdr as the kernel and glibc lay them out
class _IoVec(ctypes.Structure):
    _fields_ = (("base", ctypes.c_void_p), ("len", ctypes.c_size_t))


class _MsgHdr(ctypes.Structure):
    _fields_ = (
        ("name", ctypes.c_void_p),
        ("namelen", ctypes.c_uint32),
        ("iov", ctypes.POINTER(_IoVec)),
        ("iovlen", ctypes.c_size_t),
        ("control", ctypes.c_void_p),
        ("controllen", ctypes.c_size_t),
        ("flags", ctypes.c_int),
    )


class _MMsgHdr(ctypes.Structure):
    _fields_ = (("hdr", _MsgHdr), ("len", ctypes.c_uint))


_recvmmsg_fn: Callable[..., int] | None = None


def _recvmmsg() -> Callable[..., int]:
    """libc's recvmmsg with its argument types; raises OSError/AttributeError if none."""
    global _recvmmsg_fn
    if _recvmmsg_fn is None:
        if not sys.platform.startswith("linux"):
            raise OSError(errno.ENOSYS, "recvmmsg is Linux only")
        fn = ctypes.CDLL(None, use_errno=True).recvmmsg
        fn.argtypes = (
            ctypes.c_int,
            ctypes.POINTER(_MMsgHdr),
            ctypes.c_uint,
            ctypes.c_int,
            ctypes.c_void_p,
        )
        fn.restype = ctypes.c_int
        _recvmmsg_fn = fn
    return _recvmmsg_fn


class MmsgReader(SocketcanReader):
    """recvmmsg(2): every queued frame in one syscall, no address asked for (so no ioctl)."""

    SLOTS = 64  # frames per syscall

    def __init__(self, bus: can.BusABC, rcvbuf_bytes: int) -> None:
        recvmmsg = _recvmmsg()  # first: raises where there is none, before touching the socket
        super().__init__(bus, rcvbuf_bytes)
        n, ctrl = self.SLOTS, _ANCILLARY_SIZE
        self._call = recvmmsg
        self._fd = self.sock.fileno()
        # one frame buffer and one control buffer per slot, all in two flat arrays
        self._frames = (ctypes.c_char * (CANFD_MTU * n))()
        self._ctrl = (ctypes.c_char * (ctrl * n))()
        self._iov = (_IoVec * n)()
        self._msgs = (_MMsgHdr * n)()
        fbase, cbase = ctypes.addressof(self._frames), ctypes.addressof(self._ctrl)
        for i in range(n):
            self._iov[i].base, self._iov[i].len = fbase + i * CANFD_MTU, CANFD_MTU
            h = self._msgs[i].hdr
            h.iov, h.iovlen = ctypes.pointer(self._iov[i]), 1
            h.control, h.controllen = cbase + i * ctrl, ctrl
        self._fview = memoryview(self._frames).cast("B")
        self._cview = memoryview(self._ctrl).cast("B")

    def read(self, max_frames: int) -> list[Frame]:
        out: list[Frame] = []
        fv, cv, msgs = self._fview, self._cview, self._msgs
        unpack, unpack_cmsg = _CLASSIC.unpack_from, _CMSG.unpack_from
        ctrl = _ANCILLARY_SIZE
        while len(out) < max_frames:
            want = min(self.SLOTS, max_frames - len(out))
            n = self._call(self._fd, msgs, want, MSG_DONTWAIT, None)
            if n < 0:
                code = ctypes.get_errno()
                if code == errno.EINTR:
                    continue
                if code in (errno.EAGAIN, errno.EWOULDBLOCK):
                    break
                raise OSError(code, os.strerror(code))
            for i in range(n):
                f = i * CANFD_MTU
                can_id, length, data = unpack(fv, f)
                if length != 8:  # shorter classic frames, or CAN FD (up to 64 bytes)
                    data = bytes(fv[f + 8 : f + 8 + length])
                t_s = 0.0
                hdr = msgs[i].hdr
                c = i * ctrl
                end = c + hdr.controllen
                while c + _CMSG_DATA <= end:
                    clen, _level, kind = unpack_cmsg(cv, c)
                    if clen < _CMSG_DATA:
                        break
                    if kind == SO_TIMESTAMPNS:
                        sec, nsec = _TIMESPEC.unpack_from(cv, c + _CMSG_DATA)
                        t_s = sec + nsec * 1e-9
                    elif kind == SO_RXQ_OVFL:
                        self._count_drops(_U32.unpack_from(cv, c + _CMSG_DATA)[0])
                    c += (clen + _CMSG_ALIGN - 1) & -_CMSG_ALIGN
                hdr.controllen = ctrl  # the kernel wrote the length used: give it all back
                out.append((t_s or time.time(), can_id, data))
            if n < want:  # the queue is empty
                break
        return out


class ThreadReader(Reader):
    """For buses without a file descriptor (python-can's virtual bus): one reader thread
    that hands frames to the loop through `deliver`, never a thread per frame."""

    def __init__(
        self,
        bus: can.BusABC,
        deliver: Callable[[Frame], None],
        lost: Callable[[BaseException], None],
    ) -> None:
        super().__init__(bus)
        self._deliver = deliver
        self._lost = lost
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._main, name="gradientd-rx", daemon=True)
        self._thread.start()

    def _main(self) -> None:
        while not self._stop.is_set():
            try:
                msg = self.bus.recv(0.05)
            except Exception as exc:  # the bus failed or was shut down under us
                if not self._stop.is_set():
                    self._lost(exc)
                return
            if msg is not None:
                self._deliver(from_message(msg))

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=1.0)


def bus_fileno(bus: can.BusABC) -> int:
    """The bus's file descriptor, or -1 if it has none."""
    try:
        return bus.fileno()
    except (NotImplementedError, AttributeError, OSError):
        return -1


def make_reader(
    bus: can.BusABC,
    rcvbuf_bytes: int,
    deliver: Callable[[Frame], None],
    lost: Callable[[BaseException], None],
) -> Reader:
    """The cheapest reader the bus allows: MmsgReader on python-can's AF_CAN raw socket
    (SocketcanReader where recvmmsg cannot be called, and on other sockets carrying
    struct can_frame, as the unit tests' AF_UNIX pair), Reader on another file
    descriptor, else ThreadReader (which calls `deliver` and `lost` on its own thread)."""
    fd = bus_fileno(bus)
    sock = getattr(bus, "socket", None)
    if isinstance(sock, socket.socket) and fd >= 0:
        if sock.family == getattr(socket, "AF_CAN", None):
            try:
                return MmsgReader(bus, rcvbuf_bytes)
            except (OSError, AttributeError) as exc:
                log.debug("recvmmsg not available (%s): reading with recvmsg", exc)
        return SocketcanReader(bus, rcvbuf_bytes)
    if fd >= 0:
        return Reader(bus)
    return ThreadReader(bus, deliver, lost)


def open_doorbell(
    channel: str, messages: Iterable[tuple[int, bool]], error_frames: bool
) -> socket.socket | None:
    """A non-blocking raw socket on `channel` that passes only `messages` ((frame_id,
    is_extended) pairs) and, if asked, error frames; None where it cannot be opened.

    Open it BEFORE the bus socket it rings for. A frame must be on the bus socket's queue
    when the bell wakes the loop (also with the loop on another CPU), and the kernel
    (can_rcv_filter) hands a frame to its receivers in this order: id/mask filters (the
    bus socket: python-can adds the EFF flag to each mask), then single-ID filters (the
    bell: mask with EFF and RTR, kept on the kernel's per-ID list), each list newest
    socket first; error frames go to one list, so there the newer bus socket comes first.
    """
    filters = b"".join(
        struct.pack(
            "=II",
            fid | (CAN_EFF_FLAG if ext else 0),
            (CAN_EFF_MASK if ext else CAN_SFF_MASK) | CAN_EFF_FLAG | CAN_RTR_FLAG,
        )
        for fid, ext in messages
    )
    if not filters:
        return None
    try:
        bell = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
    except (OSError, AttributeError):  # no AF_CAN here
        return None
    try:
        bell.setsockopt(SOL_CAN_RAW, CAN_RAW_FILTER, filters)
        bell.setsockopt(SOL_CAN_RAW, CAN_RAW_ERR_FILTER, CAN_ERR_MASK if error_frames else 0)
        bell.bind((channel,))
        bell.setblocking(False)
    except OSError:
        bell.close()
        return None
    return bell
