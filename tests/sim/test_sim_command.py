"""`gradientd simulate`: a candump -L log through the DBC plus the truth CSV."""

import argparse
from pathlib import Path

import cantools
import numpy as np
import pytest

from gradientd.commands import simulate
from gradientd.commands.exits import UsageError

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
    with pytest.raises(UsageError, match="did you mean a_road"):  # exit 64 (commands.cli)
        _run("--scenario", "a_raod", "--out", "/tmp/x")


def test_any_car_through_the_dbc_and_the_cars_listed(tmp_path, capsys):
    assert _run("--list") == 0
    out = capsys.readouterr().out
    for car in ("xkr", "bmw_330i", "golf_dsg", "civic_cvt"):
        assert car in out
    assert _run("--scenario", "urban", "--car", "civic_cvt", "--duration", "4", "--out",
                str(tmp_path)) == 0  # fmt: skip
    db = cantools.database.load_file(str(DBC))
    names = set()
    for line in (tmp_path / "urban.log").read_text().splitlines():
        can_id, data = line.split()[2].split("#")
        msg = db.get_message_by_frame_id(int(can_id, 16))
        decoded = msg.decode(bytes.fromhex(data), decode_choices=False)
        names.add(msg.name)
        if msg.name == "CVT_DATA":
            assert 0.4 <= decoded["CvtRatio"] <= 2.65
    assert {"CVT_DATA", "ESC_DATA", "GNSS_POSITION", "GNSS_STATUS"} <= names
    truth = np.genfromtxt(tmp_path / "urban.truth.csv", delimiter=",", names=True)
    assert {"gear_code", "gear_ratio", "latitude_deg", "specific_force_mps2"} <= set(
        truth.dtype.names
    )
    assert _run("--scenario", "urban", "--car", "civic", "--out", str(tmp_path)) == 64


def test_a_route_many_times_and_sensors_off(tmp_path):
    assert _run("--scenario", "hilly_route", "--route-seed", "2", "--runs", "2", "--duration",
                "5", "--no-gnss", "--no-accelerometer", "--out", str(tmp_path)) == 0  # fmt: skip
    a = np.genfromtxt(tmp_path / "hilly_route-run0.truth.csv", delimiter=",", names=True)
    b = np.genfromtxt(tmp_path / "hilly_route-run1.truth.csv", delimiter=",", names=True)
    assert a["latitude_deg"][0] == b["latitude_deg"][0]  # the same route ...
    assert a["mass_kg"][0] != b["mass_kg"][0]  # ... another load
    log = (tmp_path / "hilly_route-run0.log").read_text()
    assert "#" in log and " 0E8#" not in log and " 0B8#" not in log
    assert _run("--scenario", "urban", "--runs", "2", "--out", str(tmp_path)) == 64
