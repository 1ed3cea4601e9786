"""A newcomer's install: a plain `pip install .` into a new venv, used from outside the repo.

What the wheel carries (the DBC and the configs from the one copy in dbc/ and configs/)
must be enough for `gradientd demo`, `gradientd evaluate` and `gradientd replay` of a
simulated log, with no file of the checkout in reach (cwd elsewhere, no PYTHONPATH).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import venv
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def _run(argv: list[str], cwd: Path, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "GRADIENTD_CONFIG")}
    proc = subprocess.run(
        argv, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout,
        stdin=subprocess.DEVNULL,
    )  # fmt: skip
    assert proc.returncode == 0, f"{argv}: exit {proc.returncode}\n{proc.stdout}\n{proc.stderr}"
    return proc


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> tuple[Path, Path]:
    """(bin dir of a fresh venv with `pip install REPO`, a work dir outside the repo)."""
    root = tmp_path_factory.mktemp("fresh")
    env_dir = root / "venv"
    venv.create(env_dir, with_pip=True)
    bindir = env_dir / "bin"
    work = root / "work"
    work.mkdir()
    _run([str(bindir / "python"), "-m", "pip", "install", "--quiet", str(_source(root))], work, 600)
    return bindir, work


def _source(root: Path) -> Path:
    """The repository's files as a clone has them (tracked and new, not ignored): an
    in-tree build/ or egg-info of earlier builds must not leak into the wheel."""
    listed = subprocess.run(
        ["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
        cwd=REPO, capture_output=True, check=False,
    )  # fmt: skip
    if listed.returncode != 0:
        return REPO  # not a git checkout (an unpacked sdist): as it is
    src = root / "src"
    for name in filter(None, listed.stdout.decode().split("\0")):
        path = REPO / name
        if path.is_file():
            (src / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(path, src / name)
    return src


@pytest.mark.slow
def test_the_wheel_carries_the_one_copy_of_dbc_and_configs(installed) -> None:
    bindir, work = installed
    out = _run(
        [str(bindir / "python"), "-c",
         "import gradientd, gradientd.bundled as b; print(gradientd.__file__); "
         "print(b.dbc_dir()); print(' '.join(b.bundled_configs()))"],
        work,
    ).stdout.splitlines()  # fmt: skip
    package, dbc_dir, configs = out
    assert str(REPO) not in package and "site-packages" in package
    assert Path(dbc_dir) == Path(package).parent / "_data" / "dbc"
    assert (Path(dbc_dir) / "gradientd.dbc").read_bytes() == (
        REPO / "dbc/gradientd.dbc"
    ).read_bytes()
    assert configs.split() == sorted(p.name for p in (REPO / "configs").glob("*.yaml"))
    version = _run([str(bindir / "gradientd"), "--version"], work).stdout.strip()
    import gradientd

    assert version == f"gradientd {gradientd.__version__}"


@pytest.mark.slow
def test_demo_evaluate_and_replay_work_after_a_plain_pip_install(installed) -> None:
    bindir, work = installed
    gd = str(bindir / "gradientd")
    demo = _run([gd, "demo", "--bus", "virtual", "--duration-s", "30"], work).stdout
    assert "gradient vs truth over" in demo and "MAE" in demo
    evaluate = _run([gd, "evaluate", "--scenario", "motorway", "--no-benchmark"], work).stdout
    assert "| motorway |" in evaluate and "sim-xkr-calibrated.yaml" in evaluate
    _run([gd, "simulate", "--scenario", "motorway", "--duration", "60", "--out", "drives"], work)
    replay = _run([gd, "replay", "drives/motorway.log", "--out", "est.csv", "--summary"], work)
    rows = (work / "est.csv").read_text().splitlines()
    assert len(rows) > 2900, replay.stderr  # one estimate per speed frame (50 Hz for 60 s)
    valid = sum(1 for r in rows[1:] if r.split(",")[3] == "VALID")
    assert valid > 0.9 * (len(rows) - 1), replay.stderr
    check = _run([gd, "check-config", "gradientd:jaguar-xkr.yaml", "-q"], work).stdout
    assert check.strip().endswith("jaguar-xkr.yaml: OK")


def test_no_second_copy_of_dbc_or_configs_in_the_tree() -> None:
    tracked = subprocess.run(
        ["git", "ls-files"], cwd=REPO, capture_output=True, text=True, check=False
    ).stdout.split()
    if not tracked:
        pytest.skip("not a git checkout")
    names = {}
    for path in tracked:
        if path.endswith((".dbc", ".yaml")) and not path.startswith("tests/"):
            names.setdefault(Path(path).name, []).append(path)
    dupes = {n: p for n, p in names.items() if len(p) > 1 and n.endswith(".dbc")}
    assert not dupes, dupes
    assert not [p for p in tracked if p.startswith("gradientd/") and p.endswith((".dbc", ".yaml"))]
