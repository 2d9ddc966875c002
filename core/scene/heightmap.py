"""Height fields used to drop objects onto the table and onto each other without interpenetration.

An object in one stable pose is described by two maps over a square grid in its pose frame (resting
on z = 0, centre of mass on the z axis): the lowest (`bottom`) and highest (`top`) surface point of
every vertical column, found by ray casting up and down through the mesh. The table keeps the top
surface of everything placed so far. Dropping an object at (x, y, yaw) lowers it until its bottom
map touches the table's top map; the cells that touch are its support.

The height-field view is conservative: what lies under an overhang counts as solid, so objects never
slide under one another, and with the table map dilated by one cell no sliver thinner than a cell
can hide between two samples.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from biggrasp.disk_cache import load_arrays, save_arrays
from biggrasp.objects.model import ObjectModel
from biggrasp.render.raycast import MeshBank, MeshInstance, SceneGeometry, cast_grid
from biggrasp.scene.drop_kernel import DropScratch, FootprintCells


@dataclass(frozen=True)
class PoseFootprint:
    """Column extremes of an object in one resting pose.

    Attributes
    ----------
    cell_m : grid spacing, metres.
    origin_xy : (2,) pose-frame x, y of cell [0, 0]'s centre, metres.
    bottom : (ny, nx) float32, lowest surface z of each column, metres; +inf where the column is empty.
        The outermost rows and columns are always empty, so clipped look-ups outside read as empty.
    top : (ny, nx) float32, highest surface z of each column; -inf where empty.
    radius_m : largest horizontal distance of an occupied cell centre from the vertical axis, metres.
    height_m : highest point above the resting plane, metres.
    cells_xy32 : (K, 2) float32 pose-frame x, y of the K occupied cell centres, metres, grouped by
        block: the cells of block b are ``block_start[b]:block_start[b + 1]``.
    cells_bottom : (K,) float32, `bottom` at those cells.
    block_start : (B + 1,) int32 offsets of the B non-empty blocks of `DROP_BLOCK` x `DROP_BLOCK` cells.
    block_xy32 : (B, 2) float32 pose-frame x, y of each block's centre, metres.
    block_bottom : (B,) float32, lowest `bottom` of each block.
    block_probe : (B,) int32, the cell (index into `cells_*`) of each block's lowest bottom.
    kernel_cells : the cells and blocks as Warp arrays for `drop_kernel`.
    """

    cell_m: float
    origin_xy: np.ndarray
    bottom: np.ndarray
    top: np.ndarray
    radius_m: float
    height_m: float
    cells_xy32: np.ndarray
    cells_bottom: np.ndarray
    block_start: np.ndarray
    block_xy32: np.ndarray
    block_bottom: np.ndarray
    block_probe: np.ndarray
    kernel_cells: FootprintCells

    @property
    def occupied(self) -> np.ndarray:
        return np.isfinite(self.bottom)


def pose_footprint(bank: MeshBank, model: ObjectModel, pose: np.ndarray, cell_m: float) -> PoseFootprint:
    """Ray-cast the bottom and top maps of `model` transformed by the resting `pose` (4, 4)."""
    verts = model.vertices @ pose[:3, :3].T + pose[:3, 3]
    lo, hi = verts.min(axis=0), verts.max(axis=0)
    nx = int(np.ceil((hi[0] - lo[0]) / cell_m)) + 3
    ny = int(np.ceil((hi[1] - lo[1]) / cell_m)) + 3
    origin = np.array([lo[0] - cell_m, lo[1] - cell_m])
    geometry = SceneGeometry(bank, [MeshInstance(1, model.key, model.vertices, model.faces, pose)], table_size_m=None)
    below, above = lo[2] - 0.01, hi[2] + 0.01
    t_up, id_up = cast_grid(geometry, origin, cell_m, (ny, nx), below, upward=True)
    t_down, id_down = cast_grid(geometry, origin, cell_m, (ny, nx), above, upward=False)
    bottom = np.where(id_up > 0, below + t_up, np.inf).astype(np.float32)
    top = np.where(id_down > 0, above - t_down, -np.inf).astype(np.float32)
    bottom[[0, -1], :] = bottom[:, [0, -1]] = np.inf  # empty border (the grid has a cell of margin)
    top[[0, -1], :] = top[:, [0, -1]] = -np.inf
    return footprint_from_maps(cell_m, origin, bottom, top)


# Bump when `pose_footprint` changes what it computes, so older cache entries are not reused.
FOOTPRINT_VERSION = 1


def cached_pose_footprint(bank: MeshBank, model: ObjectModel, pose: np.ndarray, cell_m: float, cache_dir: Path | None) -> PoseFootprint:
    """`pose_footprint`, kept in ``<cache_dir>/footprints/<sha256 of mesh, pose and cell>.npz`` when `cache_dir` is set."""
    if cache_dir is None:
        return pose_footprint(bank, model, pose, cell_m)
    key = hashlib.sha256(f"{FOOTPRINT_VERSION}:{model.key}:{cell_m!r}:".encode() + np.asarray(pose, dtype=np.float64).tobytes())
    path = Path(cache_dir) / "footprints" / f"{key.hexdigest()}.npz"
    maps = load_arrays(path, ("origin_xy", "bottom", "top"))
    if maps is not None:
        return footprint_from_maps(cell_m, maps["origin_xy"], maps["bottom"], maps["top"])
    fp = pose_footprint(bank, model, pose, cell_m)
    save_arrays(path, origin_xy=fp.origin_xy, bottom=fp.bottom, top=fp.top)
    return fp


def footprint_from_maps(cell_m: float, origin_xy: np.ndarray, bottom: np.ndarray, top: np.ndarray) -> PoseFootprint:
    """A `PoseFootprint` from its two maps (as `pose_footprint` casts them or a cache stored them)."""
    origin = np.asarray(origin_xy, dtype=np.float64)
    height = float(top[np.isfinite(top)].max()) if np.isfinite(top).any() else 0.0
    # the cells block by block (blocks row by row, cells row by row within a block)
    k = DROP_BLOCK
    ny, nx = bottom.shape
    nby, nbx = -(-ny // k), -(-nx // k)
    padded = np.full((nby * k, nbx * k), np.inf, dtype=np.float32)
    padded[:ny, :nx] = bottom
    by_block = padded.reshape(nby, k, nbx, k).transpose(0, 2, 1, 3).ravel()
    where = np.flatnonzero(np.isfinite(by_block))
    block, within = np.divmod(where, k * k)
    oy = (block // nbx) * k + within // k
    ox = (block % nbx) * k + within % k
    x, y = origin[0] + ox * cell_m, origin[1] + oy * cell_m
    radius = float(np.sqrt(x * x + y * y).max()) if len(ox) else 0.0
    cells_bottom = by_block[where]
    counts = np.bincount(block, minlength=nby * nbx)
    blocks = np.flatnonzero(counts)
    block_start = np.concatenate([[0], np.cumsum(counts[blocks])])
    block_bottom = np.minimum.reduceat(cells_bottom, block_start[:-1]) if len(where) else np.zeros(0, dtype=np.float32)
    # the first cell of each block that holds its lowest bottom
    low = np.flatnonzero(cells_bottom == np.repeat(block_bottom, counts[blocks]))
    block_probe = low[np.searchsorted(low, block_start[:-1])]
    centre = (np.column_stack([blocks % nbx, blocks // nbx]) * k + (k - 1) / 2.0) * cell_m + origin
    arrays = {
        "cells_xy32": np.column_stack([x, y]).astype(np.float32), "cells_bottom": cells_bottom,
        "block_start": block_start.astype(np.int32), "block_xy32": centre.astype(np.float32),
        "block_bottom": block_bottom.astype(np.float32), "block_probe": block_probe.astype(np.int32),
    }
    return PoseFootprint(
        cell_m=float(cell_m), origin_xy=origin, bottom=bottom, top=top, radius_m=radius, height_m=height,
        kernel_cells=FootprintCells.wrap(**arrays), **arrays,
    )


# Side, in footprint cells, of the blocks a drop bounds before it looks at their cells.
DROP_BLOCK = 8
# Every cell of a block falls within this many table cells (along x and along y) of the cell its centre
# falls in: half the block's diagonal, (DROP_BLOCK - 1) / sqrt(2) cells, plus one for the rounding down.
DROP_REACH = int(np.ceil((DROP_BLOCK - 1) / np.sqrt(2.0))) + 1


# Side, in table cells, of the table's coarse blocks: `TableHeightField.free_distance_m` measures on them and
# `TableHeightField.drop` bounds footprint blocks with them.
TABLE_BLOCK = 4
# A footprint block's cells fall within this many coarse blocks (along x and y) of its centre's block.
DROP_REACH_BLOCKS = -(-DROP_REACH // TABLE_BLOCK)


@dataclass(frozen=True)
class Drop:
    """Where a dropped object comes to rest.

    Attributes
    ----------
    z : lift of the pose frame above the table, metres (0 = resting on the table).
    contact_xy : (K, 2) world x, y of the cells where it touches, metres.
    contact_owner : (K,) int32, what it touches there: 0 table, k object id.
    inside_table : every occupied column lies on the table.
    centre_supported : the mass centre lies at least the support margin inside the contacts' convex hull.
    contact_centroid_xy : (2,) mean world x, y of the contact cells, metres (0, 0 without contacts).
    supports : what it touches, each once, ascending (0 the table, k object k).
    """

    z: float
    contact_xy: np.ndarray
    contact_owner: np.ndarray
    inside_table: bool
    centre_supported: bool
    contact_centroid_xy: np.ndarray
    supports: tuple[int, ...]

    @classmethod
    def off_table(cls) -> "Drop":
        """A drop with a column off the table: no rest, no contacts."""
        return cls(z=0.0, contact_xy=np.zeros((0, 2)), contact_owner=np.zeros(0, dtype=np.int32), inside_table=False,
                   centre_supported=False, contact_centroid_xy=np.zeros(2), supports=())


class TableHeightField:
    """Top surface (and its owner) of everything placed on a square table at z = 0.

    `top` (n, n) float32 >= 0 is the highest surface over each cell, metres; `owner` (n, n) int32 what it
    belongs to (0 the table, k object k).

    Parameters
    ----------
    table_size_m : table side, metres; the table is centred at the origin.
    cell_m : grid spacing, metres.
    """

    def __init__(self, table_size_m: float, cell_m: float) -> None:
        self.half = table_size_m / 2.0
        self.cell_m = cell_m
        self.n = int(np.ceil(table_size_m / cell_m))
        self.top = np.zeros((self.n, self.n), dtype=np.float32)
        self.owner = np.zeros((self.n, self.n), dtype=np.int32)
        # The surface a dropped object meets: `top` dilated by one cell, so nothing thinner than a
        # cell slips between two samples, and its owner; kept up to date by `place`.
        self.top_dilated = self.top.copy()
        self.owner_dilated = self.owner.copy()
        # Per coarse block of TABLE_BLOCK x TABLE_BLOCK cells, kept up to date by `place`: whether an
        # object covers one of its cells (see `free_distance_m`), and the highest dilated surface within
        # DROP_REACH_BLOCKS blocks, which bounds what a footprint block can meet (see `drop`).
        m = -(-self.n // TABLE_BLOCK)
        self.covered_blocks = np.zeros((m, m), dtype=bool)
        self.block_top = np.zeros((m, m), dtype=np.float32)
        self.block_window = np.zeros((m, m), dtype=np.float32)
        self._drop = DropScratch(self.top_dilated, self.block_window, TABLE_BLOCK)

    def _centre(self, index: np.ndarray) -> np.ndarray:
        return -self.half + (index + 0.5) * self.cell_m

    def _top_over(self, fp: PoseFootprint, yaw: float, xy: np.ndarray):
        """Table cells covering the rotated footprint, and the footprint's top map sampled there.

        Returns the table cell indices (ix (nx,) along x, iy (ny,) along y) and the top map, (ny, nx).
        Every table cell is mapped back into the pose frame and takes the nearest footprint cell, so
        the raised surface has no holes; the footprint's empty border answers for everything outside it.
        """
        c, s = np.cos(yaw), np.sin(yaw)
        ny, nx = fp.top.shape
        corners = fp.origin_xy + np.array([[0, 0], [nx - 1, 0], [0, ny - 1], [nx - 1, ny - 1]]) * fp.cell_m
        world = corners @ np.array([[c, s], [-s, c]]) + xy
        i0 = np.floor((world.min(axis=0) + self.half) / self.cell_m).astype(int)
        i1 = np.ceil((world.max(axis=0) + self.half) / self.cell_m).astype(int)
        ix = np.arange(i0[0], i1[0] + 1)
        iy = np.arange(i0[1], i1[1] + 1)
        dx, dy = (self._centre(ix) - xy[0]) / fp.cell_m, (self._centre(iy) - xy[1]) / fp.cell_m

        def nearest(along_x: np.ndarray, along_y: np.ndarray, size: int) -> np.ndarray:
            """Index of the nearest footprint cell, from its float32 position in cells split by axis."""
            index = along_x.astype(np.float32)[None, :] + along_y.astype(np.float32)[:, None]
            np.rint(index, out=index)
            np.clip(index, 0, size - 1, out=index)
            return index.astype(np.int32)

        jx = nearest(c * dx - fp.origin_xy[0] / fp.cell_m, s * dy, nx)
        jy = nearest(-s * dx, c * dy - fp.origin_xy[1] / fp.cell_m, ny)
        jy *= nx
        jy += jx
        return ix, iy, fp.top.ravel()[jy]

    def _dilate(self, y0: int, y1: int, x0: int, x1: int) -> None:
        """Refresh the one-cell dilation of rows y0:y1, columns x0:x1: the 3 x 3 maximum of `top`, and the
        owner of the first neighbour (row by row) that holds it."""
        y0, x0 = max(y0, 0), max(x0, 0)
        y1, x1 = min(y1, self.n), min(x1, self.n)
        if y1 <= y0 or x1 <= x0:
            return
        # the window plus one cell on each side, empty where that side is off the table
        wy0, wx0, wy1, wx1 = max(y0 - 1, 0), max(x0 - 1, 0), min(y1 + 1, self.n), min(x1 + 1, self.n)
        h, w = y1 - y0 + 2, x1 - x0 + 2
        top = np.full((h, w), -np.inf, dtype=np.float32)
        owner = np.full((h, w), -1, dtype=np.int32)
        inner = (slice(wy0 - y0 + 1, wy1 - y0 + 1), slice(wx0 - x0 + 1, wx1 - x0 + 1))
        top[inner] = self.top[wy0:wy1, wx0:wx1]
        owner[inner] = self.owner[wy0:wy1, wx0:wx1]
        # One maximum over (height, earliest place). The key's high 32 bits hold the float32 height's bit
        # pattern, which orders as the heights do (all >= 0 but the -inf padding, which orders below
        # them); its low 32 bits hold the place counted backwards, so of equal heights the earliest wins.
        key = top.view(np.int32).astype(np.int64)
        key <<= 32
        key |= np.arange(top.size - 1, -1, -1, dtype=np.int64).reshape(h, w)
        rows = np.maximum(np.maximum(key[:-2], key[1:-1]), key[2:])
        best = np.maximum(np.maximum(rows[:, :-2], rows[:, 1:-1]), rows[:, 2:])
        self.top_dilated[y0:y1, x0:x1] = (best >> 32).astype(np.int32).view(np.float32)
        best &= np.int64(0xFFFFFFFF)
        self.owner_dilated[y0:y1, x0:x1] = owner.ravel()[top.size - 1 - best]

    def drop(self, fp: PoseFootprint, yaw: float, xy: np.ndarray, clearance_m: float, contact_tol_m: float, support_margin_m: float) -> Drop:
        """Lower the footprint at (xy, yaw) until it rests `clearance_m` above what lies below.

        Every occupied footprint cell is carried to the world and meets the dilated top of the table
        cell it falls in; the dilation covers the table cells that the rotated grid steps over. The
        lift is the largest (surface below - bottom of the cell) over the cells, at least 0, and the
        contacts are the table cells where that gap is within `contact_tol_m` of the lift. A drop with
        any column off the table (within a cell of its edge) stops there (``inside_table`` False, no
        contacts). Positions are computed in float32 table-cell units (exact to ~1e-4 cells). The mass
        centre, on the vertical through `xy`, is supported if it lies at least `support_margin_m` inside
        the convex hull of the contact cells' centres.

        Only the cells that can decide the result are looked at: each footprint block has an upper
        bound of its gaps (the highest surface near its centre, `block_window`, over its lowest bottom)
        and gives a lower bound of the lift (the gap of its lowest cell). A block whose upper bound is
        below the lift's lower bound minus the tolerance holds neither the largest gap nor a contact.
        The work runs in `drop_kernel`.
        """
        c, s = np.float32(np.cos(yaw) / self.cell_m), np.float32(np.sin(yaw) / self.cell_m)
        u0, v0 = np.float32((xy[0] + self.half) / self.cell_m), np.float32((xy[1] + self.half) / self.cell_m)
        # the footprint's radius bounds its cells: only a drop near the edge needs to look at all of them
        near_edge = max(abs(xy[0]), abs(xy[1])) + fp.radius_m > self.half - 1.001 * self.cell_m
        if len(fp.cells_bottom) == 0:
            return Drop.off_table()
        centre = ((xy[1] + self.half) / self.cell_m - 0.5, (xy[0] + self.half) / self.cell_m - 0.5)  # (row, column)
        found = self._drop.run(fp.kernel_cells, c, s, u0, v0, near_edge, contact_tol_m, centre, support_margin_m / self.cell_m)
        if not found.inside:
            return Drop.off_table()
        touching = np.sort(found.contacts)
        iy, ix = np.divmod(touching, self.n)
        owner = self.owner_dilated.ravel()[touching]
        row, col = found.contact_mean
        return Drop(
            z=found.lift_m + clearance_m,
            contact_xy=self._centre(np.column_stack([ix, iy])),
            contact_owner=owner,
            inside_table=True,
            centre_supported=found.centre_supported,
            contact_centroid_xy=self._centre(np.array([col, row])),
            supports=tuple(np.flatnonzero(np.bincount(owner)).tolist()) if len(owner) else (),
        )

    def free_distance_m(self) -> np.ndarray | None:
        """(m, m) lower bound of the distance from every cell centre of each block of `TABLE_BLOCK` x `TABLE_BLOCK`
        cells to the nearest cell covered by an object, metres; m = ceil(n / TABLE_BLOCK).

        None if no cell is covered. The transform runs on the blocks (TABLE_BLOCK^2 times fewer cells than
        the table) and subtracts the largest error that makes: two cell centres of blocks whose centres
        are d apart lie at least d - (TABLE_BLOCK - 1) sqrt(2) cells apart.
        """
        if not self.covered_blocks.any():
            return None
        from scipy.ndimage import distance_transform_edt

        k = TABLE_BLOCK
        return (distance_transform_edt(~self.covered_blocks) * k - (k - 1) * np.sqrt(2.0)) * self.cell_m

    def free_spot(self, rng: np.random.Generator, distance: np.ndarray | None, radius_m: float, reach_m: float) -> np.ndarray | None:
        """A random cell centre (x, y) within +-reach_m at least radius_m from every object, or None if there is none.

        `distance` comes from `free_distance_m` (None: the table is empty, any point will do). Every
        admissible cell is equally likely.
        """
        if distance is None:
            return rng.uniform(-reach_m, reach_m, size=2)
        k = TABLE_BLOCK
        lo = int(np.searchsorted(self._centre(np.arange(self.n)), -reach_m))  # the first cell centred within reach
        hi = self.n - lo
        if hi <= lo:
            return None
        first, last = lo // k, -(-hi // k)
        starts = np.maximum(np.arange(first, last) * k, lo)
        sizes = np.minimum(np.arange(first + 1, last + 1) * k, hi) - starts  # cells of each block row (column) in range
        by, bx = np.nonzero(distance[first:last, first:last] >= radius_m)
        if len(by) == 0:
            return None
        cells = sizes[by] * sizes[bx]
        end = np.cumsum(cells)
        pick = int(rng.integers(int(end[-1])))
        b = int(np.searchsorted(end, pick, side="right"))
        row, col = divmod(pick - int(end[b] - cells[b]), int(sizes[bx[b]]))
        return np.array([self._centre(starts[bx[b]] + col), self._centre(starts[by[b]] + row)])

    def place(self, fp: PoseFootprint, yaw: float, xy: np.ndarray, z: float, object_id: int) -> None:
        """Raise the table's top surface by the placed object's top map."""
        xy = np.asarray(xy, dtype=np.float64)
        ix, iy, top = self._top_over(fp, yaw, xy)
        # the part of the covered rectangle on the table, in footprint-sample and table coordinates
        tx = slice(max(int(ix[0]), 0), min(int(ix[-1]) + 1, self.n))
        ty = slice(max(int(iy[0]), 0), min(int(iy[-1]) + 1, self.n))
        new = top[ty.start - iy[0] : ty.stop - iy[0], tx.start - ix[0] : tx.stop - ix[0]] + np.float32(z)
        current, owner = self.top[ty, tx], self.owner[ty, tx]  # views
        higher = new > current
        current[higher] = new[higher]
        owner[higher] = object_id
        self._dilate(int(iy[0]) - 1, int(iy[-1]) + 2, int(ix[0]) - 1, int(ix[-1]) + 2)
        self._refresh_blocks(int(iy[0]) - 1, int(iy[-1]) + 2, int(ix[0]) - 1, int(ix[-1]) + 2)

    def _refresh_blocks(self, y0: int, y1: int, x0: int, x1: int) -> None:
        """Recompute the coarse-block maps after the dilation changed rows y0:y1, columns x0:x1."""
        from scipy.ndimage import maximum_filter

        k, m = TABLE_BLOCK, self.block_top.shape[0]
        by0, bx0 = max(y0, 0) // k, max(x0, 0) // k
        by1, bx1 = -(-min(y1, self.n) // k), -(-min(x1, self.n) // k)
        if by1 <= by0 or bx1 <= bx0:
            return
        h, w = by1 - by0, bx1 - bx0
        top = np.zeros((h * k, w * k), dtype=np.float32)  # the table's last blocks may hang over its edge
        owner = np.zeros((h * k, w * k), dtype=np.int32)
        part = (slice(by0 * k, by1 * k), slice(bx0 * k, bx1 * k))
        top[: min(h * k, self.n - by0 * k), : min(w * k, self.n - bx0 * k)] = self.top_dilated[part]
        owner[: min(h * k, self.n - by0 * k), : min(w * k, self.n - bx0 * k)] = self.owner_dilated[part]
        self.block_top[by0:by1, bx0:bx1] = _block_max(top, k)
        self.covered_blocks[by0:by1, bx0:bx1] = _block_max(owner, k) > 0
        r = DROP_REACH_BLOCKS
        wy0, wx0, wy1, wx1 = max(by0 - r, 0), max(bx0 - r, 0), min(by1 + r, m), min(bx1 + r, m)
        ry0, rx0 = max(wy0 - r, 0), max(wx0 - r, 0)
        # 'nearest' only repeats blocks of the table's own edge, which the window holds anyway
        best = maximum_filter(self.block_top[ry0 : min(wy1 + r, m), rx0 : min(wx1 + r, m)], size=2 * r + 1, mode="nearest")
        self.block_window[wy0:wy1, wx0:wx1] = best[wy0 - ry0 : wy1 - ry0, wx0 - rx0 : wx1 - rx0]


def _block_max(a: np.ndarray, k: int) -> np.ndarray:
    """(h k, w k) -> (h, w): the maximum of each k x k block (strided maxima: faster than a reshaped max)."""
    cols = a[:, 0::k].copy()
    for i in range(1, k):
        np.maximum(cols, a[:, i::k], out=cols)
    out = cols[0::k].copy()
    for i in range(1, k):
        np.maximum(out, cols[i::k], out=out)
    return out
