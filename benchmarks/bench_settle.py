"""Do settled piles stand? And what does settling cost? Measured on s1 scenes, built-in and household objects.

    python benchmarks/bench_settle.py [--builtin 20] [--household 10] [--seed 0] [--objects-per-scene N]
                                      [--builtin-pieces merged-1[,parts]]
    python benchmarks/bench_settle.py --sweep [--builtin 10]

For each object set, scenes with seeds seed .. seed+n-1 (default s1: 10-20 objects) are dropped (the
height-field generator) and settled with PhysX (the default `SettleConfig`). Each settled scene is then
simulated again for 2 s, removing nothing, with perturbed settings: dt 1/500 s instead of 1/250 s, and
friction 0.5 and 0.7 instead of 0.6, always with a 4 mm contact offset instead of 2 mm and a sleep threshold
of 1e-5 m^2/s^2 (4.5 mm/s, whatever settling used), so that slow motion is not put to sleep; it prints the share of objects whose mass centre moved more than
5 mm, the same check on the unsettled drops of the same seeds ("before"), how many objects settling
removed and why, how many scenes came to rest before the 3 s limit, and the settle stage's wall and CPU time per
scene on one core. Household scenes need the YCB meshes (``$BIGGRASP_MESH_ROOT`` or ../shared/meshes) and
their convex decompositions (``biggrasp objects prepare --objects household`` fills the cache first).

``--builtin-pieces parts,merged-1`` runs the built-in scenes once with each collision model of the built-in
objects (`DecompositionConfig.builtin_pieces`: every convex part of a recipe, or neighbouring parts merged), so
their settle times and re-simulation checks can be read side by side from one run.

``--sweep`` times the settle stage on the built-in scenes for several solver settings (timestep,
position iterations, rest window, contact offset, sleep threshold), each changed alone from the
defaults, and prints the same rest check for each: how the defaults were chosen.
Nothing is asserted.
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from collections import Counter

MOVED_M = 0.005
PERTURBED = {"dt 1/500 s": {"timestep_s": 1.0 / 500.0}, "friction 0.5": {"friction": 0.5}, "friction 0.7": {"friction": 0.7}}
# Every re-check also makes contacts at 4 mm (settling: 2 mm) and lets bodies sleep only below 4.5 mm/s
# (whatever the settle config says), so that slow motion is not put to sleep.
STRICT = {"contact_offset_m": 0.004, "sleep_threshold_m2_s2": 1.0e-5}
RECHECK_S = 2.0


def scenes_of(config, seeds, registry):
    """(pipeline, settled scenes, dropped scenes, settle wall seconds per scene, settle CPU seconds per scene)."""
    from biggrasp.pipeline import ScenePipeline

    pipeline = ScenePipeline(config, registry)
    dropped_pipeline = ScenePipeline(config.with_updates(settle={**config.settle.model_dump(), "engine": "none"}), registry)
    for seed in seeds[:1]:  # warm the object caches (stable poses, footprints, collision pieces) outside the timing
        pipeline.scene(seed)
    for key in pipeline.object_set.keys():  # every object's collision pieces (merged or decomposed once, then cached)
        for scale in config.objects.scales:
            pipeline.collision_parts(pipeline.object_set.model(key, scale))
    pipeline.stage_seconds["settle"] = pipeline.stage_cpu_seconds["settle"] = 0.0
    settled = [pipeline.scene(seed) for seed in seeds]
    settle_s = pipeline.stage_seconds["settle"] / len(seeds)
    settle_cpu_s = pipeline.stage_cpu_seconds["settle"] / len(seeds)
    dropped = [dropped_pipeline.scene(seed) for seed in seeds]
    return pipeline, settled, dropped, settle_s, settle_cpu_s


def moved(pipeline, scenes, changes) -> tuple[int, int]:
    from biggrasp.scene.settle import resimulate

    count = total = 0
    for sc in scenes:
        motion = resimulate(sc, pipeline.config.settle.with_updates(**STRICT, **changes), pipeline.collision_parts, RECHECK_S, pipeline.body_inertia)
        count += int((motion["displacement_m"] > MOVED_M).sum())
        total += len(sc.models)
    return count, total


def report(name: str, config, seeds, registry) -> None:
    t0 = time.perf_counter()
    pipeline, settled, dropped, settle_s, settle_cpu_s = scenes_of(config, seeds, registry)
    dropped_objects = sum(len(sc.models) for sc in dropped)
    kept = sum(len(sc.models) for sc in settled)
    removed = Counter(r.reason for sc in settled for r in sc.document.settle.removed)
    at_rest = sum(sc.document.settle.at_rest for sc in settled)
    simulated = sum(sc.document.settle.simulated_s for sc in settled) / len(settled)
    print(f"\n{name}: {len(seeds)} s1 scenes (seeds {seeds[0]}..{seeds[-1]}), {dropped_objects} objects dropped, {kept} kept after settling")
    print(f"  removed by settling: {dropped_objects - kept} ({100 * (dropped_objects - kept) / dropped_objects:.1f} %): "
          + ", ".join(f"{n} {reason}" for reason, n in removed.most_common()))
    print(f"  at rest before the {config.settle.max_duration_s:g} s limit: {at_rest} of {len(settled)} scenes; "
          f"simulated {simulated:.2f} s per scene; settle wall time {settle_s:.3f} s, CPU time {settle_cpu_s:.3f} s per scene (one process)")
    for label, changes in PERTURBED.items():
        after, total_after = moved(pipeline, settled, changes)
        before, total_before = moved(pipeline, dropped, changes)
        print(f"  re-simulated {RECHECK_S:g} s with {label}: moved > 5 mm: settled {after} of {total_after} "
              f"({100 * after / total_after:.1f} %); before settling {before} of {total_before} ({100 * before / total_before:.1f} %)")
    print(f"  ({time.perf_counter() - t0:.0f} s for this set)")


def sweep(config, seeds, registry) -> None:
    variants = {
        "default": {},
        "dt 1/500 s": {"timestep_s": 1.0 / 500.0},
        "dt 1/125 s": {"timestep_s": 1.0 / 125.0},
        "4 position iterations": {"solver_position_iterations": 4},
        "16 position iterations": {"solver_position_iterations": 16},
        "rest window 0.5 s": {"rest_duration_s": 0.5},
        "contact offset 2 mm": {"contact_offset_m": 0.002},
        "sleep threshold 2e-4 m2/s2": {"sleep_threshold_m2_s2": 2.0e-4},
    }
    print(f"\nsweep on {len(seeds)} built-in s1 scenes; recheck: {RECHECK_S:g} s with dt 1/500 s and friction 0.5")
    for label, changes in variants.items():
        c = config.with_updates(settle={**config.settle.model_dump(), **changes})
        pipeline, settled, dropped, settle_s, settle_cpu_s = scenes_of(c, seeds, registry)
        n, total = moved(pipeline, settled, {"timestep_s": 1.0 / 500.0, "friction": 0.5})
        kept = sum(len(sc.models) for sc in settled)
        removed = sum(len(sc.models) for sc in dropped) - kept
        rest = sum(sc.document.settle.at_rest for sc in settled)
        print(f"  {label:<46} settle {settle_s:.3f} s/scene (CPU {settle_cpu_s:.3f}), at rest {rest}/{len(seeds)}, removed {removed}, moved > 5 mm {n}/{total} ({100 * n / total:.1f} %)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--builtin", type=int, default=20, help="built-in scenes")
    parser.add_argument("--household", type=int, default=10, help="household (YCB) scenes; 0 skips them")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--objects-per-scene", type=int, default=None, help="ask for exactly this many objects (default: s1's 10-20)")
    parser.add_argument("--builtin-pieces", default="merged-1", help="comma-separated collision models of the built-in objects to run (parts, merged-1)")
    parser.add_argument("--sweep", action="store_true", help="time solver settings on the built-in scenes instead")
    args = parser.parse_args()

    import sapien

    from biggrasp.pipeline import PipelineConfig, objects_config
    from biggrasp.plugin_manager import load_registry

    registry = load_registry()
    config = PipelineConfig.for_scenario("s1")
    if args.objects_per_scene:
        config = config.with_updates(clutter={**config.clutter.model_dump(), "min_objects": args.objects_per_scene, "max_objects": args.objects_per_scene})
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores; sapien {sapien.__version__}; "
          f"settle: dt {config.settle.timestep_s:g} s, {config.settle.solver_position_iterations}+{config.settle.solver_velocity_iterations} TGS iterations, "
          f"friction {config.settle.friction}, rest < {config.settle.rest_linear_speed_m_s * 1000:g} mm/s and {config.settle.rest_angular_speed_rad_s} rad/s "
          f"over {config.settle.rest_duration_s} s, limit {config.settle.max_duration_s} s")
    seeds = list(range(args.seed, args.seed + args.builtin))
    if args.sweep:
        sweep(config, seeds, registry)
        return
    if args.builtin:
        for pieces in args.builtin_pieces.split(","):
            decomposition = {**config.settle.decomposition.model_dump(), "builtin_pieces": pieces}
            report(f"built-in objects, collision pieces '{pieces}'", config.with_updates(settle={**config.settle.model_dump(), "decomposition": decomposition}), seeds, registry)
    if args.household:
        household = config.with_updates(objects=objects_config("household").model_dump(mode="json"))
        report("household (YCB) objects", household, list(range(args.seed, args.seed + args.household)), registry)


if __name__ == "__main__":
    main()
