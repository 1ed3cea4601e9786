"""Fixtures of the hardware-in-the-loop suite: a real kernel vcan bus and real processes.

Run it through `scripts/vcan-run .venv/bin/pytest tests/hil` (inside user-mode-linux where
the host kernel has no CAN). Without vcan the tests skip locally, but FAIL when $CI is set
or GRADIENTD_REQUIRE_VCAN=1: CI must never pass by skipping them.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator
from pathlib import Path

import hilkit
import pytest

CHANNEL = "vcan0"


def _ci() -> bool:
    return os.environ.get("CI", "").strip().lower() not in ("", "0", "false", "no")


def _required() -> bool:
    return _ci() or os.environ.get("GRADIENTD_REQUIRE_VCAN", "") == "1"


def require(problem: str | None) -> None:
    """Skip (locally) or fail (in CI) when `problem` says something is missing."""
    if problem is None:
        return
    if _required():
        pytest.fail(f"HIL prerequisite missing (CI / GRADIENTD_REQUIRE_VCAN): {problem}")
    pytest.skip(problem)


@pytest.fixture
def premise() -> Callable[[bool, str], None]:
    """premise(ok, what): a test's load generator fell short of what the test needs to
    prove its point (e.g. cangen's flood under host load). Outside CI the test is skipped
    with `what` and the load average; in CI ($CI set) it fails: a CI run never passes by
    skipping, and a CI host too loaded to generate the load is a finding."""

    def check(ok: bool, what: str) -> None:
        if ok:
            return
        # (inside user-mode-linux this is the guest's own load, not the host's)
        load = ", ".join(f"{x:.1f}" for x in os.getloadavg())
        message = f"premise not met: {what} (load average here {load})"
        if _ci():
            pytest.fail(message)
        pytest.skip(message)

    return check


@pytest.hookimpl(tryfirst=True)  # before -m deselects by marker
def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    here = Path(__file__).parent
    for item in items:
        if here in item.path.parents:
            item.add_marker(pytest.mark.hil)


@pytest.fixture(scope="session")
def _vcan_session() -> str | None:
    return hilkit.vcan_problem(CHANNEL)


@pytest.fixture(autouse=True)
def vcan(_vcan_session: str | None) -> str:
    """The vcan channel every HIL test runs on (skip/fail as above when there is none)."""
    require(_vcan_session)
    return CHANNEL


@pytest.fixture
def can_utils() -> None:
    """candump, canplayer, cangen, cansend on PATH (Debian package can-utils)."""
    missing = hilkit.missing_tools()
    require(f"can-utils missing: {', '.join(missing)}" if missing else None)


@pytest.fixture
def metrics_port() -> int:
    return hilkit.free_tcp_port()


@pytest.fixture
def daemon_config(tmp_path: Path, vcan: str, metrics_port: int) -> Path:
    """The bundled example config on vcan0 with metrics on 127.0.0.1:<free port>."""
    return hilkit.write_config(tmp_path / "gradientd.yaml", channel=vcan, metrics_port=metrics_port)


@pytest.fixture
def start_daemon(tmp_path: Path, metrics_port: int) -> Iterator[object]:
    """start_daemon(config, *args, **kw) -> hilkit.Daemon running `python -m gradientd run`.

    start=False returns it unstarted (hilkit.play_drive starts it once candump runs).
    Stopped with SIGTERM at teardown; its log is in tmp_path/gradientd-N.log and is printed
    when the test fails.
    """
    started: list[hilkit.Daemon] = []

    def start(
        config: Path, *extra_args: str, port: int | None = None, start: bool = True, **kw: object
    ) -> hilkit.Daemon:
        d = hilkit.Daemon(
            config=config,
            log_path=tmp_path / f"gradientd-{len(started)}.log",
            metrics_port=metrics_port if port is None else port,
            extra_args=extra_args,
            **kw,  # type: ignore[arg-type]
        )
        started.append(d)
        return d.start() if start else d

    yield start
    for d in started:
        d.stop()
        print(f"--- {d.log_path.name} (exit {d.proc.returncode if d.proc else None}) ---")
        print(d.log_text()[-3000:])
