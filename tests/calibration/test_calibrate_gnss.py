"""`gradientd calibrate --gnss` end to end: ordinary simulated drives (no calibration
scenario, no inclinometer) as candump logs, GNSS on the bus or as a GPX track beside the
log, calibrated into a config that runs as it is, near the one from the full calibration
set; and bad input refused with the exit codes of the command (65 data, 66 no input)."""

from __future__ import annotations

import contextlib
import io
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import pytest

from gradientd.can.logs import write_drive_log
from gradientd.config import load_config
from gradientd.estimation import make_estimator
from gradientd.samples import Signal
from gradientd.sim import build_drive
from gradientd.sim.sensors import SensorSpec

pytestmark = pytest.mark.slow  # the fast loop (plain `pytest`) skips these

ROOT = Path(__file__).resolve().parents[2]
BASE = ROOT / "configs" / "sim-xkr-calibrated.yaml"  # A, B, C, kb, eta get fitted again
REFERENCE = ROOT / "configs" / "sim-xkr-fusion.yaml"  # the full calibration set's
# ordinary drives: evaluation scenarios, seeds none of the suites score
DRIVES = (("a_road", 31, 200.0), ("country", 32, 200.0), ("motorway", 33, 150.0))
T0 = datetime(2024, 5, 1, 8, 0, 0, tzinfo=UTC).timestamp()


def _cli(*argv: str) -> tuple[int, str, str]:
    from gradientd.commands.cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(list(argv))
    return code, out.getvalue(), err.getvalue()


def _gpx(drive, path: Path) -> None:
    """The drive's GNSS as a GPX track of a phone logger: UTC times, its own clock."""
    pos, st = drive.messages["GNSS_POSITION"], drive.messages["GNSS_STATUS"]
    lines = ['<?xml version="1.0"?>', '<gpx version="1.1" creator="test"><trk><trkseg>']
    for k, t in enumerate(pos.t_s):
        if st.signals["FixQuality"][k] == 0:
            continue
        tm = datetime.fromtimestamp(T0 + t, UTC).isoformat().replace("+00:00", "Z")
        lines.append(
            f'<trkpt lat="{pos.signals["Latitude"][k]:.7f}" '
            f'lon="{pos.signals["Longitude"][k]:.7f}"><ele>{st.signals["Altitude"][k]:.1f}'
            f"</ele><time>{tm}</time></trkpt>"
        )
    path.write_text("\n".join([*lines, "</trkseg></trk></gpx>"]) + "\n")


@pytest.fixture(scope="module")
def logs(tmp_path_factory) -> dict[str, Path]:
    out = tmp_path_factory.mktemp("ordinary")
    db = load_config(BASE).can.db
    paths = {}
    for name, seed, seconds in DRIVES:
        drive = build_drive(name, seed, seconds, sensors=SensorSpec(inclinometer=False))
        assert "INCLINOMETER" not in drive.messages
        paths[name] = out / f"{name}.log"
        write_drive_log(drive, db, paths[name])
        if name == "country":  # and the same drive's GNSS as a track beside a copy of it
            (out / "tracked").mkdir()
            paths["tracked"] = out / "tracked" / "country.log"
            paths["tracked"].write_bytes(paths[name].read_bytes())
            _gpx(drive, out / "tracked" / "country.gpx")
    return paths


@pytest.fixture(scope="module")
def calibrated(logs, tmp_path_factory) -> tuple[Path, str]:
    out = tmp_path_factory.mktemp("gnss-calibrated") / "car.yaml"
    code, text, err = _cli(
        "calibrate", "--config", str(BASE), "--gnss",
        *(str(logs[n]) for n, _, _ in DRIVES), "--out", str(out),
    )  # fmt: skip
    assert code == 0, err
    return out, text


def _mae(config: Path, drive) -> float:
    cfg = load_config(config)
    est = make_estimator(cfg.vehicle, cfg.estimator)
    rows = [(e.t_s, e.grade_deg) for s in cfg.signals.samples_from_drive(drive)
            if (e := est.push(s)) is not None and e.valid]  # fmt: skip
    t, g = np.array(rows).T
    return float(np.mean(np.abs(g - np.interp(t, drive.truth.t_s, drive.truth.grade_deg))))


