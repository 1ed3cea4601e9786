"""Shared fixtures for the CAN tests: the example config's CAN side, loaded once."""

from __future__ import annotations

from pathlib import Path

import pytest

from gradientd.can.can_section import parse_can
from gradientd.can.mapping import CanSettings, SignalMap
from gradientd.validate import load_yaml

REPO = Path(__file__).resolve().parents[2]
CONFIG = REPO / "configs" / "jaguar-xkr.yaml"


def load_can(path: Path = CONFIG) -> tuple[CanSettings, SignalMap]:
    root = load_yaml(path)
    return parse_can(root.section("can"), root.section("signals"), path.parent)


@pytest.fixture(scope="session")
def jaguar() -> tuple[CanSettings, SignalMap]:
    return load_can()
