"""The chameleon's grasps computed in the order given and in spatial order, side by side, for batches in image
order and drawn at random.

    python benchmarks/bench_grasp_order.py --device cuda [--grasps 1000000] [--repeats 5] [--seed 0]

One unsettled s1 scene's foreground pixels, along the smoothed normal and straight down: ``scene`` (each pixel
once, in image order: what labelling the scene evaluates), and three batches of `--grasps`: ``pixels`` (image
order, repeated), ``drawn`` (pixels drawn at random with replacement, so a batch repeats each pixel about
grasps / pixels times, and sorted copies of one pixel run side by side) and ``jittered`` (drawn, each point
then moved by up to half a pixel's spacing in x and y: no two grasps alike, though a million of them on one
scene lie far closer together than its pixels). Each batch is evaluated with
``order="given"`` and ``order="spatial"`` (`biggrasp.grasp_order`: sorted by the Z-order of the points' cells
on the height field, results put back), alternately. Printed per batch and mode: grasps/s of the kernels
alone (CUDA events of every Warp kernel, the spatial order's own kernels included, plus the key sort, timed
apart with events since it is no Warp kernel), of the whole call (wall clock: copies and checks), and whether
both orders give the same results bit for bit. On the CPU both times are the whole call's wall clock.
"""

from __future__ import annotations

import argparse
import statistics

import numpy as np
from chameleon_scene import chameleon_scene, s1_pipeline
from timing import kernel_s, wall_s


def _sort_s(field, points: np.ndarray, device: str, repeats: int) -> float:
    """Median seconds of the spatial order's key sort on `device` (events), for these points."""
    import warp as wp

    from biggrasp.grasp_order import spatial_order

    wp_points = wp.array(points, dtype=wp.vec3, device=device)
    spatial_order(wp_points, field.origin_xy, field.cell_m, field.height.shape)  # warm up
    times = []
    for _ in range(repeats):
        start, end = wp.Event(device, enable_timing=True), wp.Event(device, enable_timing=True)
        wp.record_event(start)
        spatial_order(wp_points, field.origin_xy, field.cell_m, field.height.shape)
        wp.record_event(end)
        wp.synchronize_device(device)
        times.append(wp.get_event_elapsed_time(start, end) / 1000.0)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--grasps", type=int, default=1_000_000)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    import warp as wp

    from biggrasp.plugins.chameleon_dhef.kernel import evaluate_grasps
    from biggrasp.plugins.chameleon_dhef.spec import ChameleonSpec

    wp.init()
    cuda = not wp.get_device(args.device).is_cpu
    spec = ChameleonSpec()
    inputs = chameleon_scene(s1_pipeline("none"), args.seed, spec)
    field, n = inputs.field, len(inputs.points)
    rng = np.random.default_rng(0)
    drawn = rng.integers(n, size=args.grasps)
    spacing = float(np.median(np.linalg.norm(np.diff(inputs.points[:, :2], axis=0), axis=1)))  # neighbours along a row
    jitter = np.zeros((args.grasps, 3), np.float32)
    jitter[:, :2] = rng.uniform(-0.5 * spacing, 0.5 * spacing, (args.grasps, 2))
    batches = {"scene": (np.arange(n), None), "pixels": (np.arange(args.grasps) % n, None), "drawn": (drawn, None), "jittered": (drawn, jitter)}
    print(f"# warp {wp.__version__}, {wp.get_device(args.device).name}; {args.grasps:,} grasps of an unsettled s1 scene (seed {args.seed}, "
          f"{n:,} pixels, {1000 * spacing:.2f} mm apart); medians of {args.repeats}, orders alternating")
    print(f"{'batch':<9} {'mode':<9} {'order':<8} {'kernels grasps/s' if cuda else '':>18} {'whole call grasps/s':>20}  same")
    for batch, (index, shift) in batches.items():
        count = len(index)
        points = inputs.points[index] + (0.0 if shift is None else shift)
        for mode, axes in (("normal", inputs.normal[index]), ("vertical", inputs.vertical[index])):
            run = {order: (lambda o=order: evaluate_grasps(field, points, axes, spec, args.device, order=o)) for order in ("given", "spatial")}
            results = {order: fn() for order, fn in run.items()}  # compile, load, warm up
            same = all(np.array_equal(v, getattr(results["spatial"], k)) for k, v in vars(results["given"]).items())
            kernels: dict[str, list[float]] = {order: [] for order in run}
            whole: dict[str, list[float]] = {order: [] for order in run}
            for _ in range(args.repeats):
                for order, fn in run.items():
                    whole[order].append(wall_s(fn))
                    if cuda:
                        kernels[order].append(kernel_s(fn))
            sort = _sort_s(field, points, args.device, args.repeats) if cuda else 0.0
            for order in run:
                k = ""
                if cuda:
                    k = f"{count / (statistics.median(kernels[order]) + (sort if order == 'spatial' else 0.0)):,.0f}"
                print(f"{batch:<9} {mode:<9} {order:<8} {k:>18} {count / statistics.median(whole[order]):>20,.0f}  {'yes' if same else 'NO'}",
                      flush=True)
        if cuda:
            print(f"{'':<9} key sort alone: {1000 * sort:.3f} ms", flush=True)


if __name__ == "__main__":
    main()
