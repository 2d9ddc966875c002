"""Approach axes from a depth image alone: the surface normal at a pixel, smoothed over a pad's size.

The labels' approach axis (`biggrasp.render.smoothing`) is the mean of the rendered surface normals of the
point's object within a radius of the point. At planning time a robot has neither rendered normals nor object
ids, only depth; so here the normal at a pixel is that of the plane fitted (least squares, through the
centroid) to the depth image's back-projected foreground points within the same radius of the pixel's point,
turned to face the camera. For a gently curved surface the two agree; the plane fit needs no per-pixel
normals, which a noisy depth image gives only badly.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from pydantic import Field

from biggrasp.config import Config
from biggrasp.render.camera import Camera
from biggrasp.render.smoothing import approach_axes, window_radii
from biggrasp.render.view import RenderedView

MIN_POINTS = 3  # a plane needs three points; fewer give no normal

APPROACHES = ("network", "depth")
# The default for heads that predict a direction map (approach "map", no yaw): measured with the shipped
# chameleon model on 25 stacked household piles (docs/picking.md, "Where the approach comes from").
DIRECTION_HEAD_DEFAULT = "depth"


class ApproachConfig(Config):
    """Where a network planner's approach axis comes from: the network's predicted direction map, or the
    depth image's surface normal at the chosen pixel (`depth_approach`)."""

    source: Literal["network", "depth"] | None = Field(None, description="'network': the head's decoding (its predicted direction); 'depth': the depth image's smoothed surface normal; None: 'depth' for heads that predict a direction map and no yaw, 'network' for the others")
    # the chameleon labels' approach_radius_m and max_tilt_rad (ChameleonSpec): the depth normal is smoothed as the labels' is
    radius_m: float = Field(0.010, ge=0.0, le=0.1, description="'depth': the normal is fitted to the depth points within this distance of the pixel's point, metres")
    max_tilt_rad: float = Field(math.pi / 3.0, ge=0.0, le=1.4, description="'depth': axes are tilted at most this far from vertical, radians")

    def resolve(self, decoding) -> str:
        """``network`` or ``depth`` for a head's `GraspDecoding`: `source`, or its default (see the field).
        ConfigError for ``depth`` where the decoding predicts no direction (a vertical approach) or also a
        yaw about it (a jaw's angle maps: another axis would need another closing axis)."""
        from biggrasp.errors import ConfigError

        direction_head = decoding.approach == "map" and decoding.angle_maps is None
        if self.source is None:
            return DIRECTION_HEAD_DEFAULT if direction_head else "network"
        if self.source == "depth" and not direction_head:
            raise ConfigError("approach 'depth' replaces a predicted direction map; this head's decoding "
                              + ("also predicts a yaw (angle maps)" if decoding.angle_maps is not None else "approaches vertically"))
        return self.source


