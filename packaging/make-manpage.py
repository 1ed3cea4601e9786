#!/usr/bin/env python3
"""Write gradientd(1), in roff, from the `--help` of gradientd and of each of its commands.

Runs the CLI it is given (e.g. `make-manpage.py -- /opt/gradientd/bin/python -m gradientd`)
rather than importing its parser, so the page always says what the installed program
says, wherever the parser lives. The commands are the ones the top-level help lists.
Standard library only; the date comes from SOURCE_DATE_EPOCH (reproducible builds).

Usage: packaging/make-manpage.py [--out FILE] -- COMMAND...   (scripts/build-deb.sh)
"""

from __future__ import annotations

import argparse
import datetime
import os
import re
import subprocess
import sys
from dataclasses import dataclass

# argparse's group headings (3.10+: "options"; 3.9 and older: "optional arguments").
_FIRST_GROUPS = ("positional arguments:", "options:", "optional arguments:")
# Help text starts at column >= 14 (argparse puts it at most at 24 and "-h, --help" is
# always there), so an indented line is an entry (2, or 4 for a sub-command choice) or
# the wrapped continuation of the entry above it (>= 8).
_CONTINUATION_INDENT = 8


@dataclass(frozen=True)
class Entry:
    """One option, positional or command of a help group: what is typed and what it does."""

    invocation: str
    help: str
    indent: int


@dataclass(frozen=True)
class Help:
    """A parsed `--help`: the usage line, the description's lines, the argument groups."""

    usage: str
    description: list[str]
    groups: list[tuple[str, list[Entry]]]


def run_help(command: list[str], *args: str) -> str:
    env = {k: v for k, v in os.environ.items() if k != "GRADIENTD_CONFIG"}
    env.update(COLUMNS="1000", LC_ALL="C.UTF-8", PYTHONDONTWRITEBYTECODE="1")
    # (from /: `python -m gradientd` in a checkout would run the checkout's gradientd)
    proc = subprocess.run(
        [*command, *args], capture_output=True, text=True, env=env, cwd="/", timeout=120,
        check=False,
    )  # fmt: skip
    if proc.returncode != 0 or not proc.stdout.strip():
        sys.exit(
            f"make-manpage: `{' '.join([*command, *args])}` exited {proc.returncode}: "
            f"{(proc.stderr.strip().splitlines() or [''])[-1]}"
        )
    return proc.stdout


def parse_help(text: str) -> Help:
    lines = text.rstrip("\n").split("\n")
    if not lines[0].startswith("usage: "):
        sys.exit(f"make-manpage: a help that does not start with 'usage:': {lines[0]!r}")
    i = 1
    usage = [lines[0][len("usage: ") :]]
    while i < len(lines) and lines[i].strip():
        usage.append(lines[i].strip())
        i += 1
    start = next((j for j in range(i, len(lines)) if lines[j] in _FIRST_GROUPS), len(lines))
    description = lines[i:start]
    groups: list[tuple[str, list[Entry]]] = []
    for line in lines[start:]:
        if not line.strip():
            continue
        indent = len(line) - len(line.lstrip())
        if indent == 0:
            groups.append((line.rstrip(":"), []))
        elif indent >= _CONTINUATION_INDENT and groups and groups[-1][1]:
            last = groups[-1][1][-1]
            joined = f"{last.help} {line.strip()}".strip()
            groups[-1][1][-1] = Entry(last.invocation, joined, last.indent)
        elif groups:
            invocation, _, help_text = line.strip().partition("  ")
            groups[-1][1].append(Entry(invocation, help_text.strip(), indent))
    return Help(" ".join(usage), description, groups)


def esc(text: str) -> str:
    """Text for roff: backslashes, and the minus of an option (a dash that starts a word)."""
    text = text.replace("\\", "\\e")
    return re.sub(r"(?<![\w.])-", r"\\-", text)


def line_out(text: str) -> str:
    """One input line of roff: a leading '.' or "'" would be read as a request."""
    text = esc(text)
    return "\\&" + text if text.startswith((".", "'")) else text


def fmt_invocation(invocation: str) -> str:
    """`-q, --quiet`, `--config FILE`, `LOG`, `run`: option names and commands bold,
    the values the user fills in (upper case) italic."""
    out = []
    for alternative in invocation.split(", "):
        words = []
        for n, word in enumerate(alternative.split(" ")):
            if word == "...":
                words.append(esc(word))
                continue
            bold = (n == 0 and word.startswith("-")) or not re.search(r"[A-Z]", word)
            words.append(f"\\f{'B' if bold else 'I'}{esc(word)}\\fR")
        out.append(" ".join(words))
    return ", ".join(out)


