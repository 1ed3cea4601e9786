"""The exit codes of the commands (sysexits.h) and the two errors a command raises before
any work starts; gradientd.commands.cli maps them (and ConfigError) to one line and a code."""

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


class UsageError(Exception):
    """A bad argument found before any work started: one line, exit 64 (EX_USAGE)."""


class Unavailable(Exception):
    """Something the command needs is not here (an optional package, a vcan interface):
    one line that says how to get it, exit 69 (EX_UNAVAILABLE)."""
