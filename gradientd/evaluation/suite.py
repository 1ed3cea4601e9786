"""Score the estimator against the simulator's truth on the scenario suite.

Pipeline per scenario: simulate (gradientd.sim) -> samples through the config's signal
map (the same arrays `gradientd simulate` encodes into frames) -> the configured
estimator's batch path -> scores against the truth.  The truth (100 Hz) is linearly
interpolated onto the estimator's output times; only valid estimates are scored for
accuracy, and coverage says how much of the time at or above the speed gate had one.
Valid estimates below the speed gate (a method with an accelerometer gives them at low
speed and at rest, issue #13) are scored apart, in the low-speed columns, so the main
columns compare methods on the same rows; where the method reports a one-sigma, the
share of errors within one and two sigma says whether it is honest.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

G = 9.80665
LEVEL_CALIBRATION_DRIVES = ("cal_level_mixed",)
# The paper's own figures (Mangan & Wang 2007, sec. V) on the drives it was designed for.
PAPER_TARGETS = {"mae_deg": 0.45, "within_1deg_pct": 95.0, "recovery_s": 2.0}
PAPER_DRIVES = ("motorway", "a_road", "dual_carriageway_acc")


@dataclass(frozen=True)
class Score:
    """Accuracy of one scenario; NaN where there was nothing to score."""

    scenario: str
    duration_s: float
    n_valid: int
    mae_deg: float
    rmse_deg: float
    max_err_deg: float
    std_err_deg: float
    bias_deg: float
    within_1deg_pct: float
    within_05deg_pct: float
    coverage_pct: float  # share of time at >= gate speed with a valid estimate
    recovery_s: float  # longest stretch of valid estimates with |error| > 1 deg
    flat_accel_mae_mps2: float  # |a_flat - (a_true + g sin theta_true)| on valid rows
    runtime_s: float
    bench_mae_deg: float = math.nan  # the inclinometer benchmark vs truth, at >= gate speed
    # valid estimates below the speed gate (standstill and low speed, issue #13)
    low_speed_n: int = 0
    low_speed_mae_deg: float = math.nan
    low_speed_within_1deg_pct: float = math.nan
    # share of valid estimates whose error is within their reported one / two sigma
    within_1sigma_pct: float = math.nan
    within_2sigma_pct: float = math.nan

    def meets_paper(self) -> bool:
        return (
            self.mae_deg <= PAPER_TARGETS["mae_deg"]
            and self.within_1deg_pct >= PAPER_TARGETS["within_1deg_pct"]
            and self.recovery_s <= PAPER_TARGETS["recovery_s"]
        )


@dataclass(frozen=True)
class Run:
    """A scored scenario with the arrays behind the score (for plots)."""

    score: Score
    drive: Any
    result: Any
    true_grade_deg: np.ndarray
    benchmark_deg: np.ndarray | None


def longest_run_s(t_s: np.ndarray, bad: np.ndarray, max_gap_s: float = 0.1) -> float:
    """Longest time span of consecutive `bad` rows (a gap > max_gap_s ends a run)."""
    if not bad.any():
        return 0.0
    dt = float(np.median(np.diff(t_s))) if t_s.size > 1 else 0.0
    best = 0.0
    start = None
    prev = None
    for t, b in zip(t_s.tolist(), bad.tolist(), strict=True):
        if b and start is not None and prev is not None and t - prev <= max_gap_s:
            prev = t
        elif b:
            start = prev = t
        else:
            start = None
            prev = None
            continue
        best = max(best, prev - start + dt)
    return best


def score_result(
    name: str, drive: Any, result: Any, gate_mps: float, runtime_s: float = 0.0
) -> tuple[Score, np.ndarray]:
    """Scores of one batch result against the drive's truth."""
    tr = drive.truth
    t = np.asarray(result.t_s, dtype=float)
    grade_true = np.interp(t, tr.t_s, tr.grade_deg)
    speed_true = np.abs(np.interp(t, tr.t_s, tr.speed_mps))
    accel_true = np.interp(t, tr.t_s, tr.accel_mps2)
    valid_all = np.asarray(result.valid, dtype=bool)
    # below the gate by the speed the estimator saw (the truth's where it gives none)
    measured = getattr(result, "speed_mps", None)
    speed = np.abs(np.asarray(measured, dtype=float)) if measured is not None else speed_true
    low = valid_all & (speed < gate_mps)
    valid = valid_all & ~low
    grade = np.asarray(result.grade_deg, dtype=float)
    err = grade[valid] - grade_true[valid]
    fast = speed_true >= gate_mps
    coverage = 100.0 * float(valid_all[fast].mean()) if fast.any() else math.nan
    a_flat = np.asarray(result.accel_flat_mps2, dtype=float)[valid]
    model_err = a_flat - (accel_true[valid] + G * np.sin(np.radians(grade_true[valid])))
    nan = math.nan
    if err.size:
        s = Score(
            name,
            drive.duration_s,
            int(err.size),
            float(np.mean(np.abs(err))),
            float(np.sqrt(np.mean(err**2))),
            float(np.max(np.abs(err))),
            float(np.std(err)),
            float(np.mean(err)),
            100.0 * float(np.mean(np.abs(err) <= 1.0)),
            100.0 * float(np.mean(np.abs(err) <= 0.5)),
            coverage,
            longest_run_s(t[valid], np.abs(err) > 1.0),
            float(np.mean(np.abs(model_err))),
            runtime_s,
        )
    else:
        s = Score(
            name, drive.duration_s, 0, nan, nan, nan, nan, nan, nan, nan, coverage, nan, nan,
            runtime_s,
        )  # fmt: skip
    extra: dict[str, Any] = {}
    if low.any():
        e_low = grade[low] - grade_true[low]
        extra.update(
            low_speed_n=int(low.sum()),
            low_speed_mae_deg=float(np.mean(np.abs(e_low))),
            low_speed_within_1deg_pct=100.0 * float(np.mean(np.abs(e_low) <= 1.0)),
        )
    std = getattr(result, "grade_std_deg", None)
    if std is not None:
        sd = np.asarray(std, dtype=float)[valid_all]
        if sd.size and np.all(sd > 0.0):
            e_all = np.abs(grade[valid_all] - grade_true[valid_all])
            extra.update(
                within_1sigma_pct=100.0 * float(np.mean(e_all <= sd)),
                within_2sigma_pct=100.0 * float(np.mean(e_all <= 2.0 * sd)),
            )
    if extra:
        s = dataclasses.replace(s, **extra)
    return s, grade_true


