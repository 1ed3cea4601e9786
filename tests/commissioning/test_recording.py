"""A recording's columns are what cantools decodes from each frame (every signal, Intel and
Motorola, signed, scaled), and the mapped inputs are what the decoder gives."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from gradientd.can.codec import FrameDecoder
from gradientd.can.dbc import read_dbc
from gradientd.commissioning.inputs import mapped_inputs
from gradientd.commissioning.recording import from_frames, read_recording
from gradientd.config import load_config

pytestmark = pytest.mark.slow  # the fast loop (plain `pytest`) skips these

REPO = Path(__file__).resolve().parents[2]


def _opendbc(name: str) -> Path:
    import opendbc

    return Path(opendbc.__file__).parent / "dbc" / name


# Intel (gradientd, Hyundai) and Motorola (Toyota) byte order, signed and unsigned fields
DBCS = {
    "gradientd": REPO / "dbc" / "gradientd.dbc",
    "toyota": _opendbc("toyota_2017_ref_pt.dbc"),
    "hyundai": _opendbc("hyundai_kia_generic.dbc"),
}
_loaded: dict[str, Any] = {}


def _db(name: str) -> Any:
    if name not in _loaded:
        _loaded[name] = read_dbc(DBCS[name]).db
    return _loaded[name]


@settings(max_examples=40, deadline=None)
# a 64-bit unsigned signal with its top bit set (read as a negative int64 before)
@example(which="hyundai", pick=1311, payloads=[b"\x00" * 7 + b"\x80"])
@given(
    which=st.sampled_from(sorted(DBCS)),
    pick=st.integers(0, 10_000),
    payloads=st.lists(st.binary(min_size=8, max_size=8), min_size=1, max_size=6),
)
def test_columns_are_cantools_decodes(which: str, pick: int, payloads: list[bytes]) -> None:
    db = _db(which)
    plain = [m for m in db.messages
             if m.length <= 8 and not any(s.multiplexer_ids for s in m.signals)]  # fmt: skip
    message = plain[pick % len(plain)]
    frames = [(0.01 * i, message.frame_id, bool(message.is_extended_frame), p[: message.length])
              for i, p in enumerate(payloads)]  # fmt: skip
    rec = from_frames(frames, db)
    got = rec.messages[message.name]
    for sig in message.signals:
        want = [
            message.decode(p[: message.length], decode_choices=False, scaling=True,
                           allow_truncated=True)[sig.name]
            for p in payloads
        ]  # fmt: skip
        col = got.physical(sig.name)
        if sig.is_float:
            np.testing.assert_array_equal(np.isnan(col), np.isnan(np.asarray(want, float)))
            ok = ~np.isnan(col)
            np.testing.assert_allclose(col[ok], np.asarray(want, float)[ok], rtol=1e-6)
        else:
            np.testing.assert_allclose(col, np.asarray(want, dtype=float), rtol=0, atol=1e-9)


def test_frames_on_other_ids_and_of_other_lengths_are_counted_not_kept() -> None:
    db = _db("gradientd")
    wheel = db.get_message_by_name("WHEEL_SPEEDS")
    frames = [
        (0.0, wheel.frame_id, False, bytes(8)),
        (0.01, wheel.frame_id, False, bytes(7)),  # short
        (0.02, 0x7FE, False, bytes(8)),  # not in the DBC
    ]
    rec = from_frames(frames, db)
    assert rec.messages["WHEEL_SPEEDS"].n == 1
    assert rec.messages["WHEEL_SPEEDS"].wrong_length == 1
    assert sum(rec.other_ids.values()) == 1


@pytest.fixture(scope="module")
def sonata(tmp_path_factory: pytest.TempPathFactory) -> tuple[Any, Path]:
    from gradientd.can.encode import write_config_log
    from gradientd.sim import build_drive
    from tests.realcars import cars

    config = load_config(REPO / "configs" / "hyundai-sonata-lf-6at.yaml")
    log = tmp_path_factory.mktemp("rec") / "sonata.log"
    write_config_log(build_drive("country", 1, 30.0, car=cars.SONATA_6AT), config, log)
    return config, log


def test_mapped_inputs_are_the_decoders_samples(sonata: tuple[Any, Path]) -> None:
    """On a clean recording every input's column equals what the streaming decoder gives
    (the decoder checks and drops; here nothing is dropped)."""
    config, log = sonata
    rec = read_recording([log], config.can.db)
    inputs = mapped_inputs(config, rec)
    decoder = FrameDecoder(config.can.db, config.signals, can_settings=config.can)
    from gradientd.can.logs import read_frames

    by_signal: dict[object, list[float]] = {}
    t_end = 0.0
    for t, fid, ext, data in read_frames(log):
        t_end = t
        for s in decoder.decode(fid, data, t, ext):
            by_signal.setdefault(s.signal, []).append(s.value)
    # the frames still held at the end (a counter's integrity hold): released by time
    for s in decoder.advance(t_end + 10.0):
        by_signal.setdefault(s.signal, []).append(s.value)
    for signal, series in inputs.items():
        got = by_signal[signal]
        # the decoder holds back the first frames of a counter sequence (unconfirmed)
        tail = series.value[len(series.value) - len(got) :]
        np.testing.assert_allclose(tail, got, rtol=1e-12, atol=1e-12, err_msg=str(signal))
