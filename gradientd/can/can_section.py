"""The `can:` section: which DBC (and output DBC), the bus, and the whole mapping checked.

`parse_can` validates the `can:` and `signals:` sections against the DBC they name and
returns the `CanSettings` and `SignalMap` (gradientd.can.mapping). `can.dbc` names one DBC
or a list: a path relative to the config, `gradientd:NAME.dbc` (bundled) or
`opendbc:NAME.dbc` (the installed opendbc package, its generated DBCs too), read and merged
by gradientd.can.dbc_sources; the messages the config uses must be among those that load
strictly.
"""

from __future__ import annotations

import logging
from pathlib import Path

from gradientd.can.dbc import DbcFile
from gradientd.can.dbc_sources import DbcSource, OpendbcMissing, SourceError, load, resolve
from gradientd.can.forms import SIGNAL_ALIASES, SignalSource
from gradientd.can.integrity import ProtectionSpec
from gradientd.can.integrity_section import parse_integrity, protection
from gradientd.can.mapping import CanSettings, MessageMapping, SignalMap
from gradientd.can.ranges import parse_ranges
from gradientd.can.signals_section import (
    MAX_STALENESS_S,
    cycle_time_s,
    input_timeout,
    message_sanity,
    parse_source,
    required_inputs,
    used_at,
)
from gradientd.samples import Signal
from gradientd.validate import ConfigError, MissingPackage, Section
from gradientd.validate import close_hint as _close

log = logging.getLogger("gradientd")

MIN_OUTPUT_PERIOD_S = 0.001
MAX_OUTPUT_PERIOD_S = 1.0


def _sources(sec: Section, config_dir: Path, key: str) -> tuple[DbcSource, ...]:
    """The DBC files `can.<key>` names: one name or a list (gradientd.can.dbc_sources)."""
    out = []
    for value in sec.strings(key):
        try:
            out.append(resolve(value, config_dir))
        except OpendbcMissing as exc:
            raise MissingPackage(
                str(exc), file=sec.file, line=sec.line_of(key), key=sec.key_path(key)
            ) from None
        except SourceError as exc:
            raise sec.error(key, str(exc)) from None
    return tuple(out)


def _load(sec: Section, key: str, sources: tuple[DbcSource, ...]) -> DbcFile:
    try:
        return load(sources)
    except ConfigError as exc:
        # Keep cantools' message and line, and say which config key pointed there.
        raise ConfigError(
            f"{exc.message} (from {sec.key_path(key)} in {sec.file}:{sec.line_of(key)})",
            file=exc.file,
            line=exc.line,
        ) from None


def _files(dbc: DbcFile) -> tuple[Path, ...]:
    return tuple(Path(f) for f in dict.fromkeys((str(dbc.path), *dbc.includes)))


