"""Replay recorded CAN logs through the exact streaming estimator the daemon runs.

log -> read_frames (prefiltered to the mapped IDs) -> FrameDecoder -> the streaming estimator
-> one row per estimate, and optionally the output frame on the output-period grid in log
time (`current(t)` at each tick, as the daemon sends it). Streams: memory stays flat on
logs of any length unless the caller keeps the rows (plots do).

Bounded in time too: a jump of the log's time by more than `RESTART_GAP_S` forward (or
1 s back) starts a new recording (the estimator afresh), and over a gap the output grid
gives at most `MAX_OUTPUT_GAP_S` of frames, so no time stamp, and no pair of logs with
different time bases (one relative, one epoch), can make `--frames-out` run for ever.
"""

from __future__ import annotations

import math
import time
from collections import Counter
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from gradientd.can.codec import FrameDecoder, OutputEncoder, id_label
from gradientd.can.logs import LogStats, read_frames, time_ordered
from gradientd.samples import POSITION_SIGNALS, SOURCE_NAMES, Estimate, Sample, Signal, Status

# the GNSS inputs the estimator holds (the daemon pushes every sample; replay the same)
_ESTIMATOR_GNSS = frozenset({Signal.ALTITUDE, Signal.GNSS_FIX})

RESTART_GAP_S = 60.0  # log time jumping forward by more: a new recording
MAX_OUTPUT_GAP_S = 1.0  # output frames over a gap in the log: at most this much of them
RELATIVE_BELOW_S = 1e8  # first time stamp below this (3 years): relative time, not epoch

ROW_FIELDS = (
    "t_s",
    "grade_deg",
    "valid",
    "status",
    "speed_mps",
    "accel_measured_mps2",
    "accel_flat_mps2",
    "inclinometer_deg",
)


