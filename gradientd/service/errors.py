"""How the daemon reports trouble: one log line per problem, rate limited, errno named.

Used by every seam of the daemon (gradientd.service.daemon). A socket error's errno tells
"the link went down or away" (LINK_ERRNOS: close the bus and reopen it) from a one-off.
"""

from __future__ import annotations

import errno
import logging
import time
from typing import Any

log = logging.getLogger("gradientd")

# Socket errors that mean the interface went down or away: close and reopen.
LINK_ERRNOS = frozenset({errno.ENETDOWN, errno.ENODEV, errno.ENXIO, errno.EBADF, errno.ENETUNREACH})


class Limiter:
    """At most one log line per key and interval; says how many were suppressed."""

    def __init__(self, interval_s: float) -> None:
        self.interval_s = interval_s
        self._last: dict[str, float] = {}
        self._suppressed: dict[str, int] = {}

    def __call__(self, key: str, level: int, msg: str, *args: Any) -> None:
        now = time.monotonic()
        last = self._last.get(key)
        if last is not None and now - last < self.interval_s:
            self._suppressed[key] = self._suppressed.get(key, 0) + 1
            return
        self._last[key] = now
        n = self._suppressed.pop(key, 0)
        suffix = f" ({n} more since the last report)" if n else ""
        log.log(level, msg + suffix, *args)


def error_code(exc: BaseException) -> int | None:
    code = getattr(exc, "error_code", None) or getattr(exc, "errno", None)
    if code is None and exc.__cause__ is not None:
        code = getattr(exc.__cause__, "errno", None)
    return code


def error_text(exc: BaseException) -> str:
    """The exception's text with its errno named: "[Errno 97] ... (EAFNOSUPPORT)"."""
    code = error_code(exc)
    text = str(exc) or type(exc).__name__
    if isinstance(code, int) and code:
        name = errno.errorcode.get(code, str(code))
        if name not in text:
            return f"{text} ({name})"
    return text
