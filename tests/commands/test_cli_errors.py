"""Every subcommand's errors: a bad argument, a missing file and a missing optional package
each end it with one line on stderr, the sysexits code, and no traceback.

The cases run in two real Python processes (one with gradientd's optional packages made
unimportable by a finder on sys.meta_path, as on a plain `pip install gradientd`), each
case's file descriptors 1 and 2 captured on their own, so what is checked is what a user
sees on the terminal.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from gradientd import __version__
from gradientd.commands.cli import COMMANDS, main
from gradientd.commands.exits import EXTRAS

REPO = Path(__file__).resolve().parents[2]

# argv[1]: the modules to block (comma-separated), argv[2]: the cases (JSON), argv[3]: the
# results (JSON). Each case runs gradientd's main() with fds 1 and 2 sent to files.
RUNNER = r"""
import importlib.util, json, os, sys, tempfile, traceback

blocked = {m for m in sys.argv[1].split(",") if m}


class Blocker:  # a plain install: the optional packages are not there
    @staticmethod
    def find_spec(name, path=None, target=None):
        if name.partition(".")[0] in blocked:
            raise ModuleNotFoundError(f"No module named {name!r}", name=name)
        return None


sys.meta_path.insert(0, Blocker)
for name in blocked:
    try:
        importlib.util.find_spec(name)
    except ModuleNotFoundError:
        continue
    raise SystemExit(f"{name} is not blocked")
from gradientd.commands.cli import main

results = []
for argv in json.load(open(sys.argv[2])):
    out, err = tempfile.TemporaryFile(), tempfile.TemporaryFile()
    saved = os.dup(1), os.dup(2)
    sys.stdout.flush(); sys.stderr.flush()
    os.dup2(out.fileno(), 1); os.dup2(err.fileno(), 2)
    try:
        code = main(argv)
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else 1
    except BaseException:
        traceback.print_exc()
        code = -1
    finally:
        sys.stdout.flush(); sys.stderr.flush()
        os.dup2(saved[0], 1); os.dup2(saved[1], 2)
    texts = []
    for f in (out, err):
        f.seek(0)
        texts.append(f.read().decode(errors="replace"))
    results.append({"argv": argv, "code": code, "stdout": texts[0], "stderr": texts[1]})
json.dump(results, open(sys.argv[3], "w"))
"""


def _run_cases(tmp_path: Path, cases: list[list[str]], blocked: list[str]) -> list[dict]:
    (tmp_path / "cases.json").write_text(json.dumps(cases))
    env = {k: v for k, v in os.environ.items() if k != "GRADIENTD_CONFIG"}
    env["PYTHONPATH"] = str(REPO)
    proc = subprocess.run(
        [sys.executable, "-c", RUNNER, ",".join(blocked), str(tmp_path / "cases.json"),
         str(tmp_path / "results.json")],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300,
        stdin=subprocess.DEVNULL,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    return json.loads((tmp_path / "results.json").read_text())


def _check(results: list[dict], expected: dict[str, tuple[list[str], int, str]]) -> None:
    """One line on stderr naming the command's error, the code, no traceback."""
    problems = []
    for (name, (_argv, code, needle)), r in zip(expected.items(), results, strict=True):
        lines = [line for line in r["stderr"].splitlines() if line.strip()]
        print(f"{name:13s} exit {r['code']:3d}  {lines[0] if lines else '(nothing)'}")
        if r["code"] != code:
            problems.append(f"{name}: exit {r['code']}, expected {code}: {r['stderr']!r}")
        elif len(lines) != 1 or "Traceback" in r["stderr"]:
            problems.append(f"{name}: not one line: {r['stderr']!r}")
        elif not lines[0].startswith("gradientd") or needle not in lines[0]:
            problems.append(f"{name}: {lines[0]!r} does not say {needle!r}")
    assert problems == []


