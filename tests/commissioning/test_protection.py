"""Counters and checksums found on frames packed with the car's own scheme (the decoder's
computation, gradientd.can.integrity): which fields, which scheme, VW's E2E data IDs
read off the frames; a nibble sum is not taken for the gear that sits in the same sum."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from gradientd.can.encode import write_config_log
from gradientd.can.integrity import ProtectionSpec
from gradientd.commissioning.protection import (
    counter_candidates,
    find_protection,
    holding,
    learn_data_ids,
)
from gradientd.commissioning.recording import read_recording
from gradientd.config import load_config
from gradientd.sim import build_drive
from tests.realcars import cars

pytestmark = pytest.mark.slow  # the fast loop (plain `pytest`) skips these

REPO = Path(__file__).resolve().parents[2]


def _recorded(config_name: str, car: Any, tmp: Path) -> tuple[Any, Any]:
    config = load_config(REPO / "configs" / config_name)
    log = tmp / "bus.log"
    write_config_log(build_drive("country", 2, 20.0, car=car), config, log)
    return config, read_recording([log], config.can.db)


@pytest.fixture(scope="module")
def golf(tmp_path_factory: pytest.TempPathFactory) -> tuple[Any, Any]:
    return _recorded("vw-golf-mk7-dsg.yaml", "golf_dsg", tmp_path_factory.mktemp("golf"))


@pytest.fixture(scope="module")
def sonata(tmp_path_factory: pytest.TempPathFactory) -> tuple[Any, Any]:
    return _recorded("hyundai-sonata-lf-6at.yaml", cars.SONATA_6AT,
                     tmp_path_factory.mktemp("sonata"))  # fmt: skip


@pytest.mark.parametrize("message", ["ESP_21", "Getriebe_11", "ESP_05"])
def test_vw_data_ids_are_read_off_the_frames(golf: tuple[Any, Any], message: str) -> None:
    config, rec = golf
    spec = config.can.protections[message]
    frames = rec.messages[message]
    blank = ProtectionSpec(spec.scheme, spec.counter, spec.checksum, options={"data_ids": (0,)})
    ids = learn_data_ids(blank, config.can.db.get_message_by_name(message), frames)
    want = tuple(spec.options["data_ids"])
    assert ids == (want if len(set(want)) > 1 else want[:1])


def test_a_wrong_scheme_holds_on_few_frames_and_the_search_finds_the_right_one(
    golf: tuple[Any, Any],
) -> None:
    config, rec = golf
    spec = config.can.protections["ESP_21"]
    message = config.can.db.get_message_by_name("ESP_21")
    frames = rec.messages["ESP_21"]
    assert holding(spec, message, frames).checksum_share == 1.0
    wrong = ProtectionSpec("chrysler", spec.counter, spec.checksum)
    assert (holding(wrong, message, frames).checksum_share or 0.0) < 0.1
    found, share = find_protection(message, frames, fields=(spec.counter, spec.checksum))
    assert found is not None and share == 1.0
    assert found.scheme in ("e2e_p2", "vw_mqb", "vw_mlb", "vw_meb")  # one algorithm
    assert tuple(found.options["data_ids"]) == tuple(spec.options["data_ids"])


def test_counters_found_by_how_they_count(sonata: tuple[Any, Any]) -> None:
    config, rec = sonata
    tcu13 = config.can.db.get_message_by_name("TCU13")
    assert counter_candidates(tcu13, rec.messages["TCU13"]) == [("CF_Tcu_Alive3", None)]
    whl = config.can.db.get_message_by_name("WHL_SPD11")
    # its counter is two fields (LSB, MSB): each 2-bit half alone counts too, the LSB +1
    assert ("WHL_SPD_AliveCounter_LSB", None) in counter_candidates(whl, rec.messages["WHL_SPD11"])


def test_a_checksum_left_0_is_no_checksum(sonata: tuple[Any, Any]) -> None:
    """The Sonata's config declares TCU13 unprotected (its frames carry checksum 0, as a
    sender whose algorithm is unknown looks): nothing holds there but the counter; and no
    slow field (the gear nibble, which a nibble sum would "check" as well) is taken."""
    config, rec = sonata
    tcu13 = config.can.db.get_message_by_name("TCU13")
    found, _ = find_protection(tcu13, rec.messages["TCU13"], ["hyundai"])
    assert found is not None and not found.checksum and found.counter == ("CF_Tcu_Alive3",)
