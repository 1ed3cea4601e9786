"""Bounded loading (issue #15 item 3): hostile configs and DBCs are refused with one line
and exit 78, in well under a second and a few MB, by every command that loads a config.

Before: an alias bomb grew to 3.9 GB (MemoryError after 57 s), nesting 3,000-10,000 deep
was a RecursionError traceback (exit 1: systemd's Restart=on-failure restarts that in a
loop), 400-5,000-digit numbers raised, /dev/zero or a FIFO as the config or DBC path was
a MemoryError or a hang, a DBC message of 100,000 bytes took cantools over 120 s, and
`interface: nosuchiface` was retried for ever. The SIGHUP side of these cases is in
tests/hil/test_faults_lifecycle.py (reload refused, the old config kept).
"""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time
import tracemalloc
from collections.abc import Callable
from pathlib import Path

import pytest

from gradientd.config import load_config, parse_config
from gradientd.validate import ConfigError, parse_yaml

REPO = Path(__file__).resolve().parents[1]
CONFIG = REPO / "configs" / "jaguar-xkr.yaml"
DBC = REPO / "dbc" / "gradientd.dbc"
EX_CONFIG = 78


def _good() -> str:
    text = CONFIG.read_text().replace("dbc: gradientd:gradientd.dbc", f"dbc: {DBC}")
    assert f"dbc: {DBC}" in text
    return text.replace("channel: can0", "channel: vcan-none")


def _bomb(levels: int = 9) -> str:
    lines = ["l0: &l0 [x, x, x, x, x, x, x, x, x]"]
    lines += [f"l{k}: &l{k} [{', '.join([f'*l{k - 1}'] * 9)}]" for k in range(1, levels)]
    return "\n".join(lines) + "\n"


def _with_dbc(tmp_path: Path, dbc: Path | str) -> Path:
    path = tmp_path / "car.yaml"
    path.write_text(_good().replace(f"dbc: {DBC}", f"dbc: {dbc}"))
    return path


def _dbc_text(old: str, new: str) -> str:
    text = DBC.read_text()
    assert old in text
    return text.replace(old, new, 1)


