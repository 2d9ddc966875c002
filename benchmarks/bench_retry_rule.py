"""Clutter-removal rounds with and without the retry rule, on the same piles, side by side.

    python benchmarks/bench_retry_rule.py [--rounds 20] [--objects builtin] [--layout stacked] [--per-round 5]
                                          [--cells chameleon_dhef/centroid,suction/oracle,...]

The rule (`biggrasp.sim.rounds.retry_exclusion`): a grasp that failed on the pile as it still is keeps the
planner off its spot until the pile changes. "Without" runs the same rounds with `retry_exclusion` replaced
by one that excludes nothing, which is how rounds ran before the rule. Each cell runs rounds 0..R-1 (scene
seeds 0..R-1) in this process, without pose samples, and prints successes / attempts, objects removed and the
outcome counts of both, and how many attempts chose the previous failed attempt's pixel again. Every chosen
grasp is attempted (`--replans 0`, as rounds ran when the rule came, and the figures in docs/picking.md);
`--replans N` lets the motion planner turn down grasps first, in both runs (its own A/B:
`bench_replans.py`).
"""

from __future__ import annotations

import argparse
import time

from round_cells import add_pile_arguments, cell_config


def _repeats(rounds: list[dict]) -> int:
    """Attempts whose pixel is the pixel of the failed attempt just before them in the same round."""
    count = 0
    for r in rounds:
        for before, after in zip(r["attempts"], r["attempts"][1:]):
            if not before["success"] and before.get("grasp") and after.get("grasp") and before["grasp"]["pixel"] == after["grasp"]["pixel"]:
                count += 1
    return count


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_pile_arguments(parser)
    parser.add_argument("--replans", type=int, default=0, help="grasps the motion planner may turn down before each attempt")
    args = parser.parse_args()

    import biggrasp.sim.rounds as rounds_module
    from biggrasp.sim.benchmark import run_round, summarise

    with_rule = rounds_module.retry_exclusion
    print(f"# {args.rounds} rounds of {args.objects} {args.layout} piles of {args.per_round} objects per cell, seeds 0..{args.rounds - 1}; "
          f"replans {args.replans}; one process")
    for cell in args.cells.split(","):
        gripper, planner = cell.split("/")
        config = cell_config(args, cell, args.replans)
        lines = []
        for label, rule in (("without the rule", lambda view, failed: None), ("with the rule", with_rule)):
            rounds_module.retry_exclusion = rule
            try:
                t = time.perf_counter()
                rounds = [run_round(config, k) for k in range(args.rounds)]
                s = summarise(rounds)
            finally:
                rounds_module.retry_exclusion = with_rule
            lines.append(f"{label}: {s['successes']}/{s['attempts']} ({100 * s['grasp_success_rate']:.1f} %), removed {s['removed']}/{s['objects']} "
                         f"({100 * s['declutter_rate']:.1f} %), repeats of the previous failed pixel {_repeats(rounds)}, {s['reasons']}, {time.perf_counter() - t:.0f} s")
        print(f"{gripper} / {planner}\n  " + "\n  ".join(lines), flush=True)


if __name__ == "__main__":
    main()
