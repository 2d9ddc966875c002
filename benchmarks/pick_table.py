"""The clutter-removal table: every (objects, layout, gripper, planner) cell with at least --min-attempts attempts.

Each cell runs the benchmark's rounds from scene seed --seed on (round r: seed + r, the same piles for every
cell), first the rounds its expected attempts per round suggest, then more, a few at a time, until the cell
has made --min-attempts attempts; so cells share their first rounds' piles object for object and the cells
of grippers that fail often (whose rounds end early) clear more piles. Every finished cell is appended to
--out as a JSON line (the `biggrasp.sim.benchmark.summarise` figures, the rounds, the wall time); --table
prints the markdown table of a finished --out file.

    python benchmarks/pick_table.py --out runs/pick_table.jsonl [--min-attempts 100] [--workers 2] [--approach network|depth]
    python benchmarks/pick_table.py --out runs/pick_table.jsonl --table
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

GROUPS = [("household", "isolated"), ("household", "stacked"), ("adversarial", "isolated"), ("adversarial", "stacked")]
GRIPPERS = ("chameleon_dhef", "suction", "jaw")
PLANNERS = ("centroid", "oracle")
FIRST_ROUNDS = 25  # every cell clears at least these piles (the chameleon's cells reach 100 attempts in about 25)


def run_cell(objects: str, layout: str, gripper: str, planner: str, min_attempts: int, seed: int, per_round: int, workers: int,
             approach: str | None = None) -> dict:
    from biggrasp.sim.benchmark import PickBenchmarkConfig, run_rounds, summarise

    records: list[dict] = []
    t0 = time.perf_counter()
    rounds = FIRST_ROUNDS
    while True:
        start = len(records)
        config = PickBenchmarkConfig(gripper=gripper, planner=planner, approach=approach, objects=objects, layout=layout, rounds=rounds,
                                     objects_per_round=per_round, seed=seed + start)
        for record in run_rounds(config, workers):
            record.pop("document", None)
            for attempt in record["attempts"]:
                attempt.pop("depth", None)
                attempt.pop("states", None)
            records.append(record)
        attempts = sum(len(r["attempts"]) for r in records)
        if attempts >= min_attempts:
            break
        per = attempts / len(records)
        rounds = max(2, math.ceil((min_attempts - attempts) / max(per, 0.5) * 1.1))
    summary = summarise(records)
    # the summary's "objects" is the piles' object count; the cell's object set is "object_set"
    return {**summary, "object_set": objects, "layout": layout, "gripper": gripper, "planner": planner, "approach": approach, "seed": seed,
            "objects_per_round": per_round,
            "wall_s": time.perf_counter() - t0, "workers": workers}


def table(rows: list[dict]) -> str:
    lines = ["| objects | layout | gripper | planner | rounds | attempts | grasp success (95 % CI) | declutter (95 % CI) | failures | turned down |",
             "|---|---|---|---|---|---|---|---|---|---|"]

    def pct(rate, ci) -> str:
        return "-" if rate is None else f"{100 * rate:.1f} % ({100 * ci[0]:.1f}-{100 * ci[1]:.1f})"

    for r in rows:
        failures = ", ".join(f"{n} {why}" for why, n in r["reasons"].items() if why != "success") or "none"
        turned = ", ".join(f"{n} {why}" for why, n in (r.get("rejected") or {}).items()) or ("none" if "rejected" in r else "-")
        planner = r["planner"] + (f" (--approach {r['approach']})" if r.get("approach") else "")
        lines.append(f"| {r['object_set']} | {r['layout']} | {r['gripper']} | {planner} | {r['rounds']} | {r['attempts']} | "
                     f"{pct(r['grasp_success_rate'], r['grasp_success_ci95'])} | {pct(r['declutter_rate'], r['declutter_ci95'])} | {failures} | {turned} |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, required=True, help="JSON lines file, one finished cell a line (cells in it are not run again)")
    parser.add_argument("--min-attempts", type=int, default=100)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--objects-per-round", type=int, default=5)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--grippers", default=",".join(GRIPPERS))
    parser.add_argument("--planners", default=",".join(PLANNERS))
    parser.add_argument("--groups", default=",".join(f"{o}/{l}" for o, l in GROUPS), help="objects/layout pairs, comma-separated")
    parser.add_argument("--approach", choices=("network", "depth"), default=None,
                        help="the bignet planners' approach axis (default: the planner's); the other planners take the labels' pose")
    parser.add_argument("--table", action="store_true", help="print the markdown table of --out and stop")
    args = parser.parse_args()
    done = [json.loads(line) for line in args.out.read_text().splitlines() if line.strip()] if args.out.exists() else []
    if args.table:
        order = {(o, l): k for k, (o, l) in enumerate(GROUPS)}
        done.sort(key=lambda r: (order.get((r["object_set"], r["layout"]), 99), GRIPPERS.index(r["gripper"]) if r["gripper"] in GRIPPERS else 99,
                                 PLANNERS.index(r["planner"]) if r["planner"] in PLANNERS else 99))
        print(table(done))
        return
    have = {(r["object_set"], r["layout"], r["gripper"], r["planner"], r.get("approach")) for r in done}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    for group in args.groups.split(","):
        objects, layout = group.split("/")
        for gripper in args.grippers.split(","):
            for planner in args.planners.split(","):
                approach = args.approach if planner.partition(":")[0] == "bignet" else None
                if (objects, layout, gripper, planner, approach) in have:
                    continue
                row = run_cell(objects, layout, gripper, planner, args.min_attempts, args.seed, args.objects_per_round, args.workers, approach)
                with args.out.open("a") as f:
                    f.write(json.dumps(row) + "\n")
                print(f"{objects} {layout} {gripper} {planner}{'' if approach is None else ' --approach ' + approach}: {row['attempts']} attempts in {row['rounds']} rounds, "
                      f"grasp success {100 * row['grasp_success_rate']:.1f} %, declutter {100 * row['declutter_rate']:.1f} %, {row['wall_s']:.0f} s", flush=True)


if __name__ == "__main__":
    main()
