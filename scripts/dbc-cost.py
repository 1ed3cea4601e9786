#!/usr/bin/env python3
"""What parsing a large DBC costs (issue #28): peak RSS and time of gradientd's DBC load.

  .venv/bin/python scripts/dbc-cost.py [--sizes-mb 1 4 8 16 31] [--kind signals|comments]

Writes a synthetic DBC of each size (`--kind signals`: messages of eight signals with a
value table, a comment and an attribute each, as a supplier's export has them;
`comments`: the same messages with long comments, few tokens per byte), then loads it in
a fresh process three ways: cantools on the whole file (what 0.1.0 did), and
`gradientd.can.dbc.read_dbc` with and without its cost bound; prints the peak RSS
(the child's VmHWM) and the wall time of each, and the cost estimate of the
pre-scan (gradientd.can.dbc_bounds.parse_cost).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

HEAD = """VERSION ""

NS_ :
BS_:
BU_: ECU GW
"""


def message_block(i: int, kind: str) -> str:
    fid = 0x100 + i % 0x600 if i < 0x600 else 0x80000000 | (0x10000 + i)
    lines = [f"BO_ {fid} MSG_{i}: 8 ECU"]
    for k in range(8):
        lines.append(f' SG_ SIG_{i}_{k} : {k * 8}|8@1+ (0.5,-10) [-10|117.5] "unit" GW')
    lines.append("")
    text = "\n".join(lines) + "\n"
    for k in range(8):
        words = 40 if kind == "comments" else 4
        text += f'CM_ SG_ {fid} SIG_{i}_{k} "' + " ".join(["signal"] * words) + '";\n'
        text += f'BA_ "GenSigStartValue" SG_ {fid} SIG_{i}_{k} 20;\n'
        text += f'VAL_ {fid} SIG_{i}_{k} 0 "zero" 1 "one" 2 "two" 255 "invalid" ;\n'
    text += f'BA_ "GenMsgCycleTime" BO_ {fid} 20;\n'
    return text


def write_dbc(path: Path, size_bytes: int, kind: str) -> int:
    """A DBC of about `size_bytes`; returns its messages."""
    with path.open("w") as f:
        f.write(HEAD)
        f.write('BA_DEF_ BO_ "GenMsgCycleTime" INT 0 65535;\n')
        f.write('BA_DEF_ SG_ "GenSigStartValue" INT 0 100000;\n')
        written, i = 0, 0
        while written < size_bytes:
            block = message_block(i, kind)
            f.write(block)
            written += len(block)
            i += 1
    return i


CHILD = r"""
import json, sys, time
sys.path.insert(0, sys.argv[1])
path, how = sys.argv[2], sys.argv[3]
t0, c0 = time.perf_counter(), time.process_time()
error = None
try:
    if how == "cantools":
        import cantools
        cantools.database.load_file(path, database_format="dbc", strict=False)
    else:
        from gradientd.can import dbc, dbc_bounds
        if how == "unbounded":
            dbc_bounds.MAX_DBC_TOKENS = 10**12
        dbc.read_dbc(path)
except Exception as exc:
    error = str(exc).splitlines()[0][:400]
elapsed, cpu = time.perf_counter() - t0, time.process_time() - c0
# VmHWM: this process image's peak (getrusage's ru_maxrss keeps the forking parent's)
hwm = [l for l in open("/proc/self/status") if l.startswith("VmHWM:")][0].split()[1]
print(json.dumps({"s": elapsed, "cpu_s": cpu, "rss_mib": int(hwm) / 1024, "error": error}))
"""


def measure(path: Path, how: str) -> dict:
    out = subprocess.run([sys.executable, "-c", CHILD, str(REPO), str(path), how],
                         capture_output=True, text=True, timeout=900, check=False)  # fmt: skip
    lines = out.stdout.strip().splitlines()
    failed = {"s": 0, "cpu_s": 0, "rss_mib": 0, "error": out.stderr[-200:]}
    return json.loads(lines[-1]) if lines else failed


def main() -> int:
    from gradientd.can.dbc_bounds import parse_cost

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes-mb", type=float, nargs="+", default=[1, 4, 8, 16, 31])
    parser.add_argument("--kind", choices=("signals", "comments"), default="signals")
    parser.add_argument("--ways", nargs="+", default=["cantools", "unbounded", "bounded"])
    args = parser.parse_args()
    print("| DBC MiB | messages | cost estimate MiB | " + " | ".join(
        f"{w} RSS MiB | {w} s" for w in args.ways) + " |")  # fmt: skip
    print("|---|---|---|" + "---|---|" * len(args.ways))
    with tempfile.TemporaryDirectory() as tmp:
        for mb in args.sizes_mb:
            path = Path(tmp) / f"big-{mb:g}.dbc"
            n = write_dbc(path, int(mb * 1024 * 1024), args.kind)
            cost = parse_cost(path.read_bytes()) / 2**20
            cells = []
            for how in args.ways:
                r = measure(path, how)
                note = " (refused)" if r["error"] else ""
                cells.append(f"{r['rss_mib']:.0f}{note} | {r['s']:.2f}")
            size = path.stat().st_size / 2**20
            print(f"| {size:.1f} | {n} | {cost:.0f} | " + " | ".join(cells) + " |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
