"""Top-down height fields of a scene: the highest surface and its owner on a regular world grid.

Gripper contact models sample the scene here rather than in the perspective depth image, so a pad
of a given size covers the same number of samples wherever it is, and sampling is a cheap lookup.

Walls are kept sharp. A plain bilinear field smears a vertical wall over the cell between the last
sample on top and the first below, which puts a thin object's wall up to a cell inside its true
position (10 % of the wrap force on a 4 mm cylinder at 0.5 mm cells). So `render_heightfield` also
casts one horizontal ray across every cell edge where the height jumps by more than `wall_rise_m`, and
`HeightField.sample` draws the wall as a straight boundary through those exact crossings inside the
cell (marching squares), with each side's own height.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import warp as wp

from biggrasp.render.raycast import SceneGeometry, cast_grid, cast_rays

wp.set_module_options({"fuse_fp": False, "enable_backward": False})

# A cell edge whose two heights differ by more than this many cells is a wall (slope above 80 degrees).
WALL_RISE_CELLS = float(np.float32(math.tan(math.radians(80.0))))
# Horizontal wall rays run this far below the top of the wall (at most halfway down it), metres.
WALL_PROBE_DEPTH_M = 0.001
WALL_REACH_SLACK = 1.0e-3  # wall rays reach this fraction of a cell past the higher sample
# Crossings are kept this fraction of an edge away from its samples (both bounds exact float32 values).
CROSSING_LO = wp.constant(float(np.float32(1.0e-3)))
CROSSING_HI = wp.constant(float(np.float32(1.0) - np.float32(1.0e-3)))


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
    wall_x : (ny, nx - 1) float32 or None. Where a wall crosses the edge from cell [iy, ix] to
        [iy, ix + 1], as a fraction of the edge from [iy, ix]; NaN where unknown (no wall, or the
        horizontal ray found none between the two centres).
    wall_y : (ny - 1, nx) float32 or None, the same for the edge from [iy, ix] to [iy + 1, ix].
    """

    height: np.ndarray
    owner: np.ndarray
    origin_xy: np.ndarray
    cell_m: float
    wall_x: np.ndarray | None = None
    wall_y: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.height.ndim != 2 or self.height.dtype != np.float32:
            raise ValueError(f"height must be (ny, nx) float32, got {self.height.shape} {self.height.dtype}")
        if self.owner.shape != self.height.shape or self.owner.dtype != np.int32:
            raise ValueError(f"owner must be {self.height.shape} int32, got {self.owner.shape} {self.owner.dtype}")
        if not self.cell_m > 0:
            raise ValueError(f"cell_m must be > 0, got {self.cell_m}")
        ny, nx = self.height.shape
        for name, shape in (("wall_x", (ny, nx - 1)), ("wall_y", (ny - 1, nx))):
            wall = getattr(self, name)
            if wall is not None and (wall.shape != shape or wall.dtype != np.float32):
                raise ValueError(f"{name} must be {shape} float32, got {wall.shape} {wall.dtype}")

    @property
    def shape(self) -> tuple[int, int]:
        return self.height.shape

    @property
    def inv_cell(self) -> np.float32:
        """1 / cell_m as the float32 both samplers multiply by."""
        return np.float32(1.0) / np.float32(self.cell_m)

    @property
    def wall_rise_m(self) -> np.float32:
        """Height jump across a cell edge above which the edge holds a wall, metres (float32)."""
        return np.float32(WALL_RISE_CELLS) * np.float32(self.cell_m)

    def with_walls(self, wall_x: np.ndarray, wall_y: np.ndarray) -> "HeightField":
        return HeightField(self.height, self.owner, self.origin_xy, self.cell_m, wall_x, wall_y)

    def kernel_arrays(self, device: str) -> "FieldArrays":
        """The field as the `sample_field` Warp function reads it, on `device`: on ``cpu`` the kernels read this
        field's arrays in place (they only read them), on ``cuda`` each is copied over once."""
        ny, nx = self.height.shape
        f = FieldArrays()
        f.height = wp.array(self.height, dtype=wp.float32, device=device, copy=False)
        f.owner = wp.array(self.owner, dtype=wp.int32, device=device, copy=False)
        f.quad, f.steep = cell_quads(f.height, self.wall_rise_m)
        # A grid one sample wide has no edges that way; the sampler still reads one crossing there (of an
        # edge whose ends are the same sample, so never crossed), which must lie inside the array.
        wall_x = self.wall_x if self.wall_x is not None and self.wall_x.size else np.full((ny, max(nx - 1, 1)), np.nan, np.float32)
        wall_y = self.wall_y if self.wall_y is not None and self.wall_y.size else np.full((max(ny - 1, 1), nx), np.nan, np.float32)
        f.wall_x = wp.array(np.ascontiguousarray(wall_x), dtype=wp.float32, device=device, copy=False)
        f.wall_y = wp.array(np.ascontiguousarray(wall_y), dtype=wp.float32, device=device, copy=False)
        f.ox = float(np.float32(self.origin_xy[0]))
        f.oy = float(np.float32(self.origin_xy[1]))
        f.cell = float(np.float32(self.cell_m))
        f.inv_cell = float(self.inv_cell)
        f.wall_rise = float(self.wall_rise_m)
        return f

    def sample(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Height and owner at world points, by the field's sampling rule.

        Parameters
        ----------
        xy : (..., 2) world x, y, metres.

        Returns
        -------
        height : (...) float32; points outside the grid read 0 (the table plane).
        owner : (...) int32; -1 outside the grid.

        The rule, per cell quad (the four samples around the point, tx, ty its position in it):
        - no edge of the quad jumps by more than `wall_rise_m` (max - min of its four heights):
          bilinear height, owner of the nearest sample;
        - otherwise the quad holds a wall. Its samples are "high" (>= the mid height m of the quad's
          extremes) or "low"; the wall is the straight boundary between them through the points where
          it crosses the quad's edges (the edge's `wall_x` / `wall_y` fraction where known, else where the
          linear interpolation of the edge reaches m); when high and low samples alternate around the
          quad (a saddle), the quad centre's mean height decides which pair is connected. A point on
          the high side gets the bilinear height of the quad with its low samples replaced by the mean
          of the high ones, and the owner of the nearest high sample; the low side likewise.

        This is the sampling rule of every contact model's NumPy reference; kernels reproduce it
        operation for operation in float32 (`sample_field`).
        """
        xy = np.asarray(xy, dtype=np.float32)
        shape = xy.shape[:-1]
        flat = xy.reshape(-1, 2)
        height, owner, _, _ = _sample_numpy(self, flat[:, 0], flat[:, 1])
        return height.reshape(shape), owner.reshape(shape)

    def sample_slope(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """`sample` plus the height's gradient (dh/dx, dh/dy) of the interpolant used at each point
        (the bilinear patch, or in a wall quad the point's side); 0 outside the grid. float32."""
        xy = np.asarray(xy, dtype=np.float32)
        shape = xy.shape[:-1]
        flat = xy.reshape(-1, 2)
        height, owner, gx, gy = _sample_numpy(self, flat[:, 0], flat[:, 1])
        return height.reshape(shape), owner.reshape(shape), gx.reshape(shape), gy.reshape(shape)


_F32 = np.float32


def _sample_numpy(field: HeightField, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    h = field.height
    ny, nx = h.shape
    inv = field.inv_cell
    fx = (x - _F32(field.origin_xy[0])) * inv
    fy = (y - _F32(field.origin_xy[1])) * inv
    inside = (fx >= 0) & (fy >= 0) & (fx <= _F32(nx - 1)) & (fy <= _F32(ny - 1))
    ix0 = np.clip(np.floor(fx).astype(np.int64), 0, max(nx - 2, 0))
    iy0 = np.clip(np.floor(fy).astype(np.int64), 0, max(ny - 2, 0))
    ix1, iy1 = np.minimum(ix0 + 1, nx - 1), np.minimum(iy0 + 1, ny - 1)
    tx = np.clip(fx - ix0.astype(_F32), _F32(0), _F32(1)).astype(_F32)
    ty = np.clip(fy - iy0.astype(_F32), _F32(0), _F32(1)).astype(_F32)
    h00, h10, h01, h11 = h[iy0, ix0], h[iy0, ix1], h[iy1, ix0], h[iy1, ix1]
    o00, o10, o01, o11 = (field.owner[iy0, ix0], field.owner[iy0, ix1], field.owner[iy1, ix0], field.owner[iy1, ix1])

    height = _bilerp(h00, h10, h01, h11, tx, ty)
    gx, gy = _bilerp_slope(h00, h10, h01, h11, tx, ty, inv)
    near_x, near_y = tx >= _F32(0.5), ty >= _F32(0.5)
    owner = np.where(near_y, np.where(near_x, o11, o01), np.where(near_x, o10, o00))

    hi_ = np.maximum(np.maximum(h00, h10), np.maximum(h01, h11))
    lo_ = np.minimum(np.minimum(h00, h10), np.minimum(h01, h11))
    wall = (hi_ - lo_) > field.wall_rise_m
    if np.any(wall):
        w = np.nonzero(wall)[0]
        hw, ow, gxw, gyw = _wall_quads(
            field, ix0[w], iy0[w], ix1[w], iy1[w], tx[w], ty[w], (h00[w], h10[w], h01[w], h11[w]), (o00[w], o10[w], o01[w], o11[w]), hi_[w], lo_[w], inv
        )
        height[w], owner[w], gx[w], gy[w] = hw, ow, gxw, gyw
    height = np.where(inside, height, _F32(0)).astype(_F32)
    owner = np.where(inside, owner, np.int32(-1)).astype(np.int32)
    gx = np.where(inside, gx, _F32(0)).astype(_F32)
    gy = np.where(inside, gy, _F32(0)).astype(_F32)
    return height, owner, gx, gy


def _bilerp(h00, h10, h01, h11, tx, ty):
    top = h00 * (_F32(1) - tx) + h10 * tx
    bottom = h01 * (_F32(1) - tx) + h11 * tx
    return (top * (_F32(1) - ty) + bottom * ty).astype(_F32)


def _bilerp_slope(h00, h10, h01, h11, tx, ty, cell):
    """Gradient of the bilinear patch, per metre (`cell` is the inverse cell size, 1/m)."""
    gx = ((h10 - h00) * (_F32(1) - ty) + (h11 - h01) * ty) * cell
    gy = ((h01 - h00) * (_F32(1) - tx) + (h11 - h10) * tx) * cell
    return gx.astype(_F32), gy.astype(_F32)


def _edge_fraction(wall: np.ndarray | None, iy: np.ndarray, ix: np.ndarray, ha, hb, mid) -> np.ndarray:
    """Crossing of an edge from sample a to sample b: the cast fraction if known, else where a->b reaches mid."""
    with np.errstate(divide="ignore", invalid="ignore"):  # edges with equal ends are never crossed
        linear = ((mid - ha) / (hb - ha)).astype(_F32)
    if wall is None or wall.size == 0:
        return _keep_off_corners(linear)
    cast = wall[iy, ix]
    return _keep_off_corners(np.where(np.isnan(cast), linear, cast).astype(_F32))


def _keep_off_corners(fraction):
    """Crossings a hair away from the samples, so a wall through a sample still has a side to test."""
    return np.clip(fraction, _F32(CROSSING_LO), _F32(CROSSING_HI)).astype(_F32)


def _side(ax, ay, bx, by, px, py):
    """Sign of the cross product (b - a) x (p - a): which side of the line a->b the point p is on."""
    return (bx - ax) * (py - ay) - (by - ay) * (px - ax)


def _wall_quads(field, ix0, iy0, ix1, iy1, tx, ty, h, o, hi_, lo_, inv_cell):
    """Height and owner in quads that hold a wall (the marching-squares rule of `HeightField.sample`)."""
    h00, h10, h01, h11 = h
    o00, o10, o01, o11 = o
    mid = ((hi_ + lo_) * _F32(0.5)).astype(_F32)
    b00, b10, b01, b11 = h00 >= mid, h10 >= mid, h01 >= mid, h11 >= mid
    one, zero = _F32(1), _F32(0)
    # Crossings on the four edges (used only where the edge's ends differ): bottom (y = 0), top (y = 1),
    # left (x = 0), right (x = 1), each as a position along its edge.
    e_b = _edge_fraction(field.wall_x, iy0, ix0, h00, h10, mid)
    e_t = _edge_fraction(field.wall_x, iy1, ix0, h01, h11, mid)
    e_l = _edge_fraction(field.wall_y, iy0, ix0, h00, h01, mid)
    e_r = _edge_fraction(field.wall_y, iy0, ix1, h10, h11, mid)
    cross_b, cross_t, cross_l, cross_r = b00 != b10, b01 != b11, b00 != b01, b10 != b11
    saddle = cross_b & cross_t & cross_l & cross_r
    # Two crossings (no saddle): the segment between them, in the order bottom, right, top, left.
    pts_x = np.stack([e_b, np.full_like(e_b, one), e_t, np.full_like(e_b, zero)])
    pts_y = np.stack([np.full_like(e_b, zero), e_r, np.full_like(e_b, one), e_l])
    crossed = np.stack([cross_b, cross_r, cross_t, cross_l])
    first = np.argmax(crossed, axis=0)
    second = 3 - np.argmax(crossed[::-1], axis=0)
    k = np.arange(len(tx))
    ax, ay, bx, by = pts_x[first, k], pts_y[first, k], pts_x[second, k], pts_y[second, k]
    # The corner farthest from the segment's line tells which side is high.
    corners_x = np.array([0, 1, 0, 1], dtype=_F32)[:, None]
    corners_y = np.array([0, 0, 1, 1], dtype=_F32)[:, None]
    corner_side = _side(ax[None], ay[None], bx[None], by[None], corners_x, corners_y)
    ref = np.argmax(np.abs(corner_side), axis=0)
    ref_high = np.stack([b00, b10, b01, b11])[ref, k]
    p_side = _side(ax, ay, bx, by, tx, ty)
    same = (p_side > 0) == (corner_side[ref, k] > 0)
    high = np.where(same, ref_high, ~ref_high)
    # Saddle: the centre's mean height says whether the high or the low corners join through the middle;
    # the other pair's corners are each cut off by the segment across their two edges.
    centre_high = (h00 + h10 + h01 + h11) * _F32(0.25) >= mid
    with np.errstate(invalid="ignore"):
        cut_00 = _side(e_b, zero, zero, e_l, tx, ty) * _side(e_b, zero, zero, e_l, zero, zero) > 0  # on corner 00's side
        cut_10 = _side(e_b, zero, one, e_r, tx, ty) * _side(e_b, zero, one, e_r, one, zero) > 0
        cut_01 = _side(zero, e_l, e_t, one, tx, ty) * _side(zero, e_l, e_t, one, zero, one) > 0
        cut_11 = _side(one, e_r, e_t, one, tx, ty) * _side(one, e_r, e_t, one, one, one) > 0
    # b00 == b11 in a saddle: when the centre has their class they are joined and 10, 01 are cut off.
    joined_00 = centre_high == b00
    in_cut = np.where(joined_00, cut_10 | cut_01, cut_00 | cut_11)
    saddle_high = np.where(joined_00, np.where(in_cut, b10, b00), np.where(in_cut, b00, b10))
    high = np.where(saddle, saddle_high, high)

    def side_corners(keep):
        """The quad's samples with those not in `keep` replaced by the mean of those in `keep`."""
        k00, k10, k01, k11 = keep
        count = k00.astype(_F32) + k10.astype(_F32) + k01.astype(_F32) + k11.astype(_F32)
        total = np.where(k00, h00, zero) + np.where(k10, h10, zero) + np.where(k01, h01, zero) + np.where(k11, h11, zero)
        mean = (total / count).astype(_F32)
        return np.where(k00, h00, mean), np.where(k10, h10, mean), np.where(k01, h01, mean), np.where(k11, h11, mean)

    hc = side_corners((b00, b10, b01, b11))
    lc = side_corners((~b00, ~b10, ~b01, ~b11))
    corners = [np.where(high, a, b) for a, b in zip(hc, lc)]
    height = _bilerp(*corners, tx, ty)
    gx, gy = _bilerp_slope(*corners, tx, ty, inv_cell)
    owner = _nearest_owner(tx, ty, (o00, o10, o01, o11), np.where(high[None], np.stack([b00, b10, b01, b11]), ~np.stack([b00, b10, b01, b11])))
    return height.astype(_F32), owner, gx, gy


def _nearest_owner(tx, ty, owners, allowed):
    """Owner of the nearest sample among the `allowed` corners (ties: the order 00, 10, 01, 11)."""
    cx = np.array([0, 1, 0, 1], dtype=_F32)[:, None]
    cy = np.array([0, 0, 1, 1], dtype=_F32)[:, None]
    d2 = (tx[None] - cx) ** 2 + (ty[None] - cy) ** 2
    d2 = np.where(allowed, d2, _F32(np.inf))
    best = np.argmin(d2, axis=0)
    return np.stack(owners)[best, np.arange(len(tx))].astype(np.int32)


@wp.struct
class FieldArrays:
    """A `HeightField` as Warp kernels read it (see `HeightField.kernel_arrays`)."""

    height: wp.array2d(dtype=wp.float32)
    owner: wp.array2d(dtype=wp.int32)
    quad: wp.array2d(dtype=wp.vec4)
    steep: wp.array2d(dtype=wp.uint8)
    wall_x: wp.array2d(dtype=wp.float32)
    wall_y: wp.array2d(dtype=wp.float32)
    ox: float
    oy: float
    cell: float
    inv_cell: float
    wall_rise: float


@wp.kernel
def _quad_kernel(height: wp.array2d(dtype=wp.float32), wall_rise: float, quad: wp.array2d(dtype=wp.vec4), steep: wp.array2d(dtype=wp.uint8)):
    iy0, ix0 = wp.tid()
    iy1 = wp.min(iy0 + 1, height.shape[0] - 1)
    ix1 = wp.min(ix0 + 1, height.shape[1] - 1)
    h00 = height[iy0, ix0]
    h10 = height[iy0, ix1]
    h01 = height[iy1, ix0]
    h11 = height[iy1, ix1]
    quad[iy0, ix0] = wp.vec4(h00, h10, h01, h11)
    hi = wp.max(wp.max(h00, h10), wp.max(h01, h11))
    lo = wp.min(wp.min(h00, h10), wp.min(h01, h11))
    steep[iy0, ix0] = wp.uint8(0)
    if hi - lo > wall_rise:
        steep[iy0, ix0] = wp.uint8(1)


def cell_quads(height: wp.array2d, wall_rise_m: float) -> tuple[wp.array2d, wp.array2d]:
    """Each cell quad's four heights and whether a wall may cross it, on `height`'s device.

    A look-up then reads one 16-byte quad instead of four heights from two rows, and tests one flag
    instead of the quad's highest and lowest sample against `wall_rise_m`; the sampler's answers are the
    same bit for bit (the flag is that test, in the same float32 operations).

    Parameters
    ----------
    height : (ny, nx) float32 Warp array, the field's heights.
    wall_rise_m : the field's `wall_rise_m`.

    Returns
    -------
    quad : (max(ny - 1, 1), max(nx - 1, 1)) vec4, the heights at [iy, ix], [iy, ix + 1], [iy + 1, ix],
        [iy + 1, ix + 1] (indices clamped to the grid).
    steep : the same shape, uint8: 1 where the quad's heights span more than `wall_rise_m`.
    """
    ny, nx = height.shape
    shape = (max(ny - 1, 1), max(nx - 1, 1))
    quad = wp.empty(shape, dtype=wp.vec4, device=height.device)
    steep = wp.empty(shape, dtype=wp.uint8, device=height.device)
    wp.launch(_quad_kernel, dim=shape, inputs=[height, float(wall_rise_m)], outputs=[quad, steep], device=height.device)
    return quad, steep


@wp.func
def _lerp2(h00: float, h10: float, h01: float, h11: float, tx: float, ty: float):
    top = h00 * (1.0 - tx) + h10 * tx
    bottom = h01 * (1.0 - tx) + h11 * tx
    return top * (1.0 - ty) + bottom * ty


@wp.func
def _crossing(cast: float, ha: float, hb: float, mid: float):
    c = cast
    # NaN (no wall found on this edge), tested as x != x: the CPU build of wp.isnan calls a library function
    # through a pointer, and around each call every float register is saved and reloaded
    if cast != cast:
        c = (mid - ha) / (hb - ha)
    return wp.clamp(c, CROSSING_LO, CROSSING_HI)


@wp.func
def _side_of(ax: float, ay: float, bx: float, by: float, px: float, py: float):
    return (bx - ax) * (py - ay) - (by - ay) * (px - ax)


@wp.func
def _pick(k: int, v0: float, v1: float, v2: float, v3: float):
    if k == 0:
        return v0
    if k == 1:
        return v1
    if k == 2:
        return v2
    return v3


@wp.func
def _lerp2_slope(h00: float, h10: float, h01: float, h11: float, tx: float, ty: float, inv_cell: float):
    gx = ((h10 - h00) * (1.0 - ty) + (h11 - h01) * ty) * inv_cell
    gy = ((h01 - h00) * (1.0 - tx) + (h11 - h10) * tx) * inv_cell
    return gx, gy


@wp.func
def _side_height(k00: int, k10: int, k01: int, k11: int, h00: float, h10: float, h01: float, h11: float, tx: float, ty: float, inv_cell: float):
    """Height and gradient of the quad's bilinear patch with the samples not kept replaced by the mean of the kept."""
    count = float(k00) + float(k10) + float(k01) + float(k11)
    total = float(0.0)
    if k00 == 1:
        total = total + h00
    if k10 == 1:
        total = total + h10
    if k01 == 1:
        total = total + h01
    if k11 == 1:
        total = total + h11
    mean = total / count
    a = mean
    b = mean
    c = mean
    d = mean
    if k00 == 1:
        a = h00
    if k10 == 1:
        b = h10
    if k01 == 1:
        c = h01
    if k11 == 1:
        d = h11
    gx, gy = _lerp2_slope(a, b, c, d, tx, ty, inv_cell)
    return _lerp2(a, b, c, d, tx, ty), gx, gy


@wp.func
def _nearest_allowed(tx: float, ty: float, a00: int, a10: int, a01: int, a11: int, o00: int, o10: int, o01: int, o11: int):
    best = float(1.0e30)
    owner = o00
    d = tx * tx + ty * ty
    if a00 == 1 and d < best:
        best = d
        owner = o00
    d = (tx - 1.0) * (tx - 1.0) + ty * ty
    if a10 == 1 and d < best:
        best = d
        owner = o10
    d = tx * tx + (ty - 1.0) * (ty - 1.0)
    if a01 == 1 and d < best:
        best = d
        owner = o01
    d = (tx - 1.0) * (tx - 1.0) + (ty - 1.0) * (ty - 1.0)
    if a11 == 1 and d < best:
        best = d
        owner = o11
    return owner


@wp.func
def sample_field(f: FieldArrays, x: float, y: float):
    """Height and owner at world (x, y) by `HeightField.sample`'s rule; (0, -1) off the grid."""
    h, o, gx, gy = sample_field_slope(f, x, y)
    return h, o


@wp.func
def sample_field_slope(f: FieldArrays, x: float, y: float):
    """Height, owner and gradient (dh/dx, dh/dy) at world (x, y) by `HeightField.sample_slope`'s rule."""
    ny = f.height.shape[0]
    nx = f.height.shape[1]
    fx = (x - f.ox) * f.inv_cell
    fy = (y - f.oy) * f.inv_cell
    # written so that NaN reads as off the grid, as in NumPy
    if not (fx >= 0.0 and fy >= 0.0 and fx <= float(nx - 1) and fy <= float(ny - 1)):
        return 0.0, -1, 0.0, 0.0
    # The steps below shorten every look-up's chain of dependent operations without changing a bit: fx, fy
    # >= 0, so truncation is the floor (one conversion instead of a rounding and a conversion), and with
    # ix0 <= fx <= ix0 + 1 (also at the clamped last cell) fx - ix0 is exact and within [0, 1] unclamped.
    ix0 = wp.min(int(fx), wp.max(nx - 2, 0))
    iy0 = wp.min(int(fy), wp.max(ny - 2, 0))
    ix1 = wp.min(ix0 + 1, nx - 1)
    iy1 = wp.min(iy0 + 1, ny - 1)
    tx = fx - float(ix0)
    ty = fy - float(iy0)
    q = f.quad[iy0, ix0]
    h00 = q[0]
    h10 = q[1]
    h01 = q[2]
    h11 = q[3]
    if f.steep[iy0, ix0] == wp.uint8(0):
        jx = ix0
        jy = iy0
        if tx >= 0.5:
            jx = ix1
        if ty >= 0.5:
            jy = iy1
        gx, gy = _lerp2_slope(h00, h10, h01, h11, tx, ty, f.inv_cell)
        return _lerp2(h00, h10, h01, h11, tx, ty), f.owner[jy, jx], gx, gy
    o00 = f.owner[iy0, ix0]
    o10 = f.owner[iy0, ix1]
    o01 = f.owner[iy1, ix0]
    o11 = f.owner[iy1, ix1]
    hi = wp.max(wp.max(h00, h10), wp.max(h01, h11))
    lo = wp.min(wp.min(h00, h10), wp.min(h01, h11))
    mid = (hi + lo) * 0.5
    b00 = int(h00 >= mid)
    b10 = int(h10 >= mid)
    b01 = int(h01 >= mid)
    b11 = int(h11 >= mid)
    e_b = _crossing(f.wall_x[iy0, ix0], h00, h10, mid)
    e_t = _crossing(f.wall_x[iy1, ix0], h01, h11, mid)
    e_l = _crossing(f.wall_y[iy0, ix0], h00, h01, mid)
    e_r = _crossing(f.wall_y[iy0, ix1], h10, h11, mid)
    cross_b = int(b00 != b10)
    cross_r = int(b10 != b11)
    cross_t = int(b01 != b11)
    cross_l = int(b00 != b01)
    high = int(0)
    if cross_b == 1 and cross_r == 1 and cross_t == 1 and cross_l == 1:
        centre_high = int((h00 + h10 + h01 + h11) * 0.25 >= mid)
        cut_00 = _side_of(e_b, 0.0, 0.0, e_l, tx, ty) * _side_of(e_b, 0.0, 0.0, e_l, 0.0, 0.0) > 0.0
        cut_10 = _side_of(e_b, 0.0, 1.0, e_r, tx, ty) * _side_of(e_b, 0.0, 1.0, e_r, 1.0, 0.0) > 0.0
        cut_01 = _side_of(0.0, e_l, e_t, 1.0, tx, ty) * _side_of(0.0, e_l, e_t, 1.0, 0.0, 1.0) > 0.0
        cut_11 = _side_of(1.0, e_r, e_t, 1.0, tx, ty) * _side_of(1.0, e_r, e_t, 1.0, 1.0, 1.0) > 0.0
        if centre_high == b00:
            high = b00
            if cut_10 or cut_01:
                high = b10
        else:
            high = b10
            if cut_00 or cut_11:
                high = b00
    else:
        # the first and last crossed edges in the order bottom, right, top, left
        first = int(-1)
        second = int(-1)
        if cross_b == 1:
            first = 0
            second = 0
        if cross_r == 1:
            if first < 0:
                first = 1
            second = 1
        if cross_t == 1:
            if first < 0:
                first = 2
            second = 2
        if cross_l == 1:
            if first < 0:
                first = 3
            second = 3
        ax = _pick(first, e_b, 1.0, e_t, 0.0)
        ay = _pick(first, 0.0, e_r, 1.0, e_l)
        bx = _pick(second, e_b, 1.0, e_t, 0.0)
        by = _pick(second, 0.0, e_r, 1.0, e_l)
        s00 = _side_of(ax, ay, bx, by, 0.0, 0.0)
        s10 = _side_of(ax, ay, bx, by, 1.0, 0.0)
        s01 = _side_of(ax, ay, bx, by, 0.0, 1.0)
        s11 = _side_of(ax, ay, bx, by, 1.0, 1.0)
        ref_side = s00
        ref_high = b00
        if wp.abs(s10) > wp.abs(ref_side):
            ref_side = s10
            ref_high = b10
        if wp.abs(s01) > wp.abs(ref_side):
            ref_side = s01
            ref_high = b01
        if wp.abs(s11) > wp.abs(ref_side):
            ref_side = s11
            ref_high = b11
        p_side = _side_of(ax, ay, bx, by, tx, ty)
        if (p_side > 0.0) == (ref_side > 0.0):
            high = ref_high
        else:
            high = 1 - ref_high
    k00 = b00
    k10 = b10
    k01 = b01
    k11 = b11
    if high == 0:
        k00 = 1 - b00
        k10 = 1 - b10
        k01 = 1 - b01
        k11 = 1 - b11
    h, gx, gy = _side_height(k00, k10, k01, k11, h00, h10, h01, h11, tx, ty, f.inv_cell)
    return h, _nearest_allowed(tx, ty, k00, k10, k01, k11, o00, o10, o01, o11), gx, gy


def render_heightfield(geometry: SceneGeometry, lo_xy: np.ndarray, hi_xy: np.ndarray, cell_m: float, top_z: float | None = None) -> HeightField:
    """Ray-cast straight down from z = `top_z` on a grid covering [lo_xy, hi_xy] (metres, world), then
    locate every wall between neighbouring samples with one horizontal ray (see the module docstring).

    `top_z` defaults to 1 cm above the highest object, so heights keep float32's precision near the
    scene (about 3e-8 m) rather than that of a distant ray origin.
    """
    lo_xy, hi_xy = np.asarray(lo_xy, dtype=np.float64), np.asarray(hi_xy, dtype=np.float64)
    if not cell_m > 0 or np.any(hi_xy <= lo_xy):
        raise ValueError(f"need cell_m > 0 and hi_xy > lo_xy, got {cell_m}, {lo_xy}, {hi_xy}")
    if top_z is None:
        top_z = (float(geometry.box_hi.numpy()[:, 2].max()) if geometry.count else 0.0) + 0.01
    nx = int(np.floor((hi_xy[0] - lo_xy[0]) / cell_m + 1e-9)) + 1
    ny = int(np.floor((hi_xy[1] - lo_xy[1]) / cell_m + 1e-9)) + 1
    t, owner = cast_grid(geometry, lo_xy, cell_m, (ny, nx), top_z, upward=False)
    height = np.where(owner >= 0, top_z - t, 0.0).astype(np.float32)
    field = HeightField(height=height, owner=owner, origin_xy=lo_xy.copy(), cell_m=float(cell_m))
    return field.with_walls(*locate_walls(field, geometry))


def surface_above(geometry: SceneGeometry, xy: np.ndarray, margin_m: float, cell_m: float) -> tuple[HeightField, np.ndarray, int]:
    """The surface point above world (x, y) metres, on a height field of `cell_m` covering ±`margin_m`
    around it: (the field, (1, 3) float64 point, the owner there: object id, 0 table, -1 nothing)."""
    xy = np.asarray(xy, dtype=np.float64).reshape(2)
    field = render_heightfield(geometry, xy - margin_m, xy + margin_m, cell_m)
    z, owner = field.sample(xy[None])
    return field, np.array([[xy[0], xy[1], float(z[0])]]), int(owner[0])


def locate_walls(field: HeightField, geometry: SceneGeometry) -> tuple[np.ndarray, np.ndarray]:
    """`wall_x`, `wall_y` of `field`: for every edge whose heights differ by more than `wall_rise_m`, a
    horizontal ray from the lower sample's centre towards the higher one, `WALL_PROBE_DEPTH_M` below the
    higher top (at most halfway down), finds where the wall stands between them."""
    h = field.height
    cell = float(field.cell_m)
    ox, oy = float(field.origin_xy[0]), float(field.origin_xy[1])
    origins, directions, where = [], [], []
    for axis in (1, 0):  # x edges, then y edges
        a = h[:, :-1] if axis == 1 else h[:-1, :]
        b = h[:, 1:] if axis == 1 else h[1:, :]
        iy, ix = np.nonzero(np.abs(b - a) > field.wall_rise_m)
        ha, hb = a[iy, ix].astype(np.float64), b[iy, ix].astype(np.float64)
        up = hb > ha  # the wall rises from sample a to sample b
        low_x = ox + (ix + np.where(up | (axis == 0), 0, 1)) * cell
        low_y = oy + (iy + np.where(up | (axis == 1), 0, 1)) * cell
        top = np.maximum(ha, hb)
        z = top - np.minimum(WALL_PROBE_DEPTH_M, 0.5 * np.abs(hb - ha))
        sign = np.where(up, 1.0, -1.0)
        d = np.zeros((len(iy), 3))
        d[:, 0 if axis == 1 else 1] = sign * cell
        origins.append(np.stack([low_x, low_y, z], axis=-1))
        directions.append(d)
        where.append((axis, iy, ix, up))
    origins = np.concatenate(origins) if origins else np.zeros((0, 3))
    directions = np.concatenate(directions) if directions else np.zeros((0, 3))
    # A little past the far centre: a wall standing exactly on a sample is found at t = 1 despite rounding.
    hits = cast_rays(geometry, origins, directions, max_t=1.0 + WALL_REACH_SLACK)
    walls = []
    start = 0
    for axis, iy, ix, up in where:
        t = hits.t[start : start + len(iy)]
        start += len(iy)
        shape = (h.shape[0], h.shape[1] - 1) if axis == 1 else (h.shape[0] - 1, h.shape[1])
        wall = np.full(shape, np.nan, dtype=np.float32)
        found = np.isfinite(t)
        t = np.minimum(t, 1.0)
        frac = np.where(up, t, 1.0 - t).astype(np.float32)
        wall[iy[found], ix[found]] = frac[found]
        walls.append(wall)
    return walls[0], walls[1]