@dataclass
class ReplaySummary:
    """What a replay read, used, skipped and produced."""

    logs: list[str] = field(default_factory=list)
    log_stats: LogStats = field(default_factory=LogStats)
    frames_used: int = 0
    rejects: Counter[tuple[str, str]] = field(default_factory=Counter)
    unprotected: set[str] = field(default_factory=set)
    integrity: str = "strict"
    protection: dict[str, str] = field(default_factory=dict)
    lenient_failures: Counter[tuple[str, str]] = field(default_factory=Counter)
    samples: int = 0
    samples_ignored: dict[str, int] = field(default_factory=dict)
    estimates: int = 0
    valid_estimates: int = 0
    status_counts: Counter[str] = field(default_factory=Counter)
    # why not VALID (IMPLAUSIBLE_INPUT's check, Estimate.reason) and where the VALID ones
    # came from (Estimate.source by name)
    reason_counts: Counter[str] = field(default_factory=Counter)
    source_counts: Counter[str] = field(default_factory=Counter)
    output_frames: int = 0
    output_frames_skipped: int = 0  # output-grid ticks not written over gaps in the log
    estimator_resets: int = 0
    reset_reasons: Counter[str] = field(default_factory=Counter)
    time_bases: dict[str, str] = field(default_factory=dict)  # log -> relative / epoch
    has_inclinometer: bool = False
    reference_n: int = 0  # valid estimates with a benchmark reference
    reference_mae_deg: float = math.nan  # their mean |estimate - benchmark|
    elapsed_s: float = 0.0
    log_span_s: float = 0.0

    @property
    def frames_rejected(self) -> int:
        return sum(n for (_, reason), n in self.rejects.items() if reason != "unknown_id")

    def format(self) -> str:
        st = self.log_stats
        lines = [
            f"logs: {len(self.logs)} ({', '.join(self.logs)})",
            f"lines read: {st.lines}",
            f"frames read: {st.frames} (on mapped IDs: {st.passed}, "
            f"on other IDs: {st.frames - st.passed})",
            f"frames used: {self.frames_used}",
            f"frames rejected: {self.frames_rejected}",
        ]
        for (message, reason), n in sorted(self.rejects.items()):
            if reason != "unknown_id":
                lines.append(f"  {message} {reason}: {n}")
        skipped = sum(st.skipped.values())
        lines.append(f"lines skipped: {skipped}")
        for reason, n in sorted(st.skipped.items()):
            lines.append(f"  {reason}: {n}")
        if self.integrity == "lenient":
            failed = sum(self.lenient_failures.values())
            lines.append(
                "integrity: LENIENT (--integrity lenient): counters and checksums were not "
                f"enforced; {failed} frames failed them and were used anyway"
            )
            for (message, reason), n in sorted(self.lenient_failures.items()):
                lines.append(f"  {message} {reason}: {n}")
        else:
            lines.append("integrity: strict")
        for message, label in sorted(self.protection.items()):
            lines.append(f"  {message}: {label}")
        ignored = sum(self.samples_ignored.values())
        lines.append(f"samples: {self.samples} (ignored by the estimator: {ignored})")
        share = 100.0 * self.valid_estimates / self.estimates if self.estimates else 0.0
        lines.append(f"estimates: {self.estimates} (valid: {self.valid_estimates}, {share:.1f} %)")
        for status, n in self.status_counts.most_common():
            lines.append(f"  {status}: {n}")
            if status == "IMPLAUSIBLE_INPUT":
                for reason, k in self.reason_counts.most_common():
                    lines.append(f"    {reason or 'unnamed'}: {k}")
        if self.source_counts:
            lines.append("valid estimates by source:")
            for source, n in self.source_counts.most_common():
                lines.append(f"  {source}: {n}")
        if self.reference_n:
            lines.append(
                f"valid estimates vs the inclinometer benchmark: mean |error| "
                f"{self.reference_mae_deg:.3f} deg over {self.reference_n} (benchmark with "
                "default gain/zero, not calibrated)"
            )
        if self.output_frames:
            lines.append(f"output frames: {self.output_frames}")
        if self.output_frames_skipped:
            lines.append(
                f"output frames not written over gaps in the log (> {MAX_OUTPUT_GAP_S:g} s): "
                f"{self.output_frames_skipped}"
            )
        if st.reordered:
            lines.append(f"frames put back in time order: {st.reordered}")
        if st.damaged_bytes:
            lines.append(f"damaged bytes skipped to find the next record: {st.damaged_bytes}")
        if self.estimator_resets:
            why = ", ".join(f"{r}: {n}" for r, n in sorted(self.reset_reasons.items()))
            lines.append(f"estimator restarts (a new recording): {self.estimator_resets} ({why})")
        if len(set(self.time_bases.values())) > 1:
            lines.append(
                "time bases differ ("
                + ", ".join(f"{Path(p).name}: {b}" for p, b in self.time_bases.items())
                + "): each replayed as a recording of its own"
            )
        rate = st.lines / self.elapsed_s if self.elapsed_s > 0 else 0.0
        lines.append(
            f"log time: {self.log_span_s:.1f} s, replayed in {self.elapsed_s:.2f} s "
            f"({rate:,.0f} lines/s)"
        )
        return "\n".join(lines)


class Progress:
    """A one-line progress report on a stream, at most every `interval_s` of wall time."""

    def __init__(self, stream: IO[str], interval_s: float = 1.0) -> None:
        self.stream = stream
        self.interval_s = interval_s
        self._next = time.monotonic() + interval_s
        self._start = time.monotonic()
        isatty = getattr(stream, "isatty", None)
        self._end = "\r" if isatty is not None and isatty() else "\n"  # no \r in log files

    def update(self, path: str, log_t_s: float, lines: int, force: bool = False) -> None:
        now = time.monotonic()
        if not force and now < self._next:
            return
        self._next = now + self.interval_s
        rate = lines / max(now - self._start, 1e-9)
        self.stream.write(
            f"replay: {Path(path).name} t={log_t_s:.1f} s, {lines:,} lines ({rate:,.0f}/s)"
            + self._end
        )
        self.stream.flush()

    def done(self) -> None:
        if self._end == "\r":
            self.stream.write("\n")
        self.stream.flush()


