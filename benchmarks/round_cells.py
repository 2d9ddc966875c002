"""What the clutter-removal A/B benchmarks share (`bench_retry_rule.py`, `bench_replans.py`): their pile and
cell arguments and the cell config they build (run from this folder's scripts)."""

from __future__ import annotations

import argparse

CELLS = "chameleon_dhef/centroid,chameleon_dhef/oracle,suction/centroid,suction/oracle,jaw/centroid,jaw/oracle"


def add_pile_arguments(parser: argparse.ArgumentParser) -> None:
    """--rounds, --objects, --layout, --per-round and --cells (comma-separated gripper/planner pairs)."""
    parser.add_argument("--rounds", type=int, default=20)
    parser.add_argument("--objects", default="builtin")
    parser.add_argument("--layout", choices=("isolated", "stacked"), default="stacked")
    parser.add_argument("--per-round", type=int, default=5)
    parser.add_argument("--cells", default=CELLS, help="comma-separated gripper/planner pairs")


def cell_config(args: argparse.Namespace, cell: str, replans: int):
    """The `PickBenchmarkConfig` of "gripper/planner" `cell` on the arguments' piles (seeds 0..rounds-1, no pose samples)."""
    from biggrasp.sim.benchmark import PickBenchmarkConfig

    gripper, planner = cell.split("/")
    return PickBenchmarkConfig.parse({"gripper": gripper, "planner": planner, "objects": args.objects, "layout": args.layout, "rounds": args.rounds,
                                      "objects_per_round": args.per_round, "seed": 0, "sample_s": None, "replans": replans})
