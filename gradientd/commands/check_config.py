"""Check configs, their DBC and signal map, and print what the daemon will read and send.

Loads each FILE exactly as `gradientd run` would (the same bounded loaders and the same
validation, so a config this accepts is one the daemon starts with) and prints, without
opening any bus:

  reads   each mapped message: CAN ID, name, length, cycle time, integrity (counter and
          checksum, or unprotected), and each input it feeds: DBC signal(s), unit
          conversion, gear codes, staleness timeout
  sends   the output frame (ID, name, length, period), or nothing when listen-only
  bus     interface and channel; where /metrics is served
  state   the learned-state file (methods robust, fusion): what a start would do with
          it (restore, ignore, or set a bad one aside)

With --log RECORDING (any log `gradientd replay` reads; repeat for several), the mapping
is checked against a drive of the car (gradientd.commissioning): cycle times, counters and
checksums, DBC ranges, each input's sign and scale, the gear codes, final drive and tyre
radius; each finding is one line with its fix, and --write-config OUT writes the config
with those fixes (comments and order kept; what changed listed at its top).

FILE defaults to what `gradientd run` uses: $GRADIENTD_CONFIG, else
/etc/gradientd/gradientd.yaml. `gradientd:NAME.yaml` names a config bundled with gradientd.
With several files each gets its verdict line only: `FILE: OK` on stdout, or the error on
stderr (--log checks one config: with several it is a usage error, exit 64).
Exit status: 0 every config is valid (and, with --log, nothing found), 65 --log found
something, 66 a log cannot be read, 69 a config needs an optional package that is not
installed (the line names its extra), 78 a config is not valid (one line naming the file,
line and key). A config whose `vehicle:` section is not complete yet (a first mapping of a
car) has its CAN side checked and printed all the same, with the vehicle keys still
missing (exit 78).

Examples:
  gradientd check-config /etc/gradientd/gradientd.yaml
  gradientd check-config gradientd:jaguar-xkr.yaml
  gradientd check-config my-car.yaml --log track.log --write-config my-car.fixed.yaml
  gradientd check-config configs/*.yaml
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "files",
        nargs="*",
        metavar="FILE",
        help="configs to check (default: $GRADIENTD_CONFIG, else /etc/gradientd/gradientd.yaml)",
    )
    parser.add_argument(
        "--config", metavar="FILE", dest="config_opt", help="the same as FILE (as for run)"
    )
    parser.add_argument(
        "--quiet", "-q", action="store_true", help="print only the one-line verdict"
    )
    parser.add_argument(
        "--log", action="append", dest="logs", metavar="RECORDING",
        help="check the mapping against this recording of the car (candump, ASC, BLF, "
        "TRC; repeat for several): each finding one line with its fix",
    )  # fmt: skip
    parser.add_argument(
        "--write-config", metavar="OUT",
        help="with --log: write the config with the fixes applied to OUT",
    )  # fmt: skip


def _ms(seconds: float | None) -> str:
    if seconds is None:
        return "no cycle time in the DBC"
    return f"every {seconds * 1e3:g} ms"


def _id(frame_id: int, extended: bool) -> str:
    return f"0x{frame_id:08X}" if extended else f"0x{frame_id:03X}"


def listen_only(config: Any) -> bool:
    """Whether the daemon will never transmit on this config (bring-up on a new car)."""
    daemon = getattr(config, "daemon", None)
    return bool(getattr(daemon, "listen_only", False))


def _integrity(config: Any, message: Any) -> str:
    """What protects the message and why (gradientd.can.integrity_section, field_names)."""
    label = config.can.protection_label(message.name)
    why = config.can.protection_reasons.get(message.name, "")
    if config.can.protections.get(message.name) is None:
        if label.endswith("(dbc)"):
            return f"unprotected ({why or 'no counter or checksum in the DBC'})"
        return f"UNPROTECTED ({why or 'declared in the config'}: counter and checksum not checked)"
    return f"integrity {label} ({why})"


def _gear(code: int) -> str:
    from gradientd.samples import Gear

    try:
        return Gear(int(code)).name.lower()
    except ValueError:
        return str(int(code))


def _values(values: Any) -> str:
    return "/".join(f"{v:g}" for v in sorted(values))


def _source(src: Any, staleness_s: float | None) -> str:
    """One input: its signals and every form applied (the order the decoder applies them)."""
    signals = ", ".join(src.dbc_signals)
    if len(src.dbc_signals) > 1:
        signals = f"mean({signals})"
    if src.subtract is not None:
        signals = f"{signals} - {src.subtract}"
    forms = []
    if src.gear_codes is not None:
        codes = ", ".join(f"{k}->{_gear(v)}" for k, v in sorted(src.gear_codes.items()))
        forms.append(f"gear codes {codes}")
    elif src.pressed_values is not None:
        forms.append(f"pressed when {_values(src.pressed_values)}")
    else:
        if src.scale != 1.0 or src.scale_by is not None:
            forms.append(f"x {src.scale:.6g}" + (f" x {src.scale_by}" if src.scale_by else ""))
        if src.offset != 0.0:
            forms.append(f"{src.offset:+.6g}")
    if src.sign_signal is not None:
        forms.append(f"negated when {src.sign_signal} is {_values(src.negative_values)}")
    if src.valid_signal is not None:
        if src.valid_values is not None:
            forms.append(f"valid when {src.valid_signal} is {_values(src.valid_values)}")
        else:
            bad = _values(src.invalid_values or ())
            forms.append(f"invalid when {src.valid_signal} is {bad}")
    if src.shift_signal is not None:
        forms.append(f"shifting when {src.shift_signal} is {_values(src.shift_values)}")
    if src.mux_signal is not None:
        forms.append(f"on {src.mux_signal} page {'/'.join(str(i) for i in sorted(src.mux_ids))}")
    if src.per_wheel:
        forms.append("per wheel")
    how = ", ".join(forms) or "as is"
    stale = "" if staleness_s is None else f"; stale after {staleness_s:g} s"
    return f"{src.signal.value:<15} <- {signals} ({how}{stale})"


def describe(config: Any) -> list[str]:
    """What the daemon reads and sends with this config, one line each."""
    c = config.can
    db = c.db
    lines = [f"dbc     {c.dbc_path} ({len(db.messages)} messages)"]
    if len(c.dbc_files) > 1:  # several files, or includes (gradientd.can.dbc_sources)
        lines.append(f"        with {', '.join(Path(f).name for f in c.dbc_files[1:])}")
    if c.output_dbc_path is not None and c.output_dbc_path != c.dbc_path:
        lines.append(f"        output frame from {c.output_dbc_path}")
    lo = listen_only(config)
    lines.append(
        f"bus     {c.interface} {c.channel}; "
        + ("LISTEN-ONLY: never transmits" if lo else "transmits the output frame")
    )
    messages = list(config.signals.messages.values())
    lines.append(f"reads   {len(messages)} messages (kernel filters pass exactly these IDs):")
    for mm in sorted(messages, key=lambda m: m.frame_id):
        message = db.get_message_by_name(mm.name)
        lines.append(
            f"  {_id(mm.frame_id, mm.is_extended)} {mm.name}: {mm.length} bytes, "
            f"{_ms(mm.cycle_time_s)}, {_integrity(config, message)}"
        )
        for src in mm.sources:
            lines.append("      " + _source(src, config.signals.staleness_s.get(src.signal)))
    if c.dbc_skipped:
        n = len(c.dbc_skipped)
        lines.append(f"skipped {n} DBC message(s) that cannot be used (none mapped):")
        lines.extend(f"        {line}" for line in c.dbc_skipped)
    unmapped = sorted(s.value for s in _all_inputs() - set(config.signals.mapped))
    if unmapped:
        lines.append(f"        not mapped: {', '.join(unmapped)}")
    out = c.output_database.get_message_by_name(c.output_message)
    if lo:
        lines.append(f"sends   nothing (listen-only; would send {c.output_message})")
    else:
        lines.append(
            f"sends   {_id(out.frame_id, bool(out.is_extended_frame))} {out.name}: "
            f"{out.length} bytes, after every estimate and at least every "
            f"{c.output_period_s * 1e3:g} ms"
        )
    m = config.metrics
    if m.enabled:
        host = f"[{m.address}]" if ":" in m.address else m.address
        lines.append(f"metrics http://{host}:{m.port}/metrics")
    else:
        lines.append("metrics off")
    est = config.estimator
    if est is not None:  # None: the CAN side checked alone (check_mapping)
        lines.append(
            f"estimator method {est.method}, model {est.model}, speed gate "
            f"{est.speed_gate_mps:g} m/s"
        )
        state = _state(config)
        if state is not None:
            lines.append(state)
    return lines


def _state(config: Any) -> str | None:
    """What a start would do with the learned-state file (read only: nothing is renamed)."""
    import time

    from gradientd.estimation import make_estimator
    from gradientd.service.state import StateStore

    store = StateStore(config.state, config.vehicle, config.estimator.method)
    if not store.learns(make_estimator(config.vehicle, config.estimator)):
        return None
    verdict, _, reason = store.inspect(time.time())
    where = store.path if store.path is not None else "-"
    what = {
        "none": reason,
        "restore": f"restored at start ({reason})",
        "ignore": f"ignored at start ({reason}); the next save replaces it",
        "set aside": f"BAD, set aside at start as {where}.bad-<time> ({reason}); the "
        "daemon then starts from the config's priors",
    }[verdict]
    return f"state   {where}: {what}"


def _all_inputs() -> set[Any]:
    from gradientd.samples import Signal

    return set(Signal)


def run(args: argparse.Namespace) -> int:
    import sys

    from gradientd.commands._checks import config_path
    from gradientd.commands.exits import UsageError, error_line
    from gradientd.config import daemon_config_path, load_config
    from gradientd.validate import ConfigError

    if args.files and args.config_opt:
        raise UsageError("give the configs as FILE ... or one --config FILE, not both")
    given = args.files or ([args.config_opt] if args.config_opt else [])
    if args.write_config and not args.logs:
        raise UsageError("--write-config needs --log RECORDING (the drive it corrects from)")
    if args.logs and len(given) > 1:
        raise UsageError(
            f"--log checks one config against its car's recording; {len(given)} configs given"
        )
    if len(given) <= 1:  # one config: the verdict and what it reads and sends
        path = daemon_config_path(config_path(given[0]) if given else None)
        try:
            config = load_config(path)  # ConfigError -> one line, exit 78 (commands.cli)
        except ConfigError as exc:
            if not (exc.key or "").startswith("vehicle"):
                raise
            return _mapping_only(path, exc, args.quiet)
        print(f"{path}: OK")
        if not args.quiet:
            for line in describe(config):
                print(line)
        if args.logs:
            from gradientd.commands._commission import check_log

            return check_log(path, config, args.logs, args.write_config, args.quiet)
        return 0
    worst = 0
    for value in given:  # several: one verdict line each, the worst exit status
        try:
            path = config_path(value)
            load_config(path)
        except ConfigError as exc:
            code, line = error_line("check-config", exc)
            print(line, file=sys.stderr, flush=True)
            worst = max(worst, code)
            continue
        print(f"{path}: OK", flush=True)
    return worst


def _mapping_only(path: Any, vehicle_error: Any, quiet: bool) -> int:
    """A config whose vehicle is not complete yet (a first mapping): check the CAN side on
    its own, print it, and say what the vehicle still lacks; exit 78 all the same (the
    daemon refuses the config until then)."""
    from gradientd.commands.exits import EX_CONFIG
    from gradientd.config import check_mapping

    check = check_mapping(path)  # a problem of the CAN side: its own one-line error
    missing = ", ".join(check.vehicle_missing)
    print(f"{path}: the can: and signals: mapping is OK; the vehicle: section is not complete")
    if not quiet:
        for line in describe(check):
            print(line)
    if missing:
        print(f"vehicle missing {missing}: `gradientd run` refuses the config until they are "
              "given (the car's published data; configs/*.yaml cite their sources)")  # fmt: skip
    else:
        print(f"vehicle {vehicle_error}")
    return EX_CONFIG
