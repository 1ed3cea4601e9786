"""Bounds a DBC must meet before cantools sees it: its cost, and sizes cantools is slow on.

Cost (issue #28): cantools' parse holds every token of the file as an object, about 250
bytes each, and takes 5-7 us per token; and while it reads a quoted string (a comment) it
holds ~220 bytes per character of it (scripts/dbc-cost.py: a 31 MB DBC under the 32 MiB
file cap took 1.3 GB RSS and 38 s here, 644 MB in the issue, where the unit allows 256 MB;
a DBC of one 2 MB comment, 447 MB). `check_parse_cost` counts the tokens first (one
regular expression over the bytes whose quantifiers are possessive, so that it holds no
such state itself; it stops at the cap: 0.1 s at most; of a file it reads only a prefix
long enough to decide, `check_file_parse_cost`) and refuses, with one line, a DBC
of more than MAX_DBC_TOKENS tokens or with a string longer than MAX_STRING_BYTES, before
any of it is parsed (gradientd.can.dbc, on every DBC it reads).

Sizes: cantools' strict check of a message is quadratic in the message's length: a `BO_`
of 20,000 bytes took 16 s, one of 100,000 over 120 s, so an absurd length in a config's
DBC would stall a start or a SIGHUP reload. A CAN frame carries at most 64 bytes (CAN FD);
a signal starts within them and is at most 64 bytes long. These limits are checked here
with one regular-expression pass over the text (milliseconds for the largest opendbc
DBC, 0.8 MB), and the file itself is read bounded (gradientd.files). gradientd.can.dbc
calls it before cantools' strict parse of a whole DBC (`parse_dbc`); its lenient
`read_dbc` skips such messages itself (prescan).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

from gradientd.files import open_regular
from gradientd.validate import ConfigError

MAX_MESSAGE_BYTES = 64  # CAN FD
MAX_SIGNAL_BITS = 8 * MAX_MESSAGE_BYTES
# The parse's budget: the unit's MemoryMax (256 MiB, systemd/gradientd.service) less the
# running daemon (~50 MiB; the old pipeline stays until the new one is built) leaves
# ~200 MiB; 250,000 tokens are ~62 MiB of parse (the rest is the margin: a slower box,
# the new pipeline beside the old one), ~1.8 s on this machine (7-10 s in user-mode-linux
# under load, within daemon.reload_timeout_s), twice the largest DBC opendbc ships
# (ford_lincoln_base_pt.dbc, 0.8 MB: 132,203 tokens)
MAX_DBC_TOKENS = 250_000
COST_BYTES_PER_TOKEN = 260  # cantools, measured 238-259 B per token (scripts/dbc-cost.py)
COST_SECONDS_PER_TOKEN = 7e-6  # measured 5.4-7.0 us per token
LARGEST_OPENDBC_TOKENS = 132_203
MAX_STRING_BYTES = 16384  # 30x opendbc's longest string (516 bytes): ~3.5 MiB while read
# a token as cantools' tokenizer sees one: a quoted string (possessive: no backtracking
# state per character; an unterminated one runs to the end), a word or number, any other
_TOKEN = re.compile(rb'"(?:[^"\\]++|\\.)*+"?|[A-Za-z0-9_.+\-]+|\S')
_TOKEN_TEXT = re.compile(_TOKEN.pattern.decode())  # the same over text (a composed DBC)

_MESSAGE = re.compile(r"^[ \t]*BO_[ \t]+\S+[ \t]+(\w+)[ \t]*:[ \t]*(\d+)", re.MULTILINE)
_SIGNAL = re.compile(
    r"^[ \t]*SG_[ \t]+(\w+)[^:\n]*:[ \t]*(\d+)[ \t]*\|[ \t]*(\d+)[ \t]*@", re.MULTILINE
)


def _line(text: str, pos: int) -> int:
    return text.count("\n", 0, pos) + 1


def _signal_problem(name: str, start: str, length: str) -> str | None:
    if (
        len(start) > 6
        or len(length) > 6
        or int(start) >= MAX_SIGNAL_BITS
        or int(length) > MAX_SIGNAL_BITS
    ):
        return (
            f"signal {name} at bit {start[:12]}, {length[:12]} bits long, lies outside a "
            f"{MAX_MESSAGE_BYTES}-byte frame"
        )
    return None


def signal_problem(line: str) -> str | None:
    """Why one `SG_` line lies outside any CAN frame (cantools' strict check of it would be
    slow: a signal at bit 100,000 took 8 s), or None."""
    m = _SIGNAL.match(line)
    return None if m is None else _signal_problem(m.group(1), m.group(2), m.group(3))


def check_dbc_bounds(text: str, path: str | Path) -> None:
    """Raise a ConfigError naming the file and line of the first message longer than 64
    bytes or signal outside 64 bytes (start bit >= 512 or length > 512 bits)."""
    for m in _MESSAGE.finditer(text):
        digits = m.group(2)
        if len(digits) > 6 or int(digits) > MAX_MESSAGE_BYTES:
            raise ConfigError(
                f"invalid DBC: message {m.group(1)} is {digits[:12]} bytes long; a CAN frame "
                f"carries at most {MAX_MESSAGE_BYTES}",
                file=path,
                line=_line(text, m.start()),
            )
    for m in _SIGNAL.finditer(text):
        problem = _signal_problem(m.group(1), m.group(2), m.group(3))
        if problem is not None:
            raise ConfigError(f"invalid DBC: {problem}", file=path, line=_line(text, m.start()))


def count_tokens(data: bytes | str, limit: int | None = None) -> int:
    """The DBC's tokens, counting stops past `limit` (then limit + 1)."""
    return _scan(data, limit).tokens


