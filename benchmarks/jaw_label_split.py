"""The parallel jaw's label call per scene, split into its kernel call and the host work around it, for the
labelling as it is and as it was (used by bench_grippers.py --labels).

New: `JawContactModel.label`: each pixel's yaw-0 frame made on the host, every yaw's frame by the kernel's
threads (`evaluate_jaw_yaws`), the grasp kernel and the wrench-resistance kernel on the model's device
(`plugins/jaw/quality.py`), `GraspPoses` and `GraspResults` for each pixel's best yaw only. Old:
`plugins/jaw/reference.label_reference`, the labelling before that change: every yaw's frame from its repeated
axis, `GraspResults` of every yaw, `wrench_resistance` on them in NumPy. Both are run alternately on the same view
(old, new, old, new, ...), each from the scene alone (the height field included), and their maps compared.

Columns: label, the whole call (median of the repeats); field, the jaw's height field alone (ray casting on the
model's device, walls on the host); kernel, the launcher alone on the label's poses and field (old:
`evaluate_jaws` of every yaw's host-made pose; new: `evaluate_jaw_yaws` with the quality kernel; poses in, results
out); host, label - field - kernel: what runs on the host around them (approach axes, frames, results, the quality
on the host for old, maps).
"""

from __future__ import annotations

import statistics

import numpy as np

from timing import wall_s

HEADER = (f"{'seed':>4} {'pixels':>7} {'poses':>8} {'path':>4} {'label s':>8} {'field s':>8} {'kernel s':>8} {'host s':>8}"
          f" {'old/new label':>13} {'old/new host':>12} {'maps':>9}")


def label_split(model, pipeline, seeds, repeats: int) -> list[str]:
    """Table rows (HEADER) of the old and new label call on the scenes `seeds` of `pipeline`, on `model.device`."""
    from biggrasp.grasps import approach_frames
    from biggrasp.plugins.jaw.kernel import evaluate_jaw_yaws, evaluate_jaws
    from biggrasp.plugins.jaw.model import scene_heightfield
    from biggrasp.plugins.jaw.quality import ObjectLoads
    from biggrasp.plugins.jaw.reference import label_reference
    from biggrasp.plugins.jaw.rules import yaw_angles
    from biggrasp.quality import QualityContext

    rows, totals = [], {"old": np.zeros(4), "new": np.zeros(4)}
    for seed in seeds:
        scene = pipeline.scene(seed)
        view = pipeline.render(scene)
        points = view.points_world()[view.mask]
        axes = model.approach(view, points, view.object_ids[view.mask])
        poses = model.poses(points, axes)
        context = QualityContext.of(view, scene, np.zeros((0, 2)))
        loads = ObjectLoads.of(context.masses_kg, context.centres_m)
        field = scene_heightfield(scene, model.spec, model.bank)
        paths = {"old": lambda: label_reference(model, view, scene), "new": lambda: model.label(view, scene)}
        frames, yaw = approach_frames(axes), yaw_angles(model.spec.angles)
        kernels = {"old": lambda: evaluate_jaws(field, poses.position, poses.rotation, model.spec, model.device),
                   "new": lambda: evaluate_jaw_yaws(field, points, frames, yaw, model.spec, model.device, loads=loads)}
        maps = {name: fn() for name, fn in paths.items()}  # warm: kernels compiled and loaded
        same = all(np.array_equal(maps["old"].maps[k], maps["new"].maps[k]) for k in maps["new"].maps)
        times: dict[str, dict[str, list[float]]] = {n: {"label": [], "field": [], "kernel": []} for n in paths}
        for _ in range(repeats):
            for name in ("old", "new"):
                times[name]["label"].append(wall_s(paths[name]))
                times[name]["field"].append(wall_s(lambda: scene_heightfield(scene, model.spec, model.bank)))
                times[name]["kernel"].append(wall_s(kernels[name]))
        split = {}
        for name in ("old", "new"):
            label, fld, kern = (statistics.median(times[name][k]) for k in ("label", "field", "kernel"))
            split[name] = (label, fld, kern, label - fld - kern)
            totals[name] += split[name]
        for name in ("old", "new"):
            label, fld, kern, host = split[name]
            line = f"{seed:4d} {int(view.mask.sum()):7d} {len(poses):8d} {name:>4} {label:8.3f} {fld:8.3f} {kern:8.3f} {host:8.3f}"
            if name == "new":
                line += (f" {split['old'][0] / label:12.2f}x {split['old'][3] / host:11.2f}x"
                         f" {'identical' if same else 'DIFFER':>9}")
            rows.append(line)
    for name in ("old", "new"):
        label, fld, kern, host = totals[name] / len(seeds)
        line = f"{'mean':>4} {'':>7} {'':>8} {name:>4} {label:8.3f} {fld:8.3f} {kern:8.3f} {host:8.3f}"
        if name == "new":
            o = totals["old"] / len(seeds)
            line += f" {o[0] / label:12.2f}x {o[3] / host:11.2f}x"
        rows.append(line)
    return rows