def test_calibrate_from_ordinary_drives_with_gnss(calibrated) -> None:
    path, text = calibrated
    # what it fitted, against what
    assert "GNSS: the wheel speeds read +1." in text  # the simulated tyres: ~1 % fast
    assert "effective rolling radius is 0.33" in text
    assert text.count("GNSS from the bus") == len(DRIVES)
    assert "paper model against the GNSS gradient" in text
    assert "driveline: inertia engine side" in text
    assert "accelerometer: offset +0.0" in text
    cfg = load_config(path)
    assert cfg.estimator.method == "fusion"
    assert cfg.vehicle.driveline is not None and cfg.vehicle.driveline.calibrated
    # the XKR's ESC accelerometer reads g sin(0.35 deg) + 0.02 = 0.080 m/s^2 (+/- its
    # turn-on bias of 0.005 per drive): from 550 s of driving against GNSS within 0.01
    assert cfg.estimator.options.accel_offset_mps2 == pytest.approx(0.080, abs=0.01)
    written = path.read_text()
    assert "resistance (GNSS), kb (GNSS), eta (GNSS), driveline (GNSS)" in written
    assert "effective rolling radius" in written
    assert _cli("check-config", "--config", str(path))[0] == 0


def test_the_gnss_config_is_near_the_full_calibration_sets(calibrated) -> None:
    # on a drive none of them saw (the hilly country road, another seed): the config from
    # 9 minutes of ordinary driving within 0.05 deg MAE of the full calibration set's
    # (scripts/sim-calibrate-gnss.sh measures the suite: within 0.03 on every scenario)
    drive = build_drive("country", 7, 200.0)
    ours, ref = _mae(calibrated[0], drive), _mae(REFERENCE, drive)
    print(f"MAE: from GNSS drives {ours:.3f}, full calibration set {ref:.3f} deg")
    assert ours <= ref + 0.05


def test_a_track_beside_the_log(logs, calibrated, tmp_path) -> None:
    # a config without GNSS on the bus: the GPX beside the log, put on its clock by speed
    text = BASE.read_text()
    block = text[text.index("  latitude:") : text.index("\ndaemon:")]
    base = tmp_path / "no-gnss.yaml"
    base.write_text(text.replace(block, ""))
    assert Signal.LATITUDE not in load_config(base).signals.mapped
    out = tmp_path / "car.yaml"
    code, printed, err = _cli(
        "calibrate", "--config", str(base), "--gnss", str(logs["tracked"]), "--out", str(out),
    )  # fmt: skip
    assert code == 0, err
    assert f"GNSS from track {logs['tracked'].with_suffix('.gpx')}" in printed
    offset = float(printed.split(" s onto the log's clock")[0].rsplit(", ", 1)[-1])
    # the logger's clock in UTC; the log's from 0 at the first frame
    assert offset == pytest.approx(-T0, abs=0.1)
    assert "speed correlation" in printed and load_config(out).estimator.method == "fusion"


def test_bad_input(logs, tmp_path) -> None:
    text = BASE.read_text()
    block = text[text.index("  latitude:") : text.index("\ndaemon:")]
    base = tmp_path / "no-gnss.yaml"
    base.write_text(text.replace(block, ""))
    # no GNSS on the bus and no track: 65, naming the log and what would do
    code, _, err = _cli("calibrate", "--config", str(base), "--gnss", str(logs["a_road"]))
    assert code == 65
    assert err.startswith(f"gradientd: error: {logs['a_road']}: no GNSS") and err.count("\n") == 1
    # a track that is not there: 66
    code, _, err = _cli("calibrate", "--config", str(base), "--gnss", str(logs["a_road"]),
                        "--track", str(tmp_path / "none.gpx"))  # fmt: skip
    assert code == 66 and "none.gpx" in err and err.count("\n") == 1
    # a broken track: 65 with its file and line
    bad = tmp_path / "bad.nmea"
    body = "GPGGA,080000.00,52xx.0000,N,00136.0000,W,1,09,0.9,100.0,M,47.0,M,,"
    checksum = 0
    for ch in body:
        checksum ^= ord(ch)
    bad.write_text(f"${body}*{checksum:02X}\n")
    code, _, err = _cli("calibrate", "--config", str(base), "--gnss", str(logs["a_road"]),
                        "--track", str(bad))  # fmt: skip
    assert code == 65 and err.startswith(f"gradientd: error: {bad}:1: ") and err.count("\n") == 1
    # another drive's track: 65
    code, _, err = _cli("calibrate", "--config", str(base), "--gnss", str(logs["a_road"]),
                        "--track", str(logs["tracked"].with_suffix(".gpx")))  # fmt: skip
    assert code == 65 and "not this drive's track" in err
    # one --track per --gnss
    code, _, err = _cli("calibrate", "--config", str(base), "--gnss", str(logs["a_road"]),
                        str(logs["country"]), "--track", str(bad))  # fmt: skip
    assert code == 64 and "one --track per --gnss" in err
