"""The newcomer's path: arguments are checked before any work starts, each problem is one
line that says what to do, and `evaluate` lists its scenarios."""

from __future__ import annotations

import errno
import importlib.util
import socket
import time
from pathlib import Path

import pytest

from gradientd.commands import demo
from gradientd.commands.cli import main


@pytest.fixture
def no_matplotlib(monkeypatch):
    real = importlib.util.find_spec

    def find_spec(name, *args, **kwargs):
        if name == "matplotlib" or name.startswith("matplotlib."):
            return None
        return real(name, *args, **kwargs)

    monkeypatch.setattr(importlib.util, "find_spec", find_spec)


def _quick(argv: list[str]) -> int:
    # CPU time: the work a late check lets happen (simulating a drive) is CPU, and host
    # load adds none to it
    t0 = time.process_time()
    rc = main(argv)
    assert time.process_time() - t0 < 3.0, "the check came after the work"
    return rc


def test_demo_unknown_scenario_fails_at_once(capsys) -> None:
    assert _quick(["demo", "--scenario", "a_raod"]) == 64
    captured = capsys.readouterr()
    assert "simulating" not in captured.out
    assert captured.err.strip() == (
        "gradientd demo: error: unknown scenario 'a_raod' (did you mean a_road?); "
        "see `gradientd simulate --list`"
    )


@pytest.mark.parametrize(
    "argv",
    [
        ["demo", "--plot", "x.png", "--duration-s", "5"],
        ["evaluate", "--plot", "PLOTDIR", "--scenario", "motorway"],
        ["replay", "LOG", "--plot", "PLOTDIR/replay.png"],
    ],
)
def test_plot_without_matplotlib_is_one_line_with_the_fix_before_any_work(
    argv, no_matplotlib, tmp_path: Path, capsys
) -> None:
    log = tmp_path / "drive.log"
    log.write_text("(0.000000) vcan0 0B0#0000000000000000\n" * 10)
    argv = [a.replace("PLOTDIR", str(tmp_path / "plots")).replace("LOG", str(log)) for a in argv]
    assert _quick(argv) == 69
    captured = capsys.readouterr()
    assert "simulating" not in captured.out + captured.err
    err = captured.err.strip().splitlines()
    assert len(err) == 1 and "needs matplotlib" in err[0]
    assert "pip install 'gradientd[plot]'" in err[0]
    assert not (tmp_path / "plots").exists()


def test_evaluate_lists_its_scenarios(capsys) -> None:
    from gradientd.sim import SCENARIOS

    assert main(["evaluate", "--list"]) == 0
    rows = capsys.readouterr().out.strip().splitlines()
    assert [r.split()[0] for r in rows] == list(SCENARIOS)


def test_evaluate_unknown_scenario_and_bad_duration_fail_at_once(capsys) -> None:
    assert _quick(["evaluate", "--scenario", "nosuch"]) == 64
    assert "unknown scenario 'nosuch'" in capsys.readouterr().err
    assert _quick(["evaluate", "--scenario", "motorway", "--duration", "-5"]) == 64
    assert "--duration must be" in capsys.readouterr().err


def test_evaluate_missing_config_is_78(tmp_path: Path, capsys) -> None:
    assert (
        _quick(["evaluate", "--scenario", "motorway", "--config", str(tmp_path / "x.yaml")]) == 78
    )
    assert capsys.readouterr().err.startswith(f"gradientd: error: {tmp_path / 'x.yaml'}")


def test_demo_on_vcan_without_can_in_the_kernel_says_how(monkeypatch, capsys) -> None:
    def no_af_can(*args, **kwargs):
        raise OSError(errno.EAFNOSUPPORT, "Address family not supported by protocol")

    monkeypatch.setattr(socket, "socket", no_af_can)
    assert _quick(["demo", "--bus", "vcan"]) == 69
    err = capsys.readouterr().err.strip()
    assert "no SocketCAN" in err and "--bus virtual" in err and "scripts/vcan-run" in err


def test_demo_on_vcan_without_the_interface_says_how(monkeypatch, capsys) -> None:
    class FakeSocket:
        def __init__(self, *args, **kwargs):
            pass

        def close(self):
            pass

    import gradientd.service.bus

    monkeypatch.setattr(socket, "socket", FakeSocket)
    monkeypatch.setattr(gradientd.service.bus, "link_state", lambda channel: False)
    assert _quick(["demo", "--bus", "vcan", "--channel", "vcan-nosuch9"]) == 69
    err = capsys.readouterr().err.strip()
    assert "there is no vcan-nosuch9" in err
    assert "modprobe vcan && sudo ip link add dev vcan-nosuch9 type vcan" in err


def test_vcan_problem_is_none_where_vcan_is_up(monkeypatch) -> None:
    class FakeSocket:
        def __init__(self, *args, **kwargs):
            pass

        def close(self):
            pass

    import gradientd.service.bus

    monkeypatch.setattr(socket, "socket", FakeSocket)
    monkeypatch.setattr(gradientd.service.bus, "link_state", lambda channel: True)
    assert demo.vcan_problem("vcan0") is None