@dataclass(frozen=True)
class _Scan:
    """How far a scan got: tokens, where a string over MAX_STRING_BYTES starts (-1: none
    found), and where the scan of a longer prefix resumes (`last`: the start of the first
    token the prefix may have cut)."""

    tokens: int = 0
    long_string_at: int = -1
    last: int = 0


def _scan(
    data: bytes | bytearray | str,
    limit: int | None,
    resume: _Scan | None = None,
    whole: bool = True,
) -> _Scan:
    """The tokens (stops past `limit` tokens or at the first string longer than
    MAX_STRING_BYTES). Not `whole`: `data` is a prefix of the file, and a token that
    ends within a byte of its end may be cut (a word, a string, or a string's escape cut
    from its backslash, which reads as two tokens): it is not counted, and the scan of a
    longer prefix resumes at it (`resume`); a string over the bound is over it in the
    file too (the file's is at least as long)."""
    start = resume or _Scan()
    n = start.tokens
    if isinstance(data, str):
        pattern, quote = _TOKEN_TEXT, '"'
    else:
        pattern, quote = _TOKEN, 0x22  # type: ignore[assignment]
    prev = m = None
    for match in pattern.finditer(data, start.last):  # type: ignore[arg-type]
        prev, m = m, match
        n += 1
        begin = m.start()
        if data[begin] == quote and m.end() - begin > MAX_STRING_BYTES:
            return _Scan(n, begin, begin)
        if limit is not None and n > limit:
            break
    last = len(data)
    if not whole:  # at most the last two tokens end within a byte of the prefix's end
        for cut in (m, prev):
            if cut is None or cut.end() < len(data) - 1:
                break
            n, last = n - 1, cut.start()
    return _Scan(n, -1, last)


def parse_cost(data: bytes | str) -> int:
    """Estimated bytes cantools' parse of this DBC takes (COST_BYTES_PER_TOKEN a token)."""
    raw = data.encode("utf-8", "replace") if isinstance(data, str) else data
    return COST_BYTES_PER_TOKEN * count_tokens(raw)


def check_parse_cost(
    data: bytes | bytearray | str, path: str | Path, limit: int | None = None
) -> None:
    """Raise a ConfigError if parsing the DBC (its bytes, or its text with its includes
    in place) would cost more than the budget: more than `limit` tokens, default
    MAX_DBC_TOKENS, or a string over MAX_STRING_BYTES."""
    limit = MAX_DBC_TOKENS if limit is None else limit
    _refuse_if_costly(data, path, limit, _scan(data, limit))


def _refuse_if_costly(
    data: bytes | bytearray | str, path: str | Path, limit: int, scan: _Scan
) -> None:
    if scan.long_string_at >= 0:
        newline = "\n" if isinstance(data, str) else b"\n"
        raise ConfigError(
            f"DBC too large to parse within the memory budget: a quoted string of more than "
            f"{MAX_STRING_BYTES:,} bytes (cantools holds ~220 bytes per character while it "
            "reads one): shorten that comment",
            file=path,
            line=data.count(newline, 0, scan.long_string_at) + 1,  # type: ignore[arg-type]
        )
    if scan.tokens <= limit:
        return
    mib = COST_BYTES_PER_TOKEN * limit / 2**20
    raise ConfigError(
        f"DBC too large to parse within the memory budget: more than {limit:,} tokens "
        f"(~{mib:.0f} MiB and ~{COST_SECONDS_PER_TOKEN * limit:.1f} s for cantools; the "
        f"largest DBC opendbc ships has {LARGEST_OPENDBC_TOKENS:,}): cut it down to the "
        "messages the config maps (and the output message)",
        file=path,
    )


def check_file_parse_cost(
    path: str | Path, max_bytes: int, limit: int | None = None, first_bytes: int = 1 << 18
) -> None:
    """`check_parse_cost` on a file, read only as far as it needs: a growing prefix
    (`first_bytes`, then as far as the bound would reach at its density), each scanned
    on from the last one's last token, so a DBC far over the bound is refused after reading a little
    more than the bound's worth of it.

    The tokens a prefix's scan counts are the file's (the one it may have cut is left to
    the next prefix, `_scan`), and a string it finds over the bound is over it in the
    file, so a refusal of a prefix is the file's. Reading all of an 8 MiB DBC into fresh
    memory took 0.4-0.5 s in user-mode-linux, where its refusal should take a fraction of
    a second (tests/hil/test_faults_dbc_cost.py). Raises the OSError of `open_regular`.
    """
    limit = MAX_DBC_TOKENS if limit is None else limit
    data = bytearray()
    want = first_bytes
    scan = None
    with open_regular(path, max_bytes) as f:
        while True:
            data += f.read(min(want, max_bytes + 1) - len(data))
            end = len(data) < want or len(data) > max_bytes  # the end (or the reader's cap)
            scan = _scan(data, limit, scan, whole=end)  # on from where the last one stopped
            _refuse_if_costly(data, path, limit, scan)
            if end:
                return
            # the next prefix: where the bound would fall at this prefix's density (and a
            # margin), so that a refusal reads little past it; at least a quarter more, at
            # most 4x (a file far under the bound is read in a few steps)
            ahead = int(len(data) * (limit + 1) / max(scan.tokens, 1) * 1.05)
            want = min(max(ahead, len(data) + len(data) // 4 + 1), 4 * len(data))
