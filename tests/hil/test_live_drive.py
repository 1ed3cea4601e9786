"""A simulated drive played onto vcan0 at real speed, through the daemon as users run it.

canplayer plays a `gradientd simulate` log; `python -m gradientd run` estimates live;
candump captures the bus (inputs and the daemon's output frames, in bus order); the
output frames are decoded with cantools through dbc/gradientd.dbc and compared with

- the simulator's truth (accuracy of the live path),
- `gradientd replay` of the captured inputs: the same frames with the same kernel
  timestamps the daemon saw, so the live estimate must equal the replay's to one LSB of
  RoadGradient (0.01 deg), status for status,
- the daemon's /metrics, scraped over HTTP: frames received per message = frames played,
  frames sent = output frames captured, no kernel drops.
"""

from __future__ import annotations

import bisect
import itertools
import math
from pathlib import Path

import hilkit
import numpy as np
import pytest

from gradientd.config import load_config
from gradientd.samples import Status

pytestmark = pytest.mark.usefixtures("can_utils")

# The paper's kind of drive (#3: motorway, A-road, dual carriageway on ACC): a standing
# start, shifts up to 5th, then ACC cruise; 60 s keeps the test near a minute.
SCENARIO = "dual_carriageway_acc"
DURATION_S = 60.0
# The live path must give what the offline path gives (asserted to 1 LSB, and within
# 0.05 deg of MAE), and the paper method's accuracy on this drive must meet #3's bound.
MAE_BOUND_DEG = 0.45
LSB_DEG = 0.01  # RoadGradient resolution in the DBC
LAG_WINDOW_S = 0.25  # a cycle-timer frame may carry the estimate of a speed frame this old
STALE_WINDOW_S = 0.5  # an INPUT_STALE frame must follow a real input gap within this
BURST_S = 0.01  # a speed frame closer than this to the one before: the sender catching up

SPEED_ID = 0x0B0  # WHEEL_SPEEDS: one estimate per frame
OUTPUT_ID = 0x3A0  # GRADIENTD_OUTPUT
MAPPED = {0x0A0: "ENGINE_DATA", 0x0B0: "WHEEL_SPEEDS", 0x0C0: "TRANSMISSION_DATA",
          0x0D0: "BRAKE_DATA", 0x0E0: "INCLINOMETER"}  # fmt: skip


# Issue #12: the simulator's 8-speed automatic, dual-clutch and CVT cars on the same drive,
# each through the config `gradientd calibrate` wrote from its calibration logs
# (scripts/sim-calibrate.sh CAR; the robust method with the fitted driveline); 30 s each
# to keep the suite short. car: (config, seconds, MAE bound deg).
CARS = {
    "xkr": (hilkit.CONFIG, DURATION_S, MAE_BOUND_DEG),  # the bundled example, the paper's car
    "bmw_330i": (hilkit.REPO / "configs" / "sim-bmw330i.yaml", 30.0, MAE_BOUND_DEG),
    "golf_dsg": (hilkit.REPO / "configs" / "sim-golf-dsg.yaml", 30.0, MAE_BOUND_DEG),
    "civic_cvt": (hilkit.REPO / "configs" / "sim-civic-cvt.yaml", 30.0, MAE_BOUND_DEG),
}


