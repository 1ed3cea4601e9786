"""Tests for gradientd.service.state: the learned mass and offsets kept across restarts
(issue #13)."""

from __future__ import annotations

import asyncio
import dataclasses
import json
import logging
import math
import os
import stat
import sys
import threading
import time
from pathlib import Path

import pytest
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "estimation"))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from gradientd.config import load_config
from gradientd.estimation import make_estimator
from gradientd.estimation.fusion import FusionOptions
from gradientd.estimation.prior_check import FLOOR
from gradientd.estimation.robust import RobustOptions
from gradientd.service.state import LearnedState, StateStore, car_fingerprint
from gradientd.settings import STATE_FILE_NAME, StateSettings, parse_state
from gradientd.validate import ConfigError, parse_yaml

REPO = Path(__file__).resolve().parents[2]
CONFIG = REPO / "configs" / "jaguar-xkr.yaml"
NOW = 1.8e9  # a wall-clock time, s


@pytest.fixture(scope="module")
def config():
    return load_config(CONFIG)


@pytest.fixture(scope="module")
def fusion_settings(config):
    return dataclasses.replace(config.estimator, method="fusion", options=FusionOptions())


@pytest.fixture(scope="module")
def learned(config, fusion_settings):
    """Values a fusion estimator could have learned: 8 % heavier, an offset, a bias."""
    est = make_estimator(config.vehicle, fusion_settings)
    values = est.method.learned()
    values.update(mass_ratio=1.08, mass_var_kg2=400.0, accel_offset_mps2=0.07,
                  accel_offset_var=1e-4, bias_mps2=0.03, bias_var=4e-4)  # fmt: skip
    return values


def store(tmp_path: Path, config, **kw) -> StateStore:
    settings = StateSettings(file=tmp_path / STATE_FILE_NAME, **kw)
    return StateStore(settings, config.vehicle, "fusion")


def saved_estimator(config, fusion_settings, values):
    est = make_estimator(config.vehicle, fusion_settings)
    est.method.restore(values)
    return est


def test_save_then_restore_resumes_what_was_learned(tmp_path, config, fusion_settings, learned):
    s = store(tmp_path, config)
    assert s.save(saved_estimator(config, fusion_settings, learned), NOW)
    # written atomically: the file and nothing else (no temporary left), private
    assert [p.name for p in tmp_path.iterdir()] == [STATE_FILE_NAME]
    assert stat.S_IMODE(os.stat(tmp_path / STATE_FILE_NAME).st_mode) == 0o600
    doc = json.loads((tmp_path / STATE_FILE_NAME).read_text())
    assert doc["method"] == "fusion" and doc["car"] == car_fingerprint(config.vehicle, "fusion")
    fresh = make_estimator(config.vehicle, fusion_settings)
    assert s.restore(fresh, NOW + 5.0)
    got = fresh.method.learned()
    for key in ("mass_ratio", "accel_offset_mps2", "bias_mps2", "pitch_deg_per_mps2"):
        assert got[key] == pytest.approx(learned[key])
    assert fresh.method.mass_kg == pytest.approx(1.08 * config.vehicle.mass_kg)


def test_a_long_absence_reopens_load_and_bias_keeps_the_car(
    tmp_path, config, fusion_settings, learned
) -> None:
    s = store(tmp_path, config, resume_within_s=30.0)
    s.save(saved_estimator(config, fusion_settings, learned), NOW)
    fresh = make_estimator(config.vehicle, fusion_settings)
    assert s.restore(fresh, NOW + 3600.0)  # parked for an hour: people may have got in
    got = fresh.method.learned()
    assert got["mass_ratio"] == 1.0 and got["bias_mps2"] == 0.0
    assert got["accel_offset_mps2"] == pytest.approx(0.07)  # the car's own: kept


def _write(tmp_path: Path, text: str) -> None:
    (tmp_path / STATE_FILE_NAME).write_text(text)


