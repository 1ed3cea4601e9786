"""Config faults: `gradientd run` refuses to start with one line naming file, line and key.

Each case runs `python -m gradientd run --config FILE` as a user (or systemd) would:
exit status 78 (EX_CONFIG, which the unit's RestartPreventExitStatus= keeps from being
restarted in a loop), exactly one line on stderr, and the daemon never got as far as
opening the bus. SIGHUP with a bad config on a running daemon is in
tests/hil/test_faults_lifecycle.py.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

REPO = Path(__file__).resolve().parents[1]
CONFIG = REPO / "configs" / "jaguar-xkr.yaml"
DBC = REPO / "dbc" / "gradientd.dbc"
EX_CONFIG = 78


def _config_text(**replace: str) -> str:
    text = CONFIG.read_text()
    text = text.replace("\n  dbc: gradientd:gradientd.dbc", f"\n  dbc: {DBC}")
    text = text.replace("channel: can0", "channel: vcan-none")
    for old, new in replace.items():
        assert old in text, old
        text = text.replace(old, new, 1)
    return text


def _line_of(text: str, needle: str) -> int:
    return text[: text.index(needle)].count("\n") + 1


def run_gradientd(config: Path, *extra: str) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(REPO), env.get("PYTHONPATH")]))
    return subprocess.run(
        [sys.executable, "-m", "gradientd", "run", "--config", str(config), *extra],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=REPO,
        env=env,
        stdin=subprocess.DEVNULL,
    )


def _refused(proc: subprocess.CompletedProcess[str]) -> str:
    assert proc.returncode == EX_CONFIG, (proc.returncode, proc.stderr)
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("gradientd: error: ")
    assert "Traceback" not in proc.stderr
    assert "starting" not in proc.stdout + proc.stderr  # stopped before the service began
    return lines[0]


def _case_bad_yaml(tmp_path: Path) -> tuple[Path, list[str]]:
    text = _config_text(**{"speed_gate_mps: 8.0": "speed_gate_mps: [8.0"})
    path = tmp_path / "bad-yaml.yaml"
    path.write_text(text)
    return path, [f"{path}:", "invalid YAML"]


def _case_unknown_key(tmp_path: Path) -> tuple[Path, list[str]]:
    text = _config_text(**{"speed_gate_mps: 8.0": "speed_gate_mp: 8.0"})
    path = tmp_path / "unknown-key.yaml"
    path.write_text(text)
    line = _line_of(text, "speed_gate_mp:")
    return path, [f"{path}:{line}: estimator.speed_gate_mp: unknown key", "speed_gate_mps"]


def _case_missing_dbc(tmp_path: Path) -> tuple[Path, list[str]]:
    text = _config_text(**{f"dbc: {DBC}": "dbc: no-such.dbc"})
    path = tmp_path / "missing-dbc.yaml"
    path.write_text(text)
    line = _line_of(text, "dbc: no-such.dbc")
    return path, [f"{path}:{line}: can.dbc:", "DBC file not found: no-such.dbc"]


def _case_strict_dbc(tmp_path: Path) -> tuple[Path, list[str]]:
    dbc_text = DBC.read_text()
    # EngineSpeed moved onto EngineTorque's bits: a mapped message with overlapping signals
    bad = dbc_text.replace("SG_ EngineSpeed : 16|16@1+", "SG_ EngineSpeed : 8|16@1+")
    assert bad != dbc_text
    dbc = tmp_path / "overlap.dbc"
    dbc.write_text(bad)
    text = _config_text(**{f"dbc: {DBC}": f"dbc: {dbc}"})
    path = tmp_path / "strict-dbc.yaml"
    path.write_text(text)
    line = _line_of(bad, "BO_ 160 ENGINE_DATA")
    wanted = [f"{dbc}:{line}: message ENGINE_DATA cannot be used", "overlapping"]
    return path, [*wanted, "signals.engine_torque.message", str(path)]


def _case_unknown_signal(tmp_path: Path) -> tuple[Path, list[str]]:
    text = _config_text(**{"signal: EngineTorque": "signal: EngineTorq"})
    path = tmp_path / "unknown-signal.yaml"
    path.write_text(text)
    line = _line_of(text, "signal: EngineTorq")
    return path, [f"{path}:{line}: signals.engine_torque.signal", "EngineTorq", "EngineTorque"]


def _case_bad_value(tmp_path: Path) -> tuple[Path, list[str]]:
    text = _config_text(**{"mass_kg: 1950.0": "mass_kg: heavy"})
    path = tmp_path / "bad-value.yaml"
    path.write_text(text)
    line = _line_of(text, "mass_kg: heavy")
    return path, [f"{path}:{line}: vehicle.mass_kg: expected a number"]


def _case_no_file(tmp_path: Path) -> tuple[Path, list[str]]:
    path = tmp_path / "absent.yaml"
    return path, [f"{path}: cannot read config"]


def _case_object_tag(tmp_path: Path) -> tuple[Path, list[str]]:
    # yaml.safe: a Python object tag is a YAML error, never a constructor call
    text = _config_text(**{"mass_kg: 1950.0": "mass_kg: !!python/object/apply:os.system [true]"})
    path = tmp_path / "object-tag.yaml"
    path.write_text(text)
    line = _line_of(text, "mass_kg: !!python")
    return path, [f"{path}:{line}: invalid YAML", "unsupported tag"]


def _case_object_scalar_tag(tmp_path: Path) -> tuple[Path, list[str]]:
    text = _config_text(**{"mass_kg: 1950.0": "mass_kg: !!python/name:os.system"})
    path = tmp_path / "name-tag.yaml"
    path.write_text(text)
    line = _line_of(text, "mass_kg: !!python")
    return path, [f"{path}:{line}: invalid YAML"]


CASES = {
    "bad_yaml": _case_bad_yaml,
    "unknown_key": _case_unknown_key,
    "missing_dbc": _case_missing_dbc,
    "dbc_fails_strict_loading": _case_strict_dbc,
    "signal_not_in_dbc": _case_unknown_signal,
    "bad_value": _case_bad_value,
    "no_config_file": _case_no_file,
    "python_object_tag": _case_object_tag,
    "python_name_tag": _case_object_scalar_tag,
}


@pytest.mark.slow
@pytest.mark.parametrize("case", list(CASES))
def test_run_refuses_to_start_with_one_line_and_exit_78(case: str, tmp_path: Path) -> None:
    config, wanted = CASES[case](tmp_path)
    line = _refused(run_gradientd(config))
    for part in wanted:
        assert part in line, f"{part!r} not in {line!r}"
    # the file (and line, where there is one) come first, as compilers print them
    assert re.match(r"gradientd: error: /\S+?(:\d+)?: ", line), line


def test_the_good_config_itself_is_accepted(tmp_path: Path) -> None:
    """Guard against the cases passing for a reason other than the fault they inject."""
    from gradientd.config import parse_config

    text = _config_text()
    config = parse_config(text, tmp_path / "good.yaml")
    assert config.can.channel == "vcan-none"
    assert yaml.safe_load(text)["vehicle"]["mass_kg"] == 1950.0
