"""Grasp batches in spatial order: neighbouring grasps side by side, for GPU kernels whose threads diverge.

A CUDA warp runs 32 threads in lockstep, so a contact kernel whose threads each search a surface runs for as
long as the slowest of its 32 grasps, on every branch any of them takes. Grasps of neighbouring pixels take
nearly the same paths; grasps drawn at random from a scene do not. `spatial_order` sorts a batch by the
Morton (Z-order) code of each grasp point's cell on a grid over the scene, so that consecutive grasps lie
close together whatever order they came in; `gather` puts per-grasp inputs in that order and `scatter`
puts per-grasp results back in the caller's. Each grasp is computed from its own inputs only, so the results
are the same bit for bit in either order.
"""

from __future__ import annotations

import numpy as np
import warp as wp

wp.set_module_options({"fuse_fp": False, "enable_backward": False})

MAX_CELL_BITS = 15  # a grid of up to 32,768 cells a side: a 16 m table at the 0.5 mm field cell


@wp.func
def _spread_bits(v: int):
    """The low 15 bits of v with a zero bit between each two (bit k to bit 2 k)."""
    x = v & 0x00007FFF
    x = (x | (x << 8)) & 0x00FF00FF
    x = (x | (x << 4)) & 0x0F0F0F0F
    x = (x | (x << 2)) & 0x33333333
    x = (x | (x << 1)) & 0x55555555
    return x


@wp.kernel
def _morton_kernel(points: wp.array(dtype=wp.vec3), ox: float, oy: float, inv_cell: float, nx: int, ny: int,
                   keys: wp.array(dtype=wp.int32), values: wp.array(dtype=wp.int32)):
    g = wp.tid()
    p = points[g]
    ix = wp.clamp(int(wp.floor((p[0] - ox) * inv_cell)), 0, nx - 1)
    iy = wp.clamp(int(wp.floor((p[1] - oy) * inv_cell)), 0, ny - 1)
    keys[g] = _spread_bits(ix) | (_spread_bits(iy) << 1)
    values[g] = g


def spatial_order(points: wp.array, origin_xy: tuple[float, float], cell_m: float, shape: tuple[int, int]) -> wp.array:
    """(G,) int32 on `points`' device: the grasp indices in Z-order of their points' grid cells (stable:
    grasps of one cell keep their order).

    Parameters
    ----------
    points : (G,) wp.vec3 world grasp points, metres.
    origin_xy : world (x, y) of cell (0, 0), metres; cell_m : the cells' side, metres.
    shape : (ny, nx) cells; points beyond the grid count as its edge cells.
    """
    ny, nx = int(shape[0]), int(shape[1])
    if not cell_m > 0 or nx < 1 or ny < 1:
        raise ValueError(f"need cell_m > 0 and a non-empty grid, got {cell_m} and {shape}")
    if max(nx, ny) > 1 << MAX_CELL_BITS:
        raise ValueError(f"a grid of {nx} x {ny} cells: at most {1 << MAX_CELL_BITS} a side")
    n = points.shape[0]
    device = points.device
    if n == 0:
        return wp.empty(0, dtype=wp.int32, device=device)
    keys = wp.empty(2 * n, dtype=wp.int32, device=device)  # radix_sort_pairs sorts in place with scratch after the data
    values = wp.empty(2 * n, dtype=wp.int32, device=device)
    wp.launch(_morton_kernel, dim=n, inputs=[points, float(origin_xy[0]), float(origin_xy[1]), float(1.0 / cell_m), nx, ny],
              outputs=[keys, values], device=device)
    bits = max(1, int(np.ceil(np.log2(max(nx, ny)))))
    wp.utils.radix_sort_pairs(keys, values, n, end_bit=2 * bits)
    return values[:n]


@wp.kernel
def _gather_vec3(source: wp.array(dtype=wp.vec3), order: wp.array(dtype=wp.int32), out: wp.array(dtype=wp.vec3)):
    i = wp.tid()
    out[i] = source[order[i]]


@wp.kernel
def _scatter_float(source: wp.array(dtype=float), order: wp.array(dtype=wp.int32), out: wp.array(dtype=float)):
    i = wp.tid()
    out[order[i]] = source[i]


@wp.kernel
def _scatter_int(source: wp.array(dtype=wp.int32), order: wp.array(dtype=wp.int32), out: wp.array(dtype=wp.int32)):
    i = wp.tid()
    out[order[i]] = source[i]


@wp.kernel
def _scatter_vec3(source: wp.array(dtype=wp.vec3), order: wp.array(dtype=wp.int32), out: wp.array(dtype=wp.vec3)):
    i = wp.tid()
    out[order[i]] = source[i]


_SCATTER = {wp.float32: _scatter_float, wp.int32: _scatter_int, wp.vec3: _scatter_vec3}


def gather(source: wp.array, order: wp.array) -> wp.array:
    """(G,) wp.vec3: ``source[order[i]]`` at i (the inputs in the order `spatial_order` gives)."""
    out = wp.empty(order.shape[0], dtype=wp.vec3, device=source.device)
    if order.shape[0]:
        wp.launch(_gather_vec3, dim=order.shape[0], inputs=[source, order], outputs=[out], device=source.device)
    return out


def scatter(source: wp.array, order: wp.array) -> wp.array:
    """``out[order[i]] = source[i]`` (results in that order put back in the caller's); float32, int32 or vec3."""
    kernel = _SCATTER.get(source.dtype)
    if kernel is None:
        raise ValueError(f"scatter takes float32, int32 or vec3 arrays, got {source.dtype}")
    out = wp.empty(source.shape[0], dtype=source.dtype, device=source.device)
    if source.shape[0]:
        wp.launch(kernel, dim=source.shape[0], inputs=[source, order], outputs=[out], device=source.device)
    return out
