"""No finding where there is nothing to find: the shipped real-car configs on drives of
their car (other seeds and roads than the mis-mapping matrix's), whole and cut short, give
no fault and no failed check; a cut too short for the physics says so."""

from __future__ import annotations

from pathlib import Path

import pytest

from gradientd.can.encode import write_config_log
from gradientd.can.logs import read_frames
from gradientd.commissioning import check_recording, from_frames
from gradientd.config import load_config
from gradientd.sim import build_drive
from tests.realcars.helpers import CONFIGS
from tests.realcars.test_realcars import CARS

pytestmark = pytest.mark.slow  # the fast loop (plain `pytest`) skips these

DRIVES = (("country", 2, 90.0), ("motorway", 3, 60.0))
CUTS_S = (10.0, 30.0, None)


@pytest.mark.parametrize("car", list(CARS))
def test_the_shipped_configs_give_no_fault(car: str, tmp_path: Path) -> None:
    spec = CARS[car]
    path = CONFIGS / spec.config
    config = load_config(path)
    text = path.read_text()
    for scenario, seed, duration in DRIVES:
        log = tmp_path / f"{scenario}.log"
        write_config_log(build_drive(scenario, seed, duration, car=spec.sim_car), config, log)
        frames = list(read_frames(log))
        for cut in CUTS_S:
            kept = [f for f in frames if cut is None or f[0] < frames[0][0] + cut]
            findings, _ = check_recording(config, text, from_frames(kept, config.can.db))
            where = f"{scenario} seed {seed}, first {cut or duration:g} s"
            assert not findings.faults, (where, [f.line() for f in findings.faults])
            internal = [n.line() for n in findings.notes if n.check == "internal"]
            assert not internal, (where, internal)
            short = any(n.check == "physics" for n in findings.notes)
            assert short == (cut == 10.0), where
