"""Simulated picking speed and outcomes: clutter-removal rounds with the chameleon on s1 piles, and the
arm's kinematic accuracy.

    python benchmarks/bench_pick.py [--seeds 3] [--seed 0] [--planners centroid,random] [--objects builtin]
    python benchmarks/bench_pick.py --kinematics-only

Picking. For each seed, the s1 scene of that seed (10-20 objects, settled with PhysX) is cleared once per
planner, VGN/GIGA style: render the pile at its simulated poses, label every pixel with the chameleon
model, choose a grasp (random: a foreground pixel; centroid: the best-quality pixel within 10 px of the top
object's mass centre), pick it with the iiwa in SAPIEN (plan, approach, grip at the reached pose, lift
10 cm, hold 1 s), until the pile is clear, two attempts in a row fail, or nothing is in view. Everything
runs in this one process on one core (Warp on the CPU, PhysX single-threaded). Printed: attempts,
successes, objects removed, the reasons of the failures, simulated picks per minute per core (attempts
over the wall time of the rounds, scene generation excluded) and the share of that time in rendering,
labelling (the labels of each view and the gripper evaluated at each reached pose), planning (the
grasp choice, IK, collision checks), physics (PhysX steps), setup (building each simulation) and the rest.
The first round also pays one-off costs (Warp kernels loading); the machine's load is printed beside.

Kinematics. Forward kinematics of Pinocchio against an independent Denavit-Hartenberg chain on random
configurations within the limits; IK (position and full rotation) on the TCP poses of random
configurations, and IK with the tool axis free on grasp-like poses over the table (points up to 15 cm
above it, approach axes up to 60 degrees from vertical, 10 cm stand-off): success rate, errors, time.
Nothing is asserted.
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))


def kinematics_report(samples: int, seed: int) -> None:
    from test_robot_iiwa14 import dh_flange

    from biggrasp.robots.iiwa14 import RobotPlacement, ToolConfig
    from biggrasp.robots.kinematics import ArmKinematics
    from biggrasp.robots.motion import tool_pose

    rng = np.random.default_rng(seed)
    bare = ArmKinematics(None)
    fk_error = max(float(np.abs(bare.frame_pose(q, "iiwa_link_flange") - dh_flange(q)).max()) for q in rng.uniform(bare.limits.lower, bare.limits.upper, (samples, 7)))
    print(f"FK: Pinocchio against the DH chain, {samples} random configurations: largest element difference {fk_error:.3e}")
    arm = ArmKinematics(ToolConfig())
    for label, targets, axis_only in (
        ("full pose, random configurations", [arm.tcp_pose(q) for q in rng.uniform(arm.limits.lower, arm.limits.upper, (samples, 7))], False),
        ("tool axis free, grasp-like poses over the table", _grasp_poses(rng, samples, RobotPlacement().base_T(), tool_pose), True),
    ):
        t0 = time.perf_counter()
        results = [arm.solve(T, axis_only=axis_only) for T in targets]
        seconds = (time.perf_counter() - t0) / len(targets)
        ok = [r for r in results if r.success]
        within = all(arm.limits.contains(r.q) for r in results)
        p = np.array([r.position_error_m for r in ok])
        a = np.array([r.angle_error_rad for r in ok])
        print(
            f"IK ({label}): {len(ok)} of {len(results)} solved ({100.0 * len(ok) / len(results):.1f} %), all within the joint limits: {within}; "
            f"solved: position error median {np.median(p) * 1e6:.2f} um, max {p.max() * 1e6:.2f} um, angle error median {np.degrees(np.median(a)) * 1e3:.3f} mdeg, "
            f"max {np.degrees(a.max()) * 1e3:.3f} mdeg; {seconds * 1e3:.2f} ms per query"
        )


def _grasp_poses(rng, count, base_T, tool_pose):
    world_to_base = np.linalg.inv(base_T)
    out = []
    for _ in range(count):
        point = np.array([*rng.uniform(-0.175, 0.175, 2), rng.uniform(0.0, 0.15)])
        tilt, azimuth = rng.uniform(0.0, math.pi / 3), rng.uniform(0.0, 2 * math.pi)
        a = np.array([math.sin(tilt) * math.cos(azimuth), math.sin(tilt) * math.sin(azimuth), math.cos(tilt)])
        out.append(world_to_base @ tool_pose(point + 0.1 * a, -a))
    return out


def picking_report(args) -> None:
    from biggrasp.pipeline import PipelineConfig, ScenePipeline, objects_config
    from biggrasp.plugin_manager import load_registry
    from biggrasp.labelling import make_contact_model
    from biggrasp.sim.planners import make_planner
    from biggrasp.sim.rounds import STAGES, declutter_round

    registry = load_registry()
    pipeline = ScenePipeline(PipelineConfig.for_scenario("s1", objects=objects_config(args.objects).model_dump(mode="json")), registry)
    definition = registry.gripper(args.gripper)
    spec = definition.spec_model()
    model = make_contact_model(definition, spec, "cpu")
    executor = definition.executor(spec)
    seeds = list(range(args.seed, args.seed + args.seeds))
    scenes = {seed: pipeline.scene(seed) for seed in seeds}
    print(f"{len(seeds)} s1 {args.objects} piles (seeds {seeds[0]}..{seeds[-1]}), {sum(len(s.document.objects) for s in scenes.values())} objects after settling")
    for planner in args.planners.split(","):
        totals = {s: 0.0 for s in STAGES}
        wall = 0.0
        attempts = successes = removed = objects = 0
        reasons: Counter = Counter()
        ends: Counter = Counter()
        for seed in seeds:
            t0 = time.perf_counter()
            result = declutter_round(pipeline, scenes[seed], model, executor, make_planner(planner), seed)
            wall += time.perf_counter() - t0
            for s in STAGES:
                totals[s] += result.seconds[s]
            attempts += len(result.attempts)
            successes += result.successes
            removed += result.removed
            objects += result.objects
            reasons.update(a.result.reason for a in result.attempts)
            ends[result.end] += 1
        rest = wall - sum(totals.values())
        shares = ", ".join(f"{s} {100.0 * totals[s] / wall:.1f} %" for s in STAGES) + f", other {100.0 * rest / wall:.1f} %"
        print(
            f"{planner}: {attempts} attempts, {successes} successes ({100.0 * successes / max(attempts, 1):.1f} %), {removed} of {objects} objects removed; "
            f"{attempts / (wall / 60.0):.1f} picks per minute on one core ({wall:.2f} s wall, {wall / max(attempts, 1):.3f} s per pick)"
        )
        print(f"  time: {shares}")
        print(f"  outcomes: {dict(reasons)}; rounds ended: {dict(ends)}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--planners", default="centroid,random")
    parser.add_argument("--gripper", default="chameleon_dhef", help="registered gripper with an executor")
    parser.add_argument("--objects", default="builtin", help="builtin, household, adversarial or a folder")
    parser.add_argument("--kinematics-samples", type=int, default=500)
    parser.add_argument("--kinematics-only", action="store_true")
    args = parser.parse_args()
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"{platform.node()}: {os.cpu_count()} cores, load {load:.2f}; python {platform.python_version()}")
    kinematics_report(args.kinematics_samples, args.seed)
    if not args.kinematics_only:
        picking_report(args)


if __name__ == "__main__":
    main()
