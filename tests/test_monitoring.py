"""What Prometheus, Grafana and journald get from a running daemon: a scrape that
`promtool check metrics` accepts (no `_created` series, base units), a dashboard that
works when provisioned, and every logger's lines with a journald priority."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
EXAMPLE = REPO / "configs" / "jaguar-xkr.yaml"
BOARD = REPO / "dashboards" / "gradientd.json"


def _promtool() -> str:
    path = shutil.which("promtool")
    if path is None:
        if os.environ.get("CI"):
            pytest.fail("promtool not found (scripts/install-system-deps.sh installs prometheus)")
        pytest.skip("promtool not installed (apt-get install prometheus)")
    return path


@pytest.fixture(scope="module")
def live_scrape() -> str:
    """/metrics of a real `gradientd run` process (python-can's virtual bus, port 0)."""
    env = dict(os.environ, PYTHONPATH=str(REPO), PYTHONUNBUFFERED="1",
               GRADIENTD_CONFIG=str(EXAMPLE))  # fmt: skip
    proc = subprocess.Popen(
        [sys.executable, "-m", "gradientd", "run", "--interface", "virtual",
         "--channel", f"promtool-{os.getpid()}", "--metrics-port", "0"],
        cwd=REPO, env=env, stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True,
    )  # fmt: skip
    try:
        url = None
        deadline = time.monotonic() + 30
        assert proc.stderr is not None
        while time.monotonic() < deadline and url is None:
            line = proc.stderr.readline()
            if not line and proc.poll() is not None:
                break
            if "metrics on " in line:
                url = line.split("metrics on ", 1)[1].strip()
        assert url, "the daemon did not start its metrics server"
        time.sleep(0.5)  # a few output cycles
        with urllib.request.urlopen(url, timeout=10) as r:
            return r.read().decode()
    finally:
        proc.terminate()
        proc.wait(timeout=10)


@pytest.mark.slow
def test_promtool_check_metrics_is_clean_on_a_live_scrape(live_scrape: str) -> None:
    proc = subprocess.run([_promtool(), "check", "metrics"], input=live_scrape,
                          capture_output=True, text=True, check=False)  # fmt: skip
    assert proc.returncode == 0 and not (proc.stdout + proc.stderr).strip(), (
        proc.stdout + proc.stderr
    )


def test_no_created_series_and_the_mass_in_grams(live_scrape: str) -> None:
    names = {line.split("{")[0].split()[0] for line in live_scrape.splitlines()
             if line and not line.startswith("#")}  # fmt: skip
    assert names, live_scrape[:200]
    assert not [n for n in names if n.endswith("_created")]
    assert "gradientd_estimated_mass_grams" in names
    assert not [n for n in names if "kilogram" in n]
    assert "gradientd_listen_only" in names


def test_the_default_port_is_outside_the_prometheus_exporter_allocations() -> None:
    """9100-9999 is fully allocated to exporters and allocations continue above 10000
    (Prometheus wiki, "Default port allocations"; 9108 was graphite_exporter's)."""
    from gradientd.settings import MetricsSettings

    port = MetricsSettings().port
    assert port == 29108
    assert not 9090 <= port <= 11000
    assert port < 32768, "inside Linux's ephemeral port range"
    services = Path("/etc/services")
    if services.is_file():
        assert not re.search(rf"\s{port}/tcp", services.read_text())


def test_every_logger_goes_through_the_journald_formatter(tmp_path: Path) -> None:
    """Under systemd ($JOURNAL_STREAM = stderr's device:inode) every line, gradientd's and
    python-can's and asyncio's, starts with its sd-daemon(3) priority prefix."""
    err = tmp_path / "stderr.txt"
    code = (
        "import logging, os, sys, warnings\n"
        "st = os.fstat(2)\n"
        "os.environ['JOURNAL_STREAM'] = f'{st.st_dev}:{st.st_ino}'\n"
        "from gradientd.commands.run import setup_logging\n"
        "setup_logging('info')\n"
        "logging.getLogger('gradientd').info('own info')\n"
        "logging.getLogger('gradientd.service.metrics').error('own error')\n"
        "logging.getLogger('can').warning('python-can warning')\n"
        "logging.getLogger('can.interfaces.socketcan').info('python-can info (dropped)')\n"
        "logging.getLogger('asyncio').error('asyncio error')\n"
        "warnings.warn('a library warning')\n"
    )
    with err.open("w") as fh:
        subprocess.run([sys.executable, "-c", code], cwd=REPO, stderr=fh, check=True,
                       env=dict(os.environ, PYTHONPATH=str(REPO)))  # fmt: skip
    lines = err.read_text().splitlines()
    firsts = [line for line in lines if not line.startswith(" ")]
    assert firsts[:5] == [
        "<6>own info",
        "<3>own error",
        "<4>python-can warning",
        "<3>asyncio error",
        firsts[4],
    ], lines
    assert firsts[4].startswith("<4>") and "a library warning" in firsts[4]
    assert not [line for line in lines if "dropped" in line]


def _exprs(board: dict) -> list[str]:
    return [t["expr"] for p in board["panels"] for t in p["targets"]]


def test_dashboard_works_when_provisioned_from_a_file() -> None:
    """File provisioning does not fill `__inputs`: every datasource must be the
    `datasource` template variable."""
    board = json.loads(BOARD.read_text())
    assert "__inputs" not in board
    assert "DS_PROMETHEUS" not in BOARD.read_text()
    variables = {v["name"]: v for v in board["templating"]["list"]}
    assert variables["datasource"]["type"] == "datasource"
    assert variables["datasource"]["query"] == "prometheus"
    uses = [p["datasource"] for p in board["panels"]]
    uses += [t["datasource"] for p in board["panels"] for t in p["targets"]]
    uses += [v["datasource"] for v in variables.values() if "datasource" in v]
    assert uses and all(u == {"type": "prometheus", "uid": "${datasource}"} for u in uses)


def test_dashboard_hides_the_gradient_while_invalid_and_has_one_unit_per_panel() -> None:
    board = json.loads(BOARD.read_text())
    gradient = next(p for p in board["panels"] if p["title"] == "Road gradient")
    for target in gradient["targets"]:
        # only the samples taken while the last output frame was VALID: a gap, not 0
        assert re.search(r"and on \(instance, job\)\s+gradientd_gradient_valid\{[^}]*\} == 1",
                         target["expr"]), target["expr"]  # fmt: skip
    for panel in board["panels"]:
        assert panel["fieldConfig"]["defaults"]["unit"], panel["title"]
        assert not panel["fieldConfig"]["overrides"], panel["title"]  # no second unit
    ids = [p["id"] for p in board["panels"]]
    assert len(ids) == len(set(ids))


def test_dashboard_status_names_are_the_status_enum() -> None:
    from gradientd.samples import Status

    board = json.loads(BOARD.read_text())
    status = next(p for p in board["panels"] if p["title"] == "Status")
    names = {k: v["text"] for m in status["fieldConfig"]["defaults"]["mappings"]
             for k, v in m["options"].items()}  # fmt: skip
    assert names == {str(s.value): s.name for s in Status}


def test_dashboard_is_what_the_generator_writes(tmp_path: Path) -> None:
    out = tmp_path / "board.json"
    subprocess.run([sys.executable, str(REPO / "scripts" / "make-dashboard.py"), str(out)],
                   check=True, capture_output=True)  # fmt: skip
    assert out.read_text() == BOARD.read_text(), "run scripts/make-dashboard.py"