def _cases(tmp_path: Path) -> dict[str, dict[str, tuple[list[str], int, str]]]:
    """kind -> subcommand -> (argv, exit code, what the line must say)."""
    log = tmp_path / "drive.log"
    log.write_text("(1.000000) can0 0B0#0000000000000000\n")
    nope = tmp_path / "nope"
    out = str(tmp_path / "out")
    opel = "gradientd:opel-omega-2001.yaml"  # on opendbc's DBC: needs gradientd[cars]
    sim = ["simulate", "--scenario", "a_road", "--out", out, "--config"]
    return {
        "bad argument": {
            "run": (["run", "--metrics-port", "x"], 64, "--metrics-port"),
            "check-config": (["check-config", "--nosuch"], 64, "--nosuch"),
            "dbc": (["dbc"], 64, "DBC"),
            "demo": (["demo", "--speed", "fast"], 64, "--speed"),
            "replay": (["replay"], 64, "LOG"),
            "simulate": (["simulate", "--seed", "x"], 64, "--seed"),
            "calibrate": (["calibrate", "--eta-method", "nosuch"], 64, "--eta-method"),
            "evaluate": (["evaluate", "--duration", "x"], 64, "--duration"),
            "batch": (["batch", str(log), "--out", out, "--group", "x"], 64, "--group"),
            "map": (["map", str(log), "--out", out, "--segment-m", "x"], 64, "--segment-m"),
        },
        "missing file": {
            "run": (["run", "--config", f"{nope}.yaml"], 78, f"{nope}.yaml"),
            "check-config": (["check-config", f"{nope}.yaml"], 78, f"{nope}.yaml"),
            "dbc": (["dbc", f"{nope}.dbc"], 66, f"{nope}.dbc"),
            "demo": (["demo", "--log", f"{nope}.log"], 66, f"{nope}.log"),
            "replay": (["replay", f"{nope}.log"], 66, f"{nope}.log"),
            "simulate": ([*sim, f"{nope}.yaml"], 78, f"{nope}.yaml"),
            "calibrate": (["calibrate", "--drive", f"{nope}.log"], 66, f"{nope}.log"),
            "evaluate": (["evaluate", "--config", f"{nope}.yaml"], 78, f"{nope}.yaml"),
            "batch": (["batch", str(nope), "--out", out], 66, str(nope)),
            "map": (["map", str(nope), "--out", out], 66, str(nope)),
        },
        "missing extra": {
            "run": (["run", "--config", opel], 69, "gradientd[cars]"),
            "check-config": (["check-config", opel], 69, "gradientd[cars]"),
            "dbc": (["dbc", "opendbc:vw_mqb.dbc"], 69, "gradientd[cars]"),
            "demo": (["demo", "--plot", f"{out}.png"], 69, "gradientd[plot]"),
            "replay": (["replay", str(log), "--plot", f"{out}.png"], 69, "gradientd[plot]"),
            "simulate": ([*sim, opel], 69, "gradientd[cars]"),
            "calibrate": (["calibrate", "--config", opel, "--drive", str(log)], 69, "[cars]"),
            "evaluate": (["evaluate", "--plot", out], 69, "gradientd[plot]"),
            "batch": (["batch", str(log), "--out", out], 69, "gradientd[fleet]"),
            "map": (["map", str(log), "--out", out], 69, "gradientd[fleet]"),
        },
    }