def parse_can(
    can_section: Section, signals_section: Section, config_dir: str | Path
) -> tuple[CanSettings, SignalMap]:
    """Validate the `can:` and `signals:` sections against the DBC they name."""
    sec = can_section
    config_dir = Path(config_dir)
    dbc_sources = _sources(sec, config_dir, "dbc")
    dbc = _load(sec, "dbc", dbc_sources)
    dbc_path = dbc.path
    db = dbc.db
    interface = sec.string("interface", "socketcan")
    channel = sec.raw("channel", "can0")
    if isinstance(channel, int) and not isinstance(channel, bool):
        channel = str(channel)  # e.g. `channel: 0` for vector/pcan-style interfaces
    if not isinstance(channel, str) or not channel:
        raise sec.error("channel", f"expected a channel name such as can0, got {channel!r}")
    output_message = sec.string("output_message", "GRADIENTD_OUTPUT")
    # The output frame may live in another DBC than the car's (gradientd's own).
    if "output_dbc" in sec:
        output_dbc = _load(sec, "output_dbc", _sources(sec, config_dir, "output_dbc"))
        output_dbc_path = output_dbc.path
        where = "output_dbc"
    else:
        sec.mark_used("output_dbc")
        output_dbc_path, output_dbc, where = dbc_path, dbc, "dbc"
    output_db = output_dbc.db
    if output_message in output_dbc.skipped:
        raise output_dbc.error(output_message, used_at(sec, "output_message"))
    out_names = [m.name for m in output_db.messages]
    if output_message not in out_names:
        hint = _close(output_message, out_names)
        if where == "dbc" and not hint:
            hint = " (set can.output_dbc: gradientd:gradientd.dbc for gradientd's own frame)"
        raise sec.error(
            "output_message", f"message {output_message!r} is not in the {where} DBC{hint}"
        )
    out_msg = output_db.get_message_by_name(output_message)
    out_signals = {s.name for s in out_msg.signals}
    for needed in ("RoadGradient", "GradientStatus"):
        if needed not in out_signals:
            raise sec.error("output_message", f"message {output_message} has no {needed} signal")
    message_sanity(sec, "output_message", out_msg, "the output message")
    out_key = (out_msg.frame_id, bool(out_msg.is_extended_frame))
    if output_db is not db:
        for m in db.messages:
            if (m.frame_id, bool(m.is_extended_frame)) == out_key:
                raise sec.error(
                    "output_dbc",
                    f"the output frame's ID {out_msg.frame_id:#x} is {m.name}'s in the car's DBC",
                )
    output_period_s = sec.number(
        "output_period_s", 0.02, ge=MIN_OUTPUT_PERIOD_S, le=MAX_OUTPUT_PERIOD_S
    )
    integrity = parse_integrity(sec, dbc)
    ranges = parse_ranges(sec, db)
    cycles = sec.number("staleness_cycles", 5.0, ge=1.0, le=100.0)
    min_s = sec.number("staleness_min_s", 0.1, gt=0.0, le=MAX_STALENESS_S)
    default_s = sec.number("staleness_default_s", 1.0, gt=0.0, le=MAX_STALENESS_S)
    sec.finish()

    sources: dict[Signal, SignalSource] = {}
    staleness: dict[Signal, float] = {}
    mapped_at: dict[str, ConfigError] = {}
    valid = [s.value for s in Signal] + list(SIGNAL_ALIASES)
    for key in tuple(signals_section.keys()):
        if key not in valid:
            raise signals_section.error(key, f"unknown input{_close(str(key), valid)}")
    for alias, target in SIGNAL_ALIASES.items():
        if alias in signals_section and target.value in signals_section:
            raise signals_section.error(alias, f"{alias} is {target.value}: map only one")
    for signal in Signal:
        alias_key = next((a for a, t in SIGNAL_ALIASES.items() if t is signal), None)
        key = signal.value
        if alias_key is not None and alias_key in signals_section:
            key = alias_key
        sub = signals_section.optional_section(key)
        if sub is None:
            continue
        src = parse_source(sub, signal, dbc)
        message = db.get_message_by_name(src.message)
        if src.message == output_message and output_db is db:
            raise sub.error(
                "message", f"{src.message} is the output message: gradientd never reads its own"
            )
        if (message.frame_id, bool(message.is_extended_frame)) == out_key:
            raise sub.error(
                "message",
                f"{src.message} has the output message's ID {out_msg.frame_id:#x}: gradientd "
                "would read its own frames",
            )
        message_sanity(sub, "message", message, "message")
        mapped_at.setdefault(src.message, sub.error("message", ""))
        staleness[signal] = input_timeout(
            sub, signal, cycle_time_s(message), cycles, min_s, default_s, src.message
        )
        sub.finish()
        sources[signal] = src
    signals_section.finish()
    required_inputs(signals_section, sources)
    if Signal.TURBINE_SPEED in sources and Signal.TC_SLIP in sources:
        raise signals_section.error("tc_slip", "map either turbine_speed or tc_slip, not both")

    by_message: dict[str, list[SignalSource]] = {}
    for src in sources.values():
        by_message.setdefault(src.message, []).append(src)
    messages = {}
    for name, srcs in by_message.items():
        m = db.get_message_by_name(name)
        messages[name] = MessageMapping(
            name=name,
            frame_id=m.frame_id,
            is_extended=bool(m.is_extended_frame),
            length=m.length,
            cycle_time_s=cycle_time_s(m),
            sources=tuple(srcs),
        )
    protections: dict[str, ProtectionSpec] = {}
    unprotected: dict[str, str] = {}
    reasons: dict[str, str] = {}
    for name in messages:
        spec, kind, why = protection(integrity, db.get_message_by_name(name), mapped_at[name])
        if spec is None:
            unprotected[name] = kind
        else:
            protections[name] = spec
        reasons[name] = why
    if integrity.messages is not None:
        integrity.messages.mark_used(*integrity.messages.keys())
    used = set(messages) | ({output_message} if output_dbc is dbc else set())
    loaded = [(dbc, used)] + ([(output_dbc, {output_message})] if output_dbc is not dbc else [])
    for one, uses in loaded:
        if warning := one.warning(uses):
            log.warning("%s", warning)
        for line in one.details(uses):
            log.debug("skipped: %s", line)
    settings = CanSettings(
        dbc_path=dbc_path,
        db=db,
        dbc_files=_files(dbc),
        output_dbc_files=_files(output_dbc),
        dbc_skipped=tuple(line for one, uses in loaded for line in one.details(uses)),
        output_dbc_path=output_dbc_path,
        output_db=output_db,
        interface=interface,
        channel=channel,
        output_message=output_message,
        output_period_s=output_period_s,
        protections=protections,
        unprotected=unprotected,
        protection_reasons=reasons,
        ranges=ranges,
    )
    smap = SignalMap(messages=messages, staleness_s=staleness, mapped=frozenset(sources))
    return settings, smap