def depth_normals(points: np.ndarray, foreground: np.ndarray, pixels: np.ndarray, radius_m: float, half_window_px: np.ndarray,
                  viewpoint: np.ndarray) -> np.ndarray:
    """Unit surface normals at `pixels` of a depth image, each fitted to its neighbours within `radius_m`.

    Parameters
    ----------
    points : (H, W, 3) float, the depth image's back-projected points, metres, any frame (NaN where no return).
    foreground : (H, W) bool, the pixels that may take part (background, e.g. the table, excluded).
    pixels : (N, 2) int (u, v): column, row of each query pixel.
    radius_m : the neighbours are the foreground points within this 3-D distance of the query pixel's point, metres.
    half_window_px : (N,) int, half-width of the square pixel window searched around each query pixel (it
        should cover `radius_m` at the pixel's depth: ceil(radius_m f / z)).
    viewpoint : (3,) the camera centre in the frame of `points`: each normal is turned to face it.

    Returns
    -------
    (N, 3) float64: the unit normal of the least-squares plane through the neighbours (the eigenvector of their
    covariance with the smallest eigenvalue), pointing towards `viewpoint`; zero where the query pixel has no
    finite point or fewer than 3 neighbours.
    """
    points = np.asarray(points, dtype=np.float64)
    foreground = np.asarray(foreground, dtype=bool)
    pixels = np.asarray(pixels, dtype=np.int64).reshape(-1, 2)
    half_window_px = np.asarray(half_window_px, dtype=np.int64).reshape(-1)
    viewpoint = np.asarray(viewpoint, dtype=np.float64).reshape(3)
    if points.ndim != 3 or points.shape[2] != 3 or foreground.shape != points.shape[:2]:
        raise ValueError(f"points must be (H, W, 3) and foreground (H, W), got {points.shape} and {foreground.shape}")
    if half_window_px.shape != (len(pixels),) or (half_window_px < 0).any():
        raise ValueError(f"half_window_px must be (N,) = ({len(pixels)},), >= 0, got {half_window_px.shape}")
    if not radius_m >= 0:
        raise ValueError(f"radius_m must be >= 0, got {radius_m}")
    h, w = foreground.shape
    out = np.zeros((len(pixels), 3), dtype=np.float64)
    for k, ((u, v), half) in enumerate(zip(pixels, half_window_px)):
        if not (0 <= u < w and 0 <= v < h) or not np.isfinite(points[v, u]).all():
            continue
        window = (slice(max(v - half, 0), min(v + half + 1, h)), slice(max(u - half, 0), min(u + half + 1, w)))
        near = points[window][foreground[window]]
        near = near[np.sum((near - points[v, u]) ** 2, axis=1) <= radius_m * radius_m]  # NaN compares False
        if len(near) < MIN_POINTS:
            continue
        centred = near - near.mean(axis=0)
        _, vectors = np.linalg.eigh(centred.T @ centred)
        normal = vectors[:, 0]
        out[k] = normal if np.dot(viewpoint - points[v, u], normal) >= 0 else -normal
    return out


def depth_approach(depth: np.ndarray, camera: Camera, pixels: np.ndarray, radius_m: float, max_tilt_rad: float, *,
                   min_height_m: float | None = None, foreground: np.ndarray | None = None) -> np.ndarray:
    """(N, 3) float32 unit approach axes, world frame, at `pixels` (N, 2) (u, v) of `depth` ((H, W) metres along
    the optical axis, 0 where no return): `depth_normals` of its back-projected foreground points within
    `radius_m`, tilted at most `max_tilt_rad` from vertical as the labels' axes are (`approach_axes`; +z where
    no normal could be fitted). The foreground is `foreground` ((H, W) bool) where given, else the pixels
    whose point stands more than `min_height_m` above the table plane (world z = 0). Only the window around
    each pixel (`window_radii`) is back-projected."""
    depth = np.asarray(depth, dtype=np.float32)
    if depth.shape != (camera.height, camera.width):
        raise ValueError(f"depth has shape {depth.shape}; the camera takes {camera.height} x {camera.width} images")
    if (min_height_m is None) == (foreground is None):
        raise ValueError("give one of min_height_m and foreground")
    if foreground is not None and np.shape(foreground) != depth.shape:
        raise ValueError(f"foreground must be {depth.shape}, got {np.shape(foreground)}")
    view = RenderedView(depth=depth, mask=np.zeros(depth.shape, bool), object_ids=np.zeros(depth.shape, np.int32),
                        normals=np.zeros((*depth.shape, 3), np.float32), camera=camera)
    pixels = np.asarray(pixels, dtype=np.int64).reshape(-1, 2)
    if len(pixels) and ((pixels < 0).any() or (pixels[:, 0] >= camera.width).any() or (pixels[:, 1] >= camera.height).any()):
        raise ValueError(f"pixels must lie in the {camera.width} x {camera.height} image")
    at = view.points_world_at(pixels[:, 1], pixels[:, 0])
    _, _, halves = window_radii(view, np.nan_to_num(at), radius_m)
    normals = np.zeros((len(pixels), 3), dtype=np.float64)
    h, w = depth.shape
    for k, ((u, v), half) in enumerate(zip(pixels, halves)):
        v0, v1, u0, u1 = max(v - half, 0), min(v + half + 1, h), max(u - half, 0), min(u + half + 1, w)
        rows, cols = np.mgrid[v0:v1, u0:u1]
        points = view.points_world_at(rows, cols)
        near = foreground[v0:v1, u0:u1] if foreground is not None else np.nan_to_num(points[..., 2], nan=-np.inf) > min_height_m
        normals[k] = depth_normals(points, near, np.array([[u - u0, v - v0]]), radius_m, np.array([half]), camera.position)[0]
    return approach_axes(normals, max_tilt_rad)
