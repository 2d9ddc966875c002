"""Approach axes from a rendered view: the surface normal around a point, smoothed over a pad's size.

A gripper that approaches "along the surface normal" should not follow every facet of a mesh or the
noise of a depth camera, but the surface it will actually press on. So the axis at a point P is the mean
of the unit normals the camera sees on P's object within `radius_m` of P (3-D distance), normalised,
then tilted no further than `max_tilt_rad` from vertical (an arm reaching over a table).
"""

from __future__ import annotations

import math

import numpy as np
import warp as wp

from biggrasp.render.view import RenderedView

wp.set_module_options({"fuse_fp": False, "enable_backward": False})

VERTICAL = np.array([0.0, 0.0, 1.0], dtype=np.float32)

# Windows wider than this many pixels each side are sampled every (1 + w // STRIDE_PIXELS) pixels.
STRIDE_PIXELS = 8


def window_radii(view: RenderedView, points: np.ndarray, radius_m: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pixel of each point and the half-width of its window: (u, v, w) as (G,) int32.

    The window covers `radius_m` at the point's depth: w = ceil(radius_m f / z) with f the larger focal length.
    """
    cam = view.camera
    uv = cam.project(points)
    T = np.linalg.inv(cam.T_world_camera)
    z = points @ T[:3, :3].T[:, 2] + T[2, 3]
    f = max(float(cam.K[0, 0]), float(cam.K[1, 1]))
    w = np.ceil(radius_m * f / np.maximum(z, 1e-6)).astype(np.int64)
    return np.rint(uv[:, 0]).astype(np.int32), np.rint(uv[:, 1]).astype(np.int32), np.minimum(w, 4096).astype(np.int32)


@wp.kernel
def _smooth_kernel(
    points_world: wp.array2d(dtype=wp.vec3),
    normals: wp.array2d(dtype=wp.vec3),
    object_ids: wp.array2d(dtype=wp.int32),
    points: wp.array(dtype=wp.vec3),
    objects: wp.array(dtype=wp.int32),
    pu: wp.array(dtype=wp.int32),
    pv: wp.array(dtype=wp.int32),
    pw: wp.array(dtype=wp.int32),
    radius: float,
    stride_pixels: int,
    out: wp.array(dtype=wp.vec3),
):
    g = wp.tid()
    h = object_ids.shape[0]
    w = object_ids.shape[1]
    half = pw[g]
    stride = 1 + half / stride_pixels
    p = points[g]
    oid = objects[g]
    acc = wp.vec3(0.0, 0.0, 0.0)
    r2 = radius * radius
    dv = -half
    while dv <= half:
        v = pv[g] + dv
        du = -half
        while du <= half:
            u = pu[g] + du
            if v >= 0 and v < h and u >= 0 and u < w:
                if object_ids[v, u] == oid:
                    d = points_world[v, u] - p
                    if d[0] * d[0] + d[1] * d[1] + d[2] * d[2] <= r2:
                        acc = acc + normals[v, u]
            du += stride
        dv += stride
    out[g] = acc


def smoothed_normals(view: RenderedView, points: np.ndarray, objects: np.ndarray, radius_m: float, device: str = "cpu") -> np.ndarray:
    """Σ of the seen unit normals on each point's object within `radius_m` of it: (G, 3) float32, not normalised.

    Parameters
    ----------
    view : the rendered view whose normals (world frame) and depth are sampled.
    points : (G, 3) world points P, metres (usually the view's own pixel points).
    objects : (G,) int, the object each point belongs to (pixels of other objects are left out).
    radius_m : smoothing radius, metres; 0 takes the point's own pixel only.

    Pixels are visited in a square window around each point's pixel, every 1 + w // 8 pixels when the
    window's half-width w exceeds 8, so a window costs at most about 17 x 17 reads.
    """
    points = np.ascontiguousarray(points, dtype=np.float64)
    objects = np.ascontiguousarray(objects, dtype=np.int32)
    if points.ndim != 2 or points.shape[1] != 3 or objects.shape != (len(points),):
        raise ValueError(f"points must be (G, 3) and objects (G,), got {points.shape} and {objects.shape}")
    if not radius_m >= 0:
        raise ValueError(f"radius_m must be >= 0, got {radius_m}")
    n = len(points)
    if n == 0:
        return np.zeros((0, 3), dtype=np.float32)
    pu, pv, pw = window_radii(view, points, radius_m)
    world = np.nan_to_num(view.points_world(), nan=1.0e6).astype(np.float32)
    wp.init()
    out = wp.zeros(n, dtype=wp.vec3, device=device)
    wp.launch(
        _smooth_kernel,
        dim=n,
        inputs=[
            wp.array(world, dtype=wp.vec3, device=device),
            wp.array(np.ascontiguousarray(view.normals, dtype=np.float32), dtype=wp.vec3, device=device),
            wp.array(np.ascontiguousarray(view.object_ids, dtype=np.int32), dtype=wp.int32, device=device),
            wp.array(points.astype(np.float32), dtype=wp.vec3, device=device),
            wp.array(objects, dtype=wp.int32, device=device),
            wp.array(pu, dtype=wp.int32, device=device),
            wp.array(pv, dtype=wp.int32, device=device),
            wp.array(pw, dtype=wp.int32, device=device),
            float(radius_m),
            STRIDE_PIXELS,
        ],
        outputs=[out],
        device=device,
    )
    return out.numpy()


def smoothed_normals_reference(view: RenderedView, points: np.ndarray, objects: np.ndarray, radius_m: float) -> np.ndarray:
    """`smoothed_normals` in plain NumPy (for the tests): the same window, stride and order, float32 sums."""
    points = np.asarray(points, dtype=np.float64)
    pu, pv, pw = window_radii(view, points, radius_m)
    world = np.nan_to_num(view.points_world(), nan=1.0e6).astype(np.float32)
    h, w = view.object_ids.shape
    out = np.zeros((len(points), 3), dtype=np.float32)
    for g in range(len(points)):
        half = int(pw[g])
        stride = 1 + half // STRIDE_PIXELS
        offs = np.arange(-half, half + 1, stride)
        v = pv[g] + offs[:, None]
        u = pu[g] + offs[None, :]
        inside = (v >= 0) & (v < h) & (u >= 0) & (u < w)
        vv, uu = np.broadcast_to(v, inside.shape)[inside], np.broadcast_to(u, inside.shape)[inside]
        keep = view.object_ids[vv, uu] == objects[g]
        d = world[vv, uu] - points[g].astype(np.float32)
        keep &= np.sum(d * d, axis=1) <= np.float32(radius_m) * np.float32(radius_m)
        out[g] = np.sum(view.normals[vv[keep], uu[keep]], axis=0, dtype=np.float32)
    return out


def approach_axes(normal_sums: np.ndarray, max_tilt_rad: float) -> np.ndarray:
    """Unit approach axes from summed normals, tilted at most `max_tilt_rad` from +z: (G, 3) float32.

    A zero sum (no normal seen) gives +z. An axis pointing more than `max_tilt_rad` from vertical is
    turned towards vertical, in its own vertical plane, until it is `max_tilt_rad` from it.
    """
    s = np.asarray(normal_sums, dtype=np.float64)
    length = np.linalg.norm(s, axis=1)
    a = np.where(length[:, None] > 1e-12, s / np.maximum(length, 1e-300)[:, None], [0.0, 0.0, 1.0])
    horizontal = np.linalg.norm(a[:, :2], axis=1)
    tilt = np.arctan2(horizontal, a[:, 2])
    limit = float(max_tilt_rad)
    over = tilt > limit
    if np.any(over):
        heading = a[over, :2] / np.maximum(horizontal[over], 1e-300)[:, None]
        heading[horizontal[over] <= 1e-12] = [1.0, 0.0]
        a[over] = np.c_[heading * math.sin(limit), np.full(int(over.sum()), math.cos(limit))]
    a = a / np.linalg.norm(a, axis=1)[:, None]
    return a.astype(np.float32)


def approach_rule(view: RenderedView, points: np.ndarray, objects: np.ndarray, rule: str, radius_m: float, max_tilt_rad: float,
                  device: str = "cpu") -> np.ndarray:
    """(G, 3) float32 approach axes at world points (G, 3) of the given objects (G,) by a gripper spec's
    rule: ``"vertical"`` (+z everywhere) or ``"normal"`` (`smoothed_normals` over `radius_m`, tilted at most
    `max_tilt_rad`, `approach_axes`)."""
    if rule == "vertical":
        return np.tile(VERTICAL, (len(points), 1))
    return approach_axes(smoothed_normals(view, points, objects, radius_m, device), max_tilt_rad)


def chosen_axis(approach: np.ndarray | None, owner: int, rule) -> np.ndarray:
    """(1, 3) float32: the unit axis of a single grasp, `approach` (3,) normalised if given, else +z over the
    table or nothing (`owner` < 1), else `rule()` (the gripper's rule at that point, (1, 3))."""
    if approach is not None:
        axis = np.asarray(approach, dtype=np.float64).reshape(3)
        return (axis / np.linalg.norm(axis)).astype(np.float32)[None]
    if owner < 1:
        return VERTICAL[None]
    return rule()
