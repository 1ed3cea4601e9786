"""The gradientd service: CAN frames in, streaming estimate, gradient frame out, metrics.

One thread, one asyncio loop. Sockets are watched with ``loop.add_reader`` (not
can.Notifier, which hangs when the interface goes down, python-can issue 1865); each
wake-up reads the queued frames into a bounded queue, decodes them (FrameDecoder),
pushes the samples through the streaming estimator and sends the output frame at once,
so the rx-to-tx latency is one pass through Python. A cycle timer keeps the output frame
coming with the current status when no estimate came (no input -> INPUT_MISSING / STALE).

On SocketCAN the loop does not wake for every mapped frame: it sleeps on a "doorbell"
socket that passes only the speed message (each speed frame makes an estimate) and error
frames, and then reads everything queued on the bus socket in one recvmmsg(2), oldest
first (gradientd.can.socket_reader). The other inputs wait in the kernel's queue until
the next speed frame or output cycle; that is 7x fewer wake-ups, and on a small box the
cost of the live path is wake-ups and syscalls, not Python.

The daemon covers python-can's gaps itself: a socket error (ENETDOWN when the link goes
down, ENODEV when it is deleted) closes the bus and it is reopened every
``reconnect_interval_s`` once the link is back; a send that fails (ENOBUFS: tx queue full)
is counted and the frame dropped, never retried or queued; CAN error frames are
subscribed to (CAN_RAW_ERR_FILTER) and counted by class, and bus-off is reported as
BUS_FAULT. An exception anywhere in the pipeline is counted, logged on one line (rate
limited) and the pipeline goes on.

The code is split by seam, one file each, every one a mixin of Daemon (gradientd.service.base
holds the state they share and says how they fit together): bus.py opens, loses and
reopens the bus; intake.py reads frames into the receive queue; estimation_loop.py decodes
and estimates; output.py sends the output frame and runs the cycle timer; reload.py
handles SIGHUP; lifecycle.py starts, talks to systemd, handles signals and shuts down.
What one config builds is pipeline.py's, the time base clock.py's, the error lines
errors.py's.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import can

from gradientd.config import Config
from gradientd.samples import Estimate
from gradientd.service.base import DaemonBase
from gradientd.service.bus import BusConnection
from gradientd.service.clock import Clock
from gradientd.service.estimation_loop import EstimationLoop
from gradientd.service.intake import FrameIntake
from gradientd.service.lifecycle import Lifecycle
from gradientd.service.metrics import DaemonMetrics
from gradientd.service.notify import Notifier
from gradientd.service.output import OutputSender
from gradientd.service.pipeline import Overrides, build_pipeline, default_estimator
from gradientd.service.reload import Reloader


class Daemon(
    Lifecycle, Reloader, OutputSender, EstimationLoop, FrameIntake, BusConnection, DaemonBase
):
    """`gradientd run`: see the module docstring. Create, then `await run()`; `stop()` and
    `reload()` may be called from any thread."""

    def __init__(
        self,
        config: Config,
        *,
        overrides: Overrides | None = None,
        notifier: Notifier | None = None,
        clock: Clock | None = None,
        bus_factory: Callable[[Config], can.BusABC] | None = None,
        estimator_factory: Callable[..., Any] = default_estimator,
        install_signal_handlers: bool = True,
    ) -> None:
        self.overrides = overrides or Overrides()
        self.config = self.overrides.apply(config)
        self.notifier = notifier or Notifier()
        self.clock = clock or Clock()
        self.metrics = DaemonMetrics()
        self._bus_factory = bus_factory
        self._estimator_factory = estimator_factory
        self._install_signals = install_signal_handlers
        self.pipe = build_pipeline(self.config, estimator_factory)
        # What the estimator learned online (mass, offsets) lasts across restarts (issue #13)
        self._learned = self._restore_learned()
        # Called after each output frame was sent: (estimate, rx time of the speed frame it
        # answers or None for a cycle frame, payload). For the demo and tests.
        self.on_output: Callable[[Estimate, float | None, bytes], None] | None = None
        self._init_state()