def score_estimates(
    name: str,
    drive: Any,
    t_s: np.ndarray,
    grade_deg: np.ndarray,
    valid: np.ndarray,
    accel_flat_mps2: np.ndarray | None = None,
    gate_mps: float = 8.0,
    speed_mps: np.ndarray | None = None,
    grade_std_deg: np.ndarray | None = None,
) -> Score:
    """`score_result` for plain arrays (e.g. a streaming run collected by a script)."""
    from types import SimpleNamespace

    t = np.asarray(t_s, dtype=float)
    flat = np.full(t.size, np.nan) if accel_flat_mps2 is None else accel_flat_mps2
    res = SimpleNamespace(
        t_s=t, grade_deg=grade_deg, valid=valid, accel_flat_mps2=flat, speed_mps=speed_mps,
        grade_std_deg=grade_std_deg,
    )  # fmt: skip
    return score_result(name, drive, res, gate_mps)[0]


_BENCH_CACHE: dict[tuple[int, int, str], Any] = {}


def benchmark_params(config: Any, seed: int = 0, car: str = "xkr") -> Any:
    """The paper's benchmark calibrated as a user would: gain and zero on the level
    calibration drive (known to be level; never the truth of the scored drive)."""
    from gradientd.estimation.benchmark import benchmark_batch, calibrate_benchmark
    from gradientd.sim import build_drive

    key = (id(config), seed, car)
    if key not in _BENCH_CACHE:
        drive = build_drive(LEVEL_CALIBRATION_DRIVES[0], seed, car=car)
        res = benchmark_batch(config.signals.samples_from_drive(drive))
        _BENCH_CACHE[key] = calibrate_benchmark(res, np.ones(len(res.t_s), bool))
    return _BENCH_CACHE[key]


