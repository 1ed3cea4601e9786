"""Frame intake (FrameIntake): frames off the bus socket into the bounded receive queue.

On SocketCAN the loop watches the doorbell (`_on_bell`): a speed or error frame rings it,
and `_pump` reads what the bus socket holds, one recvmmsg(2) per batch of
`daemon.rx_batch_frames` (`_on_readable`; at most PUMP_BATCHES batches within
PUMP_BUDGET_S), into the receive queue (`daemon.rx_queue_frames`; when full,
`daemon.queue_overflow` says which frame goes, counted), and hands each batch to the
estimation loop (EstimationLoop._drain) at once. Without a doorbell the loop watches the
bus's own socket (`_on_readable`); an interface without a file descriptor is read by a
thread (`_deliver_from_thread`: one wake-up of the loop per batch). Error frames are
counted by class and followed into the controller's bus state (`_on_error_frame`, called
by the drain in arrival order). A receive error that means the link went away closes the
bus (BusConnection._bus_lost).
"""

from __future__ import annotations

import contextlib
import errno
import logging
import time

import can

from gradientd.can.socket_reader import CANFD_MTU, Frame
from gradientd.service.base import DaemonBase
from gradientd.service.errors import LINK_ERRNOS, error_text

# <linux/can/error.h>
CAN_ERR_CRTL_WARNING = 0x04 | 0x08  # RX/TX error counter reached the warning level
CAN_ERR_CRTL_PASSIVE = 0x10 | 0x20  # RX/TX error passive
CAN_ERR_CRTL_ACTIVE = 0x40  # back to error active
# Work per wake-up of the doorbell: at most PUMP_BATCHES batches, and no new batch after
# PUMP_BUDGET_S. Under a flood of the speed message every frame is an estimate (~150 us
# inside UML), so this bounds one callback, which a SIGTERM waits for, to about one
# batch; the cycle timer and the next ring read the rest (a full queue drops, counted).
PUMP_BATCHES = 4
PUMP_BUDGET_S = 0.01


class FrameIntake(DaemonBase):
    """The Daemon's receive path: socket -> receive queue; error frames -> bus state."""

    def _deliver_from_thread(self, frame: Frame) -> None:
        """Called on the reader thread: bounded queue, one wake-up per batch."""
        q = self._rxq
        if len(q) >= self._rxq_max:
            if self.config.daemon.queue_overflow == "drop_newest":
                self._thread_drops += 1
                return
            with contextlib.suppress(IndexError):
                q.popleft()
            self._thread_drops += 1
        q.append(frame)
        if not self._wake_pending and self._loop is not None:
            self._wake_pending = True
            with contextlib.suppress(RuntimeError):  # loop closed while stopping
                self._loop.call_soon_threadsafe(self._drain)

    def _lost_from_thread(self, exc: BaseException) -> None:
        if self._loop is not None:
            bus = self.bus
            with contextlib.suppress(RuntimeError):
                self._loop.call_soon_threadsafe(self._bus_lost_if, bus, exc)

    def _bus_lost_if(self, bus: can.BusABC | None, exc: BaseException) -> None:
        if bus is not None and bus is self.bus:
            self._bus_lost(exc)

    def _on_bell(self) -> None:
        """A speed (or error) frame arrived: read all the bus socket holds, answer at once,
        and only then take the ring off the bell (one syscall less before the answer)."""
        self._pump()
        bell = self._bell
        if bell is None:  # the pump found the link gone
            return
        try:
            bell.recv(CANFD_MTU)  # one per call: the loop calls again while more are queued
        except (BlockingIOError, InterruptedError):
            pass
        except OSError as exc:  # the link went down or away: the bell hears it too
            self._receive_error(exc)

    def _pump(self) -> None:
        """Read the bus socket until it is empty, within PUMP_BATCHES and PUMP_BUDGET_S
        (the clock is read only when a full batch came: the normal case reads none)."""
        batch = self.config.daemon.rx_batch_frames
        start = None
        for _ in range(PUMP_BATCHES):
            if self._reader is None or self._stopping or self._on_readable() < batch:
                return
            now = time.monotonic()
            if start is None:
                start = now
            elif now - start > PUMP_BUDGET_S:
                return

    def _receive_error(self, exc: OSError) -> None:
        if exc.errno in LINK_ERRNOS:
            self._bus_lost(exc)
            return
        self.metrics.pipeline_errors.labels("receive").inc()
        self._limit("recv", logging.WARNING, "receive error: %s", error_text(exc))
        if exc.errno not in (errno.EAGAIN, errno.EINTR):
            self._bus_lost(exc)

    def _on_readable(self) -> int:
        """Read a batch off the bus and process it; returns the number of frames read."""
        reader = self._reader
        if reader is None:
            return 0
        try:
            frames = reader.read(self.config.daemon.rx_batch_frames)
        except OSError as exc:
            self._receive_error(exc)
            return 0
        except can.CanError as exc:
            self._bus_lost(exc)
            return 0
        except Exception as exc:
            self.metrics.pipeline_errors.labels("receive").inc()
            self._limit("recv", logging.ERROR, "receive error: %s: %s", type(exc).__name__, exc)
            return 0
        if reader.kernel_drops != self._kernel_drops_seen:
            self.metrics.kernel_dropped.inc(reader.kernel_drops - self._kernel_drops_seen)
            self._kernel_drops_seen = reader.kernel_drops
        q = self._rxq
        for frame in frames:
            if len(q) >= self._rxq_max:
                self.metrics.queue_dropped.inc()
                if self.config.daemon.queue_overflow == "drop_newest":
                    continue
                q.popleft()
            q.append(frame)
        self._drain()
        return len(frames)

    def _on_error_frame(self, can_id: int, data: bytes) -> None:
        """Count CAN error frames by class and follow the controller's bus state."""
        m = self.metrics
        m.hot.count_error_frame(can_id)
        crtl = data[1] if len(data) > 1 else 0
        state = self._bus_state
        if can_id & 0x040:
            state = "bus_off"
        elif can_id & 0x100:
            state = "error_active"
        elif can_id & 0x004:
            if crtl & CAN_ERR_CRTL_PASSIVE:
                state = "error_passive"
            elif crtl & CAN_ERR_CRTL_WARNING:
                state = "error_warning"
            elif crtl & CAN_ERR_CRTL_ACTIVE:
                state = "error_active"
        if can_id & (0x040 | 0x100):  # bus-off, and a while after its restart
            hold_s = self.config.daemon.bus_fault_hold_s
            self._bus_fault_until = time.monotonic() + hold_s
        if state != self._bus_state:
            level = logging.WARNING if state in ("bus_off", "error_passive") else logging.INFO
            self._limit("bus_state_" + state, level, "bus %s: %s", self.config.can.channel, state)
            self._bus_state = state
            m.bus_state.state(state)
