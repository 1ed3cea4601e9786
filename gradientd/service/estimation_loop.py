"""The estimation loop (EstimationLoop): receive queue -> FrameDecoder -> Estimator.

`_drain` takes the queued frames in arrival order, at most `daemon.rx_batch_frames` per
call: error frames to FrameIntake._on_error_frame, RTR frames skipped, the rest counted
per message and decoded (gradientd.can.codec.FrameDecoder: frame -> Samples, rejects
counted by reason, never raises), each Sample pushed through the streaming estimator
(the very code replay and the tests run), and the newest Estimate of the batch handed to
the output (OutputSender._send). An exception in decode or estimate is counted, logged
(rate limited) and that frame or sample skipped. `_check_clock_step` (every second)
restarts the estimator when the wall clock steps. Until a config's first
`daemon.commissioning_after_s` of driving, each frame is also kept for its one-shot
commissioning (`_commission_tick`: handed to the worker thread, which logs the findings;
gradientd.commissioning.live).
"""

from __future__ import annotations

import logging
import math
import time

from gradientd.can.socket_reader import (
    CAN_EFF_FLAG,
    CAN_EFF_MASK,
    CAN_ERR_FLAG,
    CAN_RTR_FLAG,
    CAN_SFF_MASK,
)
from gradientd.samples import Estimate
from gradientd.service.base import DaemonBase
from gradientd.service.worker import WorkerUnavailable

log = logging.getLogger("gradientd")


class EstimationLoop(DaemonBase):
    """The Daemon's pipeline from the receive queue to the output."""

    def _drain(self) -> None:
        """Decode, estimate and publish what is queued (a bounded batch per call)."""
        self._wake_pending = False
        if self._thread_drops:
            self.metrics.queue_dropped.inc(self._thread_drops)
            self._thread_drops = 0
        q = self._rxq
        if not q or self._stopping:
            return
        self._rx_mono = time.monotonic()  # frames came (the hold's quiet-bus release)
        pipe = self.pipe
        decode = pipe.decoder.decode
        push = pipe.estimator.push
        names = pipe.names
        hot = self.metrics.hot
        received = hot.received
        estimates = hot.estimates
        last_seen = self._last_sample_t
        newest: Estimate | None = None
        newest_rx_t = 0.0
        decoded_any = progressed = False
        budget = self.config.daemon.rx_batch_frames
        keep = self._commission_keep  # frames for the one-shot commissioning, until it runs
        while q and budget:
            budget -= 1
            t_s, can_id, data = q.popleft()
            if can_id & CAN_ERR_FLAG:
                self._on_error_frame(can_id, data)
                continue
            if can_id & CAN_RTR_FLAG:
                continue
            ext = bool(can_id & CAN_EFF_FLAG)
            fid = can_id & (CAN_EFF_MASK if ext else CAN_SFF_MASK)
            self.frames_in += 1
            received[names.get((fid, ext), "unmapped")] += 1
            if keep is not None:
                keep((t_s, fid, ext, data))
            try:
                samples = decode(fid, data, t_s, ext)
            except Exception as exc:
                self._pipeline_error("decode", exc)
                continue
            for sample in samples:
                decoded_any = True
                last_seen[sample.signal] = sample.t_s
                try:
                    est = push(sample)
                except Exception as exc:
                    self._pipeline_error("estimate", exc)
                    continue
                progressed = True
                if est is not None:
                    estimates[est.status] += 1
                    newest = est
                    newest_rx_t = t_s
        if progressed:  # the estimator took a sample: the pipeline moves
            self._progress_seq += 1
        if decoded_any and not self._traffic:
            self._first_traffic()
        if newest is not None:
            if keep is not None:
                self._commission_tick(newest)
            self._send(newest, newest_rx_t)
        if q and self._loop is not None and not self._wake_pending:
            self._wake_pending = True
            self._loop.call_soon(self._drain)

    def _commission_tick(self, est: Estimate) -> None:
        """Count driving time; once there is enough, hand the frames to the worker thread
        for the one-shot commissioning (gradientd.commissioning.live), which logs."""
        c = self._commission
        if c is None or not c.moving(est.t_s, est.speed_mps):
            return
        frames = c.take()
        self._commission_keep = None

        def done(result: object, exc: BaseException | None) -> None:  # on the worker
            if exc is not None:
                log.warning("commissioning: the check failed: %s: %s", type(exc).__name__, exc)

        try:
            self._worker.submit(lambda: c.run(frames), done)
        except WorkerUnavailable as exc:
            log.warning("commissioning: no worker thread (%s): not checked", exc)

    def _check_clock_step(self) -> None:
        """A stepped wall clock (NTP, RTC) would make new frames look out of order or stale
        for as long as the step: restart the estimator instead."""
        step = self.clock.resync()
        if abs(step) > 1.0:
            log.warning("wall clock stepped by %+.1f s; estimator restarted", step)
            self.pipe.estimator = self._estimator_factory(
                self.config.vehicle, self.config.estimator
            )
            self._last_sample_t.clear()
            self._token_t = -math.inf
