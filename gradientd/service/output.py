"""The output sender (OutputSender): Estimate -> GRADIENTD_OUTPUT on the bus; the cycle timer.

An answer to a speed frame goes out at once (`_send`), through a token bucket
(base.OUTPUT_BURST frames back to back, refilled one per output period), so the daemon's
transmissions never grow with a flood. A bus-off, and `daemon.bus_fault_hold_s` after
the controller's restart, turn the estimate into BUS_FAULT; listen-only estimates and
counts but never transmits. gradientd.can.codec.OutputEncoder packs the frame (rolling
counter, checksum), written straight onto python-can's raw socket (one syscall) or by
`bus.send`; a send that fails is counted and the frame dropped, never retried or queued.
The cycle timer (`_tick`, re-armed 1.5 periods ahead by every frame sent) sends the
current estimate, valid or not, when no speed frame came for that long.
"""

from __future__ import annotations

import errno
import logging
import math
import struct
import time

import can

from gradientd.samples import Estimate, Status
from gradientd.service.base import OUTPUT_BURST, DaemonBase
from gradientd.service.errors import LINK_ERRNOS, error_code, error_text

_FRAME = struct.Struct("=IB3x8s")  # struct can_frame, the payload zero-padded to 8 bytes


class OutputSender(DaemonBase):
    """The Daemon's output path: token bucket, bus-off hold, listen-only, encode, send."""

    def _send(self, est: Estimate, rx_t_s: float | None, next_in: float = 1.5) -> None:
        """Encode and send one output frame now; never blocks, never queues, never raises.

        rx_t_s: receive time of the speed frame this estimate answers (for the latency),
        None for a cycle frame. The cycle timer is re-armed `next_in` periods from now.
        The clock is read after the send (the latency then counts it), and before it only
        while a bus-off hold runs: a clock read is a syscall where there is no vDSO (UML).
        """
        bus = self.bus
        if bus is None or self._stopping:
            return
        if rx_t_s is not None:
            # An answer to a speed frame: the token bucket (OUTPUT_BURST), refilled by the
            # kernel's receive times of the frames answered, so no clock read is added
            # before the send. Cycle frames need none: the cycle timer runs only when no
            # answer went out for 1.5 periods, and a withheld answer does not re-arm it.
            t = rx_t_s
            if t > self._token_t:
                gained = (t - self._token_t) / self.config.can.output_period_s
                self._tokens = min(OUTPUT_BURST, self._tokens + gained)
                self._token_t = t
            elif t < self._token_t - 1.0:  # the clock stepped back: start the refill again
                self._token_t = t
            if self._tokens < 1.0:  # a second answer within one period: withhold it
                self.metrics.output_withheld.inc()
                return
            self._tokens -= 1.0
        if self.config.daemon.listen_only:  # estimate and count, never transmit
            self._record(est, None)
            self._arm_tick(time.monotonic() + next_in * self._period_wall)
            return
        pipe = self.pipe
        if self._bus_fault_until != -math.inf and time.monotonic() >= self._bus_fault_until:
            self._bus_fault_until = -math.inf  # the hold after a bus-off or restart is over
        if self._bus_state == "bus_off" or self._bus_fault_until != -math.inf:
            est = Estimate(est.t_s, 0.0, False, Status.BUS_FAULT, speed_mps=est.speed_mps)
        try:
            payload = pipe.encoder.encode(est)
            raw = self._raw_tx
            if raw is not None and len(payload) <= 8:
                # straight onto python-can's raw socket: one syscall, no select, no Message
                raw.send(_FRAME.pack(pipe.output_can_id, len(payload), payload))
            else:
                msg = can.Message(
                    timestamp=self.clock.now(),
                    arbitration_id=pipe.output_id,
                    is_extended_id=pipe.output_extended,
                    data=payload,
                )
                bus.send(msg, timeout=0.0)
        except (can.CanError, OSError) as exc:  # BlockingIOError/ENOBUFS: tx queue full
            self._on_send_error(exc)
            self._arm_tick(time.monotonic() + next_in * self._period_wall)
            return
        except Exception as exc:
            self._pipeline_error("output", exc)
            self._arm_tick(time.monotonic() + next_in * self._period_wall)
            return
        mono = time.monotonic()
        self._last_sent_mono = mono
        self._arm_tick(mono + next_in * self._period_wall)
        self.frames_out += 1
        hot = self.metrics.hot
        hot.sent += 1
        if rx_t_s is not None:
            hot.observe_latency(max(0.0, (self.clock.at(mono) - rx_t_s) / self.clock.scale))
        self._record(est, payload, rx_t_s)

    def _record(self, est: Estimate, payload: bytes | None, rx_t_s: float | None = None) -> None:
        """The output's metrics and hooks (payload None: listen-only, nothing was sent)."""
        hot = self.metrics.hot
        hot.grade_deg = est.grade_deg if est.valid else 0.0
        hot.grade_std_deg = est.grade_std_deg if est.valid else 0.0
        hot.mass_kg = est.mass_kg
        hot.status = est.status
        hot.suspect = est.suspect
        hot.source = est.source if est.valid else -1
        self.last_output = est
        if self.on_output is not None and payload is not None:
            try:
                self.on_output(est, rx_t_s, payload)
            except Exception as exc:
                self._pipeline_error("output", exc)

    def _on_send_error(self, exc: BaseException) -> None:
        code = error_code(exc)
        if code == errno.ENOBUFS or code == errno.EAGAIN or "buffer full" in str(exc).lower():
            reason = "tx_queue_full"
        elif code in LINK_ERRNOS:
            reason = "bus_down"
        else:
            reason = "other"
        self.metrics.send_errors.labels(reason).inc()
        self._limit(
            "send_" + reason,
            logging.WARNING,
            "output frame dropped (%s): %s",
            reason,
            error_text(exc),
        )
        if reason == "bus_down":
            self._bus_lost(exc)

    @property
    def _period_wall(self) -> float:
        return self.config.can.output_period_s / self.clock.scale

    def _arm_tick(self, when_mono: float) -> None:
        """(Re)arm the cycle timer: it fires only if no frame went out until then."""
        if self._loop is None:
            return
        if self._tick_handle is not None:
            self._tick_handle.cancel()
        self._tick_handle = self._loop.call_at(when_mono, self._tick)

    def _tick(self) -> None:
        """The output cycle: a frame follows each estimate at once (which re-arms this
        timer 1.5 periods ahead, so a jittery input never doubles frames up); when none
        came, this sends the current status every period, valid or not."""
        self._tick_handle = None
        if self._stopping:
            return
        if self._bell is not None:
            self._pump()  # the frames that rang no bell (no speed frame came for a while)
            if self._tick_handle is not None:  # the pump sent a frame and re-armed the cycle
                return
        mono = time.monotonic()
        try:
            now = self.clock.at(mono)
            if self._release_held(now):
                return  # the held samples' estimate went out and re-armed the cycle
            if self.bus is not None:
                # the estimator runs the decoder's hold behind the bus (gradientd.can.codec)
                estimate = self.pipe.estimator.current(self.pipe.decoder.known_until(now))
                self._send(estimate, None, next_in=1.0)
            self._progress_seq += 1
        except Exception as exc:
            self._pipeline_error("output", exc)
        if self._tick_handle is None:
            self._arm_tick(mono + self._period_wall)

    def _release_held(self, t_s: float) -> bool:
        """The samples whose hold ended while no frame came (the decoder holds frames where
        a message has a counter): estimated now, the newest estimate sent. True if sent.

        Only on a bus quiet for a whole hold by the wall clock, with nothing queued: while
        frames come they release what is due themselves, and a frame still to be decoded
        may be the real one that contradicts a held forgery."""
        hold = self.pipe.decoder.hold_s
        if not hold or self._rxq or time.monotonic() - self._rx_mono < hold:
            return False
        samples = self.pipe.decoder.advance(t_s)
        if not samples:
            return False
        push = self.pipe.estimator.push
        newest: Estimate | None = None
        for sample in samples:
            self._last_sample_t[sample.signal] = sample.t_s
            try:
                est = push(sample)
            except Exception as exc:
                self._pipeline_error("estimate", exc)
                continue
            if est is not None:
                self.metrics.hot.estimates[est.status] += 1
                newest = est
        self._progress_seq += 1
        if not self._traffic:
            self._first_traffic()
        if newest is None:
            return False
        self._send(newest, None)
        return self._tick_handle is not None
