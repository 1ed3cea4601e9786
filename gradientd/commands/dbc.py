"""List a DBC's messages and signals as gradientd loads them (generated opendbc DBCs too).

For mapping a car (README "Map your car", step 1): the DBC as a config names it (a path,
`gradientd:NAME.dbc`, `opendbc:NAME.dbc` including the generated `*_generated.dbc`), read
by the very loader the config uses: includes followed, several files merged, broken
messages skipped with why (where `cantools dump` stops on the whole file). One line per
message: ID, name, length, cycle time, the counter and checksum gradientd finds in it (and
by which naming convention); with -m, each signal: bits, byte order, sign, scale, offset,
range, unit, value table.

Examples:
  gradientd dbc opendbc:toyota_nodsu_pt_generated.dbc
  gradientd dbc opendbc:vw_mqb.dbc -m ESP_21 -m ESP_05
  gradientd dbc powertrain.dbc chassis.dbc --skipped
Exit status: 0; 78 a DBC that cannot be loaded; 64 a message the DBC does not have (or an
unknown bundled or opendbc name); 66 a DBC file that does not exist; 69 an `opendbc:` name
without the opendbc package (pip install 'gradientd[cars]').
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path
from typing import Any


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("dbc", nargs="+", metavar="DBC", help="a DBC as can.dbc names it")
    parser.add_argument(
        "-m", "--message", action="append", default=[], metavar="NAME",
        help="print this message's signals (repeatable)",
    )  # fmt: skip
    parser.add_argument(
        "--skipped", action="store_true", help="also list the messages that cannot be used"
    )


def _id(m: Any) -> str:
    return f"0x{m.frame_id:08X}" if m.is_extended_frame else f"0x{m.frame_id:03X}"


def _fields(m: Any) -> str:
    from gradientd.can.field_names import why
    from gradientd.can.integrity import SchemeError, detect_fields

    try:
        counter, checksum = detect_fields(m)
    except SchemeError as exc:
        return f"integrity fields unclear: {exc}"
    parts = []
    for role, names in (("counter", counter), ("checksum", checksum)):
        if names:
            parts.append(f"{role} {'+'.join(names)} ({why(m, names[0])})")
    return "; ".join(parts) or "no counter or checksum"


def message_line(m: Any) -> str:
    cycle = f"every {m.cycle_time:g} ms" if m.cycle_time else "no cycle time"
    return f"{_id(m)} {m.name}: {m.length} bytes, {cycle}; {_fields(m)}"


def signal_line(s: Any) -> str:
    order = "Motorola" if s.byte_order == "big_endian" else "Intel"
    kind = "float" if s.is_float else ("signed" if s.is_signed else "unsigned")
    bounds = s.minimum is not None and s.maximum is not None
    rng = f"[{s.minimum:g}|{s.maximum:g}]" if bounds else ""
    mux = f" mux page {sorted(s.multiplexer_ids)}" if s.multiplexer_ids else ""
    if s.is_multiplexer:
        mux = " multiplexer"
    line = (
        f"    {s.name}: bit {s.start}, {s.length} bits {order} {kind}, x {s.scale:g} "
        f"{s.offset:+g} {rng} {s.unit or 'no unit'!r}{mux}"
    )
    if s.choices:
        shown = ", ".join(f"{int(k)}={v}" for k, v in sorted(s.choices.items())[:16])
        line += f"; values {shown}" + (" ..." if len(s.choices) > 16 else "")
    return line


def run(args: argparse.Namespace) -> int:
    from gradientd.can.dbc_sources import DbcNotFound, OpendbcMissing, SourceError, load, resolve
    from gradientd.commands.exits import NoInput, Unavailable, UsageError
    from gradientd.validate import close_hint

    logging.getLogger("gradientd").setLevel(logging.ERROR)  # the listing says what is skipped
    try:
        sources = [resolve(name, Path.cwd()) for name in args.dbc]
    except OpendbcMissing as exc:  # a missing extra: 69
        raise Unavailable(str(exc)) from None
    except DbcNotFound as exc:  # a missing file: 66
        raise NoInput(str(exc)) from None
    except SourceError as exc:
        raise UsageError(str(exc)) from None
    dbc = load(sources)  # ConfigError: one line, exit 78
    files = [str(dbc.path), *dbc.includes]
    usable = [m for m in dbc.db.messages if m.name not in dbc.skipped]
    print(f"{' + '.join(Path(f).name for f in files)}: {len(usable)} messages usable, "
          f"{len(dbc.skipped)} skipped")  # fmt: skip
    names = {m.name: m for m in dbc.db.messages}
    for wanted in args.message:
        if wanted not in names and wanted not in dbc.skipped:
            raise UsageError(f"no message {wanted!r} in the DBC{close_hint(wanted, names)}")
    shown = [names[n] for n in args.message if n in names] or sorted(
        usable, key=lambda m: (m.is_extended_frame, m.frame_id)
    )
    for m in shown:
        if m.name in dbc.skipped:
            print(f"{_id(m)} {m.name}: cannot be used: {dbc.skipped[m.name]}")
            continue
        print(message_line(m))
        if args.message:
            for s in sorted(m.signals, key=lambda s: s.start):
                print(signal_line(s))
    for name in args.message:
        if name in dbc.skipped and name not in names:
            print(f"{name}: cannot be used: {dbc.skipped[name]}")
    if args.skipped and not args.message:
        for line in dbc.details():
            print(f"skipped {line}")
    return 0