def _one_warning(caplog, tmp_path: Path, action: str, text: str) -> str:
    """The one warning says what happened, and the file is where that leaves it: set
    aside (renamed STATE.bad-<time>, its bytes kept) or ignored (left for the next save)."""
    warnings = [r for r in caplog.records if r.levelno == logging.WARNING]
    assert len(warnings) == 1, [r.getMessage() for r in warnings]
    message = warnings[0].getMessage()
    path = tmp_path / STATE_FILE_NAME
    aside = sorted(tmp_path.glob(f"{STATE_FILE_NAME}.bad-*"))
    if action == "set aside":
        assert "set aside as" in message and not path.exists() and len(aside) == 1
        assert aside[0].read_text() == text
    else:
        assert "ignored" in message and path.read_text() == text and not aside
    return message


@pytest.mark.parametrize(
    "mangle, action",
    [
        (lambda doc: "not json at all {", "set aside"),
        (lambda doc: json.dumps(doc)[:40], "set aside"),  # truncated
        (lambda doc: json.dumps({**doc, "format": "something else"}), "set aside"),
        (lambda doc: json.dumps({**doc, "version": 99}), "set aside"),  # another version
        (lambda doc: json.dumps({**doc, "car": "0" * 32}), "ignored"),  # another car's
        (lambda doc: json.dumps({**doc, "method": "robust"}), "ignored"),
        (
            lambda doc: json.dumps({**doc, "values": {**doc["values"], "mass_ratio": 7.0}}),
            "set aside",
        ),
        (
            lambda doc: json.dumps({**doc, "values": {**doc["values"], "bias_mps2": "high"}}),
            "set aside",
        ),
        (
            lambda doc: json.dumps({**doc, "values": {**doc["values"], "nonsense": 1.0}}),
            "set aside",
        ),
        (lambda doc: json.dumps({**doc, "saved_unix_s": NOW + 100.0}), "ignored"),  # clock back
        (lambda doc: json.dumps({**doc, "saved_unix_s": NOW - 400 * 86400.0}), "ignored"),
        (lambda doc: "x" * 70000, "set aside"),
        # issue #28: each crashed the start (exit 1), and the file stayed: a restart loop
        (lambda doc: "[" * 30000 + "]" * 30000, "set aside"),
        (
            lambda doc: json.dumps(doc).replace('"saved_unix_s": ', '"saved_unix_s": ' + "9" * 400),
            "set aside",
        ),
        (
            lambda doc: json.dumps({**doc, "values": {**doc["values"], "mass_ratio": 1e308 * 10}}),
            "set aside",
        ),  # Infinity
        (lambda doc: json.dumps({**doc, "extra": {"a": [[[[1]]]]}}), "set aside"),
    ],
)
def test_corrupt_files_are_set_aside_foreign_ones_ignored_with_one_warning(
    tmp_path, config, fusion_settings, learned, caplog, mangle, action
) -> None:
    s = store(tmp_path, config)
    s.save(saved_estimator(config, fusion_settings, learned), NOW - 10.0)
    doc = json.loads((tmp_path / STATE_FILE_NAME).read_text())
    text = mangle(doc)
    _write(tmp_path, text)
    fresh = make_estimator(config.vehicle, fusion_settings)
    prior = fresh.method.learned()
    with caplog.at_level(logging.INFO, logger="gradientd.service.state"):
        assert not s.restore(fresh, NOW)
    _one_warning(caplog, tmp_path, action, text)
    assert (s.set_aside, s.ignored) == ((1, 0) if action == "set aside" else (0, 1))
    assert fresh.method.learned() == prior  # the priors, untouched
    # and a save after that writes a good file in its place
    assert s.save(saved_estimator(config, fusion_settings, learned), NOW)
    assert store(tmp_path, config).load(NOW + 1.0) is not None


