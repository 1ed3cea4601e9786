#!/usr/bin/env python3
"""Loss and corruption sweep (issue #28): VALID coverage on a lossy bus, forged frames used.

  .venv/bin/python scripts/loss-sweep.py [--jobs 2] [--duration 120] [--rates 0.1 0.5 1 2 5]
      [--configs jaguar-xkr vw-golf-mk7-dsg ...] [--scenarios urban motorway ...]

Each config's car (the project's own for jaguar-xkr, tests/realcars' car of its kind for
the real-car configs) drives every evaluation scenario (seed 1); the drive is encoded
through the config's DBC with its counters and checksums (gradientd.can.encode), then for
each fault kind and rate (gradientd.evaluation.bus_faults: random frame loss, one bit
flipped under a checksum, (inf)/(nan) time stamps) replayed strictly, as `gradientd
replay` does: VALID share of all estimates, against the clean run's. The same run with
spoofer episodes added (its own counter at 2x, the real counter + 1, replayed counters;
valid checksums) counts the forged frames sent and the decoded samples that came from
one (forged used; must be 0). Prints one Markdown table (docs/faults.md's).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from collections import defaultdict
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

CONFIGS = ("jaguar-xkr", "vw-golf-mk7-dsg", "hyundai-sonata-lf-6at", "audi-a4-b9-8hp",
           "bmw-335i-e90-6hp")  # fmt: skip
RATES = (0.1, 0.5, 1.0, 2.0, 5.0)
SEED = 1


def _car(config_name: str):
    if config_name == "jaguar-xkr":
        return "xkr"
    from tests.realcars.test_realcars import CARS

    return CARS[config_name].sim_car


def one_drive(task: tuple[str, str, float, tuple[float, ...]]) -> list[dict]:
    """Every fault and rate on one (config, scenario): rows of counts."""
    from gradientd.can.encode import write_config_log
    from gradientd.config import load_config
    from gradientd.evaluation import bus_faults as bf
    from gradientd.replay import load_samples, replay
    from gradientd.sim import build_drive

    config_name, scenario, duration_s, rates = task
    config = load_config(REPO / "configs" / f"{config_name}.yaml")
    drive = build_drive(scenario, SEED, duration_s, car=_car(config_name))
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        clean_log = Path(tmp) / "clean.log"
        write_config_log(drive, config, clean_log)
        clean = clean_log.read_text().splitlines(keepends=True)
        forged_clean, forged_stats = bf.forge(clean, config, SEED)
        checked = bf.with_checksum(config)
        for kind, rate in [("clean", 0.0)] + [(k, r) for k in bf.KINDS for r in rates]:
            if kind == "bit_error" and not checked:
                continue
            row = {"config": config_name, "scenario": scenario, "kind": kind, "rate": rate}
            for attack, lines in (("", clean), ("attack_", forged_clean)):
                if kind == "clean":
                    faulty, stats = list(lines), bf.FaultStats()
                else:
                    faulty, stats = bf.apply_faults(lines, config, kind, rate / 100.0, SEED)
                log = Path(tmp) / f"{attack}{kind}-{rate}.log"
                log.write_text("".join(faulty))
                summary = replay([log], config)
                row[attack + "estimates"] = summary.estimates
                row[attack + "valid"] = summary.valid_estimates
                row[attack + "second_sender"] = sum(
                    n for (_, r), n in summary.rejects.items() if r == "second_sender"
                )
                if attack:
                    used = bf.forged_used(load_samples([log], config), config, forged_stats)
                    row["forged_sent"] = forged_stats.forged
                    row["forged_used"] = used
                else:
                    row["frames"] = stats.mapped_frames
                    row["hit"] = stats.hit
            rows.append(row)
    return rows


def main() -> int:
    from gradientd.sim import EVALUATION

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--duration", type=float, default=120.0, help="s per drive")
    parser.add_argument("--rates", type=float, nargs="+", default=list(RATES), help="%%")
    parser.add_argument("--configs", nargs="+", default=list(CONFIGS))
    parser.add_argument("--scenarios", nargs="+", default=list(EVALUATION))
    args = parser.parse_args()
    tasks = [(c, s, args.duration, tuple(args.rates)) for c in args.configs for s in args.scenarios]
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        rows = [r for part in pool.map(one_drive, tasks) for r in part]
    total: dict[tuple[str, str, float], dict[str, int]] = defaultdict(lambda: defaultdict(int))
    for r in rows:
        acc = total[(r["config"], r["kind"], r["rate"])]
        for key, value in r.items():
            if isinstance(value, int):
                acc[key] += value
    print(f"{len(args.scenarios)} drives of {args.duration:g} s per config "
          f"({', '.join(args.scenarios)}), seed {SEED}\n")  # fmt: skip
    print("| config | fault | rate | frames hit | VALID % | clean VALID % | change (points) | "
          "second_sender rejects | under attack: VALID % | second_sender rejects | "
          "forged sent | forged used |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for (config_name, kind, rate), acc in total.items():
        base = total[(config_name, "clean", 0.0)]
        share = 100.0 * acc["valid"] / max(acc["estimates"], 1)
        clean_share = 100.0 * base["valid"] / max(base["estimates"], 1)
        attacked = 100.0 * acc["attack_valid"] / max(acc["attack_estimates"], 1)
        hit = 100.0 * acc["hit"] / max(acc["frames"], 1)
        label = "-" if kind == "clean" else f"{rate:g} %"
        print(f"| {config_name} | {kind} | {label} | {hit:.2f} % | {share:.1f} | "
              f"{clean_share:.1f} | {share - clean_share:+.1f} | {acc['second_sender']} | "
              f"{attacked:.1f} | {acc['attack_second_sender']} | {acc['forged_sent']} | "
              f"{acc['forged_used']} |")  # fmt: skip
    return 1 if any(acc["forged_used"] for acc in total.values()) else 0


if __name__ == "__main__":
    raise SystemExit(main())
