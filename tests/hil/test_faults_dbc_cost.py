"""A big DBC by SIGHUP on the real daemon (issue #28: a 31 MB DBC under the 32 MiB file
cap took 644 MB RSS where the unit allows 256 MB, stalled the output 4-7 s, and a SIGTERM
during that reload took 8.8 s).

- A DBC of 75 % of MAX_DBC_TOKENS (the bundled DBC and synthetic messages on extended
  IDs): the reload is applied, the daemon's peak RSS (VmHWM) stays within the parse's
  budget under the unit's MemoryMax, and the output goes on meanwhile.
- An 8 MiB DBC (1.6 M tokens; the 31 MiB case is tests/can/test_dbc_cost.py's: the
  UML guest has 256 MiB in all) and one with a 2 MiB comment: "reload refused" in under a
  second each, one line naming the bound, no RSS growth beyond reading a prefix of the
  file (gradientd.can.dbc_bounds.check_file_parse_cost: reading all 8 MiB into fresh
  memory took 0.4-0.5 s in user-mode-linux, and the refusal 0.9-1.6 s in all).
- SIGTERM a moment into the reload of the large DBC: the process ends within a second.

Every time bound is the daemon's own time: beyond what load took of it in the same run
(the car thread's stalls, the daemon loop's run-queue wait: tests/hil/faultkit.py).
"""

from __future__ import annotations

import importlib.util
import itertools
import signal
import subprocess
import sys
import time
from pathlib import Path

import faultkit
import hilkit
from faultkit import Car, OutputMonitor

from gradientd.can.dbc_bounds import MAX_DBC_TOKENS, count_tokens
from gradientd.samples import Status

MEMORY_MAX_MIB = 256  # systemd/gradientd.service


def _generator():
    path = hilkit.REPO / "scripts" / "dbc-cost.py"
    spec = importlib.util.spec_from_file_location("dbc_cost", path)
    assert spec and spec.loader
    module = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("dbc_cost", module)
    spec.loader.exec_module(module)
    return module


def big_dbc(path: Path, tokens: int) -> Path:
    """The bundled DBC and synthetic messages (extended IDs: none of the bundled ones) up
    to about `tokens` tokens."""
    dc = _generator()
    text = hilkit.DBC.read_text()
    blocks = []
    n = count_tokens(text.encode())
    for i in itertools.count(0x600):  # from 0x600 on, the generator's IDs are extended
        block = "".join(  # (no signal attributes: the bundled DBC defines none)
            line
            for line in dc.message_block(i, "signals").splitlines(keepends=True)
            if not line.startswith('BA_ "GenSigStartValue"')
        )
        n += count_tokens(block.encode())
        if n > tokens:
            break
        blocks.append(block)
    path.write_text(text + "\n" + "".join(blocks))
    return path


