"""Versions of the height-field sampler on the same footing: each pasted into its own copy of one chameleon kernel file.

    git show REV:core/render/heightfield.py > /tmp/old_heightfield.py
    python benchmarks/bench_samplers.py /tmp/old_heightfield.py core/render/heightfield.py /tmp/old_heightfield.py core/render/heightfield.py \
        [--kernel plugins/chameleon_dhef/kernel.py] [--repeats 15] [--seed 0]

`bench_chameleon_versions.py` times a baseline copy against this checkout's installed module, and on this CPU a
copy of the same code can run a few per cent faster or slower than the module it was copied from (where each
function lands in the object code). Here every sampler is compiled the same way, into a copy of the same kernel
file (`--kernel`, this checkout's by default), so only the sampler differs; naming a version twice gives a
control (two copies of the same code) for how far apart equal code lands. Every copy labels every foreground
pixel of one unsettled s1 scene in image order, along the smoothed normal and straight down, on the CPU, the
copies timed one after another `--repeats` times. Other jobs on a shared machine only slow a run down, so the
fastest of the repeats is the figure to compare (the median is printed beside it). It prints grasps/s of each,
its ratio to the first version's fastest, and whether its results equal the first's bit for bit. The kernels
are given this checkout's `FieldArrays` (with its cell quads) whichever sampler reads them.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
from pathlib import Path

import numpy as np
from bench_chameleon_versions import _load, _with_sampler
from chameleon_scene import chameleon_scene, s1_pipeline
from timing import wall_s


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("samplers", nargs="+", help="versions of core/render/heightfield.py (a file may be named more than once)")
    parser.add_argument("--kernel", default=str(Path(__file__).resolve().parents[1] / "plugins" / "chameleon_dhef" / "kernel.py"),
                        help="the kernel file every sampler is pasted into")
    parser.add_argument("--repeats", type=int, default=15)
    parser.add_argument("--seed", type=int, default=0, help="the scene's seed")
    args = parser.parse_args()

    import warp as wp

    from biggrasp.plugins.chameleon_dhef.spec import ChameleonSpec

    wp.init()
    folder = Path(tempfile.mkdtemp(prefix="bench_samplers_"))
    versions = {f"{k}: {path}": _load(_with_sampler(args.kernel, path, folder / str(k)), k) for k, path in enumerate(args.samplers)}
    spec = ChameleonSpec()
    inputs = chameleon_scene(s1_pipeline("none"), args.seed, spec)
    field, points = inputs.field, inputs.points
    n = len(points)
    print(f"# warp {wp.__version__}, CPU; {n:,} grasps (every foreground pixel of an unsettled s1 scene, seed {args.seed}, image order); "
          f"each sampler in a copy of {args.kernel}; whole call (wall clock), the fastest and the median of {args.repeats}")
    for mode, axes in (("normal", inputs.normal), ("vertical", np.tile(np.float32([0.0, 0.0, 1.0]), (n, 1)))):
        results = {name: m.evaluate_grasps(field, points, axes, spec, "cpu") for name, m in versions.items()}  # compile, load, warm up
        first = next(iter(results.values()))
        seconds: dict[str, list[float]] = {name: [] for name in versions}
        for _ in range(args.repeats):
            for name, m in versions.items():
                seconds[name].append(wall_s(lambda m=m: m.evaluate_grasps(field, points, axes, spec, "cpu")))
        base = min(next(iter(seconds.values())))
        for name, times in seconds.items():
            same = all(np.array_equal(v, getattr(first, k)) for k, v in vars(results[name]).items())
            print(f"{mode:>8} {name}: fastest {n / min(times):,.0f} grasps/s ({base / min(times):.3f}x the first), median {n / statistics.median(times):,.0f}; "
                  f"same bits as the first: {'yes' if same else 'NO'}")


if __name__ == "__main__":
    main()
