"""Drops: the Warp drop kernel against the plain NumPy drop, side by side, on the same drops.

    python benchmarks/bench_drop.py [--scenes 8] [--objects 20]

Generates s1 scenes of `--objects` built-in objects with the stacked-clutter generator (after a few warm-up
scenes, so footprints are cached and the kernel compiled). At every drop the generator makes, the table as it
is then is dropped on by both: the kernel (`TableHeightField.drop`, block bounds, support test in the
kernel) and the reference (`scene.drop_reference`: every cell, `np.unique`, a float64 mean, Qhull). Prints
microseconds per drop of each and their ratio, and how many drops disagreed: the lift and contacts must not,
the support answer only where the mass centre lies within 1e-9 m of the margin. Nothing is asserted.
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scenes", type=int, default=8)
    parser.add_argument("--objects", type=int, default=20)
    parser.add_argument("--warm-up", type=int, default=4, help="scenes generated before timing")
    args = parser.parse_args()

    from biggrasp.pipeline import PipelineConfig, ScenePipeline
    from biggrasp.plugin_manager import load_registry
    from biggrasp.scene.drop_reference import hull_inside_distance, reference_drop
    from biggrasp.scene.heightmap import TableHeightField

    config = PipelineConfig.for_scenario("s1", clutter={"min_objects": args.objects, "max_objects": args.objects})
    pipeline = ScenePipeline(config, load_registry())
    generator, objects = pipeline.generator, pipeline.object_set
    for seed in range(args.warm_up):
        generator.generate(objects, seed)

    seconds = {"kernel": 0.0, "numpy": 0.0}
    counts = {"drops": 0, "cells": 0, "contacts_differ": 0, "support_differs": 0, "support_on_margin": 0}
    kernel_drop = TableHeightField.drop

    def both(table, fp, yaw, xy, clearance_m, contact_tol_m, support_margin_m):
        t0 = time.perf_counter()
        drop = kernel_drop(table, fp, yaw, xy, clearance_m, contact_tol_m, support_margin_m)
        t1 = time.perf_counter()
        ref = reference_drop(table, fp, yaw, xy, clearance_m, contact_tol_m, support_margin_m)
        t2 = time.perf_counter()
        seconds["kernel"] += t1 - t0
        seconds["numpy"] += t2 - t1
        counts["drops"] += 1
        counts["cells"] += len(fp.cells_bottom)
        same = drop.inside_table == ref.inside_table and drop.z == ref.z and np.array_equal(drop.contact_xy, ref.contact_xy)
        counts["contacts_differ"] += not same
        if drop.centre_supported != ref.centre_supported:
            on_margin = abs(hull_inside_distance(ref.contact_xy, np.asarray(xy)) - support_margin_m) <= 1e-9
            counts["support_on_margin" if on_margin else "support_differs"] += 1
        return drop

    # The generator builds its table inside `generate`; its drops go through `both` for this run only.
    TableHeightField.drop = both
    try:
        for seed in range(1000, 1000 + args.scenes):
            generator.generate(objects, seed)
    finally:
        TableHeightField.drop = kernel_drop

    n = counts["drops"]
    kernel_us, numpy_us = seconds["kernel"] / n * 1e6, seconds["numpy"] / n * 1e6
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores; one process")
    print(f"{args.scenes} scenes of {args.objects} objects asked: {n} drops, {n / args.scenes:.0f} per scene, "
          f"{counts['cells'] / n:.0f} footprint cells per drop on average")
    print(f"kernel (block bounds, support in the kernel): {kernel_us:8.1f} us per drop")
    print(f"NumPy reference (every cell, Qhull):         {numpy_us:8.1f} us per drop")
    print(f"ratio NumPy / kernel: {numpy_us / kernel_us:.2f}")
    print(f"drops whose lift or contacts differ: {counts['contacts_differ']}; support answer differs: "
          f"{counts['support_differs']} (and {counts['support_on_margin']} with the centre on the margin)")


if __name__ == "__main__":
    main()