def _vm_hwm_mib(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


def _counts(d: hilkit.Daemon) -> tuple[float, float]:
    m = d.metrics()
    return (
        hilkit.metric_sum(m, "gradientd_config_reloads_total", result="applied"),
        hilkit.metric_sum(m, "gradientd_config_reloads_total", result="refused"),
    )


def test_a_big_dbc_by_sighup_is_bounded_and_refused_fast_past_the_bound(
    vcan, tmp_path, metrics_port, start_daemon
):
    # the large DBC's parse takes seconds of CPU, which a loaded host stretched past the
    # reload's 10 s (daemon.reload_timeout_s: abandoned, a test of its own in
    # test_faults_lifecycle); its memory and the output meanwhile are the point here
    daemon_config = hilkit.write_config(
        tmp_path / "gradientd.yaml", channel=vcan, metrics_port=metrics_port,
        overrides={"daemon": {"reload_timeout_s": 120.0}},
    )  # fmt: skip
    good = daemon_config.read_text()
    dbc_line = next(line for line in good.splitlines() if line.strip().startswith("dbc:"))
    large = big_dbc(tmp_path / "large.dbc", int(0.75 * MAX_DBC_TOKENS))
    huge = tmp_path / "huge.dbc"
    _generator().write_dbc(huge, 8 << 20, "signals")
    comment = tmp_path / "comment.dbc"
    comment.write_text(hilkit.DBC.read_text() + '\nCM_ BO_ 160 "' + "x" * (2 << 20) + '";\n')
    with OutputMonitor(vcan) as mon, Car(vcan) as car:
        d = start_daemon(daemon_config)
        d.wait_ready()
        assert d.proc is not None
        mon.pid = d.proc.pid
        mon.wait_status(Status.VALID, 0.0, 20.0, stable=5)
        rss0 = _vm_hwm_mib(d.proc.pid)
        # the large DBC: applied, within the budget, the output going on
        daemon_config.write_text(good.replace(dbc_line, f"  dbc: {large}"))
        applied0, _ = _counts(d)
        t0 = time.monotonic()
        d.signal(signal.SIGHUP)
        hilkit.wait_until(lambda: _counts(d)[0] > applied0, 120.0, 0.05, "large DBC applied")
        took_large = time.monotonic() - t0
        window = [o for o in mon.since(t0) if o.mono_s <= t0 + took_large]
        hwm_large = _vm_hwm_mib(d.proc.pid)
        # the 8 MiB DBC, the 2 MiB comment: refused at once
        took_refused = []
        for path in (huge, comment):
            daemon_config.write_text(good.replace(dbc_line, f"  dbc: {path}"))
            refused = _counts(d)[1]
            t1 = time.monotonic()
            waited0 = faultkit.runqueue_wait_s(d.proc.pid)
            d.signal(signal.SIGHUP)
            hilkit.wait_until(lambda r=refused: _counts(d)[1] > r, 10.0, 0.02, f"{path} refused")
            took = time.monotonic() - t1
            took -= faultkit.load_taken_s(  # the daemon's own time
                car, t1, t1 + took, waited0, faultkit.runqueue_wait_s(d.proc.pid)
            )
            took_refused.append(took)
        hwm_huge = _vm_hwm_mib(d.proc.pid)
        d.check_alive()
        # the output's largest gap while the large DBC loaded, beyond what load took of it
        own, gap, stall = (
            faultkit.own_gap(faultkit.output_gaps(window, car))
            if len(window) >= 2
            else (took_large, took_large, 0.0)
        )
    print(
        f"large DBC ({count_tokens(large.read_bytes()):,} tokens, "
        f"{large.stat().st_size / 2**20:.1f} MiB): applied in {took_large:.2f} s, peak RSS "
        f"{rss0:.0f} -> {hwm_large:.0f} MiB, {len(window)} output frames meanwhile, largest "
        f"own gap {own * 1e3:.0f} ms (a gap of {gap * 1e3:.0f} ms, load took "
        f"{stall * 1e3:.0f} ms of it); the 8 MiB DBC and the 2 MiB comment refused in "
        f"{took_refused[0] * 1e3:.0f} and {took_refused[1] * 1e3:.0f} ms beyond what load "
        f"took, peak RSS then {hwm_huge:.0f} MiB"
    )
    log = d.log_text()
    assert "DBC too large to parse within the memory budget" in log
    assert "a quoted string of more than 16,384 bytes" in log
    assert log.count("reload refused, keeping the running config") == 2
    assert hwm_large < MEMORY_MAX_MIB * 0.75  # the unit's MemoryMax, with a margin
    assert hwm_huge - hwm_large < 8  # a prefix of the file read (~1.3 MiB), nothing parsed
    assert max(took_refused) < 1.0
    assert own < 1.0  # the output never stalled for long (beyond what load took)
    assert faultkit.daemon_log_problems(log) == []


def test_sigterm_mid_reload_of_a_big_dbc_ends_it_within_a_second(
    vcan, tmp_path, daemon_config, start_daemon
):
    good = daemon_config.read_text()
    dbc_line = next(line for line in good.splitlines() if line.strip().startswith("dbc:"))
    large = big_dbc(tmp_path / "large.dbc", int(0.6 * MAX_DBC_TOKENS))
    with OutputMonitor(vcan), Car(vcan) as car:
        d = start_daemon(daemon_config)
        d.wait_ready()
        assert d.proc is not None
        daemon_config.write_text(good.replace(dbc_line, f"  dbc: {large}"))
        d.signal(signal.SIGHUP)
        time.sleep(0.3)  # into the parse (seconds long)
        d.signal(signal.SIGTERM)
        try:
            rc, took, stalled = faultkit.wait_exit(d.proc, car, 10.0)
        except subprocess.TimeoutExpired:
            rc, took, stalled = None, 10.0, 0.0
    log = d.log_text()
    print(
        f"SIGTERM 0.3 s into the reload: exit {rc} after {took * 1e3:.0f} ms (load took "
        f"{stalled * 1e3:.0f} ms of it)"
    )
    assert rc == 0 and took - stalled < 1.0, log[-2000:]
    assert "exiting while a reload was still loading" in log
