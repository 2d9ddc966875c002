"""Where the chameleon sampling kernel's work goes: height-field look-ups per root search and bisected drops.

    python benchmarks/chameleon_search_stats.py [--scenes 1] [--settle physx] [--kernel FILE.py]

For each settled s1 scene it labels every foreground pixel along the smoothed normal and straight down with a
counting copy of the split layout's `_sample_kernel` (the same searches; the samples it keeps are checked bit
for bit against the kernel's own, or with --kernel another version's, whose sampling kernel must store the same fields), and prints per search the distribution of look-ups, the share of samples
whose drop is bisected (each bisection is JUMP_BISECTIONS look-ups and two more searches), the look-ups per
(grasp, ray) and, for the 32 threads of a CUDA warp (32 consecutive grasps of one ray, in the labels' pixel
order and for randomly drawn pixels as `bench_chameleon_versions.py` draws them), how many look-ups the warp
issues: a warp runs each sample until its slowest thread is done, so it pays the sum over samples of the
largest count among its threads.
"""

from __future__ import annotations

import argparse
import importlib.util
import sys
from pathlib import Path

import numpy as np
import warp as wp

from biggrasp.plugins.chameleon_dhef import kernel as K
from biggrasp.render.heightfield import FieldArrays, sample_field_slope

wp.set_module_options({"fuse_fp": False, "enable_backward": False, "max_unroll": 1})

# stats[i, field, col]: sample i's search look-ups, whether its drop was bisected, the two drop searches' look-ups
_ST_SEARCH, _ST_BISECT, _ST_A, _ST_B, _ST_LOST, _ST_WALL = 0, 1, 2, 3, 4, 5
_ST_FIELDS = 6
ROOT = K.ROOT_STEPS  # a search makes at most ROOT + 1 look-ups


@wp.func
def _wall_quad(f: FieldArrays, x: float, y: float) -> int:
    """1 where `sample_field_slope` at (x, y) takes its wall branch (the quad's heights span more than wall_rise)."""
    ny = f.height.shape[0]
    nx = f.height.shape[1]
    fx = (x - f.ox) * f.inv_cell
    fy = (y - f.oy) * f.inv_cell
    if fx < 0.0 or fy < 0.0 or fx > float(nx - 1) or fy > float(ny - 1):
        return 0
    ix0 = wp.clamp(int(wp.floor(fx)), 0, wp.max(nx - 2, 0))
    iy0 = wp.clamp(int(wp.floor(fy)), 0, wp.max(ny - 2, 0))
    ix1 = wp.min(ix0 + 1, nx - 1)
    iy1 = wp.min(iy0 + 1, ny - 1)
    h00 = f.height[iy0, ix0]
    h10 = f.height[iy0, ix1]
    h01 = f.height[iy1, ix0]
    h11 = f.height[iy1, ix1]
    hi = wp.max(wp.max(h00, h10), wp.max(h01, h11))
    lo = wp.min(wp.min(h00, h10), wp.min(h01, h11))
    return int(hi - lo > f.wall_rise)


@wp.func
def _search_counted(f: FieldArrays, q: wp.vec3, a: wp.vec3, guess: float, r_step: float):
    """`kernel._search` with the number of look-ups it made plus 100 times those in a wall quad, and whether
    the line lost the surface."""
    vertical = a[0] == 0.0 and a[1] == 0.0
    t = guess
    t_lo = float(0.0)
    t_hi = float(0.0)
    o_lo = int(0)
    has_lo = int(0)
    has_hi = int(0)
    reach = K._NEWTON_REACH * r_step
    o = int(0)
    n = int(0)
    w = int(0)
    for k in range(K._ROOT_STEPS + 1):
        x = q[0]
        y = q[1]
        if not vertical:
            x = q[0] + t * a[0]
            y = q[1] + t * a[1]
        h, o, gx, gy = sample_field_slope(f, x, y)
        n += 1
        w += _wall_quad(f, x, y)
        if vertical:
            return h - q[2], o, n + 100 * w, 0
        d = a[2] - (gx * a[0] + gy * a[1])
        if not (d >= K._NEWTON_MIN * a[2]):
            d = a[2]
        ft = q[2] + t * a[2] - h
        t_lo, t_hi, o_lo, has_lo, has_hi = K._bracket(t, ft, o, t_lo, t_hi, o_lo, has_lo, has_hi)
        if wp.abs(ft) <= K._TOL:
            return t, o, n + 100 * w, 0
        if k == K._ROOT_STEPS:
            break
        bracket = has_lo * has_hi
        if bracket == 1 and wp.abs(t_hi - t_lo) <= K._BRACKET_TOL:
            return t_lo, o_lo, n + 100 * w, 0
        t, reach = K._newton_next(t, ft, d, t_lo, t_hi, bracket, reach)
    if has_lo * has_hi == 0:
        return t, -1, n + 100 * w, 1
    return t, o, n + 100 * w, 0