@pytest.mark.parametrize("kind", ["fifo", "device", "directory"])
def test_a_state_file_that_is_no_regular_file_never_blocks_and_is_set_aside(
    tmp_path, config, fusion_settings, caplog, kind
) -> None:
    """A FIFO as state.file hung the start (issue #28): it is refused without being opened,
    renamed aside (the entry, never the device behind a link), and the start goes on."""
    path = tmp_path / STATE_FILE_NAME
    if kind == "fifo":
        os.mkfifo(path)
    elif kind == "device":
        path.symlink_to("/dev/zero")
    else:
        path.mkdir()
    s = store(tmp_path, config)
    fresh = make_estimator(config.vehicle, fusion_settings)
    # never opened: an open of a FIFO with no writer blocks for ever, so the restore gets
    # 30 s on a thread (a 1 s wall-time bound would only measure the host's load)
    restored: list[bool] = []
    with caplog.at_level(logging.INFO, logger="gradientd.service.state"):
        worker = threading.Thread(target=lambda: restored.append(s.restore(fresh, NOW)),
                                  daemon=True)  # fmt: skip
        worker.start()
        worker.join(30.0)
    assert not worker.is_alive(), f"restore blocked on the {kind}"
    assert restored == [False]
    warnings = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert len(warnings) == 1 and "set aside as" in warnings[0], warnings
    assert "not a regular file" in warnings[0]
    assert not os.path.lexists(path) and len(list(tmp_path.glob("*.bad-*"))) == 1
    if kind == "device":
        assert os.path.islink(next(tmp_path.glob("*.bad-*")))  # the link moved, not /dev/zero


def test_only_the_newest_bad_files_are_kept(tmp_path, config, fusion_settings, caplog) -> None:
    from gradientd.service.state import KEEP_BAD

    s = store(tmp_path, config)
    for k in range(KEEP_BAD + 3):
        _write(tmp_path, f"bad {k}")
        s.restore(make_estimator(config.vehicle, fusion_settings), NOW + 60.0 * k)
    aside = sorted(tmp_path.glob(f"{STATE_FILE_NAME}.bad-*"))
    assert [p.read_text() for p in aside] == [f"bad {k}" for k in range(3, KEEP_BAD + 3)]


def test_no_file_yet_is_not_a_warning(tmp_path, config, fusion_settings, caplog) -> None:
    s = store(tmp_path, config)
    with caplog.at_level(logging.INFO, logger="gradientd.service.state"):
        assert not s.restore(make_estimator(config.vehicle, fusion_settings), NOW)
    assert not [r for r in caplog.records if r.levelno >= logging.WARNING]


def test_a_failing_save_is_logged_once_and_counted(
    tmp_path, config, fusion_settings, learned, caplog
) -> None:
    (tmp_path / STATE_FILE_NAME).mkdir()  # the path is a directory: rename fails
    s = store(tmp_path, config)
    est = saved_estimator(config, fusion_settings, learned)
    with caplog.at_level(logging.WARNING, logger="gradientd.service.state"):
        assert not s.save(est, NOW)
        assert not s.save(est, NOW + 60.0)
    assert s.save_errors == 2
    assert len([r for r in caplog.records if r.levelno == logging.WARNING]) == 1
    assert [p.name for p in tmp_path.iterdir()] == [STATE_FILE_NAME]  # no temporary left


def test_where_the_state_lives(tmp_path) -> None:
    assert StateSettings().path({}) is None
    env = {"STATE_DIRECTORY": "/var/lib/gradientd"}
    assert StateSettings().path(env) == Path("/var/lib/gradientd") / STATE_FILE_NAME
    assert StateSettings(enabled=False).path(env) is None
    assert StateSettings(file=tmp_path / "x.json").path(env) == tmp_path / "x.json"
    root = parse_yaml("state:\n  file: learned.json\n  save_interval_s: 30\n", tmp_path / "c.yaml")
    parsed = parse_state(root.section("state"), tmp_path)
    assert parsed.file == tmp_path / "learned.json" and parsed.save_interval_s == 30.0
    for bad in ("  save_interval_s: 0\n", "  nonsense: 1\n", "  file: ''\n"):
        with pytest.raises(ConfigError):
            root = parse_yaml("state:\n" + bad, tmp_path / "c.yaml")
            parse_state(root.section("state"), tmp_path)


def test_the_values_are_checked_by_name_and_range() -> None:
    good = {"format": "gradientd learned state", "version": 1, "car": "c", "method": "fusion",
            "saved_unix_s": NOW, "values": {"mass_ratio": 1.1}}  # fmt: skip
    assert LearnedState.from_json(json.dumps(good)).values == {"mass_ratio": 1.1}
    for value in (math.inf, -3.0, True):
        bad = {**good, "values": {"mass_ratio": value}}
        with pytest.raises(ValueError):
            LearnedState.from_json(json.dumps(bad))


# -- the robust method (its mass and force bias) ----------------------------------------