def _flag_cases(tmp_path: Path) -> dict[str, tuple[list[str], int, str]]:
    """The flags that came with commissioning (check-config --log/--write-config) and GNSS
    calibration (calibrate --gnss/--track/--method): the same convention."""
    log = tmp_path / "drive.log"
    log.write_text("(1.000000) can0 0B0#0000000000000000\n")
    nope = tmp_path / "nope"
    jaguar = str(REPO / "configs" / "jaguar-xkr.yaml")
    calibrate = ["calibrate", "--config", jaguar]
    return {
        "--log x2 cfg": (["check-config", jaguar, jaguar, "--log", str(log)], 64, "--log"),
        "--write-config": (
            ["check-config", jaguar, "--write-config", f"{nope}.yaml"],
            64,
            "--write-config needs --log",
        ),
        "--log missing": (["check-config", jaguar, "--log", f"{nope}.log"], 66, f"{nope}.log"),
        "--log empty": (["check-config", jaguar, "--log", str(tmp_path)], 66, str(tmp_path)),
        "--method": ([*calibrate, "--gnss", str(log), "--method", "x"], 64, "--method"),
        "--track count": (
            [*calibrate, "--gnss", str(log), "--track", "a.gpx", "b.gpx"],
            64,
            "--track",
        ),
        "--gnss missing": ([*calibrate, "--gnss", f"{nope}.log"], 66, f"{nope}.log"),
        "--track missing": (
            [*calibrate, "--gnss", str(log), "--track", f"{nope}.gpx"],
            66,
            f"{nope}.gpx",
        ),
        "dbc -m": (["dbc", "gradientd:gradientd.dbc", "-m", "NOSUCH"], 64, "NOSUCH"),
        "dbc name": (["dbc", "gradientd:nosuch.dbc"], 64, "nosuch.dbc"),
    }


def test_the_new_flags_fail_with_one_line_and_their_code(tmp_path: Path) -> None:
    expected = _flag_cases(tmp_path)
    results = _run_cases(tmp_path, [argv for argv, _, _ in expected.values()], [])
    _check(results, expected)


@pytest.mark.parametrize("kind", ["bad argument", "missing file", "missing extra"])
def test_every_subcommand_fails_with_one_line_and_its_code(kind: str, tmp_path: Path) -> None:
    expected = _cases(tmp_path)[kind]
    assert set(expected) == set(COMMANDS)  # a new subcommand gets its cases here
    blocked = sorted(EXTRAS) if kind == "missing extra" else []
    results = _run_cases(tmp_path, [argv for argv, _, _ in expected.values()], blocked)
    _check(results, expected)


def test_version_usage_and_several_configs(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("vehicle: [\n")
    jaguar = REPO / "configs" / "jaguar-xkr.yaml"
    cases = {
        "-V": ["-V"],
        "--version": ["--version"],
        "no command": [],
        "unknown command": ["nosuch"],
        "check-config *": ["check-config", str(jaguar), str(bad), "gradientd:opel-omega-2001.yaml"],
        "unknown bundled": ["check-config", "gradientd:jaguar-xk.yaml"],
    }
    r = dict(zip(cases, _run_cases(tmp_path, list(cases.values()), []), strict=True))
    for flag in ("-V", "--version"):
        version = (r[flag]["code"], r[flag]["stdout"], r[flag]["stderr"])
        assert version == (0, f"gradientd {__version__}\n", "")
    for name in ("no command", "unknown command"):
        assert r[name]["code"] == 64 and r[name]["stderr"].count("\n") == 1, r[name]
        assert r[name]["stderr"].startswith("gradientd: error: ")
    several = r["check-config *"]
    assert several["code"] == 78
    assert several["stdout"].splitlines() == [
        f"{jaguar}: OK",
        f"{REPO / 'configs' / 'opel-omega-2001.yaml'}: OK",
    ]
    (line,) = several["stderr"].splitlines()
    assert line.startswith(f"gradientd: error: {bad}:") and "invalid YAML" in line
    unknown = r["unknown bundled"]
    assert unknown["code"] == 78 and "did you mean jaguar-xkr.yaml" in unknown["stderr"]


def test_run_without_a_config_names_no_checkout_path(monkeypatch, tmp_path, capsys) -> None:
    """The advice works on an installed box: a bundled example by gradientd:NAME, not a
    path only a checkout of the repository has."""
    from gradientd import config as config_mod

    monkeypatch.setattr(config_mod, "SYSTEM_CONFIG_PATH", tmp_path / "gradientd.yaml")
    monkeypatch.delenv("GRADIENTD_CONFIG", raising=False)
    assert main(["run", "--interface", "virtual", "--no-metrics"]) == 78
    line = capsys.readouterr().err.strip()
    assert "\n" not in line
    assert "gradientd check-config gradientd:jaguar-xkr.yaml" in line
    assert "configs/" not in line