@wp.kernel
def _counted_sample_kernel(
    f: FieldArrays, pad: K._Pad, approach: wp.array(dtype=wp.vec3), dirs: wp.array(dtype=wp.vec2), start: int, count: int, poses: K._Poses, rays: K._Rays,
    stats: wp.array3d(dtype=wp.int32),
):
    """`kernel._sample_kernel` with `_sample_step`'s three searches counted into `stats[i, :, col]`."""
    col = wp.tid()
    j = col // count
    g = col - j * count
    a = approach[start + g]
    u = dirs[j][0] * poses.x[g] + dirs[j][1] * poses.y[g]
    o = poses.o[g]
    z1 = float(0.0)
    z2 = float(0.0)
    for i in range(1, pad.samples + 1):
        r = float(i) * pad.r_step
        gq = z1 + wp.clamp(z1 - z2, -pad.jump, pad.jump)
        zi, oi, ni, li = _search_counted(f, o + r * u, a, gq, pad.r_step)
        stats[i, _ST_SEARCH, col] = ni % 100
        stats[i, _ST_WALL, col] = ni // 100
        stats[i, _ST_LOST, col] = li
        if z1 - zi > pad.jump:
            ra, za0, rb = K._halve_drop(f, pad, o, a, u, i, z1, z2, zi)
            za, oa, na, la = _search_counted(f, o + ra * u, a, za0, pad.r_step)
            zb, ob, nb, lb = _search_counted(f, o + rb * u, a, zi, pad.r_step)
            stats[i, _ST_BISECT, col] = 1
            stats[i, _ST_A, col] = na % 100
            stats[i, _ST_B, col] = nb % 100
            stats[i, _ST_WALL, col] += na // 100 + nb // 100
            K._keep_three(rays.samples, col, i, ra, za, oa, rb, zb, ob, zi, oi)
        else:
            K._keep_one(rays.samples, col, i, zi, oi)
        z2 = z1
        z1 = zi


