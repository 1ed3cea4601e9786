"""`python -m gradientd`, skipping subcommand modules that do not import (yet).

The CLI imports every subcommand to build its parser, so one module still being written
stops all of them. The benchmarks fall back to this (and say so) only when
`python -m gradientd --version` fails; it runs the very same `gradientd.commands.cli.main`.
"""

from __future__ import annotations

import importlib
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from gradientd.commands import cli

for name, module_name in list(cli.COMMANDS.items()):
    try:
        importlib.import_module(f"gradientd.commands.{module_name}")
    except ImportError as exc:
        print(f"# _gradientd: subcommand {name} skipped ({exc})", file=sys.stderr)
        del cli.COMMANDS[name]

if __name__ == "__main__":
    sys.exit(cli.main())
