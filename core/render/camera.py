"""Pinhole camera looking straight down at the table (paper supplement, Table 1).

Camera frame follows the OpenCV convention: x right, y down, z forward (the optical axis). Looking down,
camera z is world -z, camera x is world x and camera y is world -y.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydantic import Field

from biggrasp.config import Config


class CameraConfig(Config):
    """Intrinsics of the overhead depth camera."""

    width_px: int = Field(240, ge=16, le=4096, description="image width in pixels (paper: 240)")
    height_px: int = Field(240, ge=16, le=4096, description="image height in pixels (paper: 240)")
    focal_px: float = Field(525.0, gt=10.0, le=1.0e5, description="focal length in pixels (paper: 525)")
    depth_noise_sigma_m: float = Field(
        0.002, ge=0.0, le=0.05, description="Gaussian depth noise on network inputs, metres (paper: 2 mm)"
    )


@dataclass(frozen=True)
class Camera:
    """A posed pinhole camera.

    Attributes
    ----------
    K : (3, 3) float64
        Intrinsic matrix in pixels; pixel centres sit at integer (u, v), u along columns.
    T_world_camera : (4, 4) float64
        Pose of the camera frame in the world frame (metres).
    width, height : int
        Image size in pixels.
    """

    K: np.ndarray
    T_world_camera: np.ndarray
    width: int
    height: int

    @property
    def position(self) -> np.ndarray:
        """(3,) camera centre in the world frame, metres."""
        return self.T_world_camera[:3, 3].copy()

    def project(self, points_world: np.ndarray) -> np.ndarray:
        """Project (N, 3) world points to (N, 2) pixel coordinates (u, v)."""
        points_world = np.asarray(points_world, dtype=np.float64).reshape(-1, 3)
        T_cw = np.linalg.inv(self.T_world_camera)
        p_cam = points_world @ T_cw[:3, :3].T + T_cw[:3, 3]
        uvw = p_cam @ self.K.T
        return uvw[:, :2] / uvw[:, 2:3]

    def pixel_rays(self) -> tuple[np.ndarray, np.ndarray]:
        """World-frame rays through every pixel centre.

        Returns
        -------
        origins : (H*W, 3) float64, metres, all the camera centre.
        directions : (H*W, 3) float64, not normalised: each has camera-frame z = 1, so the ray parameter
            of a hit equals its depth along the optical axis. Row-major pixel order (v, then u).
        """
        v, u = np.mgrid[0 : self.height, 0 : self.width]
        d_cam = np.stack(
            [
                (u.ravel() - self.K[0, 2]) / self.K[0, 0],
                (v.ravel() - self.K[1, 2]) / self.K[1, 1],
                np.ones(u.size),
            ],
            axis=1,
        )
        directions = d_cam @ self.T_world_camera[:3, :3].T
        origins = np.broadcast_to(self.position, directions.shape).copy()
        return origins, directions


DEVICE_CAMERA_VALUES = 17  # cx, fx, cy, fy, max(fx, fy), R (9, row-major), t (3): see device_camera_values


def device_camera_values(camera: Camera) -> np.ndarray:
    """(17,) float64: what device code back-projects pixels with (`biggrasp.layers_torch`,
    `biggrasp.render.depth_normals_torch`): cx, fx, cy, fy and the larger focal length (px), then
    T_world_camera's rotation (row-major) and translation (the camera centre, metres)."""
    K, T = np.asarray(camera.K, np.float64), np.asarray(camera.T_world_camera, np.float64)
    return np.concatenate([[K[0, 2], K[0, 0], K[1, 2], K[1, 1], max(K[0, 0], K[1, 1])], T[:3, :3].reshape(-1), T[:3, 3]])


def overhead_camera(config: CameraConfig, table_size_m: float) -> Camera:
    """Camera above the table centre at the height where the table exactly fills the image width.

    With f = 525 px, W = 240 px and a 0.35 m table the height is 525 * 0.175 / 120 = 0.765625 m; the
    0.70 m table at 480 px gives the same height.
    """
    if not table_size_m > 0:
        raise ValueError(f"table_size_m must be > 0, got {table_size_m}")
    half_width_px = config.width_px / 2.0
    height_m = config.focal_px * (table_size_m / 2.0) / half_width_px
    K = np.array(
        [
            [config.focal_px, 0.0, (config.width_px - 1) / 2.0],
            [0.0, config.focal_px, (config.height_px - 1) / 2.0],
            [0.0, 0.0, 1.0],
        ]
    )
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])  # camera x = world x, y = -world y, z = -world z
    T[:3, 3] = (0.0, 0.0, height_m)
    return Camera(K=K, T_world_camera=T, width=config.width_px, height=config.height_px)