def _benchmark(samples: Sequence[Any], params: Any, t_s: np.ndarray) -> np.ndarray | None:
    """The benchmark gradient on the estimate times (NaN where it has none)."""
    from gradientd.estimation.benchmark import benchmark_batch

    b = benchmark_batch(samples, params)
    if not b.ok.any():
        return None
    out = np.interp(t_s, b.t_s[b.ok], b.grade_deg[b.ok])
    have = np.interp(t_s, b.t_s, b.ok.astype(float)) > 0.999
    return np.where(have, out, np.nan)


def run_streaming(samples: Sequence[Any], config: Any) -> Any:
    """The configured method's streaming estimator (what the daemon runs), one row per estimate."""
    from types import SimpleNamespace

    from gradientd.estimation import make_estimator

    est = make_estimator(config.vehicle, config.estimator)
    push = est.push
    rows = []
    for sample in samples:
        e = push(sample)
        if e is not None:
            rows.append((e.t_s, e.grade_deg, e.valid, e.speed_mps, e.accel_measured_mps2,
                         e.accel_flat_mps2, e.mass_kg, int(e.status), e.grade_std_deg,
                         e.source))  # fmt: skip
    a = np.array(rows, dtype=float).reshape(-1, 10)
    return SimpleNamespace(
        t_s=a[:, 0],
        grade_deg=a[:, 1],
        valid=a[:, 2] > 0.5,
        speed_mps=a[:, 3],
        accel_measured_mps2=a[:, 4],
        accel_flat_mps2=a[:, 5],
        mass_kg=a[:, 6],
        status=a[:, 7].astype(int),
        grade_std_deg=a[:, 8],
        source=a[:, 9].astype(int),
    )


def run_scenario(
    name: str,
    config: Any,
    seed: int = 0,
    duration_s: float | None = None,
    batch: bool = False,
    with_benchmark: bool = True,
    car: str = "xkr",
) -> Run:
    """Simulate one scenario with one of the simulator's cars (gradientd.sim.cars) and run
    the configured estimator over it (streaming, as the daemon does; `batch` uses the
    numpy twin, which agrees with it to 1e-9 deg)."""
    from gradientd.sim import build_drive

    t0 = time.perf_counter()
    drive = build_drive(name, seed, duration_s, car=car)
    samples = config.signals.samples_from_drive(drive)
    if batch:
        from gradientd.estimation import estimate_batch

        result = estimate_batch(samples, config.vehicle, config.estimator)
    else:
        result = run_streaming(samples, config)
    runtime = time.perf_counter() - t0
    gate = float(getattr(config.estimator, "speed_gate_mps", 8.0))
    t = np.asarray(result.t_s, dtype=float)
    bench = _benchmark(samples, benchmark_params(config, seed, car), t) if with_benchmark else None
    score, grade_true = score_result(name, drive, result, gate, runtime)
    if bench is not None:
        ok = np.isfinite(bench) & (np.abs(np.interp(t, drive.truth.t_s, drive.truth.speed_mps))
                                   >= gate)  # fmt: skip
        if ok.any():
            score = dataclasses.replace(
                score, bench_mae_deg=float(np.mean(np.abs(bench[ok] - grade_true[ok])))
            )
    return Run(score, drive, result, grade_true, bench)


def default_scenarios() -> list[str]:
    from gradientd.sim import EVALUATION

    return [*EVALUATION, *LEVEL_CALIBRATION_DRIVES]


def format_table(scores: Sequence[Score]) -> str:
    """A plain-text table, one row per scenario (Markdown-compatible). Methods that give
    estimates below the speed gate or a one-sigma get their columns (issue #13)."""
    low = any(s.low_speed_n for s in scores)
    sigma = any(not math.isnan(s.within_1sigma_pct) for s in scores)
    head = (
        "| scenario | MAE deg | RMSE deg | max deg | std deg | bias deg | within 1 deg % | "
        "within 0.5 deg % | coverage % | recovery s | flat accel MAE m/s^2 | benchmark MAE deg |"
    )
    n_cols = 12
    if low:
        head += " low-speed n | low-speed MAE deg | low-speed within 1 deg % |"
        n_cols += 3
    if sigma:
        head += " within 1 sigma % | within 2 sigma % |"
        n_cols += 2
    rule = "|" + "|".join(["---"] * n_cols) + "|"
    rows = [head, rule]

    def f(x: float, nd: int = 2) -> str:
        return "n/a" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{nd}f}"

    for s in scores:
        line = (
            f"| {s.scenario} | {f(s.mae_deg)} | {f(s.rmse_deg)} | {f(s.max_err_deg)} | "
            f"{f(s.std_err_deg)} | {f(s.bias_deg)} | {f(s.within_1deg_pct, 1)} | "
            f"{f(s.within_05deg_pct, 1)} | {f(s.coverage_pct, 1)} | {f(s.recovery_s, 1)} | "
            f"{f(s.flat_accel_mae_mps2, 3)} | {f(s.bench_mae_deg)} |"
        )
        if low:
            line += (
                f" {s.low_speed_n} | {f(s.low_speed_mae_deg)} | "
                f"{f(s.low_speed_within_1deg_pct, 1)} |"
            )
        if sigma:
            line += f" {f(s.within_1sigma_pct, 1)} | {f(s.within_2sigma_pct, 1)} |"
        rows.append(line)
    return "\n".join(rows)