ROBUST_LEARNED = {"mass_ratio": 1.1, "mass_var_kg2": 900.0, "bias_mps2": 0.05, "standing_s": 0.0}


@pytest.fixture(scope="module")
def robust_settings(config):
    return dataclasses.replace(
        config.estimator, method="robust", options=RobustOptions(bias_time_constant_s=30.0)
    )


def _robust_saved(tmp_path: Path, config, robust_settings, **kw) -> StateStore:
    s = StateStore(StateSettings(file=tmp_path / STATE_FILE_NAME, **kw), config.vehicle, "robust")
    est = make_estimator(config.vehicle, robust_settings)
    est.method.restore(ROBUST_LEARNED)
    assert s.save(est, NOW)
    return s


def test_robust_save_then_restore_resumes_mass_and_bias(tmp_path, config, robust_settings):
    s = _robust_saved(tmp_path, config, robust_settings)
    doc = json.loads((tmp_path / STATE_FILE_NAME).read_text())
    assert doc["method"] == "robust" and doc["car"] == car_fingerprint(config.vehicle, "robust")
    assert doc["values"] == pytest.approx(ROBUST_LEARNED)
    fresh = make_estimator(config.vehicle, robust_settings)
    assert s.restore(fresh, NOW + 5.0)
    assert fresh.method.mass_kg == pytest.approx(1.1 * config.vehicle.mass_kg)
    # its variance floored (issue #25 item 2: a learned mass is never surer than 2 %)
    floor_kg = FLOOR["mass_ratio"][1] * config.vehicle.mass_kg
    assert fresh.method.learner.p_m == pytest.approx(max(900.0, floor_kg**2))
    assert fresh.method.bias_n == pytest.approx(0.05 * config.vehicle.mass_kg)


def test_robust_after_a_long_absence_starts_from_the_priors(tmp_path, config, robust_settings):
    s = _robust_saved(tmp_path, config, robust_settings, resume_within_s=30.0)
    fresh = make_estimator(config.vehicle, robust_settings)
    assert s.restore(fresh, NOW + 3600.0)
    prior = make_estimator(config.vehicle, robust_settings).method.learned()
    assert fresh.method.learned() == prior


@pytest.mark.parametrize(
    "mangle, action",
    [
        (lambda doc: json.dumps(doc)[:40], "set aside"),
        (lambda doc: json.dumps({**doc, "method": "fusion"}), "ignored"),  # the other method's
        (
            lambda doc: json.dumps({**doc, "car": car_fingerprint({"mass_kg": 1.0}, "robust")}),
            "ignored",
        ),
        (
            lambda doc: json.dumps({**doc, "values": {**doc["values"], "mass_ratio": 2.5}}),
            "set aside",
        ),
        (
            lambda doc: json.dumps({**doc, "values": {**doc["values"], "bias_mps2": math.nan}}),
            "set aside",
        ),
    ],
)
def test_robust_sets_a_corrupt_file_aside_ignores_a_foreign_one(
    tmp_path, config, robust_settings, caplog, mangle, action
) -> None:
    s = _robust_saved(tmp_path, config, robust_settings)
    doc = json.loads((tmp_path / STATE_FILE_NAME).read_text())
    text = mangle(doc)
    _write(tmp_path, text)
    fresh = make_estimator(config.vehicle, robust_settings)
    prior = fresh.method.learned()
    with caplog.at_level(logging.INFO, logger="gradientd.service.state"):
        assert not s.restore(fresh, NOW + 5.0)
    _one_warning(caplog, tmp_path, action, text)
    assert fresh.method.learned() == prior


def test_a_fusion_file_is_not_a_robust_one_and_the_other_way(
    tmp_path, config, fusion_settings, robust_settings, learned, caplog
) -> None:
    """Both methods learn a mass_ratio: the method in the file keeps them apart."""
    fusion_store = store(tmp_path, config)
    fusion_store.save(saved_estimator(config, fusion_settings, learned), NOW)
    robust_store = StateStore(fusion_store.settings, config.vehicle, "robust")
    with caplog.at_level(logging.WARNING, logger="gradientd.service.state"):
        assert not robust_store.restore(make_estimator(config.vehicle, robust_settings), NOW)
        _robust_saved(tmp_path, config, robust_settings)
        assert not fusion_store.restore(make_estimator(config.vehicle, fusion_settings), NOW)
    assert len(caplog.records) == 2
    assert all("another car's or method's" in r.getMessage() for r in caplog.records)