def _make_estimator(config: Any) -> Any:
    from gradientd.estimation import make_estimator

    return make_estimator(config.vehicle, config.estimator)


def _make_benchmark() -> Any:
    try:
        from gradientd.estimation.benchmark import GradientBenchmark
    except ImportError:  # pragma: no cover - the module is part of the package
        return None
    return GradientBenchmark()


def replay(
    paths: Sequence[str | Path],
    config: Any,
    *,
    on_estimate: Callable[[Estimate, float, float, float], None] | None = None,
    on_output_frame: Callable[[float, bytes], None] | None = None,
    on_position: Callable[[Sample], None] | None = None,
    progress: Progress | None = None,
    reorder_s: float = 0.25,
    integrity: str = "strict",
) -> ReplaySummary:
    """Run the streaming estimator over the logs, in order, as one recording.

    `on_estimate(estimate, inclinometer_deg, gear, reference_deg)` gets each estimate with
    the latest inclinometer reading, the gear code and the paper's benchmark gradient
    (gradientd.estimation.benchmark: inclinometer with acceleration correction) at that speed sample
    (each NaN while there is none); `on_output_frame(t_s,
    payload)` each output frame on the output-period grid; `on_position(sample)` each
    decoded sample of POSITION_SIGNALS (GNSS, issue #16; the estimator takes altitude
    and fix as the daemon gives them, the fusion method's absolute reference, issue #27).
    Frames out of time order by up to `reorder_s` are put back in order
    (`time_ordered`); if time goes back by more than a second (e.g. between logs) the
    estimator starts afresh. `integrity="lenient"` uses frames that fail their
    counter/checksum (hand-encoded logs) and counts them.
    """
    summary = ReplaySummary(logs=[str(p) for p in paths], integrity=integrity)
    decoder = FrameDecoder(
        config.can.db, config.signals, can_settings=config.can, integrity=integrity
    )
    estimator = _make_estimator(config)
    encoder = OutputEncoder(config.can.db, config.can) if on_output_frame else None
    period = config.can.output_period_s
    tick = math.nan
    wanted = decoder.keys
    push = estimator.push
    decode = decoder.decode
    incl = math.nan
    INCL, GEAR, SPEED = Signal.INCLINOMETER, Signal.GEAR, Signal.VEHICLE_SPEED
    gear = ref = math.nan
    bench = _make_benchmark() if INCL in config.signals.mapped else None
    ref_err_sum = 0.0
    ref_n = 0
    t_first = math.nan
    t_last = -math.inf
    n_samples = 0
    ignored: Counter[str] = Counter()
    started = time.perf_counter()
    status_counts: Counter[Any] = Counter()
    reason_counts: Counter[str] = Counter()
    source_counts: Counter[int] = Counter()
    IMPLAUSIBLE = Status.IMPLAUSIBLE_INPUT
    n_estimates = n_valid = 0
    span_s = 0.0  # log time of the recordings before the current one
    gap_ticks = max(1, math.ceil(MAX_OUTPUT_GAP_S / period))
    for path in paths:
        stats = LogStats()
        frames = time_ordered(read_frames(path, wanted, stats), reorder_s, stats)
        for k, (t_s, frame_id, ext, data) in enumerate(frames):
            if k == 0:
                summary.time_bases[str(path)] = "relative" if t_s < RELATIVE_BELOW_S else "epoch"
            back = t_s < t_last - 1.0
            if back or t_s > t_last + RESTART_GAP_S:  # a new recording: start afresh
                if t_last > -math.inf:
                    summary.estimator_resets += 1
                    summary.reset_reasons[
                        "time went back" if back else f"time jumped > {RESTART_GAP_S:g} s"
                    ] += 1
                    span_s += t_last - t_first
                    ignored.update(estimator.counts())
                    estimator = _make_estimator(config)
                    push = estimator.push
                    if bench is not None:
                        bench.reset()
                tick = math.nan
                incl = gear = math.nan
                t_last = t_first = t_s
            elif t_s > t_last:
                t_last = t_s  # (slightly out-of-order frames are ignored by the estimator)
            if encoder is not None:
                assert on_output_frame is not None  # the encoder exists for it
                if tick != tick:
                    tick = math.ceil(t_s / period)  # output grid: whole multiples of the period
                last_tick = tick + gap_ticks  # a gap in the log: at most MAX_OUTPUT_GAP_S
                while tick * period <= t_s and tick < last_tick:
                    t_tick = tick * period
                    # the estimator runs the decoder's hold behind the log (can.codec)
                    now = estimator.current(decoder.known_until(t_tick))
                    on_output_frame(t_tick, encoder.encode(now))
                    summary.output_frames += 1
                    tick += 1
                if tick * period <= t_s:
                    resume = math.ceil(t_s / period)
                    summary.output_frames_skipped += resume - tick
                    tick = resume
            for sample in decode(frame_id, data, t_s, ext):
                n_samples += 1
                signal = sample.signal
                if signal is GEAR:
                    gear = sample.value
                elif signal in POSITION_SIGNALS:  # the fleet's (issue #16) ...
                    if on_position is not None:
                        on_position(sample)
                    if signal not in _ESTIMATOR_GNSS:
                        continue
                    push(sample)  # ... and altitude and fix the fusion method's (#27)
                    continue
                elif signal is INCL:
                    incl = sample.value
                    summary.has_inclinometer = True
                    push(sample)
                    if bench is not None:
                        bench.push(sample)
                    continue
                if bench is not None and signal is SPEED:
                    value = bench.push(sample)
                    ref = math.nan if value is None else value
                est = push(sample)
                if est is not None:
                    n_estimates += 1
                    status_counts[est.status] += 1
                    if est.status is IMPLAUSIBLE:
                        reason_counts[est.reason] += 1
                    if est.valid:
                        n_valid += 1
                        source_counts[est.source] += 1
                        if ref == ref:
                            ref_err_sum += abs(est.grade_deg - ref)
                            ref_n += 1
                    if on_estimate is not None:
                        on_estimate(est, incl, gear, ref)
            if progress is not None and not k & 0x3FFF:
                progress.update(str(path), t_s, summary.log_stats.lines + stats.lines)
        summary.log_stats.merge(stats)
    if progress is not None:
        progress.update(str(paths[-1]) if paths else "", t_last, summary.log_stats.lines, True)
        progress.done()
    ignored.update(estimator.counts())
    summary.elapsed_s = time.perf_counter() - started
    summary.frames_used = sum(decoder.used.values())
    summary.rejects = decoder.rejects
    summary.unprotected = set(decoder.unprotected)
    summary.protection = dict(decoder.protection)
    summary.lenient_failures = Counter(decoder.lenient_failures)
    summary.samples = n_samples
    summary.samples_ignored = dict(ignored)
    summary.estimates = n_estimates
    summary.valid_estimates = n_valid
    summary.status_counts = Counter({s.name: n for s, n in status_counts.items()})
    summary.reason_counts = reason_counts
    summary.source_counts = Counter(
        {SOURCE_NAMES.get(s, str(s)): n for s, n in source_counts.items()}
    )
    summary.reference_n = ref_n
    summary.reference_mae_deg = ref_err_sum / ref_n if ref_n else math.nan
    summary.log_span_s = span_s + ((t_last - t_first) if t_first == t_first else 0.0)
    return summary


def load_samples(
    paths: Iterable[str | Path], config: Any, integrity: str = "strict"
) -> list[Sample]:
    """Every decoded sample of the logs, in log order (for calibration)."""
    decoder = FrameDecoder(
        config.can.db, config.signals, can_settings=config.can, integrity=integrity
    )
    out: list[Sample] = []
    for path in paths:
        for t_s, frame_id, ext, data in time_ordered(read_frames(path, decoder.keys)):
            out.extend(decoder.decode(frame_id, data, t_s, ext))
    return out


def candump_line(t_s: float, channel: str, frame_id: int, data: bytes, extended: bool) -> str:
    """One `candump -L` line."""
    ident = id_label(frame_id, extended)[2:]
    return f"({t_s:.6f}) {channel} {ident}#{data.hex().upper()}\n"