def paper_check(scores: Sequence[Score]) -> list[str]:
    """One line per paper drive: does it reach the paper's figures, and if not, which."""
    lines = []
    for s in scores:
        if s.scenario not in PAPER_DRIVES:
            continue
        misses = []
        if not s.mae_deg <= PAPER_TARGETS["mae_deg"]:
            misses.append(f"MAE {s.mae_deg:.2f} > 0.45 deg")
        if not s.within_1deg_pct >= PAPER_TARGETS["within_1deg_pct"]:
            misses.append(f"{s.within_1deg_pct:.1f} % < 95 % within 1 deg")
        if not s.recovery_s <= PAPER_TARGETS["recovery_s"]:
            misses.append(f"recovery {s.recovery_s:.1f} s > 2 s")
        lines.append(
            f"{s.scenario}: "
            + ("meets the paper's figures" if not misses else "misses: " + "; ".join(misses))
        )
    return lines


def to_json(scores: Sequence[Score], meta: dict[str, Any]) -> str:
    def clean(d: dict[str, Any]) -> dict[str, Any]:
        return {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in d.items()}

    rows = [
        {**clean(asdict(s)), "meets_paper": s.meets_paper() if s.scenario in PAPER_DRIVES else None}
        for s in scores
    ]
    return json.dumps({**meta, "scenarios": rows}, indent=2)


def plot_run(run: Run, path: Path) -> None:
    """Estimate vs truth vs benchmark, with speed and gear underneath (paper figs 18-26)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    r, tr = run.result, run.drive.truth
    t = np.asarray(r.t_s)
    valid = np.asarray(r.valid, dtype=bool)
    est = np.where(valid, np.asarray(r.grade_deg, dtype=float), np.nan)
    fig, (ax1, ax2) = plt.subplots(
        2, 1, figsize=(11, 6.5), sharex=True, gridspec_kw={"height_ratios": [2, 1]}
    )
    ax1.plot(tr.t_s, tr.grade_deg, color="black", lw=1.2, label="true gradient")
    if run.benchmark_deg is not None and len(run.benchmark_deg) == len(t):
        ax1.plot(
            t,
            run.benchmark_deg,
            color="tab:orange",
            lw=0.8,
            alpha=0.8,
            label="benchmark (inclinometer, corrected)",
        )
    ax1.plot(t, est, color="tab:blue", lw=0.9, label="estimate (valid only)")
    ax1.fill_between(
        tr.t_s, tr.grade_deg - 1, tr.grade_deg + 1, color="grey", alpha=0.15, label="+/-1 deg"
    )
    ax1.set_ylabel("gradient [deg]")
    s = run.score
    ax1.set_title(
        f"{s.scenario}: MAE {s.mae_deg:.2f} deg, {s.within_1deg_pct:.1f} % within "
        f"+/-1 deg, coverage {s.coverage_pct:.0f} %"
    )
    ax1.legend(loc="upper right", fontsize=8)
    ax1.grid(alpha=0.3)
    ax2.plot(tr.t_s, tr.speed_mps, color="tab:green", lw=1.0, label="speed")
    ax2.axhline(8.0, color="tab:green", ls=":", lw=0.8)
    ax2.set_ylabel("speed [m/s]")
    ax2.set_xlabel("time [s]")
    ax3 = ax2.twinx()
    ax3.step(tr.t_s, tr.gear, color="tab:purple", lw=0.8, where="post")
    ax3.set_ylabel("gear (simulator's code)")
    ax2.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