def test_fusion_keeps_its_fallbacks_mass_and_bias(config) -> None:
    """Fusion's sensorless fallback is a robust method: its mass and bias are kept too
    (as fallback_*), and a long absence re-opens them with fusion's own."""
    opts = FusionOptions(fallback=RobustOptions(bias_time_constant_s=30.0))
    st = dataclasses.replace(config.estimator, method="fusion", options=opts)
    est = make_estimator(config.vehicle, st)
    est.method.restore({"fallback_mass_ratio": 1.2, "fallback_mass_var_kg2": 50.0,
                        "fallback_bias_mps2": 0.04})  # fmt: skip
    values = est.method.learned()
    assert values["fallback_mass_ratio"] == pytest.approx(1.2)
    assert values["fallback_bias_mps2"] == pytest.approx(0.04)
    assert est.method.robust.bias_n == pytest.approx(0.04 * config.vehicle.mass_kg)
    assert LearnedState.from_json(LearnedState("c", "fusion", NOW, values).to_json()).values
    reset = make_estimator(config.vehicle, st)
    reset.method.restore(values, reset_load=True)
    assert reset.method.robust.mass_kg == config.vehicle.mass_kg
    assert reset.method.robust.bias_n == 0.0


def _daemon_config(tmp_path: Path, state_file: Path, method: str = "fusion") -> Path:
    doc = yaml.safe_load(CONFIG.read_text())
    if not str(doc["can"]["dbc"]).startswith("gradientd:"):
        doc["can"]["dbc"] = str((CONFIG.parent / doc["can"]["dbc"]).resolve())
    doc["estimator"]["method"] = method
    doc["state"] = {"file": str(state_file)}
    path = tmp_path / "gradientd.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


@pytest.mark.parametrize("method", ["fusion", "robust"])
def test_the_daemon_restores_at_start_and_saves_at_stop(tmp_path, method) -> None:
    """The daemon's hooks: a state file written by one run is what the next starts from."""
    from test_daemon import Harness, drive_frames

    state_file = tmp_path / "state" / STATE_FILE_NAME
    cfg = load_config(_daemon_config(tmp_path, state_file, method))
    values = make_estimator(cfg.vehicle, cfg.estimator).method.learned()
    values.update(mass_ratio=1.12, mass_var_kg2=100.0)
    if method == "fusion":
        values.update(fallback_mass_ratio=1.12, fallback_mass_var_kg2=100.0)
    t_written = time.time() - 10.0  # a restart within state.resume_within_s
    StateStore(cfg.state, cfg.vehicle, method).save(
        saved_estimator(cfg, cfg.estimator, values), t_written
    )

    async def run(channel: str):
        async with Harness(cfg, channel) as h:
            await h.play(drive_frames(cfg, 3.0, h.t0))
            await asyncio.sleep(0.1)
        return h

    h = asyncio.run(run(f"t-state-{method}"))
    m = h.daemon.pipe.estimator.method
    assert m.mass_kg == pytest.approx(1.12 * cfg.vehicle.mass_kg, rel=0.01)
    masses = [e.mass_kg for e, _, _ in h.outputs if e.mass_kg > 0]
    assert masses and abs(masses[0] / cfg.vehicle.mass_kg - 1.12) < 0.01  # from the start
    saved = json.loads(state_file.read_text())
    assert saved["method"] == method
    assert saved["saved_unix_s"] > t_written + 9.0  # written again when it stopped
    kept = m.robust if method == "fusion" else m
    key = "fallback_mass_ratio" if method == "fusion" else "mass_ratio"
    assert saved["values"][key] == pytest.approx(kept.mass_kg / cfg.vehicle.mass_kg)


