"""Bounded replay (issue #15 item 4, issue #14 item 1's replay part).

Before: memory grew with line length (a 1 GiB line: 3.1 GB RSS; a 1 GiB gzip member
4.2 GB; an 18 MB .gz of zeros a MemoryError traceback); one `(nan)`, `(inf)` or `(1e12)`
time stamp made `--frames-out` raise or never end, as did two logs of which one has
relative and one epoch time; `(inf)` on 2 % of lines gave 0 of 14,702 estimates VALID
and "log time: -inf s"; 4 KiB corrupted in the middle of a BLF dropped the rest of the
file; a BLF cut mid-record showed no sign of it; a directory, FIFO or /dev/zero was
"no such log file"; and a log from which nothing could be decoded replayed with exit 0
and a header-only CSV.
"""

from __future__ import annotations

import argparse
import gzip
import os
import random
import resource
import threading
import time
import tracemalloc
import zlib
from pathlib import Path

import can
import pytest

from gradientd.can.logs import BackgroundTraffic, LogStats, read_frames, write_drive_log
from gradientd.commands import replay as replay_command
from gradientd.config import load_config
from gradientd.replay import replay

REPO = Path(__file__).resolve().parents[1]
CONFIG = REPO / "configs" / "jaguar-xkr.yaml"
MAX_OUTPUT_GAP_S = 1.0  # gradientd.replay.MAX_OUTPUT_GAP_S (the promise, restated)


@pytest.fixture(scope="module")
def config():
    return load_config(CONFIG)


@pytest.fixture(scope="module")
def drive_log(config, tmp_path_factory) -> Path:
    from gradientd.sim import build_drive

    drive = build_drive("motorway", seed=3, duration_s=20.0)
    path = tmp_path_factory.mktemp("bounds") / "can_motorway.log"
    write_drive_log(drive, config.can.db, path, background=BackgroundTraffic(500, seed=1))
    return path


def run_cli(*argv: str) -> int:
    parser = argparse.ArgumentParser()
    replay_command.add_arguments(parser)
    return replay_command.run(parser.parse_args(list(argv)))


def _rss_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


