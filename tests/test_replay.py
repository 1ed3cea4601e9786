"""gradientd replay: the same estimates from a log as from the simulator's arrays; CLI outputs."""

from __future__ import annotations

import argparse
import csv
import io
import math
import random
from pathlib import Path

import cantools
import pytest

from gradientd.can.logs import BackgroundTraffic, write_drive_log
from gradientd.commands import replay as replay_command
from gradientd.config import default_config_path, load_config
from gradientd.estimation import make_estimator
from gradientd.estimation.suspects import SUSPECT_BY_REASON
from gradientd.replay import load_samples, replay
from gradientd.samples import Sample, Status

REPO = Path(__file__).resolve().parents[1]
CONFIG = REPO / "configs" / "jaguar-xkr.yaml"


@pytest.fixture(scope="module")
def config():
    return load_config(CONFIG)


@pytest.fixture(scope="module")
def drive():
    from gradientd.sim import build_drive

    return build_drive("a_road", seed=7, duration_s=30.0)


@pytest.fixture(scope="module")
def drive_log(drive, config, tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("replay") / "can_a_road.log"
    write_drive_log(drive, config.can.db, path, background=BackgroundTraffic(1000, seed=2))
    return path


def run_cli(*argv: str) -> int:
    parser = argparse.ArgumentParser()
    replay_command.add_arguments(parser)
    return replay_command.run(parser.parse_args(list(argv)))


def held_back(config, samples: list[Sample]) -> list[Sample]:
    """The samples a strict decoder passes on: not the first frames of each protected
    message's counter sequence (gradientd.can.codec.CONFIRM_FRAMES), nor those still held
    when the log ends (HOLD_CYCLES of the slowest protected message's DBC cycle)."""
    from gradientd.can.codec import CONFIRM_FRAMES, HOLD_CYCLES

    message_of = {
        src.signal: mm.name for mm in config.signals.messages.values() for src in mm.sources
    }
    frames: dict[str, list[float]] = {}
    out = []
    for s in samples:
        name = message_of[s.signal]
        if name in config.can.protections:
            times = frames.setdefault(name, [])
            if s.t_s not in times[-1:]:
                times.append(s.t_s)
            if len(times) <= CONFIRM_FRAMES:
                continue
        out.append(s)
    cycles = [config.signals.messages[name].cycle_time_s or 0.0 for name in config.can.protections]
    end = max(s.t_s for s in samples) - HOLD_CYCLES * max(cycles, default=0.0)
    return [s for s in out if s.t_s <= end]


@pytest.mark.slow
def test_log_replay_equals_the_estimator_on_the_drives_arrays(drive, drive_log, config) -> None:
    from_log = []
    summary = replay([drive_log], config, on_estimate=lambda e, *_: from_log.append(e))
    samples = held_back(config, config.signals.samples_from_drive(drive))
    # candump -L keeps time stamps to the microsecond; with the arrays' times rounded the
    # same way the estimates are identical, bit for bit
    rounded = [Sample(round(s.t_s, 6), s.signal, s.value, s.values) for s in samples]
    estimator = make_estimator(config.vehicle, config.estimator)
    direct = [e for s in rounded if (e := estimator.push(s))]
    assert from_log == direct
    assert len(from_log) == summary.estimates > 1000
    assert summary.frames_rejected == 0 and not summary.log_stats.skipped
    assert summary.valid_estimates > 0.5 * summary.estimates
    # and with the arrays' exact times they agree to the estimator's sensitivity to a
    # half-microsecond shift of a sample at the edge of its differentiator window
    estimator = make_estimator(config.vehicle, config.estimator)
    exact = [e for s in samples if (e := estimator.push(s))]
    for a, b in zip(from_log, exact, strict=True):
        assert a.status == b.status and a.valid == b.valid
        assert a.t_s == pytest.approx(b.t_s, abs=0.51e-6)
        assert a.grade_deg == pytest.approx(b.grade_deg, abs=0.05)


def test_cli_writes_csv_frames_summary_and_plot(drive_log, tmp_path: Path, capsys) -> None:
    out, frames, png = tmp_path / "out.csv", tmp_path / "out.log", tmp_path / "out.png"
    args = [str(drive_log), "--config", str(CONFIG), "--out", str(out)]
    assert run_cli(*args, "--frames-out", str(frames), "--plot", str(png), "--summary") == 0
    rows = list(csv.DictReader(out.open()))
    assert list(rows[0])[:4] == ["t_s", "grade_deg", "valid", "status"]
    assert "inclinometer_deg" in rows[0] and "reference_deg" in rows[0]
    errors = [
        abs(float(r["grade_deg"]) - float(r["reference_deg"]))
        for r in rows
        if r["valid"] == "1" and r["reference_deg"]
    ]
    assert len(errors) > 500 and sum(errors) / len(errors) < 2.0
    assert {r["status"] for r in rows} <= {s.name for s in Status}
    assert any(r["valid"] == "1" for r in rows)
    assert all(float(r["grade_deg"]) == 0.0 for r in rows if r["valid"] == "0")
    err = capsys.readouterr().err
    assert "frames read:" in err and "frames rejected: 0" in err and "estimates:" in err
    assert "vs the inclinometer benchmark" in err
    # why and where from (issue #26 item 4): the last two columns and the summary's counts
    assert list(rows[0])[-3:] == ["reason", "source", "suspect"]
    # (issue #25) the input a failed check names, as the estimator names it
    named = {r: s.value for r, s in SUSPECT_BY_REASON.items()}
    assert all(r["suspect"] == named.get(r["reason"], "") for r in rows if r["valid"] == "0")
    assert {r["source"] for r in rows if r["valid"] == "1"} == {"FORCE_BALANCE"}
    assert all(r["source"] == "" for r in rows if r["valid"] == "0")
    assert all(r["reason"] for r in rows if r["status"] == "IMPLAUSIBLE_INPUT")
    n_valid = sum(r["valid"] == "1" for r in rows)
    assert f"valid estimates by source:\n  FORCE_BALANCE: {n_valid}" in err
    assert png.stat().st_size > 10_000 and png.read_bytes()[:4] == b"\x89PNG"

    # output frames: on the 20 ms grid in log time, decodable through the DBC
    db = cantools.database.load_file(str(REPO / "dbc" / "gradientd.dbc"))
    lines = frames.read_text().splitlines()
    # abs=5: the GNSS frames (mapped since #16) reach the bus ~75 ms after their epoch
    assert len(lines) == pytest.approx(30.0 / 0.02, abs=5)
    statuses = set()
    for k, line in enumerate(lines):
        stamp, _, frame = line.split()
        t = float(stamp[1:-1])
        assert t == pytest.approx(round(t / 0.02) * 0.02, abs=1e-6)
        frame_id, payload = frame.split("#")
        decoded = db.decode_message(int(frame_id, 16), bytes.fromhex(payload))
        assert decoded["OutputCounter"] == k % 16
        statuses.add(str(decoded["GradientStatus"]))
        if str(decoded["GradientStatus"]) != "VALID":
            assert decoded["RoadGradient"] == 0
    assert "VALID" in statuses and len(statuses) > 1


def test_default_is_the_bundled_config_and_csv_on_stdout(drive_log, capsys) -> None:
    assert default_config_path().is_file()
    assert run_cli(str(drive_log)) == 0
    out = capsys.readouterr().out
    header = out.splitlines()[0]
    assert header.startswith("t_s,grade_deg,valid,status")
    assert len(out.splitlines()) > 1000


def test_garbage_logs_replay_to_the_end(config, tmp_path: Path, drive_log) -> None:
    text = drive_log.read_text().splitlines()
    head, tail = text[: len(text) // 2], text[len(text) // 2 :]
    t_mid = head[-1].split()[0]
    junk = [
        "garbage",
        "(12.5) can0 0B0#123",
        f"{t_mid} can0 0B0#R",
        "",
        "\x00\x01",
        f"{t_mid} can0 0B0#8813",
        f"{t_mid} can0 0B0#88138813881388138813",
    ]
    bad = tmp_path / "can_bad.log"
    last = tail[-1].split()[0] + " can0 0B0#8813881388138813"  # a mapped ID, cut short:
    bad.write_text("\n".join([*head, *junk, *tail, last])[:-7])
    summary = replay([bad], config)
    assert summary.log_stats.lines == len(text) + len(junk) + 1
    # "garbage", the odd-length hex, the binary junk and the truncated last line
    assert summary.log_stats.skipped == {"garbage": 4, "not_data_frame": 1}
    assert summary.rejects[("WHEEL_SPEEDS", "short_data")] == 1
    assert summary.rejects[("WHEEL_SPEEDS", "bad_dlc")] == 1
    assert summary.estimates > 1000  # it went on to the end
    assert "lines skipped: 5" in summary.format()


def test_lines_out_of_order_are_put_back_in_order(config, tmp_path: Path, drive_log) -> None:
    lines = drive_log.read_text().splitlines()
    rng = random.Random(5)
    for i in range(0, len(lines) - 8, 8):  # shuffle within blocks of 8 lines (~2 ms)
        block = lines[i : i + 8]
        rng.shuffle(block)
        lines[i : i + 8] = block
    shuffled = tmp_path / "can_shuffled.log"
    shuffled.write_text("\n".join(lines) + "\n")
    a, b = [], []
    replay([drive_log], config, on_estimate=lambda e, *_: a.append(e))
    summary = replay([shuffled], config, on_estimate=lambda e, *_: b.append(e))
    assert summary.log_stats.reordered > 1000
    assert sum(summary.samples_ignored.values()) == 0
    assert a == b


def test_through_the_gradientd_command(drive_log, tmp_path: Path, capsys) -> None:
    from gradientd.commands.cli import main

    assert main(["replay", str(drive_log), "--out", str(tmp_path / "a.csv")]) == 0
    bad = tmp_path / "bad.yaml"
    bad.write_text(CONFIG.read_text().replace("signal: EngineTorque", "signal: EngineTorq"))
    (tmp_path / "gradientd.dbc").write_bytes((REPO / "dbc" / "gradientd.dbc").read_bytes())
    bad.write_text(bad.read_text().replace("gradientd:gradientd.dbc", "gradientd.dbc"))
    assert main(["replay", str(drive_log), "--config", str(bad)]) == 78
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"gradientd: error: {bad}:")
    assert "did you mean EngineTorque" in err[0]


def test_missing_log_is_ex_noinput(tmp_path: Path, capsys) -> None:
    assert run_cli(str(tmp_path / "nope.log")) == 66
    assert "no such log file" in capsys.readouterr().err


def test_logs_with_time_going_back_restart_the_estimator(config, drive_log) -> None:
    summary = replay([drive_log, drive_log], config)
    once = replay([drive_log], config)
    assert summary.estimator_resets == 1
    assert summary.estimates == 2 * once.estimates
    assert summary.valid_estimates == 2 * once.valid_estimates


def test_load_samples_gives_every_decoded_sample(config, drive, drive_log) -> None:
    samples = load_samples([drive_log], config)
    assert len(samples) == len(held_back(config, config.signals.samples_from_drive(drive)))


def test_help_explains_every_flag() -> None:
    parser = argparse.ArgumentParser(formatter_class=argparse.RawDescriptionHelpFormatter)
    replay_command.add_arguments(parser)
    text = io.StringIO()
    parser.print_help(text)
    for flag in ("--config", "--out", "--frames-out", "--plot", "--summary", "--progress"):
        assert flag in text.getvalue()
    for action in parser._actions:
        assert action.help, action.dest
    first = replay_command.__doc__.strip().splitlines()[0]
    assert first and len(first) < 80


def test_progress_on_request(drive_log, tmp_path: Path, capsys) -> None:
    assert run_cli(str(drive_log), "--out", str(tmp_path / "x.csv"), "--progress") == 0
    err = capsys.readouterr().err
    assert "replay:" in err and "lines" in err
    assert math.isfinite(float(err.split("t=")[-1].split(" s")[0]))


def test_the_summary_says_why_not_valid_and_where_valid_came_from() -> None:
    """IMPLAUSIBLE_INPUT by the check that failed, VALID by source (issue #26 item 4)."""
    from collections import Counter

    from gradientd.replay import ReplaySummary

    s = ReplaySummary(
        estimates=10,
        valid_estimates=6,
        status_counts=Counter({"VALID": 6, "IMPLAUSIBLE_INPUT": 4}),
        reason_counts=Counter({"wheel_speeds": 3, "torque_envelope": 1}),
        source_counts=Counter({"FUSED": 5, "KINEMATIC": 1}),
    )
    text = s.format()
    assert "  IMPLAUSIBLE_INPUT: 4\n    wheel_speeds: 3\n    torque_envelope: 1\n" in text
    assert "valid estimates by source:\n  FUSED: 5\n  KINEMATIC: 1" in text