def _load(path: str):
    spec = importlib.util.spec_from_file_location(f"stats_{Path(path).stem}", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def _samples(mod, field, points, axes, spec, counted: bool):
    """The split layout's centre and sample launches over all grasps as one chunk: (samples, stats or None)."""
    g = len(points)
    cols = g * spec.rays
    fa = field.kernel_arrays("cpu")
    pad = mod._pad_struct(spec)
    poses = mod._struct_of_arrays(mod._Poses(), g, "cpu", x=wp.vec3, y=wp.vec3, o=wp.vec3, centre_owner=wp.int32, lift=float, target=wp.int32, reached=wp.int32, lip=wp.int32)
    rays = mod._struct_of_arrays(mod._Rays(), cols, "cpu", n=wp.int32, first=wp.int32, end_arc=float, low=float, head_max=float, head_owner=wp.int32, lip=wp.int32, sampled=wp.int32)
    rays.chains = wp.empty((2, 1, 1), dtype=wp.float32, device="cpu")
    rays.samples = wp.zeros((spec.profile_samples + 1, mod._SAMPLE_FIELDS, cols), dtype=wp.float32, device="cpu")
    wp_points = wp.array(np.ascontiguousarray(points, np.float32), dtype=wp.vec3, device="cpu")
    wp_axes = wp.array(np.ascontiguousarray(axes, np.float32), dtype=wp.vec3, device="cpu")
    dirs = wp.array(K.ray_directions(spec.rays, spec.rotation_step_rad), dtype=wp.vec2, device="cpu")
    wp.launch(mod._centre_kernel, dim=g, inputs=[fa, pad, wp_points, wp_axes, 0, poses], device="cpu")
    if not counted:
        wp.launch(mod._sample_kernel, dim=cols, inputs=[fa, pad, wp_axes, dirs, 0, g, poses, rays], device="cpu")
        return rays.samples.numpy(), None
    stats = wp.zeros((spec.profile_samples + 1, _ST_FIELDS, cols), dtype=wp.int32, device="cpu")
    wp.launch(_counted_sample_kernel, dim=cols, inputs=[fa, pad, wp_axes, dirs, 0, g, poses, rays, stats], device="cpu")
    return rays.samples.numpy(), stats.numpy()


def _warp_lookups(parts: list[np.ndarray], rays: int, g: int) -> tuple[float, float, float]:
    """parts: look-ups of each thread per sample, (samples, cols) each, cols = ray * g + grasp, one array per
    phase of a sample the kernel runs in turn (the sample's search, the halvings, the two drop searches).
    Returns, per thread, the mean look-ups; what a warp of 32 issues per thread where each phase of each sample
    waits for its slowest thread (sum over samples and phases of the max); and where each thread ran its own
    samples on (max over threads of the sum)."""
    w = (g // 32) * 32

    def warps(x):
        return x.reshape(x.shape[0], rays, g)[:, :, :w].reshape(x.shape[0], rays, w // 32, 32)

    total = warps(sum(parts))
    lockstep = sum(warps(x).max(axis=3).sum(axis=0) for x in parts)
    return float(total.sum(axis=0).mean()), float(lockstep.mean()), float(total.sum(axis=0).max(axis=2).mean())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scenes", type=int, default=1)
    parser.add_argument("--settle", choices=("physx", "none"), default="physx")
    parser.add_argument("--kernel", default=None, help="check the counted samples against this kernel.py instead of this checkout's")
    args = parser.parse_args()

    from chameleon_scene import chameleon_scene, s1_pipeline

    from biggrasp.plugins.chameleon_dhef.rules import JUMP_BISECTIONS
    from biggrasp.plugins.chameleon_dhef.spec import ChameleonSpec

    wp.init()
    mod = _load(args.kernel) if args.kernel else K
    spec = ChameleonSpec()
    pipeline = s1_pipeline(args.settle)
    print(f"# s1 scenes settled by {args.settle}, {spec.rays} rays x {spec.profile_samples} samples per grasp; a bisected drop adds "
          f"{JUMP_BISECTIONS} look-ups and two searches")
    for seed in range(args.scenes):
        inputs = chameleon_scene(pipeline, seed, spec)
        field, points = inputs.field, inputs.points
        g = len(points)
        drawn = np.random.default_rng(0).integers(g, size=g)
        for mode, axes in (("normal", inputs.normal), ("vertical", inputs.vertical)):
            samples, stats = _samples(K, field, points, axes, spec, counted=True)
            same = np.array_equal(samples, _samples(mod, field, points, axes, spec, counted=False)[0])
            s = stats[1:]
            search = s[:, _ST_SEARCH].ravel()
            bis = s[:, _ST_BISECT].astype(bool)
            drops = np.concatenate([s[:, _ST_A][bis], s[:, _ST_B][bis]])
            every = np.concatenate([search, drops])
            hist = np.bincount(every, minlength=ROOT + 2)
            print(f"seed {seed} {mode:>8}: {g:,} grasps, {every.size:,} searches ({search.size:,} samples + {drops.size:,} on drops); "
                  f"samples the same bit for bit as the kernel's: {'yes' if same else 'NO'}")
            print(f"   look-ups per search: mean {every.mean():.3f} (samples {search.mean():.3f}, drop sides {drops.mean() if drops.size else 0:.3f}); "
                  + ", ".join(f"{k}: {100 * hist[k] / every.size:.2f} %" for k in range(1, 5)) + f", 5-16: {100 * hist[5:ROOT + 1].sum() / every.size:.2f} %"
                  f", 17: {100 * hist[ROOT + 1] / every.size:.2f} %; lost the surface: {100 * s[:, _ST_LOST].mean():.2f} % of samples")
            print(f"   samples bisecting a drop: {100 * bis.mean():.2f} % ({bis.sum(axis=0).mean() * spec.rays:.2f} per grasp, "
                  f"{100 * bis.any(axis=0).mean():.1f} % of rays have one)")
            per = (s[:, _ST_SEARCH] + bis * (JUMP_BISECTIONS + s[:, _ST_A] + s[:, _ST_B])).astype(np.int64)
            share = (bis * (JUMP_BISECTIONS + s[:, _ST_A] + s[:, _ST_B])).sum() / per.sum()
            searched = s[:, _ST_SEARCH].sum() + (bis * (s[:, _ST_A] + s[:, _ST_B])).sum()
            print(f"   look-ups per (grasp, ray): {per.sum(axis=0).mean():.2f}, {100 * share:.1f} % of them for drops; "
                  f"{100 * s[:, _ST_WALL].sum() / searched:.1f} % of the searches' look-ups fall in a wall quad (the sampler's long branch)")
            for order, cols in (("pixel order", None), ("drawn pixels", drawn)):
                parts = [s[:, _ST_SEARCH], bis * JUMP_BISECTIONS, bis * s[:, _ST_A], bis * s[:, _ST_B]]
                if cols is not None:
                    parts = [x.reshape(x.shape[0], spec.rays, g)[:, :, cols].reshape(x.shape[0], -1) for x in parts]
                mean, lockstep, own = _warp_lookups([x.astype(np.int64) for x in parts], spec.rays, g)
                print(f"   warp of 32, {order}: {lockstep:.2f} look-ups per thread in lockstep per sample, {own:.2f} if each thread "
                      f"ran its samples on, against {mean:.2f} per thread")


if __name__ == "__main__":
    main()
