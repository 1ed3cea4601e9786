"""The `gradientd` command: one subcommand per job, each in gradientd/commands/.

Every error is one line on stderr and a sysexits code (gradientd.commands.exits): a bad
argument 64 (argparse's errors too, without the usage dump), a config or DBC error 78, a
missing optional package 69 naming its pip extra, a file that cannot be read or written 74,
anything unforeseen 70; `--debug` shows the traceback instead.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import os
import sys
from typing import NoReturn

from gradientd import __version__
from gradientd.commands.exits import EX_OK, EX_USAGE, error_line

# name -> module under gradientd.commands; each has add_arguments(parser) and run(args) -> int,
# and a one-line module docstring used as the subcommand's help.
COMMANDS = {
    "run": "run",
    "check-config": "check_config",
    "dbc": "dbc",
    "demo": "demo",
    "replay": "replay",
    "simulate": "simulate",
    "calibrate": "calibrate",
    "evaluate": "evaluate",
    "batch": "batch",
    "map": "map",
}


class _Parser(argparse.ArgumentParser):
    """argparse with the commands' error convention: one line on stderr, exit 64
    (argparse's own is the usage and the message, exit 2). Subcommands use it too."""

    def error(self, message: str) -> NoReturn:
        print(f"{self.prog}: error: {message} (see `{self.prog} --help`)", file=sys.stderr)
        raise SystemExit(EX_USAGE)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="gradientd",
        description="Sensorless road-gradient estimation from vehicle CAN bus data "
        "(Mangan & Wang 2007).",
    )
    parser.add_argument("-V", "--version", action="version", version=f"gradientd {__version__}")
    parser.add_argument(
        "--debug",
        action="store_true",
        help="show full tracebacks instead of one-line errors, and gradientd's debug log",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)  # _Parser
    for name, module_name in COMMANDS.items():
        module = importlib.import_module(f"gradientd.commands.{module_name}")
        doc = (module.__doc__ or "").strip().splitlines()
        summary = doc[0] if doc else name
        sp = sub.add_parser(
            name,
            help=summary,
            description=(module.__doc__ or summary).strip(),
            formatter_class=argparse.RawDescriptionHelpFormatter,
        )
        module.add_arguments(sp)
        sp.set_defaults(_module=module, _parser=sp)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args, unknown = parser.parse_known_args(argv)
    if unknown:  # named by the subcommand's parser, which has the --help that lists them
        args._parser.error(f"unrecognized arguments: {' '.join(unknown)}")
    if args.debug:  # gradientd's own debug lines (e.g. each skipped DBC message) on stderr
        handler = logging.StreamHandler()
        handler.setFormatter(logging.Formatter("gradientd: %(levelname)s: %(message)s"))
        own = logging.getLogger("gradientd")
        own.addHandler(handler)
        own.setLevel(logging.DEBUG)
    try:
        return int(args._module.run(args) or 0)
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        # stdout closed early (e.g. piped into head): not an error of ours.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return EX_OK
    except Exception as exc:
        if args.debug:
            raise
        code, line = error_line(args.command, exc)
        print(line, file=sys.stderr)
        return code


if __name__ == "__main__":
    sys.exit(main())
