"""Tests for the whole calibration (gradientd.calibration.car, `gradientd calibrate`) on
candump logs of short simulated drives, as a user records them: the written config runs
the recommended method (fusion with the accelerometer mapped, else robust) with a fitted
driveline as it is, and says what the data missed."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from gradientd.calibration.car import CalibrationOptions, RecordedDrive, calibrate_car
from gradientd.calibration.drives import load_drive
from gradientd.can.logs import write_drive_log
from gradientd.config import load_config
from gradientd.estimation import make_estimator
from gradientd.estimation.fusion import FUSED, FusionMethod
from gradientd.model.params import GRAVITY_MPS2
from gradientd.sim import build_drive
from gradientd.sim.drive import Drive
from gradientd.sim.scenarios import SCENARIOS

pytestmark = pytest.mark.slow  # the fast loop (plain `pytest`) skips these

ROOT = Path(__file__).resolve().parents[2]
# the simulated XKR's datasheet: the Jaguar example with the simulated car's converter
# chart, as scripts/sim-calibrate.sh builds it (its A, B, C, kb and eta get fitted)
BASE = ROOT / "configs" / "sim-xkr-calibrated.yaml"
DRIVES = {  # name: (scenario, seconds, kind)
    "coastdown": ("cal_coastdown", 260.0, "coastdown"),
    "braking": ("cal_braking", 140.0, "braking"),
    "level": ("cal_level_mixed", 150.0, "level"),
    "usage": ("a_road", 120.0, "usage"),
}


def _cli(*argv: str) -> int:
    from gradientd.commands.cli import main

    return main(list(argv))


@pytest.fixture(scope="module")
def sim_drives() -> dict[str, Drive]:
    return {key: build_drive(sc, 0, seconds) for key, (sc, seconds, _) in DRIVES.items()}


@pytest.fixture(scope="module")
def logs(tmp_path_factory, sim_drives) -> dict[str, Path]:
    out = tmp_path_factory.mktemp("calibration-logs")
    db = load_config(BASE).can.db
    paths = {}
    for key, drive in sim_drives.items():
        path = out / f"{key}.log"
        write_drive_log(drive, db, path)
        paths[key] = path
    return paths


@pytest.fixture(scope="module")
def calibrated(logs, tmp_path_factory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("calibrated") / "car.yaml"
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = _cli(
            "calibrate", "--config", str(BASE),
            "--coastdown", str(logs["coastdown"]), "--braking", str(logs["braking"]),
            "--level", str(logs["level"]), "--usage", str(logs["usage"]),
            "--out", str(out), "--json",
        )  # fmt: skip
    assert code == 0
    return out, json.loads(buf.getvalue())


def _mae(config_path: Path, seconds: float = 150.0) -> float:
    """MAE of the config's own method on a fresh drive (another seed) against the truth."""
    cfg = load_config(config_path)
    drive = build_drive("country", 3, seconds)
    est = make_estimator(cfg.vehicle, cfg.estimator)
    rows = [(e.t_s, e.grade_deg) for s in cfg.signals.samples_from_drive(drive)
            if (e := est.push(s)) is not None and e.valid]  # fmt: skip
    t, g = np.array(rows).T
    return float(np.mean(np.abs(g - np.interp(t, drive.truth.t_s, drive.truth.grade_deg))))


def test_the_written_config_runs_fusion_with_the_fitted_driveline(calibrated) -> None:
    # the base config maps the ESC accelerometer: calibrate recommends method fusion, and
    # says why in the config
    path, report = calibrated
    cfg = load_config(path)
    assert cfg.estimator.method == "fusion" and cfg.estimator.model == "coastdown"
    assert "# gradientd calibrate chose fusion: the ESC accelerometer is mapped" in (
        path.read_text()
    )
    assert report["estimator"]["method"] == "fusion"
    assert cfg.estimator.options.accel_offset_mps2 != 0.0  # its block is written
    assert cfg.estimator.shift_holdoff_s == pytest.approx(0.3)
    dl = cfg.vehicle.driveline
    assert dl is not None and dl.calibrated
    # the rotating parts seen through the gears: an engine-side inertia of a few tenths
    assert 0.1 <= dl.engine_inertia_kgm2 <= 0.6
    fit = report["driveline"]
    # the rotating masses and losses explain the flat-road acceleration better than eta
    # (by a quarter on these short drives with the wheel speed taken as the car's; with
    # the tyres' slip out of it, vehicle.tyre_slip_per_mps2 in the base config, part of
    # the transients the inertias explained is gone: 0.0247 -> 0.0220 m/s^2, a ninth)
    assert fit["accel_mae_after_mps2"] < 0.92 * fit["accel_mae_before_mps2"]
    text = path.read_text()
    assert "calibrated with gradientd calibrate: coastdown, braking, eta_exact, driveline" in text
    assert text.count("  driveline:") == 1 and text.count("  method:") == 1


