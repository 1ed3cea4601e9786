"""The `gradientd` command: one subcommand per job, each in gradientd/commands/.

Errors a user can fix (config, DBC, input files) print one line ``gradientd: error: ...``
and exit with a sysexits code; `--debug` shows the traceback instead.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import os
import sys

from gradientd import __version__
from gradientd.commands.exits import (
    EX_CONFIG,
    EX_OK,
    EX_UNAVAILABLE,
    EX_USAGE,
    Unavailable,
    UsageError,
)
from gradientd.validate import ConfigError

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


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="gradientd",
        description="Sensorless road-gradient estimation from vehicle CAN bus data "
        "(Mangan & Wang 2007).",
    )
    parser.add_argument("--version", action="version", version=f"gradientd {__version__}")
    parser.add_argument(
        "--debug",
        action="store_true",
        help="show full tracebacks instead of one-line errors, and gradientd's debug log",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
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
        sp.set_defaults(_module=module)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.debug:  # gradientd's own debug lines (e.g. each skipped DBC message) on stderr
        handler = logging.StreamHandler()
        handler.setFormatter(logging.Formatter("gradientd: %(levelname)s: %(message)s"))
        own = logging.getLogger("gradientd")
        own.addHandler(handler)
        own.setLevel(logging.DEBUG)
    try:
        return int(args._module.run(args) or 0)
    except ConfigError as exc:
        if args.debug:
            raise
        print(f"gradientd: error: {exc}", file=sys.stderr)
        return EX_CONFIG
    except UsageError as exc:
        if args.debug:
            raise
        print(f"gradientd {args.command}: error: {exc}", file=sys.stderr)
        return EX_USAGE
    except Unavailable as exc:
        if args.debug:
            raise
        print(f"gradientd {args.command}: error: {exc}", file=sys.stderr)
        return EX_UNAVAILABLE
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        # stdout closed early (e.g. piped into head): not an error of ours.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return EX_OK


if __name__ == "__main__":
    sys.exit(main())
