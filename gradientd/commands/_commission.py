"""`check-config --log`: the config's mapping against a recording (gradientd.commissioning),
each finding one line with its fix, and `--write-config` for the corrected config.

Exit status: 0 no findings, 65 (EX_DATAERR) findings (or no frame of the DBC in the
recording), 66 (EX_NOINPUT) a log cannot be read, 64 a bad argument."""

from __future__ import annotations

import os
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from gradientd.commands.exits import EX_DATAERR, EX_OK, NoInput, UsageError


def _same_file(a: Path, b: Path) -> bool:
    try:
        return a.exists() and b.exists() and os.path.samefile(a, b)
    except OSError:
        return False


def _write(path: Path, text: str) -> None:
    """Write `text` to `path` atomically (a temporary file in its folder, then renamed)."""
    folder = path.parent if str(path.parent) else Path(".")
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=folder)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def check_log(
    path: Path, config: Any, logs: Sequence[str], write_config: str | None, quiet: bool
) -> int:
    """Commission `config` (read from `path`) on the logs; print; write the corrected one."""
    from gradientd.commissioning import commission, read_recording
    from gradientd.files import file_problem

    out = Path(write_config) if write_config else None
    if out is not None and _same_file(out, path):
        raise UsageError(f"--write-config {out} is the config itself: write it elsewhere "
                         "and compare")  # fmt: skip
    for log in logs:
        problem = file_problem(log)
        if problem is not None:
            what = "no such log file" if problem == "no such file" else problem
            raise NoInput(f"{log}: {what}")
    text = path.read_text(encoding="utf-8")
    try:
        recording = read_recording(logs, config.can.db)
    except OSError as exc:
        raise NoInput(f"cannot read log: {exc}") from None
    names = ", ".join(Path(p).name for p in logs)
    if not recording.messages:
        print(f"gradientd: error: {names}: no frame of any message of the DBC "
              f"({recording.stats.frames} frames read): not this car's bus, or not a CAN log",
              file=sys.stderr)  # fmt: skip
        return EX_DATAERR
    report = commission(config, text, recording, source=names)
    lines = report.lines()
    if quiet:
        lines = lines[len(report.summary) :]
    for line in lines:
        print(line)
    if out is not None:
        if report.corrected is None:
            print(f"nothing to correct: {out} not written")
        else:
            _write(out, report.corrected)
            print(f"wrote {out}: {len(report.edits())} changes (listed at its top)")
    return EX_DATAERR if report.faults else EX_OK