def fmt_description(lines: list[str]) -> list[str]:
    """argparse's raw description: flush-left lines are filled as prose; indented runs
    (tables, examples) are kept as they are, indented."""
    out: list[str] = []
    para: list[str] = []

    def flush() -> None:
        block: list[str] = []
        for line in [*para, ""]:
            indented = line.startswith(" ")
            if block and (indented != block[0].startswith(" ") or not line):
                if block[0].startswith(" "):
                    cut = min(len(b) - len(b.lstrip()) for b in block)
                    out.extend([".RS 4", ".nf", *(line_out(b[cut:]) for b in block), ".fi", ".RE"])
                else:
                    out.extend(line_out(b) for b in block)
                block = []
            if line:
                block.append(line)
        para.clear()

    for line in [*lines, ""]:
        if line.strip():
            if not para:
                out.append(".PP")
            para.append(line.rstrip())
        elif para:
            flush()
    return out


def fmt_entries(entries: list[Entry]) -> list[str]:
    out = []
    for entry in entries:
        out.extend([".TP", fmt_invocation(entry.invocation), line_out(entry.help or "")])
    return out


def synopsis(prog: str, usage: str) -> list[str]:
    rest = usage[len(prog) :].strip() if usage.startswith(prog) else usage
    return [f".B {esc(prog)}", line_out(rest), ".br"]


def page_date() -> str:
    """SOURCE_DATE_EPOCH's day (the build's, reproducible), else today."""
    epoch = os.environ.get("SOURCE_DATE_EPOCH")
    when = datetime.datetime.fromtimestamp(int(epoch), datetime.UTC) if epoch else None
    return (when or datetime.datetime.now(datetime.UTC)).strftime("%Y-%m-%d")


# What the Debian package installs where (scripts/build-deb.sh), and where to read on.
_FILES_AND_SEE_ALSO = r""".SH FILES
.TP
.I /etc/gradientd/gradientd.yaml
the daemon's config (as installed: an example car, listen-only); check it with
\fBgradientd check\-config\fR
.TP
.I /usr/lib/systemd/system/gradientd.service
the systemd unit, not enabled on install: \fBsystemctl enable \-\-now gradientd\fR
.TP
.I /var/lib/gradientd/
what the estimator learned online (mass, accelerometer offset), kept across restarts
.TP
.I /usr/share/gradientd/
example configs, the Grafana dashboard, Prometheus alert rules, systemd\-networkd
examples for can0 and vcan0
.TP
.I /opt/gradientd/
the Python environment gradientd runs in
.SH SEE ALSO
.BR systemd.service (5),
.BR systemd.exec (5),
.BR candump (1),
.I /usr/share/doc/gradientd/README.md
.br
https://github.com/gradientd/gradientd
"""


def make_page(command: list[str]) -> str:
    version = run_help(command, "--version").split()[-1]
    top = parse_help(run_help(command, "--help"))
    commands = [e for _, es in top.groups for e in es if e.indent > 2]
    if not commands:
        sys.exit("make-manpage: the top-level help lists no commands")
    options = [e for _, es in top.groups if not any(e.indent > 2 for e in es) for e in es]
    helps = {c.invocation: parse_help(run_help(command, c.invocation, "--help")) for c in commands}
    summary = " ".join(" ".join(top.description).split()).rstrip(".")

    out = [
        f'.\\" Generated by packaging/make-manpage.py from `gradientd --help` ({version}).',
        f'.TH GRADIENTD 1 "{page_date()}" "gradientd {version}" "User Commands"',
        ".nh",
        ".ad l",
        ".SH NAME",
        f"gradientd \\- {esc(summary[:1].lower() + summary[1:])}",
        ".SH SYNOPSIS",
        *synopsis("gradientd", top.usage),
    ]
    for name, sub in helps.items():
        out.extend(synopsis(f"gradientd {name}", sub.usage))
    out.extend([".SH DESCRIPTION", *fmt_description(top.description), ".PP"])
    out.append("Every command takes \\fB\\-h\\fR, \\fB\\-\\-help\\fR: its section below.")
    out.extend([".SH OPTIONS", *fmt_entries(options)])
    out.extend([".SH COMMANDS", *fmt_entries(commands)])
    for name, sub in helps.items():
        out.append(f'.SS "gradientd {esc(name)}"')
        out.extend(synopsis(f"gradientd {name}", sub.usage))
        out.extend(fmt_description(sub.description))
        for title, entries in sub.groups:
            shown = [e for e in entries if e.invocation != "-h, --help"]
            if shown:
                out.extend([".PP", f"\\fI{esc(title)}:\\fR", *fmt_entries(shown)])
    if any("$GRADIENTD_CONFIG" in line for line in out):
        out.extend([".SH ENVIRONMENT", ".TP", ".B GRADIENTD_CONFIG"])
        out.append("the config of \\fBrun\\fR and \\fBcheck\\-config\\fR when none is given")
    return "\n".join(out) + "\n" + _FILES_AND_SEE_ALSO


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", help="write here instead of stdout")
    parser.add_argument("command", nargs="+", help="how to run gradientd")
    args = parser.parse_args()
    page = make_page(args.command)
    if args.out:
        with open(args.out, "w", encoding="utf-8") as f:
            f.write(page)
    else:
        sys.stdout.write(page)


if __name__ == "__main__":
    main()