def test_without_an_accelerometer_calibrate_recommends_robust(logs, tmp_path) -> None:
    text = BASE.read_text()
    block = text[text.index("  longitudinal_accel:") : text.index("  # optional: the GNSS")]
    assert block.count("\n") == 5
    base = tmp_path / "no-accel.yaml"
    base.write_text(text.replace(block, ""))
    out = tmp_path / "car.yaml"
    code = _cli(
        "calibrate", "--config", str(base),
        "--coastdown", str(logs["coastdown"]), "--level", str(logs["level"]),
        "--out", str(out),
    )  # fmt: skip
    assert code == 0
    assert load_config(out).estimator.method == "robust"
    assert "# gradientd calibrate chose robust: no accelerometer mapped" in out.read_text()
    # asked for another method, it is written, and so is why
    code = _cli(
        "calibrate", "--config", str(BASE), "--method", "robust",
        "--coastdown", str(logs["coastdown"]), "--level", str(logs["level"]),
        "--out", str(out),
    )  # fmt: skip
    assert code == 0
    assert load_config(out).estimator.method == "robust"
    assert "chose robust: asked for (--method robust)" in out.read_text()
    assert "  fusion:" not in out.read_text()


def test_the_whole_calibration_beats_the_paper_model_alone(calibrated, logs, tmp_path) -> None:
    # the same logs with the driveline switched off: the paper's model, its method
    paper = tmp_path / "paper.yaml"
    code = _cli(
        "calibrate", "--config", str(BASE), "--no-driveline",
        "--coastdown", str(logs["coastdown"]), "--braking", str(logs["braking"]),
        "--level", str(logs["level"]), "--out", str(paper),
    )  # fmt: skip
    assert code == 0
    assert load_config(paper).estimator.method == "mangan2007"
    assert load_config(paper).vehicle.driveline is None
    whole, alone = _mae(calibrated[0]), _mae(paper)
    assert whole < alone - 0.03, (whole, alone)


def test_missing_data_are_warned_about(calibrated, logs, capsys) -> None:
    _, report = calibrated
    assert report["warnings"] == [w for w in report["warnings"] if "braking" not in w]
    code = _cli(
        "calibrate", "--config", str(BASE),
        "--coastdown", str(logs["coastdown"]), "--usage", str(logs["usage"]),
    )  # fmt: skip
    text = capsys.readouterr().out
    assert code == 0
    assert "warning: no braking runs: the brake coefficient kb is the config's" in text
    # the coastdown log's runs up to speed are level driving: the driveline comes from them
    assert "driveline: inertia engine side" in text


def test_the_driveline_is_fitted_on_level_roads_before_referenced_drives(logs) -> None:
    cfg = load_config(BASE)
    level = [
        RecordedDrive(k, DRIVES[k][2], load_drive(logs[k], cfg))
        for k in ("coastdown", "braking", "level")
    ]
    usage = load_drive(logs["usage"], cfg)
    t = np.array([s.t_s for s in usage])
    # a reference 3 deg off: were it used, the driveline's losses would take it in (eta
    # takes it in, but the driveline's rows do not depend on eta beyond rounding)
    wrong = RecordedDrive("wrong", "drive", usage, (t, np.full(len(t), 3.0)))
    options = CalibrationOptions()
    a = calibrate_car(cfg.vehicle, cfg.estimator, level, options)
    b = calibrate_car(cfg.vehicle, cfg.estimator, [*level, wrong], options)
    assert a.vehicle.driveline is not None and b.vehicle.driveline is not None
    for f in dataclasses.fields(a.vehicle.driveline):
        x, y = getattr(a.vehicle.driveline, f.name), getattr(b.vehicle.driveline, f.name)
        assert np.allclose(x, y, rtol=1e-3, atol=0.5), f.name
    # with no level drive, the referenced one is used, and said so
    c = calibrate_car(cfg.vehicle, cfg.estimator, [wrong], options)
    assert any("reference gradient of the --drive logs" in w for w in c.warnings)
    assert c.vehicle.driveline is not None
    shift = np.subtract(c.vehicle.driveline.loss_n, a.vehicle.driveline.loss_n)
    assert np.max(np.abs(shift)) > 500.0  # m g sin(3 deg) = 1000 N went into the losses