@pytest.mark.slow
def test_a_long_line_is_skipped_with_memory_independent_of_its_length(config, tmp_path, drive_log):
    lines = drive_log.read_text().splitlines(keepends=True)
    path = tmp_path / "can_long.log"
    with open(path, "w") as f:
        f.writelines(lines[: len(lines) // 2])
        chunk = "A" * (1 << 20)
        for _ in range(200):  # one 200 MiB line (a 1 GiB one behaves the same, only slower)
            f.write(chunk)
        f.write("\n")
        f.writelines(lines[len(lines) // 2 :])
    clean = replay([drive_log], config)
    tracemalloc.start()
    try:
        summary = replay([path], config)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    print(f"200 MiB line: skipped {dict(summary.log_stats.skipped)}, peak {peak / 2**20:.1f} MiB")
    assert summary.log_stats.skipped == {"line_too_long": 1}
    assert summary.estimates == clean.estimates  # everything else read
    assert peak < 8 * 2**20  # measured ~2 MiB: a chunk and a line, not the line


@pytest.mark.slow
def test_a_gzip_of_zeros_is_refused_in_bounded_memory_and_time(config, tmp_path):
    """1 GiB of NULs in a 1 MB .gz (the issue's 18 MB .gz inflates to 18 GB)."""
    path = tmp_path / "zeros.log.gz"
    deflate = zlib.compressobj(9, zlib.DEFLATED, 31)
    with open(path, "wb") as f:
        block = bytes(1 << 20)
        for _ in range(1024):
            f.write(deflate.compress(block))
        f.write(deflate.flush())
    rss0 = _rss_mib()
    t0 = time.process_time()  # CPU time: inflating is CPU work, and host load adds none
    summary = replay([path], config)
    took = time.process_time() - t0
    print(f"1 GiB of zeros in {path.stat().st_size:,} bytes of gzip: {took:.2f} s of CPU, "
          f"{dict(summary.log_stats.skipped)}, RSS +{_rss_mib() - rss0:.0f} MiB")  # fmt: skip
    assert summary.log_stats.skipped == {"line_too_long": 1, "not_text": 1}
    assert took < 5.0  # 64 MiB inflated, not 1 GiB (~0.6 s here)
    assert _rss_mib() - rss0 < 20


@pytest.mark.parametrize("bad", ["(nan)", "(inf)", "(-inf)", "(1e12)", "(-5.0)"])
def test_absurd_time_stamps_are_counted_and_frames_out_stays_bounded(
    bad, config, tmp_path, drive_log
):
    lines = drive_log.read_text().splitlines()
    rng = random.Random(1)
    out = []
    n_bad = 0
    mapped = {f"{m.frame_id:03X}" for m in config.signals.messages.values()}
    for line in lines:
        out.append(line)
        if line.split()[2].split("#")[0] in mapped and rng.random() < 0.05:
            # 5 % of the mapped frames again, with the absurd time stamp
            out.append(bad + line[line.index(")") + 1 :])
            n_bad += 1
    path = tmp_path / "can_bad_t.log"
    path.write_text("\n".join(out) + "\n")
    # CPU times, the clean log's the baseline: host load stretches neither
    t0 = time.process_time()
    clean = replay([drive_log], config, on_output_frame=lambda t, p: None)
    clean_s = time.process_time() - t0
    frames: list[float] = []
    t0 = time.process_time()
    summary = replay([path], config, on_output_frame=lambda t, p: frames.append(t))
    took = time.process_time() - t0
    assert summary.log_stats.skipped["bad_timestamp"] == n_bad > 10
    assert summary.valid_estimates == clean.valid_estimates > 0
    assert summary.output_frames == clean.output_frames == len(frames)
    assert abs(summary.log_span_s - clean.log_span_s) < 1e-6
    assert took < 10 * max(clean_s, 0.2)
    assert "log time: " in summary.format() and "inf" not in summary.format().split("log time")[1]


def test_logs_with_different_time_bases_are_separate_recordings(config, tmp_path, drive_log):
    """One log in relative time (candump -tz style), one in epoch time: each is replayed,
    the output grid does not fill the 1.7e9 s between them, the summary says so."""
    lines = drive_log.read_text().splitlines()
    t0 = float(lines[0][1 : lines[0].index(")")])

    def rebased(name: str, start: float) -> Path:
        path = tmp_path / name
        path.write_text(
            "\n".join(
                f"({float(x[1 : x.index(')')]) - t0 + start:.6f}){x[x.index(')') + 1 :]}"
                for x in lines
            )
            + "\n"
        )
        return path

    relative, epoch = rebased("can_relative.log", 0.0), rebased("can_epoch.log", 1.7e9)
    t_start = time.process_time()  # CPU times, the one log's the baseline
    once = replay([relative], config, on_output_frame=lambda t, p: None)
    once_s = time.process_time() - t_start
    t_start = time.process_time()
    both = replay([relative, epoch], config, on_output_frame=lambda t, p: None)
    assert time.process_time() - t_start < 20 * max(once_s, 0.2)
    assert both.estimates == 2 * once.estimates
    assert both.estimator_resets == 1
    assert abs(both.output_frames - 2 * once.output_frames) <= 2 + MAX_OUTPUT_GAP_S / 0.02
    text = both.format()
    assert "time bases differ" in text and "relative" in text and "epoch" in text


def test_a_gap_in_the_log_gives_at_most_a_second_of_output_frames(config, tmp_path, drive_log):
    lines = drive_log.read_text().splitlines()
    half = len(lines) // 2

    def shifted(line: str, by: float) -> str:
        t = float(line[1 : line.index(")")])
        return f"({t + by:.6f}){line[line.index(')') + 1 :]}"

    path = tmp_path / "can_gap.log"
    path.write_text("\n".join([*lines[:half], *(shifted(x, 30.0) for x in lines[half:])]) + "\n")
    once = replay([drive_log], config, on_output_frame=lambda t, p: None)
    gap = replay([path], config, on_output_frame=lambda t, p: None)
    extra = gap.output_frames - once.output_frames
    print(f"30 s gap: {extra} extra output frames, {gap.output_frames_skipped} not written")
    assert 0 < extra <= MAX_OUTPUT_GAP_S / 0.02 + 1
    assert gap.output_frames_skipped >= (30.0 - MAX_OUTPUT_GAP_S) / 0.02 - 2


def _blf(config, tmp_path: Path, n: int = 6000) -> Path:
    from gradientd.can.codec import MessagePacker

    packer = MessagePacker(config.can.db.get_message_by_name("WHEEL_SPEEDS"))
    path = tmp_path / "can_drive.blf"
    with can.BLFWriter(str(path)) as w:
        for k in range(n):
            data = packer.pack({w_: 60.0 + (k % 100) * 0.01 for w_ in (
                "WheelSpeedFL", "WheelSpeedFR", "WheelSpeedRL", "WheelSpeedRR")})  # fmt: skip
            w.on_message_received(
                can.Message(timestamp=1.7e9 + k * 0.02, arbitration_id=0xB0, data=data)
            )
            w.on_message_received(
                can.Message(timestamp=1.7e9 + k * 0.02 + 0.001, arbitration_id=0x555, data=b"x")
            )
    return path


def test_a_corrupt_blf_object_is_skipped_and_the_rest_read(config, tmp_path):
    path = _blf(config, tmp_path)
    data = path.read_bytes()
    bad = bytearray(data)
    mid = len(bad) // 2
    bad[mid : mid + 4096] = random.Random(2).randbytes(4096)
    damaged = tmp_path / "can_damaged.blf"
    damaged.write_bytes(bytes(bad))
    whole = LogStats()
    n_whole = len(list(read_frames(path, None, whole)))
    stats = LogStats()
    n = len(list(read_frames(damaged, None, stats)))
    print(f"4 KiB corrupted in {len(data):,} bytes: {n} of {n_whole} frames, "
          f"{dict(stats.skipped)}, {stats.damaged_bytes} bytes skipped")  # fmt: skip
    theirs = 0
    try:
        for _ in can.BLFReader(str(damaged)):
            theirs += 1
    except Exception:  # python-can stops at the damage
        pass
    print(f"python-can read {theirs} before the damage")
    assert n_whole == 12000
    # one 128 KiB container (~2,700 frames) is lost with the damage, the rest is read
    assert n > 0.7 * n_whole and n > theirs + 2000
    assert stats.skipped["blf_bad_container"] + stats.skipped["blf_corrupt"] >= 1


def test_a_truncated_blf_is_reported(config, tmp_path):
    path = _blf(config, tmp_path)
    data = path.read_bytes()
    cut = tmp_path / "can_cut.blf"
    cut.write_bytes(data[: len(data) * 2 // 3 + 7])
    stats = LogStats()
    n = len(list(read_frames(cut, None, stats)))
    assert 0 < n < 12000
    assert stats.skipped["truncated"] == 1


def test_the_blf_reader_matches_python_can_on_a_good_file(config, tmp_path):
    path = _blf(config, tmp_path, 2000)
    ours = list(read_frames(path))
    theirs = [
        (m.timestamp, m.arbitration_id, m.is_extended_id, bytes(m.data))
        for m in can.BLFReader(str(path))
    ]
    assert len(ours) == len(theirs) == 4000
    for a, b in zip(ours, theirs, strict=True):
        assert a[1:] == b[1:]
        assert a[0] == pytest.approx(b[0], abs=1e-6)


@pytest.mark.parametrize("kind", ["directory", "fifo", "device"])
def test_what_is_not_a_log_file_is_named(kind, tmp_path, capsys):
    if kind == "directory":
        path, said = tmp_path, "is a directory, not a regular file"
    elif kind == "fifo":
        path, said = tmp_path / "fifo.log", "is a FIFO (named pipe), not a regular file"
        os.mkfifo(path)
    else:
        path, said = Path("/dev/zero"), "is a character device, not a regular file"
    # never blocked on the FIFO: a blocking open would hang for ever, so the run gets 30 s
    # on a thread (a wall-time bound of 1 s only measured the host's load)
    rc: list[int] = []
    worker = threading.Thread(target=lambda: rc.append(run_cli(str(path))), daemon=True)
    worker.start()
    worker.join(30.0)
    assert not worker.is_alive(), f"blocked on the {kind}"
    assert rc == [66]
    err = capsys.readouterr().err
    assert err.strip() == f"gradientd: error: {path}: {said}"


@pytest.mark.parametrize(
    "content",
    [b"", b"garbage\n" * 100, b"(1.000000) can0 555#0011\n" * 100, gzip.compress(b"\x00" * 10)],
    ids=["empty", "garbage", "unmapped-ids", "zeros-gz"],
)
def test_nothing_decoded_is_exit_65_with_a_clear_line(content, tmp_path, capsys):
    path = tmp_path / ("empty.log.gz" if content[:2] == b"\x1f\x8b" else "empty.log")
    path.write_bytes(content)
    out = tmp_path / "out.csv"
    assert run_cli(str(path), "--out", str(out)) == 65
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("gradientd: error: nothing could be decoded")
    assert "lines read" in err[0]


def test_a_good_log_still_exits_0(drive_log, tmp_path):
    assert run_cli(str(drive_log), "--out", str(tmp_path / "a.csv")) == 0


def test_the_restated_gap_bound_is_the_code_s() -> None:
    from gradientd import replay as module

    assert module.MAX_OUTPUT_GAP_S == MAX_OUTPUT_GAP_S
