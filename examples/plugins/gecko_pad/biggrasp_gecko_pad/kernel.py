"""The pad's contact as a Warp kernel: one thread per grasp pose, the pad's grid searched along the approach."""

from dataclasses import dataclass

import numpy as np
import warp as wp

from biggrasp.grasps import frame_arrays
from biggrasp.render.heightfield import FieldArrays, HeightField
from biggrasp.render.lines import line_surface

wp.set_module_options({"fuse_fp": False, "enable_backward": False})


@dataclass(frozen=True)
class PadContacts:
    """target (G,) int32 the object under the pad's centre; fraction (G,) float32 of the pad's samples that touch
    the target; rest_m (G,) float32 how far along the approach the pad rests above the grasp point."""

    target: np.ndarray
    fraction: np.ndarray
    rest_m: np.ndarray


def grid(side_m: float, samples: int) -> np.ndarray:
    """(n,) float32 offsets of the pad's sample rows and columns, -a/2 .. a/2."""
    k = np.arange(samples, dtype=np.float32) / np.float32(samples - 1)
    return (np.float32(-0.5 * side_m) + np.float32(side_m) * k).astype(np.float32)


@wp.kernel
def _pad_kernel(f: FieldArrays, points: wp.array(dtype=wp.vec3), xs: wp.array(dtype=wp.vec3), ys: wp.array(dtype=wp.vec3),
                approach: wp.array(dtype=wp.vec3), offsets: wp.array(dtype=float), conform: float, dt: float, steps: int, bisections: int,
                out_target: wp.array(dtype=wp.int32), out_fraction: wp.array(dtype=float), out_rest: wp.array(dtype=float)):
    g = wp.tid()
    p = points[g]
    a = approach[g]
    t0, target, found = line_surface(f, p, a, dt, steps, steps, bisections)
    if found == 0:
        target = -1
    n = offsets.shape[0]
    top = float(-1.0e6)
    for i in range(n):
        for j in range(n):
            t, o, ok = line_surface(f, p + offsets[i] * xs[g] + offsets[j] * ys[g], a, dt, steps, steps, bisections)
            if ok == 1:
                top = wp.max(top, t)
    touching = int(0)
    for i in range(n):
        for j in range(n):
            t, o, ok = line_surface(f, p + offsets[i] * xs[g] + offsets[j] * ys[g], a, dt, steps, steps, bisections)
            if ok == 1 and o == target and target >= 1 and t >= top - conform:
                touching += 1
    out_target[g] = target
    out_fraction[g] = float(touching) / float(n * n)
    out_rest[g] = top


def evaluate_pads(field: HeightField, points: np.ndarray, rotation: np.ndarray, spec, device: str = "cpu") -> PadContacts:
    """The pad at G world poses (points (G, 3) m, frames (G, 3, 3) with the approach axis last) over a height field."""
    points, xs, ys, a = frame_arrays(points, rotation)
    wp.init()
    n = len(points)
    target = wp.zeros(n, dtype=wp.int32, device=device)
    fraction = wp.zeros(n, dtype=float, device=device)
    rest = wp.zeros(n, dtype=float, device=device)
    if n:
        wp.launch(_pad_kernel, dim=n, device=device,
                  inputs=[field.kernel_arrays(device), *(wp.array(v, dtype=wp.vec3, device=device) for v in (points, xs, ys, a)),
                          wp.array(grid(spec.side_m, spec.samples), dtype=float, device=device), spec.conform_m, spec.line_step_m,
                          spec.line_steps, spec.line_bisections],
                  outputs=[target, fraction, rest])
    return PadContacts(target=target.numpy(), fraction=fraction.numpy(), rest_m=rest.numpy())
