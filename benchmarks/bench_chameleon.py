"""Chameleon pad labels: grasps per second of the Warp kernel against the NumPy reference, both approaches.

    python benchmarks/bench_chameleon.py [--scenes 3] [--reference-grasps 300] [--repeats 3] [--settle none]

For stacked 240 x 240 scenes of the built-in objects (scenario s1, settled unless --settle none), it times
on this machine's CPU (Warp launches are single-threaded there, so this is one core), per scene:
  - field: the height field with its walls (ray-cast once per scene),
  - axes: the approach axes of every foreground pixel (the smoothed normals of the view),
  - the Warp kernel on every foreground pixel, along the smoothed normal ("normal") and straight down
    ("vertical", the paper's evaluation), median of the repeats,
  - the NumPy reference on a random subset of the same pixels and axes (it is much slower),
and prints grasps/s and the kernel/reference ratio side by side, with the CPU's default (fused) layout
and, beside it, the split one. With CUDA it also times the kernel there in its default (split) layout, for the
scene's pixels and for a batch of 1 M grasps drawn from them, and the kernels alone on that batch in both
layouts, checking that the two give the same results bit for bit; the split kernels alone with each of
--chunks grasps per chunk, and each split kernel's share of the time; then the registers and local memory
of each CUDA kernel.

    python benchmarks/bench_chameleon.py --device cuda --scenes 1 --settle none --reference-grasps 100

`--device cuda` stops with an error where there is no CUDA device instead of timing the CPU alone.
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time

import numpy as np
from timing import kernel_s, wall_s

_SPLIT_KERNELS = ("_centre_kernel", "_sample_kernel", "_first_walk_kernel", "_face_kernel", "_second_walk_kernel", "_sum_kernel")


def _kernel_shares(fn) -> dict[str, float]:
    """Seconds each split kernel ran during `fn()` (CUDA events)."""
    import warp as wp

    wp.timing_begin(cuda_filter=wp.TIMING_KERNEL)
    fn()
    shares = dict.fromkeys(_SPLIT_KERNELS, 0.0)
    for record in wp.timing_end():
        for name in _SPLIT_KERNELS:
            if name in record.name:
                shares[name] += record.elapsed / 1000.0
    return shares


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scenes", type=int, default=3)
    parser.add_argument("--reference-grasps", type=int, default=300)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--settle", choices=("physx", "none"), default="physx")
    parser.add_argument("--device", choices=("auto", "cpu", "cuda"), default="auto", help="auto: CUDA too where there is one")
    parser.add_argument("--chunks", default="16384,65536,262144", help="CUDA: grasps per chunk of the split layout to time the 1 M batch with")
    args = parser.parse_args()

    import warp as wp

    from biggrasp.pipeline import PipelineConfig, ScenePipeline
    from biggrasp.plugin_manager import load_registry
    from biggrasp.plugins.chameleon_dhef import kernel as chameleon_kernel
    from biggrasp.plugins.chameleon_dhef.kernel import evaluate_grasps
    from biggrasp.plugins.chameleon_dhef.model import ChameleonContactModel, scene_heightfield
    from biggrasp.plugins.chameleon_dhef.reference import evaluate_grasps_reference
    from biggrasp.plugins.chameleon_dhef.spec import ChameleonSpec

    wp.init()
    if args.device == "cuda" and not wp.is_cuda_available():
        raise SystemExit("--device cuda: no CUDA device")
    devices = ["cpu"] + (["cuda"] if wp.is_cuda_available() and args.device != "cpu" else [])
    print(f"# {platform.platform()}; {platform.processor() or platform.machine()}; warp {wp.__version__}; devices {devices}")
    spec = ChameleonSpec()
    model = ChameleonContactModel(spec)
    config = PipelineConfig.for_scenario("s1", settle={"engine": args.settle})
    pipeline = ScenePipeline(config, load_registry())
    rng = np.random.default_rng(0)
    print(f"{'seed':>4} {'objects':>7} {'grasps':>7} {'field ms':>8} {'axes ms':>7} {'mode':>8} {'warp cpu grasps/s':>17} {'cpu split/s':>11} {'numpy grasps/s':>14} {'warp/numpy':>10}"
          + (f" {'cuda scene/s':>13} {'cuda 1M/s':>13} {'split kern 1M/s':>15} {'fused kern 1M/s':>15} {'split/fused':>11} {'same':>4}" if "cuda" in devices else ""))
    totals = {"normal": [0, 0.0], "vertical": [0, 0.0]}
    chunks = [int(c) for c in args.chunks.split(",")]
    sweeps = []
    for seed in range(args.scenes):
        scene = pipeline.scene(seed)
        view = pipeline.render(scene)
        t0 = time.perf_counter()
        field = scene_heightfield(scene.geometry(pipeline.bank), scene.table_size_m, spec)
        field_s = time.perf_counter() - t0
        points = view.points_world()[view.mask]
        t0 = time.perf_counter()
        normal = model.approach(view, points, view.object_ids[view.mask])
        axes_s = time.perf_counter() - t0
        vertical = np.tile(np.float32([0.0, 0.0, 1.0]), (len(points), 1))
        pick = rng.choice(len(points), size=min(args.reference_grasps, len(points)), replace=False)
        for mode, axes in (("normal", normal), ("vertical", vertical)):
            evaluate_grasps(field, points[:10], axes[:10], spec)  # compile / load the kernel
            warp_s = statistics.median(wall_s(lambda: evaluate_grasps(field, points, axes, spec, "cpu")) for _ in range(args.repeats))
            evaluate_grasps(field, points[:10], axes[:10], spec, layout="split")
            split_s = statistics.median(wall_s(lambda: evaluate_grasps(field, points, axes, spec, "cpu", "split")) for _ in range(args.repeats))
            ref_s = wall_s(lambda: evaluate_grasps_reference(field, points[pick], axes[pick], spec))
            totals[mode][0] += len(points)
            totals[mode][1] += warp_s
            line = (f"{seed:4d} {len(scene.document.objects):7d} {len(points):7d} {1000 * field_s:8.1f} {1000 * axes_s:7.1f} {mode:>8} "
                    f"{len(points) / warp_s:17,.0f} {len(points) / split_s:11,.0f} {len(pick) / ref_s:14,.0f} {(len(points) / warp_s) / (len(pick) / ref_s):9.1f}x")
            if "cuda" in devices:
                batch = rng.integers(len(points), size=1_000_000)
                for layout in chameleon_kernel.LAYOUTS:
                    evaluate_grasps(field, points, axes, spec, "cuda", layout)
                scene_s = statistics.median(wall_s(lambda: evaluate_grasps(field, points, axes, spec, "cuda")) for _ in range(args.repeats))
                batch_s = statistics.median(wall_s(lambda: evaluate_grasps(field, points[batch], axes[batch], spec, "cuda")) for _ in range(args.repeats))
                launch_s = {}
                for _ in range(args.repeats):  # the layouts alternate, so both see the same GPU clocks
                    for layout in chameleon_kernel.LAYOUTS:
                        t = kernel_s(lambda: evaluate_grasps(field, points[batch], axes[batch], spec, "cuda", layout))
                        launch_s.setdefault(layout, []).append(t)
                split_k, fused_k = (statistics.median(launch_s[name]) for name in ("split", "fused"))
                a = evaluate_grasps(field, points[batch], axes[batch], spec, "cuda", "split")
                b = evaluate_grasps(field, points[batch], axes[batch], spec, "cuda", "fused")
                same = all(np.array_equal(v, getattr(b, k)) for k, v in vars(a).items())
                per_chunk = {c: statistics.median(kernel_s(lambda: evaluate_grasps(field, points[batch], axes[batch], spec, "cuda", "split", c)) for _ in range(args.repeats))
                             for c in chunks}
                shares = _kernel_shares(lambda: evaluate_grasps(field, points[batch], axes[batch], spec, "cuda", "split"))
                total = sum(shares.values())
                sweeps.append(f"seed {seed} {mode:>8}, split kernels alone on 1 M grasps: "
                              + ", ".join(f"chunk {c:,} {1_000_000 / t:,.0f}/s" for c, t in per_chunk.items())
                              + "; time per kernel (default chunk): " + ", ".join(f"{k.strip('_')} {100 * v / total:.1f} %" for k, v in shares.items()))
                line += (f" {len(points) / scene_s:13,.0f} {1_000_000 / batch_s:13,.0f} {1_000_000 / split_k:15,.0f} {1_000_000 / fused_k:15,.0f}"
                         f" {fused_k / split_k:10.2f}x {'yes' if same else 'NO':>4}")
            print(line)
    for sweep in sweeps:
        print(sweep)
    for mode, (n, s) in totals.items():
        print(f"all scenes, {mode}: {n:,} grasps in {s:.3f} s on one CPU core: {n / s:,.0f} grasps/s")
    print("field ms: the height field with its walls, ray-cast on the CPU once per scene; axes ms: the smoothed normals of the view;")
    print("grasps/s: evaluate_grasps on the scene's foreground pixels (Warp: all, median of repeats; NumPy: a random subset of the same).")
    print("cpu split/s: the same on the CPU with the split layout (the CPU's default is fused).")
    print("cuda scene/s and 1M/s: the default (split) layout, including the copies of points, axes and results; split/fused kern 1M/s")
    print("time the kernels alone (CUDA events) in each layout; split/fused: how many times faster split is; same: bit-for-bit equal results.")
    if "cuda" in devices:
        for name in (*_SPLIT_KERNELS, "_grasp_kernel"):
            k = getattr(chameleon_kernel, name)
            props = wp.get_cuda_kernel_properties(k, "cuda")
            block, _grid = wp.get_suggested_block_size(k, "cuda")
            print(f"cuda {name}: {props['register_count']} registers and {props['local_memory_size']} B local memory per thread; "
                  f"at most {65536 // max(props['register_count'], 1)} threads per SM by registers; suggested block size {block}")


if __name__ == "__main__":
    main()
