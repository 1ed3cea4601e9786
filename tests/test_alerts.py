"""The shipped alerting rules: valid for Prometheus, unit-tested with promtool, and written
against metrics the daemon really exports."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from pathlib import Path

import pytest
import yaml

REPO = Path(__file__).resolve().parents[1]
RULES = REPO / "alerts" / "gradientd.rules.yml"
TESTS = REPO / "alerts" / "gradientd.rules.test.yml"
# The alerts the operator gets (issue #14): one per failure an in-vehicle box can have.
EXPECTED = {
    "GradientdGradientInvalidTooLong",
    "GradientdInputStale",
    "GradientdBusDown",
    "GradientdBusOff",
    "GradientdFramesDropped",
    "GradientdNoOutputFrames",
    "GradientdConfigReloadRefused",
    "GradientdLatencyP99High",
    "GradientdPipelineErrors",
}


def promtool() -> str:
    path = shutil.which("promtool")
    if path is None:
        if os.environ.get("CI"):
            pytest.fail("promtool not found (scripts/install-system-deps.sh installs prometheus)")
        pytest.skip("promtool not installed (apt-get install prometheus)")
    return path


def _alerts() -> dict[str, dict]:
    doc = yaml.safe_load(RULES.read_text())
    return {r["alert"]: r for g in doc["groups"] for r in g["rules"] if "alert" in r}


def test_every_alert_is_there_with_severity_summary_and_description() -> None:
    alerts = _alerts()
    assert set(alerts) == EXPECTED
    for name, rule in alerts.items():
        assert rule["labels"]["severity"] in ("warning", "critical"), name
        assert {"summary", "description"} <= set(rule["annotations"]), name


def test_promtool_accepts_the_rules() -> None:
    proc = subprocess.run([promtool(), "check", "rules", str(RULES)], capture_output=True,
                          text=True, check=False)  # fmt: skip
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert f"SUCCESS: {len(EXPECTED)} rules found" in proc.stdout


@pytest.mark.slow
def test_promtool_unit_tests_of_the_rules_pass_and_cover_every_alert() -> None:
    doc = yaml.safe_load(TESTS.read_text())
    fired = {
        case["alertname"]
        for test in doc["tests"]
        for case in test["alert_rule_test"]
        if case.get("exp_alerts")
    }
    assert fired == EXPECTED, "an alert without a test that makes it fire"
    proc = subprocess.run([promtool(), "test", "rules", TESTS.name], cwd=TESTS.parent,
                          capture_output=True, text=True, check=False)  # fmt: skip
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "SUCCESS" in proc.stdout + proc.stderr


def test_rules_use_only_metrics_the_daemon_exports() -> None:
    from gradientd.service.metrics import DaemonMetrics

    metrics = DaemonMetrics()
    exported = set()
    for family in metrics.registry.collect():
        exported.add(family.name)
        for sample in family.samples:
            exported.add(sample.name)
    used = set(re.findall(r"\bgradientd_[a-z_0-9]+\b", RULES.read_text()))
    assert used <= exported, sorted(used - exported)
