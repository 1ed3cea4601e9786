"""What one config builds for the daemon: decoder, estimator and encoder (`Pipeline`),
the command line's `Overrides` applied to the config first.

The Daemon builds one at start; a reload (gradientd.service.reload) builds the next on
the worker thread and swaps it in whole, and `Pipeline.bus_key` says whether the bus must
be reopened for it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

from gradientd.can.codec import FrameDecoder, OutputEncoder
from gradientd.can.socket_reader import CAN_EFF_FLAG
from gradientd.config import Config
from gradientd.validate import ConfigError


def default_estimator(vehicle: Any, settings: Any) -> Any:
    """The configured streaming estimator (gradientd.estimation.make_estimator)."""
    from gradientd.estimation import make_estimator

    return make_estimator(vehicle, settings)


@dataclass(frozen=True)
class Overrides:
    """Command-line values that win over the config, on start and on every reload."""

    interface: str | None = None
    channel: str | None = None
    metrics_address: str | None = None
    metrics_port: int | None = None
    metrics_enabled: bool | None = None
    output_period_s: float | None = None
    listen_only: bool | None = None

    def apply(self, config: Config) -> Config:
        can_s = config.can
        if self.interface is not None:
            can_s = replace(can_s, interface=self.interface)
        if self.channel is not None:
            can_s = replace(can_s, channel=self.channel)
        if self.output_period_s is not None:
            can_s = replace(can_s, output_period_s=self.output_period_s)
        m = config.metrics
        if self.metrics_address is not None:
            m = replace(m, address=self.metrics_address)
        if self.metrics_port is not None:
            m = replace(m, port=self.metrics_port)
        if self.metrics_enabled is not None:
            m = replace(m, enabled=self.metrics_enabled)
        d = config.daemon
        if self.listen_only is not None:
            d = replace(d, listen_only=self.listen_only)
        return replace(config, can=can_s, metrics=m, daemon=d)


class Pipeline:
    """Decoder, estimator and encoder built from one config; replaced whole on reload."""

    def __init__(self, config: Config, estimator_factory: Callable[..., Any]) -> None:
        self.config = config
        self.decoder = FrameDecoder(config.can.db, config.signals, can_settings=config.can)
        self.encoder = OutputEncoder(config.can.db, config.can)
        self.estimator = estimator_factory(config.vehicle, config.estimator)
        self.names = {(m.frame_id, m.is_extended): m.name for m in config.signals.messages.values()}
        self.output_id = self.encoder.frame_id
        self.output_extended = self.encoder.is_extended
        self.output_can_id = self.output_id | (CAN_EFF_FLAG if self.output_extended else 0)

    def bus_key(self) -> tuple:
        c = self.config
        filters = tuple(sorted((f["can_id"], f["can_mask"]) for f in c.signals.receive_filters()))
        return (
            c.can.interface,
            c.can.channel,
            filters,
            c.daemon.error_frames,
            c.daemon.rcvbuf_bytes,
        )


def build_pipeline(config: Config, estimator_factory: Callable[..., Any] | None = None) -> Pipeline:
    """The decoder, estimator and encoder a config gives, or a ConfigError (exit 78).

    A config that validates but cannot be built (a value no check foresaw) is a config
    problem too: one line, exit 78 at start, "reload refused" on SIGHUP. check-config
    calls this to prove a config would run."""
    try:
        return Pipeline(config, estimator_factory or default_estimator)
    except ConfigError:
        raise
    except Exception as exc:
        raise ConfigError(
            f"cannot build the pipeline: {type(exc).__name__}: {exc}", file=config.path
        ) from exc


def decoder_rejects(decoder: FrameDecoder) -> list[tuple[str, str, int]]:
    """(message, reason, count) rows from the decoder's reject counters."""
    return [(str(k[0]), str(k[1]), int(v)) for k, v in list(decoder.rejects.items())]
