#!/usr/bin/env python3
"""Load every DBC the installed opendbc package ships, generated ones included, by name as a
config names it, and print what gradientd makes of it.

For each name (`opendbc:NAME.dbc`: the plain DBCs of opendbc/dbc/, then the `*_generated`
ones its generator composes from opendbc/dbc/generator/): whether gradientd loads it
(gradientd.can.dbc_sources: includes followed, a generator script's output where there is
no file), how many messages it can use, which it skips and why (a config that maps a
skipped message is refused with that reason), and whether cantools alone loads the file
strictly (a generated DBC: its template alone, without its includes). A Markdown table on
stdout, a one-line tally per kind last (the table of docs/real-cars.md).

    .venv/bin/python scripts/opendbc-survey.py [--kind plain|generated|all]
"""

from __future__ import annotations

import argparse
import logging
import sys

import cantools

from gradientd.can.dbc_sources import generated_names, resolve
from gradientd.can.dbc_text import opendbc_dir
from gradientd.validate import ConfigError


def cantools_strict(path: str) -> str:
    try:
        cantools.database.load_file(path, strict=True)
        return "loads"
    except Exception as exc:  # what cantools says, shortened
        try:
            cantools.database.load_file(path, strict=False)
            return "refused (strict checks)"
        except Exception:
            return f"does not parse ({type(exc).__name__})"


def cell(text: str, limit: int = 110) -> str:
    text = text.replace("|", "\\|")
    return text if len(text) <= limit else text[: limit - 3] + "..."


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--kind", choices=("plain", "generated", "all"), default="all")
    args = parser.parse_args()
    logging.disable(logging.WARNING)
    folder = opendbc_dir()
    if folder is None:
        sys.exit("opendbc is not installed (pip install opendbc)")
    kinds = {
        "plain": sorted(p.name for p in folder.glob("*.dbc")),
        "generated": generated_names(folder),
    }
    if args.kind != "all":
        kinds = {args.kind: kinds[args.kind]}
    print("| DBC (opendbc:NAME) | kind | gradientd loads | messages usable | cantools alone "
          "| skipped messages (why) |")  # fmt: skip
    print("|---|---|---|---|---|---|")
    tally = {}
    for kind, names in kinds.items():
        loads = refused = 0
        for name in names:
            source = resolve(f"opendbc:{name}", ".")
            before = "(no file)" if source.made is not None else cantools_strict(str(source.path))
            try:
                dbc = source.read()
            except ConfigError as exc:
                refused += 1
                why = str(exc).replace(str(folder) + "/", "")
                print(f"| {name} | {kind} | **no**: {cell(why)} | 0 | {before} | |")
                continue
            loads += 1
            usable = sum(1 for m in dbc.db.messages if m.name not in dbc.skipped)
            skipped = "; ".join(f"{n}: {why}" for n, why in dbc.skipped.items())
            parts = f" (+{len(dbc.includes)} included)" if dbc.includes else ""
            print(f"| {name} | {kind} | yes{parts} | {usable} | {before} | {cell(skipped)} |")
        tally[kind] = (loads, refused, len(names))
    print()
    for kind, (loads, refused, total) in tally.items():
        print(f"{kind}: gradientd loads {loads} of {total} ({refused} refused)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
