"""Clutter-removal rounds whose planner's labels of a view are made once per choice, against labels made
again at every ask, on the same piles, side by side.

    python benchmarks/bench_labelled_once.py [--rounds 20] [--objects builtin] [--layout stacked] [--per-round 5]
                                             [--replans 3] [--cells jaw/oracle,suction/oracle,...]

`biggrasp.sim.rounds.choose_planned` asks the planner again after a grasp the arm cannot make; the oracle
labels the whole view at every ask. "Labelled at every ask" replaces `LabelledOnce` by the model itself (in
this process: one worker). Each cell runs rounds 0..R-1 both ways and prints the outcomes (they must be the
same), the labelling stage's seconds, the rounds' wall time and their ratios.
"""

from __future__ import annotations

import argparse
import json
import time

from round_cells import add_pile_arguments, cell_config


def _run(config) -> tuple[list[dict], float]:
    from biggrasp.sim.benchmark import run_rounds

    t = time.perf_counter()
    rounds = list(run_rounds(config, 1))
    return rounds, time.perf_counter() - t


def _outcomes(rounds: list[dict]) -> str:
    """Every attempt's grasp, outcome and turned-down grasps: equal strings, equal rounds."""
    return json.dumps([[(a["reason"], a.get("grasp"), a["rejected"], a["labelled"]) for a in r["attempts"]] + [r["end"]] for r in rounds],
                      sort_keys=True, default=str)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_pile_arguments(parser)
    parser.set_defaults(cells="jaw/oracle,suction/oracle,chameleon_dhef/oracle")
    parser.add_argument("--replans", type=int, default=3)
    args = parser.parse_args()

    from biggrasp.sim import rounds as rounds_module
    from biggrasp.sim.benchmark import summarise

    once = rounds_module.LabelledOnce
    print(f"# {args.rounds} rounds of {args.objects} {args.layout} piles of {args.per_round} objects per cell, seeds 0..{args.rounds - 1}; "
          f"replans {args.replans}; one process")
    print(f"{'cell':<24} {'attempts':>8} {'turned down':>11} {'label s every ask':>17} {'label s once':>12} {'ratio':>6} "
          f"{'wall s every ask':>16} {'wall s once':>11} {'ratio':>6}  same")
    for cell in args.cells.split(","):
        config = cell_config(args, cell, args.replans)
        rounds_module.LabelledOnce = lambda model: model
        try:
            every, wall_every = _run(config)
        finally:
            rounds_module.LabelledOnce = once
        made_once, wall_once = _run(config)
        s_once = summarise(made_once)
        label_every = sum(r["seconds"]["labelling"] for r in every)
        label_once = sum(r["seconds"]["labelling"] for r in made_once)
        same = _outcomes(every) == _outcomes(made_once)
        print(f"{cell:<24} {s_once['attempts']:>8} {sum(s_once['rejected'].values()):>11} {label_every:>17.1f} {label_once:>12.1f} "
              f"{label_every / label_once if label_once else float('nan'):>6.2f} {wall_every:>16.1f} {wall_once:>11.1f} "
              f"{wall_every / wall_once:>6.2f}  {'yes' if same else 'NO'}",
              flush=True)


if __name__ == "__main__":
    main()
