"""Does a jaw grasp of a light object keep its outcome when the start moves by a tiny amount? Counts on perturbed picks.

Each case is one built-in object (name, scale) alone at the table's centre at the object set's uniform density, in
its most probable resting pose. Its grasps are the jaw model's own at the surface point above its mass centre, one
per yaw (the model's 18 yaws, those it finds graspable). Each grasp is picked once per start offset (the object's
pose moved by (d, 0.7 d, 0) metres, d in `--offsets`; far below any physical meaning) on a fresh world
(`biggrasp.sim.pick_once`), once with the default `FingerConfig` ("now") and once with the `--before` overrides of
it ("before": by default the held object's angular damping off, the fingers as they were before it). Prints, per
object and configuration, the outcome counts and how many grasps (yaws) did not keep one outcome over all offsets,
side by side, and the wall seconds of each configuration's picks.

    python benchmarks/jaw_perturbation.py [--objects ball:0.2,cube:0.2] [--offsets 0,1e-11,...] [--yaws 0,3,...]
"""

from __future__ import annotations

import argparse
import json
import time
from collections import Counter

import numpy as np

DEFAULT_OBJECTS = "ball:0.2,can:0.15,cube:0.2,marker:0.25,torus:0.25,soap_bar:0.25"
DEFAULT_OFFSETS = "0,1e-12,1e-11,1e-10,1e-9,1e-8,1e-7,1e-6,-1e-9,-1e-7"
BEFORE = '{"held_angular_damping_per_s": null}'


def shifted(scene, d: float):
    """`scene` with its one object moved by (d, 0.7 d, 0) metres."""
    obj = scene.document.objects[0]
    T = np.asarray(obj.pose, dtype=np.float64).copy()
    T[0, 3] += d
    T[1, 3] += 0.7 * d
    centre = np.asarray(obj.centre_of_mass_m, dtype=np.float64) + np.array([d, 0.7 * d, 0.0])
    document = scene.document.model_copy(update={"objects": [obj.model_copy(update={"pose": T.tolist(), "centre_of_mass_m": centre.tolist()})]})
    return type(scene)(document=document, models=scene.models)


def run_case(name: str, scale: float, yaws: list[int], offsets: list[float], configs: dict, cache_dir: str | None) -> dict:
    """{config name: {yaw: [reason per offset]}} for one object."""
    from biggrasp.grasps import GraspPoses
    from biggrasp.objects.collision import DecompositionConfig, collision_parts
    from biggrasp.plugins.jaw.executor import FingerConfig, JawExecutor
    from biggrasp.plugins.jaw.model import JawContactModel
    from biggrasp.plugins.jaw.rules import yaw_angles
    from biggrasp.plugins.jaw.spec import JawSpec
    from biggrasp.render.heightfield import surface_above
    from biggrasp.render.raycast import MeshBank
    from biggrasp.sim import pick_once
    from biggrasp.sim.scenes import builtin_objects_scene

    scene, objects = builtin_objects_scene([(name, (0.0, 0.0))], scale=scale, cache_dir=cache_dir)
    parts = lambda model: collision_parts(objects, model, DecompositionConfig())  # noqa: E731
    spec = JawSpec()
    _, top, _ = surface_above(scene.geometry(MeshBank("cpu")), np.zeros(2), spec.field_margin_m, spec.heightfield_cell_m)
    angles = yaw_angles(spec.angles)
    out: dict = {label: {} for label in configs}
    seconds = {label: 0.0 for label in configs}
    for yaw in yaws:
        results = JawContactModel(spec).evaluate(scene, GraspPoses.from_approach(top, np.array([[0.0, 0.0, 1.0]]), angles[yaw]))
        if not bool(results.contact[0]):
            continue
        for label, overrides in configs.items():
            reasons = []
            for d in offsets:
                executor = JawExecutor(spec, FingerConfig(**overrides))
                t0 = time.perf_counter()
                result = pick_once(shifted(scene, d), executor.grasp(results, 0), executor, parts)
                seconds[label] += time.perf_counter() - t0
                reasons.append(result.reason)
            out[label][yaw] = reasons
    return {"mass_kg": float(scene.models[0].mass_kg), "outcomes": out, "seconds": seconds}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--objects", default=DEFAULT_OBJECTS, help="name:scale,... built-in objects")
    parser.add_argument("--offsets", default=DEFAULT_OFFSETS, help="start offsets d, metres (the object moved by (d, 0.7 d, 0))")
    parser.add_argument("--yaws", default=",".join(str(k) for k in range(18)), help="indices of the jaw model's yaws")
    parser.add_argument("--before", default=BEFORE, help="FingerConfig overrides (JSON) of the 'before' configuration")
    parser.add_argument("--cache-dir", default=None, help="the object set's cache of stable poses")
    parser.add_argument("--verbose", action="store_true", help="one line per grasp")
    args = parser.parse_args()
    configs = {"before": json.loads(args.before), "now": {}}
    offsets = [float(v) for v in args.offsets.split(",")]
    yaws = [int(v) for v in args.yaws.split(",")]
    totals = {label: Counter() for label in configs}
    flipping = {label: 0 for label in configs}
    grasps = 0
    seconds = {label: 0.0 for label in configs}
    print(f"{len(offsets)} offsets {offsets} m; 'before': {configs['before']}")
    print(f"{'object':16s} {'mass g':>7s} {'grasps':>6s} | {'before: outcomes':44s} {'flip':>4s} | {'now: outcomes':44s} {'flip':>4s}")
    for item in args.objects.split(","):
        name, scale = item.split(":")
        case = run_case(name, float(scale), yaws, offsets, configs, args.cache_dir)
        row = []
        n = len(case["outcomes"]["now"])
        grasps += n
        for label in configs:
            counts = Counter(r for reasons in case["outcomes"][label].values() for r in reasons)
            flips = sum(len(set(reasons)) > 1 for reasons in case["outcomes"][label].values())
            totals[label].update(counts)
            flipping[label] += flips
            seconds[label] += case["seconds"][label]
            row.append((", ".join(f"{k} {v}" for k, v in sorted(counts.items())), flips))
        print(f"{item:16s} {case['mass_kg'] * 1000:7.2f} {n:6d} | {row[0][0]:44s} {row[0][1]:4d} | {row[1][0]:44s} {row[1][1]:4d}", flush=True)
        if args.verbose:
            for label in configs:
                for yaw, reasons in case["outcomes"][label].items():
                    print(f"    {label:6s} yaw {yaw:2d}: {' '.join(r.replace(' ', '_') for r in reasons)}")
    print(f"{'all':16s} {'':7s} {grasps:6d} | " + " | ".join(f"{', '.join(f'{k} {v}' for k, v in sorted(totals[label].items())):44s} {flipping[label]:4d}" for label in configs))
    print("wall seconds of the picks: " + ", ".join(f"{label} {seconds[label]:.1f}" for label in configs) + f" (ratio now / before {seconds['now'] / max(seconds['before'], 1e-9):.2f})")


if __name__ == "__main__":
    main()
