"""The parallel jaw's label call per scene, split into its kernel call and the host work around it, for the
labelling as it is and as it was (used by bench_grippers.py --labels).

New: `JawContactModel.label`: each pixel's yaw-0 frame made on the host, every yaw's frame by the kernel's
threads, the grasp kernel, the wrench-resistance kernel (`plugins/jaw/quality.py`) and each pixel's best yaw on the
model's device (`best_jaw_yaws`), `GraspPoses` and `GraspResults` for those best yaws only. Old:
`plugins/jaw/reference.label_reference`, the labelling before that change: every yaw's frame from its repeated
axis, `GraspResults` of every yaw, `wrench_resistance` on them in NumPy. Both are run alternately on the same view
(old, new, old, new, ...), each from the scene alone (the height field included), and their maps compared.

Columns (medians over the repeats): label, the whole call; field, the jaw's height field inside it (ray casting on
the model's device, walls on the host); kernel, the launcher inside it (old: `evaluate_jaws` of every yaw's
host-made pose; new: `best_jaw_yaws`; poses in, results out, the device waited for);
host, label - field - kernel of the same call: what runs on the host around them (approach axes, frames, results,
the quality on the host for old, maps). Field and kernel are timed by wrapping the functions the label calls
(`plugins/jaw/model.py`'s names) for the duration of the call.
"""

from __future__ import annotations

import time
from contextlib import contextmanager

import numpy as np

from timing import wall_s

HEADER = (f"{'seed':>4} {'pixels':>7} {'poses':>8} {'path':>4} {'label s':>8} {'field s':>8} {'kernel s':>8} {'host s':>8}"
          f" {'old/new label':>13} {'old/new host':>12} {'maps':>9}")


@contextmanager
def timed_calls(module, names: tuple[str, ...], seconds: dict[str, float]):
    """While inside, every call of `module`'s functions `names` adds its wall time to ``seconds[name]``."""
    saved = {name: getattr(module, name) for name in names}

    def timed(name, fn):
        def call(*args, **kwargs):
            t0 = time.perf_counter()
            out = fn(*args, **kwargs)
            seconds[name] = seconds.get(name, 0.0) + time.perf_counter() - t0
            return out

        return call

    for name, fn in saved.items():
        setattr(module, name, timed(name, fn))
    try:
        yield
    finally:
        for name, fn in saved.items():
            setattr(module, name, fn)


def label_split(model, pipeline, seeds, repeats: int) -> list[str]:
    """Table rows (HEADER) of the old and new label call on the scenes `seeds` of `pipeline`, on `model.device`."""
    import biggrasp.plugins.jaw.model as jaw_model
    from biggrasp.plugins.jaw.reference import label_reference

    rows, totals = [], {"old": np.zeros(4), "new": np.zeros(4)}
    for seed in seeds:
        scene = pipeline.scene(seed)
        view = pipeline.render(scene)
        paths = {"old": lambda: label_reference(model, view, scene), "new": lambda: model.label(view, scene)}
        maps = {name: fn() for name, fn in paths.items()}  # warm: kernels compiled and loaded
        same = all(np.array_equal(maps["old"].maps[k], maps["new"].maps[k]) for k in maps["new"].maps)
        times: dict[str, list[tuple[float, float, float, float]]] = {n: [] for n in paths}
        for _ in range(repeats):
            for name in ("old", "new"):
                seconds: dict[str, float] = {}
                with timed_calls(jaw_model, ("scene_heightfield", "evaluate_jaws", "best_jaw_yaws"), seconds):
                    label = wall_s(paths[name])
                fld = seconds.get("scene_heightfield", 0.0)
                kern = seconds.get("evaluate_jaws", 0.0) + seconds.get("best_jaw_yaws", 0.0)
                times[name].append((label, fld, kern, label - fld - kern))
        split = {name: np.median(np.array(times[name]), axis=0) for name in paths}
        for name in ("old", "new"):
            totals[name] += split[name]
            label, fld, kern, host = split[name]
            line = f"{seed:4d} {int(view.mask.sum()):7d} {int(view.mask.sum()) * model.spec.angles:8d} {name:>4} {label:8.3f} {fld:8.3f} {kern:8.3f} {host:8.3f}"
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