@pytest.mark.parametrize("bad", ["deep", "digits", "fifo"])
def test_the_daemon_starts_from_the_config_beside_a_bad_state_file(tmp_path, bad, capsys) -> None:
    """Issue #28: a 30,000-deep array or a 400-digit number crashed the start (exit 1) and a
    FIFO hung it; the file stayed, so systemd restarted it for ever. Now check-config says
    what a start will do, and the daemon sets the file aside, counts it
    (gradientd_learned_state_rejected_total{action="set_aside"}), starts from the config's
    priors, and its next save writes a good file in the place."""
    from test_daemon import Harness, drive_frames

    from gradientd.commands.cli import main

    state_file = tmp_path / "state" / STATE_FILE_NAME
    state_file.parent.mkdir()
    if bad == "deep":
        state_file.write_text("[" * 30000 + "]" * 30000)
    elif bad == "digits":
        state_file.write_text('{"format": "gradientd learned state", "version": ' + "9" * 400 + "}")
    else:
        os.mkfifo(state_file)
    config_path = _daemon_config(tmp_path, state_file)
    assert main(["check-config", str(config_path)]) == 0
    out = capsys.readouterr().out
    assert f"state   {state_file}: BAD, set aside at start" in out
    assert stat.S_ISFIFO(os.lstat(state_file).st_mode) if bad == "fifo" else state_file.exists()
    cfg = load_config(config_path)

    async def run(channel: str):
        async with Harness(cfg, channel) as h:
            await h.play(drive_frames(cfg, 2.0, h.t0))
            await asyncio.sleep(0.1)
        return h

    h = asyncio.run(asyncio.wait_for(run(f"t-badstate-{bad}"), 30.0))
    metrics = h.final_metrics
    key = ("gradientd_learned_state_rejected_total", (("action", "set_aside"),))
    assert metrics[key] == 1
    assert len(list(state_file.parent.glob(f"{STATE_FILE_NAME}.bad-*"))) == 1
    m = h.daemon.pipe.estimator.method
    assert m.mass_kg == pytest.approx(cfg.vehicle.mass_kg, rel=0.05)  # the config's prior
    saved = json.loads(state_file.read_text())  # saved at stop: a good file again
    assert saved["format"] == "gradientd learned state"


@pytest.mark.slow
def test_a_restored_state_the_drive_contradicts_is_dropped_logged_and_counted(
    tmp_path, caplog
) -> None:
    """Issue #25 item 2: an accelerometer offset 0.5 m/s^2 from the config's prior (5 of its
    sigmas) is a prior the first row already contradicts: one warning naming the value, the
    counter scraped from the daemon's registry, and the estimator carries on from the
    config's priors."""
    from test_daemon import Harness, drive_frames

    state_file = tmp_path / "state" / STATE_FILE_NAME
    cfg = load_config(_daemon_config(tmp_path, state_file, "fusion"))
    values = make_estimator(cfg.vehicle, cfg.estimator).method.learned()
    prior = values["accel_offset_mps2"]
    values.update(accel_offset_mps2=prior + 0.5, accel_offset_var=1e-6)
    StateStore(cfg.state, cfg.vehicle, "fusion").save(
        saved_estimator(cfg, cfg.estimator, values), time.time() - 10.0
    )

    async def run():
        async with Harness(cfg, "t-state-dropped") as h:
            await h.play(drive_frames(cfg, 2.0, h.t0))
            await asyncio.sleep(0.1)
        return h

    with caplog.at_level(logging.WARNING, logger="gradientd.service.state"):
        h = asyncio.run(run())
    dropped = [r.getMessage() for r in caplog.records if "dropped" in r.getMessage()]
    assert len(dropped) == 1 and "accel_offset_mps2 restored" in dropped[0]
    key = ("gradientd_learned_state_rejected_total", (("action", "dropped"),))
    assert h.final_metrics[key] == 1.0
    assert h.daemon.pipe.estimator.method.learned()["accel_offset_mps2"] == pytest.approx(
        prior, abs=0.05
    )


def test_the_check_of_a_restored_state_is_configurable() -> None:
    def parse(text: str) -> StateSettings:
        return parse_state(parse_yaml(f"state:\n{text}", "x.yaml").section("state"), Path("."))

    assert parse("  check_s: 0\n").check_s == 0.0
    assert parse("  check_sigmas: 6\n").check_sigmas == 6.0
    for bad in ("  check_s: -1\n", "  check_sigmas: 1\n"):
        with pytest.raises(ConfigError, match="check_"):
            parse(bad)
