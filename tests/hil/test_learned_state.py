"""The learned mass survives a restart of the daemon in the middle of a drive (issue #13, 5).

The mass-change drive (300 kg of passengers get in at a stop halfway) is simulated and
its candump log cut in two after the car has driven on with the new load for a while.
The first part is played onto vcan0 through `python -m gradientd run` (method fusion,
configs/sim-xkr-fusion.yaml, the state file in the test's directory); SIGTERM stops the
daemon, which saves what it learned; a second daemon starts on the same state file and
the rest of the drive is played. Checked: the saved mass is the loaded car's, and the
second daemon's very first estimates carry it (scraped from /metrics over HTTP a few
seconds into the second part), not the config's empty-car mass it would start from
without the state. With `state.enabled: false` the second daemon starts from the
config's mass and the test fails.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import hilkit
import pytest

from gradientd.config import load_config

pytestmark = pytest.mark.usefixtures("can_utils")

SCENARIO = "mass_change"
DURATION_S = 240.0  # the stop with the passengers getting in is at ~113-140 s
# ~50 s of driving with the new load before the restart: a stop re-opens the mass by its
# length (mass_change_full_s), so the 20 s of loading re-open about half its variance and
# the mass takes a few excitations to learn the load (in full within the two
# minutes, scripts/fusion-report.py); 25 s were enough while every stop re-opened it all
SPLIT_S = 190.0
CONFIG = hilkit.REPO / "configs" / "sim-xkr-fusion.yaml"
ADDED_KG = 300.0  # the scenario's load (gradientd.sim.scenarios)
MASS_TOL = 0.05  # the learned mass within 5 % of the loaded car's
RESUME_TOL = 0.02  # the restarted daemon's mass within 2 % of the saved one
PROBE_S = 4.0  # how far into the second part the restarted daemon is scraped


def _split(log: Path, at_s: float, first: Path, second: Path) -> None:
    """Cut a candump -L log at `at_s` after its first frame (lines kept verbatim)."""
    t0 = None
    with open(log) as src, open(first, "w") as a, open(second, "w") as b:
        for line in src:
            if not line.startswith("("):
                continue
            t = float(line[1 : line.index(")")])
            t0 = t if t0 is None else t0
            (a if t - t0 < at_s else b).write(line)


def _mass_kg(daemon: hilkit.Daemon) -> float:
    return hilkit.metric_sum(daemon.metrics(), "gradientd_estimated_mass_grams") / 1000.0


def test_restart_mid_drive_resumes_with_the_learned_mass(
    tmp_path: Path, vcan: str, metrics_port: int, start_daemon
) -> None:
    log, _ = hilkit.simulate(tmp_path / "drive", SCENARIO, DURATION_S)
    first, second = tmp_path / "first.log", tmp_path / "second.log"
    _split(log, SPLIT_S, first, second)
    state_file = tmp_path / "state" / "learned-state.json"
    state_file.parent.mkdir()
    # resume_within_s: the restart (stop, start-up inside UML) must count as a short one
    # whatever the host's load; the default 30 s is a production choice, tested in
    # tests/service/test_state.py
    config = hilkit.write_config(
        tmp_path / "gradientd.yaml", channel=vcan, metrics_port=metrics_port, base=CONFIG,
        overrides={"state": {"file": str(state_file), "resume_within_s": 300}},
    )  # fmt: skip
    m0 = load_config(config).vehicle.mass_kg
    loaded = m0 + ADDED_KG

    a = start_daemon(config, start=False)
    run = hilkit.play_drive(a, first, tmp_path / "capture-a.log", [0x3A0], channel=vcan)
    assert run.exit_status == 0, a.log_text()[-3000:]
    saved = json.loads(state_file.read_text())
    mass_saved = saved["values"]["mass_ratio"] * m0
    print(f"config {m0:.0f} kg, loaded {loaded:.0f} kg, saved at stop {mass_saved:.0f} kg")
    assert abs(mass_saved / loaded - 1.0) <= MASS_TOL

    b = start_daemon(config)
    b.wait_metrics(timeout_s=60)
    player = hilkit.start_canplayer(second, vcan)
    try:
        time.sleep(PROBE_S)
        mass_b = _mass_kg(b)
    finally:
        _, err = player.communicate()
    assert player.returncode == 0, err.decode()
    print(f"daemon B {PROBE_S:.0f} s after the restart: {mass_b:.0f} kg")
    restored = [ln for ln in b.log_text().splitlines() if "learned state restored" in ln]
    assert restored and "re-opened" not in restored[0], b.log_text()[-3000:]
    assert abs(mass_b / mass_saved - 1.0) <= RESUME_TOL
    assert abs(mass_b - m0) > 0.5 * ADDED_KG  # not the config's empty car
    assert b.stop() == 0
