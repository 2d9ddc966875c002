"""Does the pile stand still when the next grasp is chosen? Rounds with the fixed settle time of before and with
the rest test, side by side on the same piles.

    python benchmarks/bench_pile_rest.py [--gripper suction] [--planner oracle] [--objects household] [--layout stacked]
                                         [--rounds 30] [--workers 2] [--before 0.2] [--limit 5.0] [--verbose]

Each attempt is planned on the view of the pile at its start. Between that view and the arm's arrival at the
pre-grasp (the move runs above the pile) an object should not move; one that does moved on its own, the pile
still coming to rest after the attempt before. Per setting of `PickConfig.settle_after_s` (--before: a fixed
hold of that long, as the picking simulation gave the pile before the rest test, since one window of the test
is longer than it; --limit: until at rest, at most that long) it prints the attempts after the first of each
round, those where some object's frame moved more than 1 mm or turned more than 1 degree before the
pre-grasp (and where the target did), the largest such motion, grasp success and wall time.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

MOVED_M, TURNED_RAD = 1e-3, np.radians(1.0)


def motion(before: dict, after: dict) -> dict[int, tuple[float, float]]:
    """Object id -> (how far its frame's origin moved, metres; how far it turned, radians) between two states'
    object poses ((4, 4) nested lists by id), for the objects in both."""
    out = {}
    for key, T0 in before.items():
        if key not in after:
            continue
        a, b = np.asarray(T0, dtype=np.float64), np.asarray(after[key], dtype=np.float64)
        cos = (np.trace(a[:3, :3].T @ b[:3, :3]) - 1.0) / 2.0
        out[int(key)] = (float(np.linalg.norm(b[:3, 3] - a[:3, 3])), float(np.arccos(np.clip(cos, -1.0, 1.0))))
    return out


def run(settle_after_s: float, args: argparse.Namespace) -> dict:
    from biggrasp.sim.benchmark import PickBenchmarkConfig, run_rounds

    config = PickBenchmarkConfig(gripper=args.gripper, planner=args.planner, objects=args.objects, layout=args.layout, rounds=args.rounds,
                                 seed=args.seed, sample_s=None, settle_after_s=settle_after_s)
    t0 = time.perf_counter()
    records = list(run_rounds(config, args.workers))
    wall = time.perf_counter() - t0
    later = moved = target_moved = successes = attempts = 0
    largest = 0.0
    for record in records:
        for k, attempt in enumerate(record["attempts"]):
            attempts += 1
            successes += bool(attempt["success"])
            states = {s["stage"]: s for s in attempt["states"]}
            if k == 0 or "pre-grasp" not in states:
                continue
            later += 1
            motions = motion(states["start"]["objects"], states["pre-grasp"]["objects"])
            moving = {oid for oid, (d, t) in motions.items() if d > MOVED_M or t > TURNED_RAD}
            moved += bool(moving)
            target_moved += attempt["object_id"] in moving
            if moving and args.verbose:
                print(f"  seed {record['seed']} attempt {k}: " + ", ".join(f"object {oid}{' (target)' if oid == attempt['object_id'] else ''} "
                      f"{1e3 * motions[oid][0]:.1f} mm {np.degrees(motions[oid][1]):.1f} deg" for oid in sorted(moving)) + f"; {attempt['reason']}")
            largest = max([largest, *(d for d, _ in motions.values())])
    return {"settle_after_s": settle_after_s, "rounds": len(records), "attempts": attempts, "later": later, "moved": moved,
            "target_moved": target_moved, "largest_mm": 1e3 * largest, "successes": successes, "wall_s": wall}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--gripper", default="suction")
    parser.add_argument("--planner", default="oracle")
    parser.add_argument("--objects", default="household")
    parser.add_argument("--layout", default="stacked", choices=("stacked", "isolated"))
    parser.add_argument("--rounds", type=int, default=30)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--before", type=float, default=0.2, help="the fixed settle time of before, seconds")
    parser.add_argument("--limit", type=float, default=5.0, help="the rest test's limit, seconds (PickConfig's default)")
    parser.add_argument("--verbose", action="store_true", help="print every attempt where something moved")
    args = parser.parse_args()
    print(f"{args.gripper} / {args.planner}, {args.objects} {args.layout} piles of 5, scene seeds {args.seed}-{args.seed + args.rounds - 1}, {args.workers} workers")
    print("| pile after an attempt | attempts | later attempts | some object moved before the pre-grasp | the target moved | largest move | grasp success | wall |")
    print("|---|---|---|---|---|---|---|---|")
    for value, name in ((args.before, f"held {args.before:g} s"), (args.limit, f"until at rest, at most {args.limit:g} s")):
        r = run(value, args)
        print(f"| {name} | {r['attempts']} | {r['later']} | {r['moved']} | {r['target_moved']} | {r['largest_mm']:.1f} mm | "
              f"{r['successes']} ({100.0 * r['successes'] / max(r['attempts'], 1):.1f} %) | {r['wall_s']:.0f} s |", flush=True)


if __name__ == "__main__":
    main()