def _write(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def _fifo(tmp_path: Path, name: str = "fifo") -> Path:
    path = tmp_path / name
    os.mkfifo(path)
    return path


# case -> (make the config path, what the error line must say)
CASES: dict[str, tuple[Callable[[Path], Path], str]] = {
    "alias bomb": (
        lambda tmp: _write(tmp, "bomb.yaml", _good() + _bomb()),
        "aliases expand to more than 20,000 values",
    ),
    "recursive alias": (
        lambda tmp: _write(tmp, "loop.yaml", _good() + "loop: &a [*a]\n"),
        "nested deeper than 32 levels",
    ),
    "nested 3,000 deep": (
        lambda tmp: _write(tmp, "deep.yaml", _good() + "deep: " + "{a: " * 3000 + "}" * 3000),
        "nested deeper than 32 levels",
    ),
    "5,000-digit integer": (
        lambda tmp: _write(tmp, "digits.yaml", _good().replace("1950.0", "9" * 5000, 1)),
        "a number of 5,000 characters",
    ),
    "400-digit integer": (
        lambda tmp: _write(tmp, "digits.yaml", _good().replace("1950.0", "9" * 400, 1)),
        "a number of 400 characters",
    ),
    "2 MiB config": (
        lambda tmp: _write(tmp, "big.yaml", _good() + "#" + "x" * (2 << 20) + "\n"),
        "more than the 1,048,576 allowed",
    ),
    "config is /dev/zero": (lambda tmp: Path("/dev/zero"), "is a character device"),
    "config is a FIFO": (lambda tmp: _fifo(tmp), "is a FIFO (named pipe), not a regular file"),
    "config is a directory": (lambda tmp: tmp, "is a directory, not a regular file"),
    "DBC is /dev/zero": (lambda tmp: _with_dbc(tmp, "/dev/zero"), "cannot read DBC: is a char"),
    "DBC is a FIFO": (
        lambda tmp: _with_dbc(tmp, _fifo(tmp)),
        "cannot read DBC: is a FIFO (named pipe)",
    ),
    "DBC is a directory": (
        lambda tmp: _with_dbc(tmp, tmp),
        "cannot read DBC: is a directory",
    ),
    "DBC message of 100,000 bytes": (
        lambda tmp: _with_dbc(
            tmp,
            _write(
                tmp,
                "long.dbc",
                _dbc_text("BO_ 224 INCLINOMETER: 4", "BO_ 224 INCLINOMETER: 100000"),
            ),
        ),
        "INCLINOMETER cannot be used: length 100000 is more than 64 bytes",
    ),
    "DBC signal at bit 100,000": (
        lambda tmp: _with_dbc(
            tmp,
            _write(
                tmp,
                "far.dbc",
                _dbc_text("SG_ InclinationAngle : 0|16", "SG_ InclinationAngle : 100000|16"),
            ),
        ),
        "signal InclinationAngle at bit 100000",
    ),
    "unknown interface": (
        lambda tmp: _write(
            tmp, "iface.yaml", _good().replace("interface: socketcan", "interface: nosuchiface")
        ),
        "can.interface: unknown python-can interface 'nosuchiface'",
    ),
}


@pytest.mark.parametrize("case", list(CASES))
def test_refused_in_process_fast_and_small(case: str, tmp_path: Path) -> None:
    make, wanted = CASES[case]
    path = make(tmp_path)
    # CPU time: what an expansion or a deep parse costs (host load adds none); a FIFO
    # that blocked would hang the test instead
    t0 = time.process_time()
    with pytest.raises(ConfigError) as err:
        load_config(path)
    took = time.process_time() - t0
    tracemalloc.start()
    try:
        with pytest.raises(ConfigError):
            load_config(path)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    line = str(err.value)
    print(f"{case}: {took * 1e3:.0f} ms of CPU, peak {peak / 2**20:.1f} MiB: {line[:120]}")
    assert wanted in line
    assert "\n" not in line and len(line) < 600
    assert took < 0.5  # measured 1-120 ms on this machine (the DBC cases parse it once)
    assert peak < 4 * 2**20  # measured 0-1.7 MiB (tracemalloc peak of the second load)


@pytest.mark.slow
@pytest.mark.parametrize(
    "case", ["alias bomb", "nested 3,000 deep", "config is a FIFO", "DBC message of 100,000 bytes"]
)
@pytest.mark.parametrize("command", ["run", "replay", "calibrate"])
def test_every_command_exits_78_with_one_line(command: str, case: str, tmp_path: Path) -> None:
    make, wanted = CASES[case]
    path = make(tmp_path)
    log = _write(tmp_path, "drive.log", "(1.000000) can0 0B0#0000000000000000\n")
    args = {
        "run": ["run", "--config", str(path)],
        "replay": ["replay", str(log), "--config", str(path)],
        "calibrate": ["calibrate", "--config", str(path), "--drive", str(log)],
    }[command]
    env = dict(os.environ, PYTHONPATH=str(REPO))
    proc = subprocess.run(
        [sys.executable, "-m", "gradientd", *args],
        capture_output=True,
        text=True,
        timeout=60,
        env=env,
        stdin=subprocess.DEVNULL,
    )
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == EX_CONFIG, proc.stderr
    assert len(lines) == 1 and lines[0].startswith("gradientd: error: "), proc.stderr
    assert wanted in lines[0]


@pytest.mark.slow
def test_an_unknown_interface_on_the_command_line_exits_78() -> None:
    env = dict(os.environ, PYTHONPATH=str(REPO))
    proc = subprocess.run(
        [sys.executable, "-m", "gradientd", "run", "--interface", "socketcann"],
        capture_output=True,
        text=True,
        timeout=60,
        env=env,
        stdin=subprocess.DEVNULL,
    )
    assert proc.returncode == EX_CONFIG
    assert proc.stderr.strip() == (
        "gradientd: error: --interface: unknown python-can interface 'socketcann' "
        "(did you mean socketcan, socketcand?)"
    )


def test_a_failure_no_check_foresaw_is_still_a_config_error(monkeypatch, tmp_path) -> None:
    """Anything raised while building a config becomes one ConfigError line (exit 78)."""
    import gradientd.config as config_module

    def broken(section):
        raise OverflowError("int too large to convert to float")

    monkeypatch.setattr(config_module, "parse_daemon", broken)
    with pytest.raises(ConfigError, match="invalid config: OverflowError: int too large"):
        parse_config(_good(), tmp_path / "car.yaml")


@pytest.mark.slow
def test_the_limits_leave_real_configs_alone() -> None:
    """Every config in the repository loads (the limits are far above real configs)."""
    for path in sorted((REPO / "configs").glob("*.yaml")):
        load_config(path)
    parse_yaml(_good() + _bomb(4), "small-aliases.yaml")  # 9**4 = 6,561 values: allowed


def test_pure_python_yaml_gives_the_same_refusals() -> None:
    """Without libyaml the same limits hold (slower scanner, same composer)."""
    code = (
        "import sys; sys.modules['yaml._yaml'] = None\n"
        "from gradientd.validate import parse_yaml, ConfigError, _EventSource\n"
        "assert _EventSource.__module__ == 'gradientd.validate'\n"
        "for text in (sys.argv[1], 'a: ' + '{b: ' * 100 + '}' * 100, 'a: ' + '9' * 50):\n"
        "    try:\n"
        "        parse_yaml(text, 'x.yaml')\n"
        "    except ConfigError as exc:\n"
        "        print(exc)\n"
    )
    env = dict(os.environ, PYTHONPATH=str(REPO))
    out = subprocess.run(
        [sys.executable, "-c", code, _bomb()], capture_output=True, text=True, env=env, timeout=60
    )
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    assert len(lines) == 3
    assert "aliases expand to more than" in lines[0]
    assert "nested deeper than 32 levels" in lines[1]
    assert "a number of 50 characters" in lines[2]


def _catch(fn: Callable[[], None], into: list[BaseException]) -> None:
    try:
        fn()
    except BaseException as exc:  # re-raised by the test on its own thread
        into.append(exc)


def test_files_refuses_what_is_not_a_regular_file_without_blocking(tmp_path: Path) -> None:
    from gradientd.files import file_problem, open_regular, read_regular

    fifo = _fifo(tmp_path)

    def refuse_each() -> None:
        for path, kind in (
            (fifo, "a FIFO"),
            (Path("/dev/zero"), "a character device"),
            (tmp_path, "a directory"),
        ):
            assert (
                file_problem(path)
                == f"is {kind}{' (named pipe)' if 'FIFO' in kind else ''}, not a regular file"
            )
            with pytest.raises(OSError, match="not a regular file"):
                open_regular(path)

    # opening nothing that blocks: a blocking open would hang for ever, so the checks get
    # 30 s on a thread (a wall-time bound of 1 s only measured the host's load)
    failed: list[BaseException] = []
    worker = threading.Thread(target=lambda: _catch(refuse_each, failed), daemon=True)
    worker.start()
    worker.join(30.0)
    assert not worker.is_alive(), "blocked opening a FIFO, device or directory"
    if failed:
        raise failed[0]
    assert file_problem(tmp_path / "absent") == "no such file"
    small = _write(tmp_path, "small.txt", "abc")
    assert read_regular(small, 3) == b"abc"
    with pytest.raises(OSError, match="more than the 2 allowed"):
        read_regular(small, 2)


def test_the_unit_has_a_finite_start_timeout() -> None:
    """Issue #14: READY=1 no longer waits for the car, so the start can be bounded."""
    unit = (REPO / "systemd" / "gradientd.service").read_text()
    values = [
        line.split("=", 1)[1].strip()
        for line in unit.splitlines()
        if line.startswith("TimeoutStartSec=")
    ]
    assert len(values) == 1 and values[0].isdigit() and 10 <= int(values[0]) <= 300
