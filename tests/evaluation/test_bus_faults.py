"""The loss/corruption sweep's faults and spoofer (gradientd.evaluation.bus_faults) on one
short drive per config: what scripts/loss-sweep.py measures for the table in
docs/faults.md, asserted (issue #28):

- at 5 % random loss, 5 % checksum bit errors and 5 % (inf)/(nan) time stamps the VALID
  share stays within 1.5 points of the clean run's, and no second sender is seen;
- the spoofer's episodes (its own counter at 2x, the real counter + 1, replayed counters)
  are each found (second_sender) and not one forged frame's value is used, also on the
  lossy bus.
"""

from __future__ import annotations

import functools
import tempfile
from pathlib import Path

import pytest

from gradientd.can.encode import write_config_log
from gradientd.config import load_config
from gradientd.evaluation import bus_faults as bf
from gradientd.replay import load_samples, replay
from gradientd.sim import build_drive
from tests.realcars.test_realcars import CARS

pytestmark = pytest.mark.slow  # the fast loop (plain `pytest`) skips these

REPO = Path(__file__).resolve().parents[2]
DRIVE_S = 45.0  # two spoofer episodes (10 s and 25 s in) and their windows


@functools.cache
def clean_lines(name: str) -> tuple[str, ...]:
    config = load_config(REPO / "configs" / f"{name}.yaml")
    car = "xkr" if name == "jaguar-xkr" else CARS[name].sim_car
    drive = build_drive("country", 1, DRIVE_S, car=car)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "drive.log"
        write_config_log(drive, config, path)
        return tuple(path.read_text().splitlines(keepends=True))


def _replay(lines, config, tmp_path: Path, name: str):
    log = tmp_path / f"{name}.log"
    log.write_text("".join(lines))
    summary = replay([log], config)
    share = 100.0 * summary.valid_estimates / max(summary.estimates, 1)
    senders = sum(n for (_, r), n in summary.rejects.items() if r == "second_sender")
    return summary, share, senders, log


@pytest.mark.parametrize("name", ["jaguar-xkr", "vw-golf-mk7-dsg", "bmw-335i-e90-6hp"])
def test_a_lossy_bus_keeps_its_coverage_and_a_spoofer_is_never_used(name, tmp_path) -> None:
    config = load_config(REPO / "configs" / f"{name}.yaml")
    lines = list(clean_lines(name))
    _, clean, senders, _ = _replay(lines, config, tmp_path, "clean")
    assert senders == 0 and clean > 50.0
    kinds = [k for k in bf.KINDS if k != "bit_error" or bf.with_checksum(config)]
    for kind in kinds:
        faulty, stats = bf.apply_faults(lines, config, kind, 0.05, seed=1)
        assert 0.04 < stats.hit / stats.mapped_frames < 0.06 or kind == "bit_error"
        _, share, senders, _ = _replay(faulty, config, tmp_path, kind)
        print(f"{name} {kind} 5 %: VALID {share:.1f} % (clean {clean:.1f} %)")
        assert abs(share - clean) <= 1.5 and senders == 0, (kind, share, clean)
    forged, fstats = bf.forge(lines, config, seed=1)
    assert fstats.forged > 100 and set(fstats.forged_times) == set(bf.targets(config))
    for kind in ("", "loss"):
        attacked = forged if not kind else bf.apply_faults(forged, config, kind, 0.05, 1)[0]
        _, share, senders, log = _replay(attacked, config, tmp_path, f"attack{kind}")
        used = bf.forged_used(load_samples([log], config), config, fstats)
        print(f"{name} spoofed {kind or 'clean'}: {fstats.forged} forged, {used} used, "
              f"{senders} second_sender rejects, VALID {share:.1f} %")  # fmt: skip
        assert used == 0
        assert senders > 50  # every episode found: the message refused while it lasts


def test_forged_frames_are_counted_when_used(tmp_path) -> None:
    """The count means something: the same forged frames replayed leniently (counters and
    checksums counted, not enforced) are used."""
    config = load_config(REPO / "configs" / "jaguar-xkr.yaml")
    forged, fstats = bf.forge(list(clean_lines("jaguar-xkr")), config, seed=1)
    log = tmp_path / "lenient.log"
    log.write_text("".join(forged))
    used = bf.forged_used(load_samples([log], config, integrity="lenient"), config, fstats)
    assert used >= fstats.forged
