"""`gradientd simulate`: a candump -L log through the DBC plus the truth CSV."""

import argparse
from pathlib import Path

import cantools
import numpy as np

from gradientd.commands import simulate

DBC = Path(__file__).resolve().parents[2] / "dbc" / "gradientd.dbc"


def _run(*argv: str) -> int:
    p = argparse.ArgumentParser()
    simulate.add_arguments(p)
    return simulate.run(p.parse_args(list(argv)))


def test_simulate_writes_a_decodable_log_and_the_truth(tmp_path, capsys):
    assert _run("--scenario", "motorway", "--duration", "6", "--seed", "4", "--out",
                str(tmp_path)) == 0  # fmt: skip
    log = (tmp_path / "motorway.log").read_text().splitlines()
    assert len(log) > 1000
    db = cantools.database.load_file(str(DBC))
    ids = set()
    for line in log[:400]:
        ts, chan, frame = line.split()
        assert ts.startswith("(") and chan == "can0"
        can_id, data = frame.split("#")
        msg = db.get_message_by_frame_id(int(can_id, 16))
        msg.decode(bytes.fromhex(data))
        ids.add(msg.name)
    assert {"ENGINE_DATA", "WHEEL_SPEEDS", "TRANSMISSION_DATA", "BRAKE_DATA"} <= ids
    truth = np.genfromtxt(tmp_path / "motorway.truth.csv", delimiter=",", names=True)
    for col in ("t_s", "speed_mps", "accel_mps2", "grade_deg", "mass_kg", "gear"):
        assert col in truth.dtype.names
    assert abs(truth["t_s"][-1] - 6.0) < 0.011


def test_same_seed_gives_identical_files(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    for d in (a, b):
        assert _run("--scenario", "urban", "--duration", "3", "--out", str(d)) == 0
    assert (a / "urban.log").read_bytes() == (b / "urban.log").read_bytes()
    assert (a / "urban.truth.csv").read_bytes() == (b / "urban.truth.csv").read_bytes()


def test_list_and_errors(capsys):
    assert _run("--list") == 0
    out = capsys.readouterr().out
    assert "a_road" in out and "cal_coastdown" in out
    assert _run("--scenario", "a_road") == 64  # no --out
    try:
        _run("--scenario", "a_raod", "--out", "/tmp/x")
    except SystemExit as exc:
        assert "a_road" in str(exc)
    else:
        raise AssertionError("unknown scenario accepted")
