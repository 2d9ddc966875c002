"""Versions of the chameleon kernel module side by side in one run: grasps/s, the ratios, and bit-for-bit checks.

    git show REV:plugins/chameleon_dhef/kernel.py > /tmp/old_kernel.py
    python benchmarks/bench_chameleon_versions.py --baseline /tmp/old_kernel.py [OTHER_kernel.py ...] --device cuda [--grasps 1000000] [--layout split]
        [--baseline-heightfield /tmp/old_heightfield.py]

Each baseline module is built from its file (as `cuda_build.py --source` does), beside this checkout's
`biggrasp.plugins.chameleon_dhef.kernel`. A baseline compiles this checkout's height-field sampler, unless
`--baseline-heightfield` names another version of `core/render/heightfield.py` (`git show
REV:core/render/heightfield.py > /tmp/old_heightfield.py`): each baseline then uses its sampling functions. All label the same batch: `--grasps` foreground pixels of one unsettled
s1 scene drawn with replacement (or in image order, repeated, with `--order pixels`, as labels take them), along the
smoothed normal and straight down, in `--layout` (each device's default if omitted). They are timed alternately, so
that all see the same clocks: on CUDA the kernels alone (CUDA events), on the CPU the whole call. It prints grasps/s
of each, how many times faster this checkout is than each baseline, whether the results are the same bit for bit as
this checkout's, and on CUDA each kernel's time per million grasps in each version.
"""

from __future__ import annotations

import argparse
import importlib.util
import re
import statistics
import sys
import tempfile
from pathlib import Path

import numpy as np
from chameleon_scene import chameleon_scene, s1_pipeline
from timing import kernel_s, wall_s

_KERNEL_NAME = re.compile(r"^forward kernel (\w+)_[0-9a-f]{8}$")


def _load(path: str, index: int):
    spec = importlib.util.spec_from_file_location(f"baseline{index}_{Path(path).stem}", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


_SAMPLER_IMPORT = "from biggrasp.render.heightfield import FieldArrays, HeightField, sample_field, sample_field_slope"


def _with_sampler(path: str, heightfield_path: str, folder: Path) -> str:
    """A copy of the kernel file `path` in `folder` whose height-field sampler is the one in `heightfield_path`
    (its Warp functions, pasted in over this checkout's `FieldArrays`, which the kernels are given); a file,
    because Warp reads every function's source back from its file."""
    kernel = Path(path).read_text()
    source = Path(heightfield_path).read_text()
    if _SAMPLER_IMPORT not in kernel:
        raise SystemExit(f"{path} does not import the sampler as `{_SAMPLER_IMPORT}`")
    sampler = source[source.index("@wp.func") : source.index("\ndef ", source.rindex("def sample_field_slope("))]
    imports = "from biggrasp.render.heightfield import CROSSING_HI, CROSSING_LO, FieldArrays, HeightField"
    at = kernel.index("\n\n", kernel.index(_SAMPLER_IMPORT)) + 2
    copied = kernel[:at].replace(_SAMPLER_IMPORT, imports) + f"# The sampler of {heightfield_path}.\n" + sampler + "\n\n" + kernel[at:]
    folder.mkdir(parents=True, exist_ok=True)
    out = folder / Path(path).name
    out.write_text(copied)
    return str(out)


def _per_kernel_s(fn) -> dict[str, float]:
    """Seconds each CUDA kernel launched by `fn()` ran, by kernel name (CUDA events)."""
    import warp as wp

    wp.timing_begin(cuda_filter=wp.TIMING_KERNEL)
    fn()
    seconds: dict[str, float] = {}
    for record in wp.timing_end():
        m = _KERNEL_NAME.match(record.name)
        name = m.group(1) if m else record.name
        seconds[name] = seconds.get(name, 0.0) + record.elapsed / 1000.0
    return seconds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--baseline", required=True, nargs="+", help="the other versions' kernel.py files")
    parser.add_argument("--baseline-heightfield", default=None, help="an older core/render/heightfield.py whose sampler the baselines use")
    parser.add_argument("--device", default="cuda")
    parser.add_argument("--grasps", type=int, default=1_000_000)
    parser.add_argument("--layout", choices=("split", "fused"), default=None)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0, help="the scene's seed")
    parser.add_argument("--order", choices=("drawn", "pixels"), default="drawn",
                        help="drawn: pixels drawn at random with replacement; pixels: the scene's pixels in image order, repeated (as labels take them)")
    args = parser.parse_args()

    import warp as wp

    from biggrasp.plugins.chameleon_dhef import kernel as this
    from biggrasp.plugins.chameleon_dhef.spec import ChameleonSpec

    wp.init()
    cuda = not wp.get_device(args.device).is_cpu
    names = [Path(path).stem for path in args.baseline]
    names = [f"{name}#{k}" if names.count(name) > 1 else name for k, name in enumerate(names)]
    folder = Path(tempfile.mkdtemp(prefix="bench_chameleon_versions_"))
    paths = [_with_sampler(path, args.baseline_heightfield, folder / str(k)) if args.baseline_heightfield else path for k, path in enumerate(args.baseline)]
    versions = {name: _load(path, k) for k, (name, path) in enumerate(zip(names, paths))}
    versions["this"] = this
    spec = ChameleonSpec()
    inputs = chameleon_scene(s1_pipeline("none"), args.seed, spec)
    field, points, normal = inputs.field, inputs.points, inputs.normal
    if args.order == "drawn":
        batch = np.random.default_rng(0).integers(len(points), size=args.grasps)
    else:
        batch = np.arange(args.grasps) % len(points)
    points = points[batch]
    modes = {"normal": normal[batch], "vertical": np.tile(np.float32([0.0, 0.0, 1.0]), (args.grasps, 1))}
    timer = kernel_s if cuda else wall_s
    what = "kernels alone (CUDA events)" if cuda else "whole call (wall clock)"
    print(f"# warp {wp.__version__}, {wp.get_device(args.device).name}; {args.grasps:,} grasps ({args.order}) of an unsettled s1 scene (seed {args.seed}, "
          f"{len(inputs.points):,} pixels); layout {args.layout or 'default'}; {what}, medians of {args.repeats}; baselines {', '.join(args.baseline)}"
          + (f" with the sampler of {args.baseline_heightfield}" if args.baseline_heightfield else ""))
    for mode, axes in modes.items():
        run = {name: (lambda m=m: m.evaluate_grasps(field, points, axes, spec, args.device, args.layout)) for name, m in versions.items()}
        results = {name: fn() for name, fn in run.items()}  # compile, load, warm up
        seconds: dict[str, list[float]] = {name: [] for name in run}
        for _ in range(args.repeats):
            for name, fn in run.items():
                seconds[name].append(timer(fn))
        this_s = statistics.median(seconds["this"])
        print(f"{mode:>8}: this {args.grasps / this_s:,.0f} grasps/s")
        for name in names:
            base_s = statistics.median(seconds[name])
            same = all(np.array_equal(v, getattr(results["this"], k)) for k, v in vars(results[name]).items())
            print(f"{'':>10}{name} {args.grasps / base_s:,.0f} grasps/s, this/{name} {base_s / this_s:.3f}x, same bit for bit: {'yes' if same else 'NO'}")
        if cuda:
            for name, fn in run.items():
                per = _per_kernel_s(fn)
                print(f"{'':>10}{name} ms per 1 M grasps: " + ", ".join(f"{k.strip('_')} {1e9 * v / args.grasps:.1f}" for k, v in per.items()))


if __name__ == "__main__":
    main()
