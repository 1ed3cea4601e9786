"""The exit codes of the commands (sysexits.h), the errors a command raises before any
work starts, and `error_line`: the one line and the code for any error that ends a command
(gradientd.commands.cli; check-config's verdict per file)."""

from __future__ import annotations

from gradientd.validate import ConfigError, MissingPackage

# sysexits.h
EX_OK = 0
EX_USAGE = 64
EX_DATAERR = 65
EX_NOINPUT = 66
EX_UNAVAILABLE = 69
EX_SOFTWARE = 70
EX_OSERR = 71
EX_CANTCREAT = 73
EX_IOERR = 74
EX_TEMPFAIL = 75
EX_CONFIG = 78

# the optional packages and the pip extra (pyproject.toml) that installs each
EXTRAS = {
    "matplotlib": "plot",
    "pyarrow": "fleet",
    "dask": "fleet",
    "distributed": "fleet",
    "opendbc": "cars",
}


def missing_extra_line(module: str, what: str = "this") -> str | None:
    """The one line for `module` not installed, naming its pip extra; None if it is not an
    optional package of gradientd's."""
    root = module.split(".")[0]
    extra = EXTRAS.get(root)
    if extra is None:
        return None
    return (
        f"{what} needs {root}, which is not installed: pip install 'gradientd[{extra}]' "
        f"(or pip install {root})"
    )


class UsageError(Exception):
    """A bad argument found before any work started: one line, exit 64 (EX_USAGE)."""


class Unavailable(Exception):
    """Something the command needs is not here (an optional package, a vcan interface):
    one line that says how to get it, exit 69 (EX_UNAVAILABLE)."""


class NoInput(Exception):
    """An input file that does not exist or cannot be read: one line, exit 66 (EX_NOINPUT)."""


def error_line(command: str, exc: Exception) -> tuple[int, str]:
    """The exit code and the one line for an error that ended a command."""
    prefix = f"gradientd {command}: error:"
    if isinstance(exc, MissingPackage):
        return EX_UNAVAILABLE, f"gradientd: error: {exc}"
    if isinstance(exc, ConfigError):
        return EX_CONFIG, f"gradientd: error: {exc}"
    if isinstance(exc, UsageError):
        return EX_USAGE, f"{prefix} {exc}"
    if isinstance(exc, Unavailable):
        return EX_UNAVAILABLE, f"{prefix} {exc}"
    if isinstance(exc, NoInput):
        return EX_NOINPUT, f"{prefix} {exc}"
    if isinstance(exc, ModuleNotFoundError) and exc.name:
        extra = missing_extra_line(exc.name, "this command")
        if extra is not None:  # an optional package that no check caught before
            return EX_UNAVAILABLE, f"{prefix} {extra}"
    if isinstance(exc, OSError):
        where = f"{exc.filename}: " if exc.filename else ""
        return EX_IOERR, f"{prefix} {where}{exc.strerror or exc}"
    text = " ".join(str(exc).split())[:300]
    return EX_SOFTWARE, (
        f"{prefix} internal error: {type(exc).__name__}: {text} (--debug shows the traceback)"
    )
