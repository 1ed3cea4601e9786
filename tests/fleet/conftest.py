"""Shared fixtures of the fleet tests: a few short simulated drives, generated once."""

from __future__ import annotations

from pathlib import Path

import pytest
from fleetkit import CLEAN, CONFIG, copy_logs, write_drive

from gradientd.commands.cli import main
from gradientd.config import load_config


@pytest.fixture(scope="session")
def config():
    return load_config(CONFIG)


@pytest.fixture(scope="session")
def source_logs(tmp_path_factory) -> dict[str, Path]:
    """Clean logs by name: three A-road drives and one urban drive, 20 s each, and a
    90 s A-road drive (k1)."""
    root = tmp_path_factory.mktemp("fleet_source")
    return {
        name: write_drive(root / f"{name}.log", scenario, seed)
        for name, scenario, seed in (
            ("a1", "a_road", 1),
            ("a2", "a_road", 2),
            ("a3", "a_road", 3),
            ("u1", "urban", 4),
        )
    } | {
        "k1": write_drive(root / "k1.log", "a_road", 5, 90.0)  # long: killed mid-drive
    }


@pytest.fixture(scope="session")
def clean_run(source_logs, tmp_path_factory) -> Path:
    """The clean drives alone, one worker: the reference output."""
    root = tmp_path_factory.mktemp("clean_in")
    copy_logs(source_logs, root, list(CLEAN))
    out = tmp_path_factory.mktemp("clean_out")
    assert main(["batch", str(root), "--out", str(out), "--config", str(CONFIG),
                 "--jobs", "1", "--quiet"]) == 0  # fmt: skip
    return out
