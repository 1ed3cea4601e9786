"""Shared pieces of the benchmarks: the repo on sys.path, simulated drive logs, reporting.

Generated logs go to benchmarks/out/ (git-ignored) and are reused when the same scenario,
duration, seed and background rate are asked for again (the simulation of a 30-minute
drive takes about a minute).
"""

from __future__ import annotations

import os
import platform
import sys
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))
OUT = REPO / "benchmarks" / "out"


def machine() -> str:
    """One line about where the numbers were measured."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    where = "user-mode-linux" if os.environ.get("VCAN_RUN") == "uml" else platform.release()
    return f"{cpu}, {os.cpu_count()} CPU(s), kernel {where}, Python {platform.python_version()}"


def load_default_config(path: str | Path | None = None) -> Any:
    from gradientd.config import default_config_path, load_config

    return load_config(path or default_config_path())


def drive_log(
    scenario: str,
    duration_s: float,
    seed: int = 0,
    background_fps: float = 0.0,
    out_dir: Path = OUT,
    config: Any = None,
) -> tuple[Path, int]:
    """A `candump -L` log of a simulated drive (cached in out_dir); (path, frames)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    name = f"{scenario}-{duration_s:g}s-seed{seed}-bg{background_fps:g}.log"
    path = out_dir / name
    count = path.with_suffix(".frames")
    if path.exists() and count.exists():
        return path, int(count.read_text())
    from gradientd.can.logs import write_drive_log
    from gradientd.sim import build_drive

    config = config or load_default_config()
    t0 = time.perf_counter()
    drive = build_drive(scenario, seed, duration_s)
    tmp = path.with_suffix(".tmp")
    n = write_drive_log(drive, config.can.db, tmp, background=background_fps or None)
    tmp.replace(path)
    count.write_text(str(n))
    print(f"# generated {path} ({n:,} frames) in {time.perf_counter() - t0:.1f} s", flush=True)
    return path, n


def report(rows: list[tuple[str, str]]) -> None:
    """Aligned `name  value` lines."""
    width = max(len(k) for k, _ in rows)
    for k, v in rows:
        print(f"{k:<{width}}  {v}")


def gradientd_command() -> list[str]:
    """argv prefix that starts gradientd: `python -m gradientd`, or the _gradientd.py shim
    when the CLI does not start (a subcommand module missing while it is being written)."""
    import subprocess

    argv = [sys.executable, "-m", "gradientd"]
    env = dict(os.environ, PYTHONPATH=str(REPO))
    ok = subprocess.run(
        [*argv, "--version"], cwd=REPO, env=env, capture_output=True, stdin=subprocess.DEVNULL
    )
    if ok.returncode == 0:
        return argv
    print("# python -m gradientd does not start; using benchmarks/_gradientd.py", flush=True)
    return [sys.executable, str(REPO / "benchmarks" / "_gradientd.py")]
