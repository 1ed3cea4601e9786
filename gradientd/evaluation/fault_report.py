"""The fault matrix's tables (markdown) and summary lines (issue #25 item 4).

`per_fault` aggregates each fault type over drives and configs per method; `grid` is the
fault x config table of wrong-VALID rows per method; `detail` one row per fault, config
and method; `can_table` the runs made through CAN frames beside the same runs on the
Sample stream; `summary` one line per method. Column meanings are in `LEGEND`.
"""

from __future__ import annotations

import statistics
from collections.abc import Iterable, Sequence

from gradientd.evaluation.fault_matrix import DETECTION_WINDOW_S, SIGMA_K, WRONG_DEG, FaultRun
from gradientd.evaluation.fault_types import FAULT_TYPES, Seen

__all__ = ["LEGEND", "can_table", "declarations", "detail", "grid", "per_fault", "summary"]

LEGEND = (
    f"wrong-VALID: VALID rows more than {WRONG_DEG:g} deg from the truth and from the clean "
    f"run, counted from {DETECTION_WINDOW_S:g} s after the onset to the end of the drive. "
    "escaped: runs of an observable fault with any; beyond sigma: wrong-VALID rows of an "
    f"unobservable fault also more than {SIGMA_K:g} x the reported sigma from the truth "
    "(the paper method reports none: every such row); the per-fault table counts both as "
    "'escaped'. detected: a suspect named, or a fault status (IMPLAUSIBLE_INPUT, "
    "OUTSIDE_ENVELOPE, INPUT_INVALID, a new code) the clean run did not have, from the "
    "onset; withdrawn: not VALID where the clean run was, for any reason. suspect ok: the "
    "injected input named (signal faults; a detection without a suspect is not ok)."
)


def _k(n: int) -> str:
    return f"{n / 1000:.1f}k" if n >= 10000 else str(n)


def _median(xs: Iterable[float | None]) -> str:
    v = [x for x in xs if x is not None]
    return f"{statistics.median(v):.2f} s" if v else "-"


def _methods(runs: Sequence[FaultRun]) -> list[str]:
    return list(dict.fromkeys(r.method for r in runs))


