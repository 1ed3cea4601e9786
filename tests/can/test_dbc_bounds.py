"""The DBC cost check on a file's growing prefix decides as the check on the whole file
does (gradientd.can.dbc_bounds.check_file_parse_cost): it refuses what the whole file's
check refuses and nothing else, whatever falls on a prefix's edge (a word, a string, an
escape), and says why truly (a long string with its line, or more tokens than the bound:
a prefix may find the latter before it reaches a long string that comes later)."""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import BinaryIO

from hypothesis import given, settings
from hypothesis import strategies as st

import gradientd.can.dbc_bounds as bounds
from gradientd.can.dbc_bounds import (
    MAX_STRING_BYTES,
    check_file_parse_cost,
    check_parse_cost,
    count_tokens,
)
from gradientd.validate import ConfigError

_TOKENS = st.one_of(
    st.text("ab_9.+-", min_size=1, max_size=12),  # words and numbers
    st.sampled_from([":", ";", "|", "@", "(", ")", ",", "[", "]"]),
    st.text('ab "\\\n', max_size=20).map(lambda s: '"' + s),  # strings, escapes, cut ones
    st.just('"' + "x" * (MAX_STRING_BYTES + 1) + '"'),  # a string over the bound
)
_GAPS = st.sampled_from([" ", "\n", "  ", "\t", " \n "])


def _verdict(check) -> tuple[str, int | None] | None:
    try:
        check()
    except ConfigError as exc:
        return str(exc).split(": ", 1)[1], exc.line
    return None


@settings(max_examples=150, deadline=None)
@given(
    parts=st.lists(st.tuples(_TOKENS, _GAPS), max_size=60),
    limit=st.integers(1, 80),
    first=st.integers(1, 64),
)
def test_a_prefix_refuses_what_the_whole_file_refuses(parts, limit, first) -> None:
    text = "".join(token + gap for token, gap in parts)
    data = text.encode()
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "x.dbc"
        path.write_bytes(data)
        whole = _verdict(lambda: check_parse_cost(data, path, limit))
        prefix = _verdict(lambda: check_file_parse_cost(path, 1 << 26, limit, first_bytes=first))
    assert (prefix is None) == (whole is None)
    if prefix is not None and "quoted string" in prefix[0]:
        assert prefix == whole  # the same string, found at the same token
    elif prefix is not None:
        assert count_tokens(data) > limit


class _CountingReader:
    """A file whose reads are summed."""

    def __init__(self, f: BinaryIO) -> None:
        self.f, self.read_bytes = f, 0

    def read(self, n: int = -1) -> bytes:
        chunk = self.f.read(n)
        self.read_bytes += len(chunk)
        return chunk

    def __enter__(self) -> _CountingReader:
        return self

    def __exit__(self, *exc: object) -> None:
        self.f.close()


def test_an_8_mib_dbc_is_refused_after_reading_a_fraction_of_it(tmp_path, monkeypatch) -> None:
    """The point of the prefix: a DBC far over the bound is not read whole (reading 8 MiB
    into fresh memory took 0.4-0.5 s in user-mode-linux)."""
    path = tmp_path / "big.dbc"
    path.write_bytes(b"BO_ 1 M: 8 X\n" * ((8 << 20) // 13))
    readers: list[_CountingReader] = []
    real = bounds.open_regular

    def counting(p: Path, n: int) -> _CountingReader:
        readers.append(_CountingReader(real(p, n)))
        return readers[-1]

    monkeypatch.setattr(bounds, "open_regular", counting)
    refused = _verdict(lambda: check_file_parse_cost(path, 32 << 20, limit=250_000))
    assert refused is not None and "more than 250,000 tokens" in refused[0]
    assert readers[0].read_bytes <= 4 << 20 < path.stat().st_size
