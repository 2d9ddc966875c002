"""Clutter-removal rounds with every chosen grasp attempted and with the motion planner turning grasps down
first, on the same piles, side by side.

    python benchmarks/bench_replans.py [--rounds 20] [--objects builtin] [--layout stacked] [--per-round 5]
                                       [--replans 3] [--workers 2] [--cells chameleon_dhef/centroid,suction/oracle,...]

Before an attempt the round plans the arm's motions to the chosen grasp (`biggrasp.sim.rounds.choose_planned`);
a grasp the arm cannot make is turned down and the planner asked again, at most --replans times. "Every grasp
attempted" runs the same rounds with replans 0. Each cell runs rounds 0..R-1 (scene seeds 0..R-1, the same
piles both ways), without pose samples, and prints successes / attempts, objects removed, the outcome counts,
the grasps turned down, how the rounds ended, and the wall time of both.
"""

from __future__ import annotations

import argparse
import time

from round_cells import add_pile_arguments, cell_config


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_pile_arguments(parser)
    parser.add_argument("--replans", type=int, default=3)
    parser.add_argument("--workers", type=int, default=1)
    args = parser.parse_args()

    from biggrasp.sim.benchmark import run_rounds, summarise

    print(f"# {args.rounds} rounds of {args.objects} {args.layout} piles of {args.per_round} objects per cell, seeds 0..{args.rounds - 1}; "
          f"{args.workers} worker(s)")
    for cell in args.cells.split(","):
        gripper, planner = cell.split("/")
        lines = []
        for label, replans in (("every grasp attempted", 0), (f"up to {args.replans} turned down", args.replans)):
            config = cell_config(args, cell, replans)
            t = time.perf_counter()
            s = summarise(list(run_rounds(config, args.workers)))
            lines.append(f"{label}: {s['successes']}/{s['attempts']} ({100 * (s['grasp_success_rate'] or 0):.1f} %), removed {s['removed']}/{s['objects']} "
                         f"({100 * s['declutter_rate']:.1f} %), {s['reasons']}, turned down {s['rejected']}, ends {s['round_ends']}, "
                         f"{time.perf_counter() - t:.0f} s")
        print(f"{gripper} / {planner}\n  " + "\n  ".join(lines), flush=True)


if __name__ == "__main__":
    main()