def declarations() -> str:
    """Every fault type: its target, parameters, onset and duration, and whether the mapped
    signals make it observable with and without the accelerometer, and why."""
    head = ["fault", "input", "kind (parameters)", "onset, duration",
            "with the accelerometer", "without it"]  # fmt: skip
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]

    def seen(s: Seen | None) -> str:
        if s is None:
            return "n/a"
        return ("observable: " if s.observable else "unobservable: ") + s.reason

    for f in FAULT_TYPES.values():
        params = ", ".join(f"{k} {v:g}" for k, v in f.params.items())
        dur = "to the end" if f.duration_s == float("inf") else f"{f.duration_s:g} s"
        cells = [f.name, f.target.value if f.target else "learned state",
                 f.kind + (f" ({params})" if params else ""),
                 f"{f.onset_frac:g} of the drive, {dur}", seen(f.with_accel),
                 seen(f.without_accel)]  # fmt: skip
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def per_fault(runs: Sequence[FaultRun]) -> str:
    """One row per fault type; per method: runs escaped (or beyond sigma) / runs,
    wrong-VALID rows, the largest error, median detection time, suspect named."""
    methods = _methods(runs)
    head = ["fault", "what", "observable (acc / no acc)"]
    for m in methods:
        head += [f"{m}: escaped / runs, wrong-VALID, max deg", f"{m}: detected, median, suspect"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name, f in FAULT_TYPES.items():
        mine = [r for r in runs if r.fault == name]
        if not mine:
            continue
        obs = "/".join("n/a" if s is None else ("yes" if s.observable else "no")
                       for s in (f.with_accel, f.without_accel))  # fmt: skip
        cells = [name, f.what, obs]
        for m in methods:
            rs = [r for r in mine if r.method == m]
            if not rs:
                cells += ["·", "·"]
                continue
            bad = sum(r.escaped or r.beyond for r in rs)
            wrong = sum(r.wrong_valid for r in rs)
            top = max(r.max_wrong_deg for r in rs)
            det = [r for r in rs if r.detect_s is not None]
            ok = sum(bool(r.suspect_ok) for r in det)
            sus = f"{ok}/{len(det)} ok" if f.suspects else "-"
            cells += [
                f"{bad}/{len(rs)}, {_k(wrong)}, {top:.1f}",
                f"{len(det)}/{len(rs)}, {_median(r.detect_s for r in rs)}, {sus}",
            ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def grid(runs: Sequence[FaultRun]) -> str:
    """Fault x config: wrong-VALID rows per method (summed over the config's drives),
    `!` after a run set with an escape, `~` before an unobservable fault's cell."""
    methods = _methods(runs)
    configs = list(dict.fromkeys(r.config for r in runs))
    head = ["fault", *configs]
    lines = [
        f"cells: wrong-VALID rows {' / '.join(methods)}",
        "",
        "| " + " | ".join(head) + " |",
        "|" + "---|" * len(head),
    ]
    for name in FAULT_TYPES:
        mine = [r for r in runs if r.fault == name]
        if not mine:
            continue
        cells = [name]
        for c in configs:
            rs = [r for r in mine if r.config == c]
            if not rs:
                cells.append("·")
                continue
            parts = []
            for m in methods:
                rm = [r for r in rs if r.method == m]
                if not rm:
                    parts.append("·")
                    continue
                esc = "!" if any(r.escaped for r in rm) else ""
                parts.append(_k(sum(r.wrong_valid for r in rm)) + esc)
            cells.append(("" if rs[0].observable else "~") + "/".join(parts))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def detail(runs: Sequence[FaultRun]) -> str:
    """One row per fault, config and method (over the config's drives)."""
    head = ["fault", "config", "method", "observable", "drives", "wrong-VALID", "max deg",
            "beyond sigma", "max dev from clean deg", "detected after s", "withdrawn after s",
            "suspect named", "VALID after window (clean)"]  # fmt: skip
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    keys = dict.fromkeys((r.fault, r.config, r.method) for r in runs)
    order = {n: i for i, n in enumerate(FAULT_TYPES)}
    for fault, config, method in sorted(keys, key=lambda k: order.get(k[0], 0)):
        rs = [r for r in runs if (r.fault, r.config, r.method) == (fault, config, method)]
        det = ", ".join("-" if r.detect_s is None else f"{r.detect_s:.2f} {r.detect_status}"
                        for r in rs)  # fmt: skip
        gone = ", ".join("-" if r.withdrawn_s is None else f"{r.withdrawn_s:.2f}" for r in rs)
        sus = ", ".join((r.suspect or "-") + ("" if r.suspect_ok is None else
                                              (" ok" if r.suspect_ok else " wrong"))
                        for r in rs)  # fmt: skip
        cells = [
            fault,
            config,
            method,
            "yes" if rs[0].observable else "no",
            str(len(rs)),
            str(sum(r.wrong_valid for r in rs)),
            f"{max(r.max_wrong_deg for r in rs):.1f}",
            str(sum(r.beyond_sigma for r in rs)),
            f"{max(r.max_dev_deg for r in rs):.1f}",
            det,
            gone,
            sus,
            f"{sum(r.valid_after for r in rs)} ({sum(r.clean_valid_after for r in rs)})",
        ]
        lines.append("| " + " | ".join(cells) + " |")  # fmt: skip
    return "\n".join(lines)


def can_table(can: Sequence[FaultRun], samples: Sequence[FaultRun]) -> str:
    """Each CAN-path run beside the same fault, drive, config and method on the samples."""
    index = {(r.drive, r.config, r.method, r.fault): r for r in samples}
    head = [
        "drive",
        "config",
        "method",
        "fault",
        "wrong-VALID CAN (samples)",
        "max deg CAN (samples)",
        "detected after s CAN (samples)",
        "suspect CAN (samples)",
    ]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]

    def d(r: FaultRun | None) -> str:
        return "-" if r is None or r.detect_s is None else f"{r.detect_s:.2f}"

    for r in can:
        s = index.get((r.drive, r.config, r.method, r.fault))
        cells = [
            r.drive,
            r.config,
            r.method,
            r.fault,
            f"{r.wrong_valid} ({s.wrong_valid if s else '?'})",
            f"{r.max_wrong_deg:.1f} ({s.max_wrong_deg:.1f})" if s else "?",
            f"{d(r)} ({d(s)})",
            f"{r.suspect or '-'} ({(s.suspect or '-') if s else '?'})",
        ]
        lines.append("| " + " | ".join(cells) + " |")  # fmt: skip
    return "\n".join(lines)


def summary(runs: Sequence[FaultRun]) -> list[str]:
    """One line per method: faults, observable, escaped, beyond sigma, suspects named."""
    out = []
    for m in _methods(runs):
        rs = [r for r in runs if r.method == m]
        obs = [r for r in rs if r.observable]
        esc = [r for r in obs if r.escaped]
        un = [r for r in rs if not r.observable]
        det = [r for r in rs if r.detect_s is not None and FAULT_TYPES[r.fault].suspects]
        ok = sum(bool(r.suspect_ok) for r in det)
        share = f"{100.0 * ok / len(det):.0f} %" if det else "-"

        def types(xs: Sequence[FaultRun]) -> int:
            return len({r.fault for r in xs})

        out.append(
            f"{m}: {len(rs)} runs of {types(rs)} fault types; observable {len(obs)} runs "
            f"({types(obs)} types), escaped {len(esc)} runs ({types(esc)} types, "
            f"{sum(r.wrong_valid for r in esc):,} wrong-VALID rows); unobservable {len(un)} "
            f"runs, beyond {SIGMA_K:g} sigma {sum(r.beyond for r in un)}; suspect named "
            f"correctly in {ok} of {len(det)} detected signal faults ({share})"
        )
    return out