@pytest.fixture(scope="session")
def drive(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    return hilkit.simulate(tmp_path_factory.mktemp("drive"), SCENARIO, DURATION_S)


def _mapped(config: Path) -> dict[int, str]:
    """The config's mapped messages: frame id -> name."""
    return {m.frame_id: name for name, m in load_config(config).signals.messages.items()}


@pytest.fixture(scope="session")
def short_drive(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    return hilkit.simulate(tmp_path_factory.mktemp("short"), SCENARIO, 30.0, seed=1)


def _staleness_by_id(config: Path) -> dict[int, float]:
    """Staleness timeout of each mapped message (the shortest of its inputs')."""
    smap = load_config(config).signals
    return {
        m.frame_id: min(smap.staleness_s[src.signal] for src in m.sources)
        for m in smap.messages.values()
    }


def _hold_s(config: Path) -> float:
    """How long the decoder holds frames (gradientd.can.codec: HOLD_CYCLES of the slowest
    protected message's DBC cycle) before their samples are used."""
    from gradientd.can.codec import HOLD_CYCLES, MAX_HOLD_S

    cfg = load_config(config)
    cycles = [
        cfg.signals.messages[name].cycle_time_s or 0.0
        for name, spec in cfg.can.protections.items()
        if spec.counter and name in cfg.signals.messages
    ]
    return min(MAX_HOLD_S, HOLD_CYCLES * max(cycles, default=0.0))


def _compare_with_replay(
    run: hilkit.LiveRun, rows: list[hilkit.ReplayRow], config: Path
) -> tuple[list[tuple[int, float, int]], dict[str, float]]:
    """Pair each live output frame with the replay's estimate it carries.

    Replay gives one estimate per WHEEL_SPEEDS frame (row k for the k-th in the capture)
    once its hold ended (`_hold_s` after it: the decoder uses a frame when a frame that
    much later has come; the last ones of the capture stay held). Speed frame k is the
    newest one whose hold had ended by the mapped input frame before the output frame.
    A live frame that follows speed frame k carries row k (the estimate it triggered), or
    an earlier row (speed frame at most LAG_WINDOW_S old) when the cycle timer fired
    before the daemon had read the newest frames: inside UML the guest is sometimes
    descheduled for ~100 ms, then canplayer catches up with a burst. A frame saying
    INPUT_STALE is right only if the bus really was silent for longer than a mapped
    message's staleness timeout shortly before it; that is checked too. Every other live
    frame must equal its row to one LSB of RoadGradient and in status; at most 0.1 % (or
    2) may not, and those are printed.

    Returns (row, grade, status) of every paired frame between the first and the last
    speed frame, and summary numbers.
    """
    outputs = hilkit.decode_outputs(run.capture, OUTPUT_ID)
    speed_idx = [i for i, f in enumerate(run.capture) if f.can_id == SPEED_ID]
    hold = _hold_s(config)
    stale_after = _staleness_by_id(config)
    t_last = max(f.t_s for f in run.capture if f.can_id in stale_after)
    held = sum(1 for i in speed_idx if run.capture[i].t_s > t_last - hold)
    assert len(rows) == len(speed_idx) - held, "one estimate per WHEEL_SPEEDS frame used"
    speed_t = [run.capture[i].t_s for i in speed_idx]
    last_seen: dict[int, float] = {}
    gap_ends: list[float] = []  # times at which a message came back after a stale gap
    paired = []
    lags: dict[int, int] = {}
    unmatched: list[str] = []
    stale_stall = 0
    prev_out = -math.inf
    # each mapped message's newest frame the daemon had surely read at its last estimate
    seen_prev: dict[int, float] = {}
    times_by_id: dict[int, list[float]] = {c: [] for c in stale_after}
    for f in run.capture:
        if f.can_id in times_by_id:
            times_by_id[f.can_id].append(f.t_s)
    for ts in times_by_id.values():
        ts.sort()
    stale_frames = 0
    max_diff = 0.0
    k = -1
    pos = 0
    t_now = -math.inf  # the newest mapped input frame so far
    for i, grade, status in outputs:
        while pos < i:  # inputs up to this output frame, in bus order
            f = run.capture[pos]
            if f.can_id in stale_after:
                if f.t_s - last_seen.get(f.can_id, f.t_s) > stale_after[f.can_id]:
                    gap_ends.append(f.t_s)
                last_seen[f.can_id] = f.t_s
                t_now = max(t_now, f.t_s)
            pos += 1
        while k + 1 < len(speed_t) and speed_t[k + 1] <= t_now - hold:
            k += 1  # the newest speed frame whose hold has ended
        if k < 0 or k >= len(rows) - 1:
            continue  # before the drive's first speed frame or after its last one
        t_out = run.capture[i].t_s
        if prev_out == -math.inf:
            prev_out = t_out
        if status == Status.INPUT_STALE:
            # a message silent for longer than its timeout, now or within the last
            # STALE_WINDOW_S (frames the daemon had not read yet when it said so)
            silent_now = any(t_out - last_seen[c] > stale_after[c] for c in last_seen)
            recent_gap = bool(gap_ends) and t_out - gap_ends[-1] <= STALE_WINDOW_S
            # or the daemon itself was held up: no output frame for longer than a timeout,
            # or long enough that, had it read nothing beyond what its previous estimate
            # proves it had read (its speed frame's hold), an input would be stale where
            # it judges (a hold behind). On waking, its cycle timer judged what it had
            # read so far; inside UML a flood starves the daemon, or leaves the kernel's
            # backlog holding frames not yet in its socket (their time stamps are taken
            # on enqueue, so the capture shows them in time).
            daemon_stall = t_out - prev_out > min(stale_after.values()) or any(
                t_out - hold - seen_prev[c] > stale_after[c] for c in seen_prev
            )
            assert silent_now or recent_gap or daemon_stall, (
                f"live frame #{i} says INPUT_STALE but no input was silent for its timeout "
                f"in the {STALE_WINDOW_S} s before it, nor was the daemon held up: "
                + _stale_context(run.capture, i, last_seen, stale_after)
            )
            if silent_now or recent_gap:
                stale_frames += 1
            else:
                stale_stall += 1
            prev_out = t_out
            continue
        matched = None
        lag = 0
        while k - lag >= 0 and t_out - run.capture[speed_idx[k - lag]].t_s <= LAG_WINDOW_S:
            row = rows[k - lag]
            diff = abs(grade - row.grade_deg)
            if Status[row.status] == status and diff <= LSB_DEG + 1e-9:
                matched = lag
                max_diff = max(max_diff, diff)
                break
            lag += 1
        if matched is None:
            unmatched.append(
                f"#{i} at {t_out:.6f}: {grade:.2f} deg {Status(status).name}, replay rows "
                f"{k - 3}..{k}: {[(r.grade_deg, r.status) for r in rows[max(0, k - 3) : k + 1]]}"
            )
            continue
        lags[matched] = lags.get(matched, 0) + 1
        paired.append((k - matched, grade, status))
        prev_out = t_out
        # read by then: the frames up to the one that ended its speed frame's hold
        known = speed_t[k - matched] + hold
        for c, ts in times_by_id.items():
            j = bisect.bisect_right(ts, known)
            if j:
                seen_prev[c] = ts[j - 1]
    stats = {
        "frames": len(paired) + stale_frames + stale_stall + len(unmatched),
        "exact": lags.get(0, 0),
        "lagged": sum(n for lag, n in lags.items() if lag),
        "max_lag": max(lags, default=0),
        "stale_after_bus_gap": stale_frames,
        "stale_after_daemon_stall": stale_stall,
        "unmatched": len(unmatched),
        "max_abs_diff_deg": round(max_diff, 4),
    }
    if unmatched:
        print("live frames the replay never produced:\n  " + "\n  ".join(unmatched))
    assert len(unmatched) <= max(2, stats["frames"] // 1000), unmatched
    return paired, stats


def _stale_context(
    capture: list[hilkit.LoggedFrame],
    i: int,
    last_seen: dict[int, float],
    stale_after: dict[int, float],
) -> str:
    """What the bus carried before output frame i: each mapped message's age against its
    timeout, its longest gap in the STALE_WINDOW_S before, and the output frames' spacing."""
    t_out = capture[i].t_s
    parts = []
    for c, timeout in sorted(stale_after.items()):
        ts = [f.t_s for f in capture[:i] if f.can_id == c and f.t_s >= t_out - 2 * STALE_WINDOW_S]
        gap = max((b - a for a, b in itertools.pairwise(ts)), default=math.nan)
        parts.append(
            f"0x{c:03X} age {t_out - last_seen.get(c, math.nan):.3f} s, "
            f"longest gap {gap:.3f} s (timeout {timeout:.3f})"
        )
    outs = [f.t_s for f in capture[max(0, i - 400) : i + 1] if f.can_id == OUTPUT_ID][-6:]
    spacing = ", ".join(f"{b - a:.3f}" for a, b in itertools.pairwise(outs))
    recent = " ".join(
        f"{f.can_id:03X}@{f.t_s - t_out:+.3f}"
        for f in capture[max(0, i - 400) : i + 1]
        if f.t_s >= t_out - 0.3
    )
    return (
        "; ".join(parts)
        + f"; last output frames' spacing (s): {spacing}; the bus before it (id@s): {recent}"
    )


def _truth_error(
    paired: list[tuple[int, float, int]], log: Path, truth_csv: Path
) -> tuple[float, int]:
    """MAE of valid live frames vs the true gradient at their speed frame's log time."""
    log_frames, _ = hilkit.read_candump(log)
    t_speed = np.array([f.t_s for f in log_frames if f.can_id == SPEED_ID])
    truth = hilkit.read_truth(truth_csv)
    ks = np.array([k for k, _, s in paired if s == Status.VALID], dtype=int)
    grades = np.array([g for _, g, s in paired if s == Status.VALID])
    true = np.interp(t_speed[ks], truth["t_s"], truth["grade_deg"])
    return float(np.mean(np.abs(grades - true))), int(ks.size)


def _check_counts(
    run: hilkit.LiveRun, log: Path, mapped: dict[int, str] = MAPPED
) -> dict[str, float]:
    """Metrics vs frames: received per message = played = captured; sent = captured."""
    played = hilkit.count_ids(hilkit.read_candump(log)[0])
    captured = hilkit.count_ids(run.capture)
    m = run.metrics_before
    for can_id, name in mapped.items():
        n_played = played.get(can_id, 0)
        assert captured.get(can_id, 0) == n_played, f"{name}: bus carried a different count"
        received = hilkit.metric_sum(m, "gradientd_frames_received_total", message=name)
        assert received == n_played, f"{name}: daemon received {received}, played {n_played}"
    # Output frames sent before the scrape: those captured before it, give or take the
    # one being sent while the scrape ran (sent is counted after the kernel stamped it).
    sent = hilkit.metric_sum(m, "gradientd_frames_sent_total")
    out_t = [f.t_s for f in run.capture if f.can_id == OUTPUT_ID]
    before_a = sum(t < run.t_scrape_a for t in out_t)
    before_b = sum(t < run.t_scrape_b for t in out_t)
    assert before_a - 1 <= sent <= before_b, (sent, before_a, before_b)
    assert hilkit.metric_sum(m, "gradientd_send_errors_total") == 0
    assert hilkit.metric_sum(m, "gradientd_kernel_dropped_frames_total") == 0
    assert hilkit.metric_sum(m, "gradientd_queue_dropped_frames_total") == 0
    assert hilkit.metric_sum(m, "gradientd_pipeline_errors_total") == 0
    estimates = hilkit.metric_sum(m, "gradientd_estimates_total")
    assert estimates == played[SPEED_ID], "one estimate per speed frame"
    return {"played": sum(played.values()), "sent": sent, "estimates": estimates}


def _bus_stalls(
    run: hilkit.LiveRun, rows: list[hilkit.ReplayRow], config: Path
) -> tuple[int, np.ndarray]:
    """What the guest's stalls did to the bus, measured on the capture (the same-run
    baseline of the checks that a stalled guest breaks).

    canplayer plays at real time by the log's time stamps: when the guest is descheduled
    the bus falls silent, then the sender catches up with a burst, which the daemon
    answers with one frame for the newest (by design: latency over completeness). A bus
    silent for longer than a staleness timeout makes the estimator say INPUT_STALE and
    warm up again, live and in the replay of the capture alike.

    Returns (paced, affected): how many speed frames came at least BURST_S after the one
    before (each of them is one the daemon can answer on its own), and a mask over `rows`
    (the capture's speed frames) of those a stall affected: from a mapped message's gap
    longer than its timeout until the replay of the capture is VALID again."""
    gaps = []
    for can_id, timeout in _staleness_by_id(config).items():
        ts = [f.t_s for f in run.capture if f.can_id == can_id]
        gaps += [(a, b) for a, b in itertools.pairwise(ts) if b - a > timeout]
    speed_t = np.array([f.t_s for f in run.capture if f.can_id == SPEED_ID])
    paced = int(np.sum(np.diff(speed_t) >= BURST_S))
    affected = np.zeros(len(rows), dtype=bool)
    t_rows = speed_t[: len(rows)]
    for start, end in gaps:
        k = int(np.searchsorted(t_rows, start, side="right"))
        while k < len(rows) and (t_rows[k] <= end or not rows[k].valid):
            affected[k] = True
            k += 1
    return paced, affected


def _rows_agreement(
    a: list[hilkit.ReplayRow], b: list[hilkit.ReplayRow], skip: np.ndarray
) -> dict[str, float]:
    """Row-by-row (same speed frame) agreement of two replays of the same drive (the last
    speed frames of a log stay held: up to 3 more in one of them, 2.5 cycles of 20 ms),
    without the rows of a that `skip` marks (`_bus_stalls`)."""
    assert abs(len(a) - len(b)) <= 3, "both logs carry the same speed frames"
    n = min(len(a), len(b))
    keep = ~skip[:n]
    a = [r for r, k in zip(a[:n], keep, strict=True) if k]
    b = [r for r, k in zip(b[:n], keep, strict=True) if k]
    va = np.array([r.valid for r in a])
    vb = np.array([r.valid for r in b])
    both = va & vb
    diff = np.abs(np.array([r.grade_deg for r in a]) - np.array([r.grade_deg for r in b]))[both]
    return {
        "median_abs_diff_deg": float(np.median(diff)),
        "mean_abs_diff_deg": float(np.mean(diff)),
        "validity_differs_pct": 100.0 * float(np.mean(va != vb)),
    }


def _replay_mae(rows: list[hilkit.ReplayRow], truth_csv: Path) -> float:
    tr = hilkit.read_truth(truth_csv)
    t = np.array([r.t_s for r in rows if r.valid])
    g = np.array([r.grade_deg for r in rows if r.valid])
    return float(np.mean(np.abs(g - np.interp(t, tr["t_s"], tr["grade_deg"]))))


@pytest.mark.parametrize("car", list(CARS))
def test_drive_on_vcan_matches_truth_replay_and_metrics(
    request: pytest.FixtureRequest,
    tmp_path: Path,
    car: str,
    vcan: str,
    metrics_port: int,
    start_daemon,
) -> None:
    base, duration_s, mae_bound = CARS[car]
    if car == "xkr":
        log, truth = request.getfixturevalue("drive")
    else:
        log, truth = hilkit.simulate(tmp_path / "drive", SCENARIO, duration_s, car=car)
    daemon_config = hilkit.write_config(
        tmp_path / "gradientd.yaml", channel=vcan, metrics_port=metrics_port, base=base
    )
    mapped = _mapped(daemon_config)
    daemon = start_daemon(daemon_config, start=False)
    run = hilkit.play_drive(daemon, log, tmp_path / "capture.log", [*mapped, OUTPUT_ID])
    assert daemon.notify is not None
    assert daemon.notify.values("READY") == ["1"], "READY=1 once the first frame decoded"
    assert run.exit_status == 0, "SIGTERM ends the daemon cleanly"
    assert "Traceback" not in daemon.log_text()

    counts = _check_counts(run, log, mapped)
    # 1. live == replay of the captured inputs (the very frames and kernel timestamps the
    #    daemon saw), frame by frame
    rows = hilkit.replay(tmp_path / "capture.log", daemon_config, tmp_path / "replay.csv")
    paired, stats = _compare_with_replay(run, rows, daemon_config)
    # 2. accuracy of the live output against the simulator's truth
    mae, n_valid = _truth_error(paired, log, truth)
    # 3. replay of the simulator's own log: the same drive, but with the log's timestamps
    #    instead of canplayer's real-time ones (jitter ~0.03 ms median, and stalls of tens
    #    of ms when UML is descheduled), which the differentiator sees: close, not equal.
    ref_rows = hilkit.replay(log, daemon_config, tmp_path / "replay-ref.csv")
    ref_mae = _replay_mae(ref_rows, truth)
    paced, affected = _bus_stalls(run, rows, daemon_config)
    agree = _rows_agreement(rows, ref_rows, affected)
    live_kept = [s for k, _, s in paired if not affected[k]]
    print(
        f"\nlive drive {SCENARIO} {duration_s:.0f} s with the {car} on {base.name} "
        f"({load_config(daemon_config).estimator.method}): played {counts['played']} frames in "
        f"{run.play_s:.1f} s, {counts['sent']:.0f} output frames; live vs replay of the "
        f"capture: {stats}; live MAE vs truth {mae:.3f} deg over {n_valid} valid frames "
        f"(bound {mae_bound}); replay of the original log: MAE {ref_mae:.3f}, "
        f"row agreement {agree} (without the {int(affected.sum())} rows bus stalls "
        f"affected); {paced} paced speed frames; SIGTERM -> exit in {run.stop_s:.2f} s"
    )
    # The daemon keeps up: one output frame per speed frame that came on its own (20 ms
    # after the one before); a catch-up burst after a guest stall gets one frame.
    assert stats["frames"] >= 0.85 * paced, "an output frame for each paced speed frame"
    assert stats["frames"] >= 0.5 * duration_s / 0.02, "the drive was not mostly stalls"
    assert stats["exact"] >= 0.90 * stats["frames"]
    assert live_kept and sum(s == Status.VALID for s in live_kept) > 0.5 * len(live_kept)
    assert agree["median_abs_diff_deg"] <= 0.02
    assert agree["mean_abs_diff_deg"] <= 0.05
    # where no bus stall (UML descheduled) made the live run re-warm, the bus's own
    # timing (canplayer's jitter) changes little
    assert agree["validity_differs_pct"] <= 10.0
    assert abs(mae - ref_mae) <= 0.05, "live accuracy = offline accuracy"
    assert mae <= mae_bound


def test_no_mapped_frame_lost_under_4000_fps_unrelated_traffic(
    tmp_path: Path, short_drive: tuple[Path, Path], daemon_config: Path, start_daemon, premise
) -> None:
    """cangen fills the bus (>= 4,000 frames/s on 0x555 and 0x7A5); kernel filters keep it
    out of the daemon's socket, and not one frame of the mapped messages is lost."""
    log, _ = short_drive
    daemon = start_daemon(daemon_config, start=False)
    # cangen sleeps -g after each burst of -c frames; in UML a sleep overshoots by 0.5-5 ms
    # with host load, so two cangens of 40 frames per 10 ms (nominally 8,000/s together)
    # give 4,000-7,000/s depending on how busy the host is; the rate is measured.
    run = hilkit.play_drive(
        daemon,
        log,
        tmp_path / "capture.log",
        [*MAPPED, OUTPUT_ID],
        background=[
            {"can_id": "555", "gap_ms": 10.0, "burst": 40},
            {"can_id": "7A5", "gap_ms": 10.0, "burst": 40},
        ],
    )
    assert run.exit_status == 0
    bg_fps = run.background_frames / run.play_s
    counts = _check_counts(run, log)  # received == played for every mapped message
    rows = hilkit.replay(tmp_path / "capture.log", daemon_config, tmp_path / "replay.csv")
    _, stats = _compare_with_replay(run, rows, daemon_config)
    print(
        f"\nunder load: {run.background_frames} unrelated frames in {run.play_s:.1f} s "
        f"= {bg_fps:.0f} frames/s; mapped frames played {counts['played']}, all received; "
        f"kernel drops on the daemon's socket 0, on candump's {run.capture_dropped}; "
        f"live vs replay: {stats}"
    )
    # the test's premise, not the daemon's promise: without the traffic it proves nothing
    # (skipped outside CI, failed in CI)
    premise(bg_fps >= 4000, f"background traffic only {bg_fps:.0f} frames/s, 4,000 needed")
    assert run.capture_dropped == 0


def test_prometheus_scrapes_the_daemon_and_serves_the_gradient(
    tmp_path: Path, short_drive: tuple[Path, Path], daemon_config: Path, start_daemon
) -> None:
    """A real Prometheus (1 s scrape interval) reads /metrics; the gradient comes back
    through its HTTP query API and equals what the daemon put in its last output frame."""
    log, _ = short_drive
    daemon = start_daemon(daemon_config)
    daemon.wait_metrics(timeout_s=60)
    prom = hilkit.PrometheusServer(tmp_path / "prom", [f"127.0.0.1:{daemon.metrics_port}"])
    try:
        prom.start()
        prom.wait_for_series("up == 1", timeout_s=60)
        run = hilkit.play_drive(daemon, log, tmp_path / "capture.log", [*MAPPED, OUTPUT_ID])
        # While the drive played, Prometheus stored the gradient every second.
        series = prom.query("max_over_time(gradientd_gradient_valid[5m])")
        assert series and float(series[0]["value"][1]) == 1.0, series
        frames = prom.query("max_over_time(gradientd_frames_received_total[5m])")
        got = {s["metric"]["message"]: float(s["value"][1]) for s in frames}
        played = hilkit.count_ids(hilkit.read_candump(log)[0])
        assert got["WHEEL_SPEEDS"] <= played[SPEED_ID]
        assert got["WHEEL_SPEEDS"] >= 0.8 * played[SPEED_ID]  # scraped within the last second
        history = prom.query("gradientd_gradient_degrees[5m]")
        assert history, "gradient series stored"
        values = [float(v) for _, v in history[0]["values"]]
        print(f"\nprometheus: {len(values)} gradient samples, last {values[-1]:.2f} deg")
        assert len(values) >= 10
        outputs = hilkit.decode_outputs(run.capture, OUTPUT_ID)
        live_values = {round(g, 2) for _, g, _ in outputs}
        assert all(round(v, 2) in live_values for v in values), "every stored value was sent"
    finally:
        prom.stop()
