"""Depth rendering by Warp ray casting: camera model, ray kernels, rendered views, sensor noise."""

from biggrasp.render.camera import Camera, CameraConfig, overhead_camera
from biggrasp.render.noise import add_depth_noise
from biggrasp.render.raycast import MeshBank, RayHits, SceneGeometry, cast_grid, cast_rays
from biggrasp.render.view import RenderedView, render_view

__all__ = [
    "Camera",
    "CameraConfig",
    "MeshBank",
    "RayHits",
    "RenderedView",
    "SceneGeometry",
    "add_depth_noise",
    "cast_grid",
    "cast_rays",
    "overhead_camera",
    "render_view",
]

from biggrasp.render.heightfield import HeightField, render_heightfield  # noqa: E402

__all__ += ["HeightField", "render_heightfield"]
