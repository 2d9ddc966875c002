"""Top-down height fields of a scene: the highest surface and its owner on a regular world grid.

Gripper contact models sample the scene here rather than in the perspective depth image, so a pad
of a given size covers the same number of samples wherever it is, and sampling is a cheap lookup.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from biggrasp.render.raycast import SceneGeometry, cast_grid


@dataclass(frozen=True)
class HeightField:
    """Highest surface along each vertical of a square world grid.

    Attributes
    ----------
    height : (ny, nx) float32, world z of the highest surface, metres (the table is 0; where nothing
        is hit, 0 as well).
    owner : (ny, nx) int32, what that surface belongs to: 0 table, k >= 1 object k, -1 nothing.
    origin_xy : (2,) float64, world x, y of the centre of cell [0, 0], metres.
    cell_m : grid spacing, metres. Cell [iy, ix] is centred at origin_xy + (ix, iy) * cell_m.
    """

    height: np.ndarray
    owner: np.ndarray
    origin_xy: np.ndarray
    cell_m: float

    def __post_init__(self) -> None:
        if self.height.ndim != 2 or self.height.dtype != np.float32:
            raise ValueError(f"height must be (ny, nx) float32, got {self.height.shape} {self.height.dtype}")
        if self.owner.shape != self.height.shape or self.owner.dtype != np.int32:
            raise ValueError(f"owner must be {self.height.shape} int32, got {self.owner.shape} {self.owner.dtype}")
        if not self.cell_m > 0:
            raise ValueError(f"cell_m must be > 0, got {self.cell_m}")

    @property
    def shape(self) -> tuple[int, int]:
        return self.height.shape

    def sample(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Height (bilinear) and owner (nearest cell) at world points.

        Parameters
        ----------
        xy : (..., 2) world x, y, metres.

        Returns
        -------
        height : (...) float32; points outside the grid read 0 (the table plane).
        owner : (...) int32; -1 outside the grid.

        This is the sampling rule of every contact model's NumPy reference; kernels reproduce it.
        """
        xy = np.asarray(xy, dtype=np.float32)
        ny, nx = self.height.shape
        fx = (xy[..., 0] - np.float32(self.origin_xy[0])) / np.float32(self.cell_m)
        fy = (xy[..., 1] - np.float32(self.origin_xy[1])) / np.float32(self.cell_m)
        inside = (fx >= 0) & (fy >= 0) & (fx <= nx - 1) & (fy <= ny - 1)
        ix0 = np.clip(np.floor(fx).astype(np.int64), 0, max(nx - 2, 0))
        iy0 = np.clip(np.floor(fy).astype(np.int64), 0, max(ny - 2, 0))
        tx = np.clip(fx - ix0, 0, 1).astype(np.float32)
        ty = np.clip(fy - iy0, 0, 1).astype(np.float32)
        h = self.height
        ix1, iy1 = np.minimum(ix0 + 1, nx - 1), np.minimum(iy0 + 1, ny - 1)
        top = h[iy0, ix0] * (1 - tx) + h[iy0, ix1] * tx
        bottom = h[iy1, ix0] * (1 - tx) + h[iy1, ix1] * tx
        height = np.where(inside, top * (1 - ty) + bottom * ty, np.float32(0)).astype(np.float32)
        jx = np.clip(np.floor(fx + 0.5).astype(np.int64), 0, nx - 1)
        jy = np.clip(np.floor(fy + 0.5).astype(np.int64), 0, ny - 1)
        owner = np.where(inside, self.owner[jy, jx], np.int32(-1)).astype(np.int32)
        return height, owner


def render_heightfield(geometry: SceneGeometry, lo_xy: np.ndarray, hi_xy: np.ndarray, cell_m: float, top_z: float = 10.0) -> HeightField:
    """Ray-cast straight down from z = `top_z` on a grid covering [lo_xy, hi_xy] (metres, world)."""
    lo_xy, hi_xy = np.asarray(lo_xy, dtype=np.float64), np.asarray(hi_xy, dtype=np.float64)
    if not cell_m > 0 or np.any(hi_xy <= lo_xy):
        raise ValueError(f"need cell_m > 0 and hi_xy > lo_xy, got {cell_m}, {lo_xy}, {hi_xy}")
    nx = int(np.floor((hi_xy[0] - lo_xy[0]) / cell_m + 1e-9)) + 1
    ny = int(np.floor((hi_xy[1] - lo_xy[1]) / cell_m + 1e-9)) + 1
    t, owner = cast_grid(geometry, lo_xy, cell_m, (ny, nx), top_z, upward=False)
    height = np.where(owner >= 0, top_z - t, 0.0).astype(np.float32)
    return HeightField(height=height, owner=owner, origin_xy=lo_xy.copy(), cell_m=float(cell_m))
