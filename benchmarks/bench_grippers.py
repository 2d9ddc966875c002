"""Grasps per second of the suction cup's and the parallel jaw's Warp kernels beside the chameleon's, against
their NumPy references.

    python benchmarks/bench_grippers.py [--scenes 3] [--reference-grasps 300] [--repeats 3] [--settle none] [--device cpu|cuda]
                                        [--stages] [--stages-batch 1000000] [--objects builtin|household|DIR] [--labels N]

For stacked 240 x 240 scenes of the built-in objects (scenario s1, settled unless --settle none), per scene
and gripper, on the foreground pixels with each gripper's own label poses (the chameleon and the cup along
the smoothed surface normal, the jaw straight down at each of its 18 yaws, so its grasps are pixel-angles):
  - the kernel on every pose (median of the repeats) on the CPU, whose Warp launches are single-threaded,
    so the rate is per core;
  - the NumPy reference on a random subset of the same poses;
  - with --device cuda, the kernel on the GPU for the scene's poses and for a batch of 1 M poses drawn from
    them (timings include the copies of the height field, the poses and the results, and the checks of the poses:
    in NumPy for the chameleon, in the kernel for the cup and the jaw).
Prints grasps/s and the kernel/reference ratio side by side, and each gripper's total over the scenes.
With --device cuda (on that device) and with --stages (on the CPU), a per-stage table of one whole suction and
jaw call for a batch of --stages-batch poses drawn from the first scene's: pose checks, poses in, outputs,
field in, kernel, results out, for the launcher as it is and for its host work before the kernel read and
checked its own poses (the old path, run alternately on the same poses; see launch_stages.py), the ratio of
their host work, then the contact model's GraspResults assembly and GraspPoses' orthonormality check.
With --labels N, a last table times the jaw's whole label call on N scenes (seeds 0..N-1) on --device, split into
its height field, its kernel call and the host work around them, for the labelling as it is and as it was (the
host's wrench resistance of every yaw), run alternately, and says whether their maps are identical (see
jaw_label_split.py); --scenes 0 skips the tables before it.
Targets (not asserted): suction >= 50 k grasps/s and jaw >= 20 k pixel-angles/s per core; >= 10 M/s on one H100.
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time

import numpy as np
from jaw_label_split import HEADER, label_split
from launch_stages import compare, stage_header
from timing import kernel_s, wall_s


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scenes", type=int, default=3)
    parser.add_argument("--reference-grasps", type=int, default=300)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--settle", choices=("physx", "none"), default="physx")
    parser.add_argument("--device", default="cpu", help="cpu, or cuda to time the GPU as well")
    parser.add_argument("--grippers", default="chameleon_dhef,suction,jaw")
    parser.add_argument("--stages", action="store_true", help="the per-stage table of a whole suction and jaw call on the CPU too")
    parser.add_argument("--stages-batch", type=int, default=1_000_000, help="poses in the per-stage table's batch")
    parser.add_argument("--objects", default="builtin", help="builtin, household, adversarial or a folder of meshes")
    parser.add_argument("--labels", type=int, default=0, help="scenes of the jaw's label-call table (0: none)")
    args = parser.parse_args()

    import warp as wp

    from biggrasp.grasps import GraspPoses
    from biggrasp.pipeline import PipelineConfig, ScenePipeline, objects_config
    from biggrasp.plugin_manager import load_registry
    from biggrasp.plugins.chameleon_dhef.kernel import evaluate_grasps
    from biggrasp.plugins.chameleon_dhef.model import scene_heightfield as chameleon_field
    from biggrasp.plugins.chameleon_dhef.reference import evaluate_grasps_reference
    from biggrasp.plugins.jaw.kernel import evaluate_jaws
    from biggrasp.plugins.jaw.model import jaw_results
    from biggrasp.plugins.jaw.model import scene_heightfield as jaw_field
    from biggrasp.plugins.jaw.reference import evaluate_jaws_reference
    from biggrasp.plugins.suction.kernel import evaluate_cups
    from biggrasp.plugins.suction.model import cup_results
    from biggrasp.plugins.suction.model import scene_heightfield as suction_field
    from biggrasp.plugins.suction.reference import evaluate_cups_reference

    wp.init()
    gpu = args.device.startswith("cuda")
    if gpu and not wp.is_cuda_available():
        raise SystemExit("--device cuda: no CUDA device here")
    registry = load_registry()
    names = args.grippers.split(",")
    models = {n: registry.gripper(n).contact_model(registry.gripper(n).spec_model(), "cpu") for n in names}

    def kernel(name, field, poses, device):
        spec = models[name].spec
        if name == "chameleon_dhef":
            return evaluate_grasps(field, poses.position, poses.approach, spec, device)
        if name == "suction":
            return evaluate_cups(field, poses.position, poses.rotation, spec, device)
        return evaluate_jaws(field, poses.position, poses.rotation, spec, device)

    def reference(name, field, poses):
        spec = models[name].spec
        if name == "chameleon_dhef":
            return evaluate_grasps_reference(field, poses.position, poses.approach, spec)
        if name == "suction":
            return evaluate_cups_reference(field, poses.position, poses.rotation, spec)
        return evaluate_jaws_reference(field, poses.position, poses.rotation, spec)

    fields = {"chameleon_dhef": lambda sc, bank: chameleon_field(sc.geometry(bank), sc.table_size_m, models["chameleon_dhef"].spec),
              "suction": lambda sc, bank: suction_field(sc, models["suction"].spec, bank),
              "jaw": lambda sc, bank: jaw_field(sc, models["jaw"].spec, bank)}

    print(f"# {platform.platform()}; {platform.processor() or platform.machine()}; warp {wp.__version__}; devices cpu" + (f", {args.device}" if gpu else ""))
    config = PipelineConfig.for_scenario("s1", settle={"engine": args.settle}, objects=objects_config(args.objects).model_dump(mode="json"))
    pipeline = ScenePipeline(config, registry)
    rng = np.random.default_rng(0)
    header = f"{'seed':>4} {'gripper':>14} {'pixels':>7} {'grasps':>8} {'field ms':>8} {'poses ms':>8} {'warp cpu grasps/s':>17} {'numpy grasps/s':>14} {'warp/numpy':>10}"
    print(header + (f" {'cuda scene/s':>13} {'cuda 1M/s':>13} {'kernel 1M/s':>13}" if gpu else ""))
    totals = {n: [0, 0.0, 0, 0.0, 0.0] for n in names}
    stage_devices = (["cpu"] if args.stages else []) + ([args.device] if gpu else [])
    staged = {"suction": (evaluate_cups, cup_results), "jaw": (evaluate_jaws, jaw_results)}
    stage_lines: dict[str, list[str]] = {d: [] for d in stage_devices}
    for seed in range(args.scenes):
        scene = pipeline.scene(seed)
        view = pipeline.render(scene)
        points = view.points_world()[view.mask]
        objects = view.object_ids[view.mask]
        for name in names:
            model = models[name]
            t0 = time.perf_counter()
            field = fields[name](scene, pipeline.bank)
            field_s = time.perf_counter() - t0
            t0 = time.perf_counter()
            axes = model.approach(view, points, objects)
            poses = model.poses(points, axes) if name == "jaw" else GraspPoses.from_approach(points, axes)
            poses_s = time.perf_counter() - t0
            kernel(name, field, poses.take(np.arange(min(10, len(poses)))), "cpu")  # compile / load the kernel
            warp_s = statistics.median(wall_s(lambda: kernel(name, field, poses, "cpu")) for _ in range(args.repeats))
            pick = rng.choice(len(poses), size=min(args.reference_grasps, len(poses)), replace=False)
            ref_s = wall_s(lambda: reference(name, field, poses.take(pick)))
            totals[name][0] += len(poses)
            totals[name][1] += warp_s
            line = (f"{seed:4d} {name:>14} {len(points):7d} {len(poses):8d} {1000 * field_s:8.1f} {1000 * poses_s:8.1f} {len(poses) / warp_s:17,.0f} "
                    f"{len(pick) / ref_s:14,.0f} {(len(poses) / warp_s) / (len(pick) / ref_s):9.1f}x")
            if gpu:
                kernel(name, field, poses, args.device)
                batch = poses.take(rng.integers(len(poses), size=1_000_000))
                scene_s = statistics.median(wall_s(lambda: kernel(name, field, poses, args.device)) for _ in range(args.repeats))
                batch_s = statistics.median(wall_s(lambda: kernel(name, field, batch, args.device)) for _ in range(args.repeats))
                launch_s = statistics.median(kernel_s(lambda: kernel(name, field, batch, args.device)) for _ in range(args.repeats))
                totals[name][2] += 1_000_000
                totals[name][3] += batch_s
                totals[name][4] += launch_s
                line += f" {len(poses) / scene_s:13,.0f} {1_000_000 / batch_s:13,.0f} {1_000_000 / launch_s:13,.0f}"
            print(line, flush=True)
            if seed == 0 and name in staged and stage_devices:
                batch = poses.take(rng.integers(len(poses), size=args.stages_batch))
                for device in stage_devices:
                    stage_lines[device] += compare(name, field, batch, model.spec, device, *staged[name], args.repeats)
    if args.labels:
        jaw = registry.gripper("jaw")
        print(f"jaw label call per scene on {args.device}, {args.objects} s1 scenes (median of {args.repeats}; old: every yaw's "
              "results scored on the host):")
        print(HEADER)
        print("\n".join(label_split(jaw.contact_model(jaw.spec_model(), args.device), pipeline, range(args.labels), args.repeats)), flush=True)
    for name, (n, s, nb, sb, kb) in totals.items():
        if not n:
            continue
        unit = "pixel-angles" if name == "jaw" else "grasps"
        print(f"all scenes, {name}: {n:,} {unit} in {s:.3f} s on one CPU core: {n / s:,.0f} {unit}/s"
              + (f"; {args.device}: {nb / sb:,.0f} {unit}/s in batches of 1 M, the kernel alone {nb / kb:,.0f} {unit}/s" if gpu else ""))
    for device, lines in stage_lines.items():
        if lines:
            print(stage_header(args.stages_batch, device, args.repeats))
            print("\n".join(lines))
    if args.scenes:
        print("field ms: the gripper's height field with its walls (CPU ray casting, once per scene and gripper); poses ms: approach axes")
        print("(smoothed normals) and frames of every pose; grasps/s: the kernel on every pose (Warp, median of repeats) and the NumPy")
        print("reference on a random subset of the same poses. cuda: scene/s and 1M/s time the whole call (the poses' shape checks,")
        print("copies to and from the GPU, launch; suction and jaw check the poses' values in the kernel); kernel 1M/s times the kernel's")
        print("launches alone with CUDA events. Stage tables: see launch_stages.py.")


if __name__ == "__main__":
    main()
