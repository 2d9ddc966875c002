"""A rendered depth view of a scene: the input of every gripper contact model."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from biggrasp.render.camera import Camera
from biggrasp.render.raycast import SceneGeometry, render_pinhole


@dataclass(frozen=True)
class RenderedView:
    """What the overhead camera sees.

    Attributes
    ----------
    depth : (H, W) float32, clean depth in metres along the optical axis; 0 where nothing is hit.
    mask : (H, W) bool, True on objects (not the table).
    object_ids : (H, W) int32, 0 for the table or nothing, k >= 1 for object k of the scene.
    normals : (H, W, 3) float32, unit surface normals in the world frame, pointing out of the surface
        (the table's is +z); zero where nothing is hit.
    camera : the camera that took the view (intrinsics `K`, extrinsics `T_world_camera`).
    """

    depth: np.ndarray
    mask: np.ndarray
    object_ids: np.ndarray
    normals: np.ndarray
    camera: Camera

    @property
    def shape(self) -> tuple[int, int]:
        return self.depth.shape

    def points_world(self) -> np.ndarray:
        """(H, W, 3) float64 world coordinates of every pixel's surface point, metres (NaN where no hit)."""
        h, w = self.depth.shape
        v, u = np.mgrid[0:h, 0:w]
        return self._points(v, u, self.depth)

    def points_world_at(self, v: np.ndarray, u: np.ndarray) -> np.ndarray:
        """(..., 3) float64 world coordinates of the surface points of the pixels (v, u) (int arrays of one
        shape: rows, columns), metres (NaN where no hit)."""
        return self._points(v, u, self.depth[v, u])

    def heights_world(self) -> np.ndarray:
        """(H, W) float64 world z of every pixel's surface point (height above the table plane), metres (NaN
        where no hit): `points_world`'s third coordinate, without computing the other two."""
        h, w = self.depth.shape
        v, u = np.mgrid[0:h, 0:w]
        K, T = self.camera.K, self.camera.T_world_camera
        z = self.depth.astype(np.float64)
        height = ((u - K[0, 2]) / K[0, 0] * T[2, 0] + (v - K[1, 2]) / K[1, 1] * T[2, 1] + T[2, 2]) * z + T[2, 3]
        height[self.depth <= 0] = np.nan
        return height

    def _points(self, v: np.ndarray, u: np.ndarray, depth: np.ndarray) -> np.ndarray:
        K = self.camera.K
        z = depth.astype(np.float64)
        p_cam = np.stack([(u - K[0, 2]) / K[0, 0] * z, (v - K[1, 2]) / K[1, 1] * z, z], axis=-1)
        T = self.camera.T_world_camera
        p = p_cam @ T[:3, :3].T + T[:3, 3]
        p[depth <= 0] = np.nan
        return p


def render_view(geometry: SceneGeometry, camera: Camera) -> RenderedView:
    """Render depth, mask, object ids and normals of `geometry` seen by `camera`."""
    depth, object_id, normal = render_pinhole(geometry, camera.K, camera.T_world_camera, camera.width, camera.height)
    ids = np.maximum(object_id, 0).astype(np.int32)
    return RenderedView(depth=depth, mask=ids > 0, object_ids=ids, normals=normal, camera=camera)
