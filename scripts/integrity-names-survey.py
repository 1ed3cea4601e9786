#!/usr/bin/env python3
"""The survey behind gradientd.can.field_names: every signal of every DBC opendbc ships
(plain and generated, loaded by name), and which naming convention calls it a message's
counter or checksum.

Prints, per convention: how many signals it names in how many DBCs, with examples; then
what changed against the names gradientd knew before (issue #26): messages whose counter or
checksum is now found, messages now ambiguous (two counter- or checksum-like signals: a
config must name one), and the messages with a checksum but no counter (or a counter but
no checksum) whose other field may hide under a name no convention knows, with the
candidates `field_names.candidates` would name.

    .venv/bin/python scripts/integrity-names-survey.py [--examples 4]
"""

from __future__ import annotations

import argparse
import logging
import re
import sys
from collections import defaultdict
from typing import Any

from gradientd.can.dbc_sources import generated_names, resolve
from gradientd.can.dbc_text import opendbc_dir
from gradientd.can.field_names import CONVENTIONS, candidates, find
from gradientd.can.integrity import SchemeError, detect_fields

# the rule before issue #26, for the comparison
_OLD_COUNTER = re.compile(r"counter|alive|rolling|msgcnt|(^|_)cnt($|_)|(^|_)bz($|_)", re.I)
_OLD_CHECKSUM = re.compile(r"checksum|chksum|crc|(^|_)chk($|_)", re.I)


def _old(message: Any) -> tuple[list[str], list[str]]:
    ok = [s for s in message.signals if not s.multiplexer_ids and not s.is_float]
    chk = [s.name for s in ok if _OLD_CHECKSUM.search(s.name)]
    cnt = [s.name for s in ok if _OLD_COUNTER.search(s.name) and s.name not in chk]
    return cnt, chk


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--examples", type=int, default=4)
    args = parser.parse_args()
    logging.disable(logging.WARNING)
    root = opendbc_dir()
    if root is None:
        sys.exit("opendbc is not installed")
    names = sorted(p.name for p in root.glob("*.dbc")) + generated_names(root)
    hits: dict[str, list[tuple[str, str, str]]] = defaultdict(list)
    gained: list[str] = []
    lost: list[str] = []
    ambiguous: list[str] = []
    half: list[str] = []
    n_messages = 0
    for dbc_name in names:
        dbc = resolve(f"opendbc:{dbc_name}", ".").read()
        for m in dbc.db.messages:
            if m.name in dbc.skipped:
                continue
            n_messages += 1
            found = find(m)
            for role in ("counter", "checksum"):
                for f in found[role]:
                    hits[f.convention.label].append((dbc_name, m.name, f.signal))
            old_cnt, old_chk = _old(m)
            try:
                cnt, chk = detect_fields(m)
            except SchemeError:
                both = ", ".join(f.signal for r in found.values() for f in r)
                ambiguous.append(f"{dbc_name} {m.name}: {both}")
                continue
            new = [s for s in (*cnt, *chk) if s not in old_cnt + old_chk]
            if new:
                gained.append(f"{dbc_name} {m.name}: {', '.join(new)}")
            gone = [s for s in (*old_cnt, *old_chk) if s not in (*cnt, *chk)]
            if gone:
                lost.append(f"{dbc_name} {m.name}: {', '.join(gone)}")
            if bool(cnt) != bool(chk):
                more = candidates(m, (*cnt, *chk))
                if more:
                    have = f"counter {cnt[0]}" if cnt else f"checksum {chk[0]}"
                    half.append(f"{dbc_name} {m.name} ({have}): {'; '.join(more)}")
    print(f"{len(names)} DBCs, {n_messages} usable messages\n")
    print("| convention | role | seen | signals | DBCs | examples (DBC message.signal) |")
    print("|---|---|---|---|---|---|")
    for conv in CONVENTIONS:
        rows = hits.get(conv.label, [])
        dbcs = {r[0] for r in rows}
        every = rows[:: max(1, len(rows) // args.examples)][: args.examples]
        shown = "; ".join(f"{d} {m}.{s}" for d, m, s in every)
        print(f"| {conv.label} | {conv.role} | {conv.seen} | {len(rows)} | {len(dbcs)} | {shown} |")
    print(f"\nnewly found (not by the names known before issue #26): {len(gained)} messages")
    for line in gained:
        print(f"  {line}")
    print(
        f"\nno longer taken for one (1-bit flags, words such as MsgCntr = message centre, "
        f"crc inside another word, signed fields): {len(lost)} messages"
    )
    for line in lost:
        print(f"  {line}")
    print(f"\nambiguous (a config names the field): {len(ambiguous)} messages")
    for line in ambiguous:
        print(f"  {line}")
    print(f"\none of the two found, candidates for the other: {len(half)} messages")
    for line in half:
        print(f"  {line}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
