"""Do the chameleon's labels say a robot can lift the objects? Shares over s1 scenes, per approach.

    python benchmarks/bench_label_stats.py [--objects household] [--scenes 20] [--settle none|physx] [--approach normal|vertical|both]

For each scene of seeds 0..N-1 it labels every foreground pixel and counts, over all visible objects, the
share of object pixels whose grasp seals, the share whose grasp holds (F_z >= 1.5 m g of its target), the
share of objects whose best-quality pixel holds (`biggrasp.label_stats`), and the share of pixels whose grasp
point lies within 0.5 mm of the pixel's own surface point. Prints one JSON line per approach.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--objects", default="household")
    parser.add_argument("--scenes", type=int, default=20)
    parser.add_argument("--settle", choices=("none", "physx"), default="none")
    parser.add_argument("--approach", choices=("normal", "vertical", "both"), default="both")
    args = parser.parse_args()

    from biggrasp.label_stats import stored_label_stats, summarize
    from biggrasp.pipeline import PipelineConfig, ScenePipeline, objects_config
    from biggrasp.plugin_manager import load_registry
    from biggrasp.plugins.chameleon_dhef.model import ChameleonContactModel
    from biggrasp.plugins.chameleon_dhef.spec import ChameleonSpec

    registry = load_registry()
    config = PipelineConfig.for_scenario("s1", settle={"engine": args.settle}).model_dump(mode="json")
    config["objects"] = objects_config(args.objects).model_dump(mode="json")
    pipeline = ScenePipeline(PipelineConfig.parse(config), registry)
    scenes = []
    for seed in range(args.scenes):
        scene = pipeline.scene(seed)
        scenes.append((scene, pipeline.render(scene)))
    for approach in (("normal", "vertical") if args.approach == "both" else (args.approach,)):
        model = ChameleonContactModel(ChameleonSpec(approach=approach))
        rows, near, total, t0 = [], 0, 0, time.perf_counter()
        for scene, view in scenes:
            labels = model.label(view, scene)
            rows += stored_label_stats(labels.maps, labels.mask, view.object_ids, {o.id: o.mass_kg for o in scene.document.objects})
            offset = np.linalg.norm(labels.maps["grasp_point"][:, labels.mask].T - view.points_world()[labels.mask], axis=1)
            near, total = near + int((offset <= 5e-4).sum()), total + len(offset)
        summary = summarize(rows)
        summary.update(objects_set=args.objects, scenes=args.scenes, settle=args.settle, approach=approach,
                       grasp_point_within_0_5mm=near / total, label_seconds=time.perf_counter() - t0)
        print(json.dumps(summary))


if __name__ == "__main__":
    main()
