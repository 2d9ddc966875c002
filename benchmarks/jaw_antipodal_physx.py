"""Which antipodal test predicts PhysX? The parallel jaw's two tests (`JawSpec.antipodal_test`) on the same
grasps, each grasp then picked once in PhysX.

For each scene seed of the object set and layout (the pick benchmark's piles of `--per-round` objects), `--pixels` random object pixels
are grasped at every one of the model's yaws, top-down, and evaluated by both tests: 'contact_line' (the line
joining the contacts in both friction cones, the faces' tilt only: the model before) and 'squeezed' (the object
turns about the approach until its contacts face each other; each face's remaining turn and tilt in the cone).
Grasps that fail for any other reason than the antipodal test are left out. The rest fall into four groups by
the two verdicts; up to `--per-group` grasps of each group and scene are picked on a fresh world of the scene
(`biggrasp.sim.pick_once`, the default fingers and pick settings). Prints each group's outcomes and, per test,
the share of its accepted and of its rejected grasps that PhysX lifted (grasps whose approach collides are not
counted: the arm never reached them).

    python benchmarks/jaw_antipodal_physx.py --layout isolated --seeds 0,1,2,3,4,5 --per-group 6 [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import time
from collections import Counter

import numpy as np

TESTS = ("contact_line", "squeezed")
GROUPS = {"both accept": (True, True), "only squeezed accepts": (False, True), "only contact_line accepts": (True, False),
          "both reject": (False, False)}
SKIPPED = "collision on approach"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--objects", default="household")
    parser.add_argument("--layout", choices=("isolated", "stacked"), default="isolated")
    parser.add_argument("--seeds", default="0,1,2,3,4,5", help="scene seeds")
    parser.add_argument("--per-round", type=int, default=5, help="objects in each scene (the pick benchmark's piles)")
    parser.add_argument("--pixels", type=int, default=300, help="random object pixels per scene")
    parser.add_argument("--per-group", type=int, default=6, help="grasps of each group and scene picked in PhysX")
    parser.add_argument("--seed", type=int, default=1, help="seed of the pixel and grasp draws")
    parser.add_argument("--json", default="", help="write every picked grasp here")
    args = parser.parse_args()

    from biggrasp.pipeline import ScenePipeline
    from biggrasp.plugins.jaw.executor import FingerConfig, JawExecutor
    from biggrasp.plugins.jaw.model import JawContactModel, scene_heightfield
    from biggrasp.plugins.jaw.rules import NOT_ANTIPODAL
    from biggrasp.sim.benchmark import PickBenchmarkConfig, check_benchmark
    from biggrasp.sim.pick import PickConfig, pick_once

    cell = PickBenchmarkConfig.parse({"gripper": "jaw", "planner": "oracle", "objects": args.objects, "layout": args.layout, "rounds": 1,
                                      "objects_per_round": args.per_round, "seed": 0, "sample_s": None, "device": "cpu"})
    registry, _, spec = check_benchmark(cell)
    pipeline = ScenePipeline(cell.pipeline_config(), registry)
    rng = np.random.default_rng(args.seed)
    picked: list[dict] = []
    t0 = time.perf_counter()
    print(f"{args.objects} {args.layout}, seeds {args.seeds}, {args.pixels} pixels x {spec.angles} yaws a scene, up to {args.per_group} picks per group and scene")
    for seed in [int(v) for v in args.seeds.split(",")]:
        scene = pipeline.scene(seed)
        view = pipeline.render(scene)
        points = view.points_world()[view.mask]
        pick = rng.choice(len(points), min(args.pixels, len(points)), replace=False)
        base = JawContactModel(spec)
        poses = base.poses(points[pick], np.tile([0.0, 0.0, 1.0], (len(pick), 1)))
        field = scene_heightfield(scene, spec, base.bank)
        results = {t: JawContactModel(spec.with_updates(antipodal_test=t)).evaluate(scene, poses, field) for t in TESTS}
        failure = {t: np.asarray(r.extras["failure"]) for t, r in results.items()}
        counted = np.ones(len(poses.position), bool)
        for t in TESTS:
            counted &= (failure[t] == 0) | (failure[t] == NOT_ANTIPODAL)
        sizes = {}
        for name, (line_ok, squeezed_ok) in GROUPS.items():
            members = np.nonzero(counted & ((failure["contact_line"] == 0) == line_ok) & ((failure["squeezed"] == 0) == squeezed_ok))[0]
            sizes[name] = len(members)
            for i in rng.choice(members, min(args.per_group, len(members)), replace=False):
                executor = JawExecutor(spec, FingerConfig())
                result = pick_once(scene, executor.grasp(results["contact_line"], int(i)), executor, pipeline.collision_parts, PickConfig(sample_s=None))
                picked.append({"seed": seed, "grasp": int(i), "group": name, "reason": result.reason,
                               "cosine": {t: float(results[t].extras["antipodal"][i]) for t in TESTS}})
        print(f"seed {seed}: {int(counted.sum())} of {len(counted)} grasps antipodal-or-only-not; groups " + ", ".join(f"{k} {v}" for k, v in sizes.items())
              + f" ({time.perf_counter() - t0:.0f} s)", flush=True)
    reached = [p for p in picked if p["reason"] != SKIPPED]
    print(f"\n{len(picked)} picks, {len(picked) - len(reached)} with a colliding approach left out")
    for name in GROUPS:
        group = [p for p in reached if p["group"] == name]
        lifted = sum(p["reason"] == "success" for p in group)
        outcomes = ", ".join(f"{k} {v}" for k, v in sorted(Counter(p["reason"] for p in group).items()))
        print(f"  {name:26s} {lifted:3d} of {len(group):3d} lifted ({outcomes})")
    for accept_index, t in enumerate(TESTS):  # GROUPS' verdicts are in TESTS' order
        for verdict in (True, False):
            group = [p for p in reached if GROUPS[p["group"]][accept_index] == verdict]
            lifted = sum(p["reason"] == "success" for p in group)
            share = lifted / len(group) if group else float("nan")
            print(f"  {t:13s} {'accepts' if verdict else 'rejects'}: {lifted:3d} of {len(group):3d} lifted ({share:.1%})")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(picked, f, indent=1)


if __name__ == "__main__":
    main()