# -- the accelerometer (method fusion) ------------------------------------------------

LEVEL_ROAD = ("coastdown", "braking", "level")  # the calibration drives on a level road


def _spec_offset_mps2(key: str) -> float:
    """The simulated accelerometer's offset from its SensorSpec: on the level, at rest, it
    reads g sin(mount) (1 + scale error) + bias (gradientd.sim.accelerometer)."""
    spec = SCENARIOS[DRIVES[key][0]].sensors
    d = np.radians(spec.accel_mount_deg)
    return float(GRAVITY_MPS2 * np.sin(d) * (1.0 + spec.accel_gain_error) + spec.accel_bias_mps2)


def _drive_offset_mps2(key: str, drive: Drive) -> float:
    """This drive's mean true offset, its turn-on bias and drift included: the same drive
    simulated again with the mounting, bias and drift zeroed (every random draw the same)
    differs from it by the offset alone."""
    scenario, seconds, _ = DRIVES[key]
    spec = SCENARIOS[scenario].sensors
    zero = dataclasses.replace(spec, accel_mount_deg=0.0, accel_bias_mps2=0.0,
                               accel_bias_drift_mps2=0.0)  # fmt: skip
    ideal = build_drive(scenario, 0, seconds, sensors=zero).messages["ESC_DATA"].signals
    real = drive.messages["ESC_DATA"].signals
    ok = real["LongAccelValid"] > 0
    return float(np.mean((real["LongitudinalAccel"] - ideal["LongitudinalAccel"])[ok]))


def test_calibrate_fits_the_accelerometers_offset_and_runs_fusion(
    logs, sim_drives, tmp_path, capsys
) -> None:
    """`gradientd calibrate` on the simulated calibration logs with a --config that asks for
    method fusion: the written accel_offset_mps2 is the sensor's true one, and the config
    runs the fusion method as it is.

    Tolerances: the sensor's turn-on bias differs from drive to drive (SensorSpec
    accel_bias_drift_mps2, one-sigma 0.005 m/s^2), so the three level-road drives' mean
    offset is the car's to about 0.005 / sqrt(3) = 0.003: within 0.005 of the SensorSpec's
    offset (0.03 deg), and within 0.0025 (0.015 deg) of those drives' own mean true offset
    (what the fit can know). The single level drive of the old fit was 0.009 off the
    SensorSpec's, a 0.05 deg bias of every fused estimate."""
    base = tmp_path / "fusion-base.yaml"
    text = BASE.read_text()
    assert text.count("  method: mangan2007") == 1
    base.write_text(text.replace("  method: mangan2007", "  method: fusion", 1))
    out = tmp_path / "car.yaml"
    code = _cli(
        "calibrate", "--config", str(base),
        "--coastdown", str(logs["coastdown"]), "--braking", str(logs["braking"]),
        "--level", str(logs["level"]), "--out", str(out),
    )  # fmt: skip
    printed = capsys.readouterr().out
    assert code == 0, printed
    assert "accelerometer: offset" in printed
    cfg = load_config(out)
    assert cfg.estimator.method == "fusion"
    fitted = cfg.estimator.options.accel_offset_mps2
    spec = _spec_offset_mps2("level")
    assert all(_spec_offset_mps2(k) == spec for k in LEVEL_ROAD)
    own = float(np.mean([_drive_offset_mps2(k, sim_drives[k]) for k in LEVEL_ROAD]))
    print(f"fitted {fitted:.5f}, SensorSpec {spec:.5f}, the drives' own {own:.5f} m/s^2")
    assert abs(fitted - spec) <= 0.005
    assert abs(fitted - own) <= 0.0025
    # as it is: the fusion method, fed the accelerometer, fusing on a drive it never saw
    est = make_estimator(cfg.vehicle, cfg.estimator)
    assert isinstance(est.method, FusionMethod)
    drive = build_drive("country", 3, 150.0)
    rows = [(e.t_s, e.grade_deg, e.source) for s in cfg.signals.samples_from_drive(drive)
            if (e := est.push(s)) is not None and e.valid]  # fmt: skip
    t, g, source = np.array(rows).T
    assert np.mean(source == FUSED) > 0.5
    err = g - np.interp(t, drive.truth.t_s, drive.truth.grade_deg)
    assert float(np.mean(np.abs(err))) < 0.2
