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
    cells_xy32 : (K, 2) float32 pose-frame x, y of the K occupied cell centres, metres.
    cells_bottom : (K,) float32, `bottom` at those cells.
    """

    cell_m: float
    origin_xy: np.ndarray
    bottom: np.ndarray
    top: np.ndarray
    radius_m: float
    height_m: float
    cells_xy32: np.ndarray
    cells_bottom: np.ndarray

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
    occupied = np.isfinite(bottom)
    oy, ox = np.nonzero(occupied)
    x, y = origin[0] + ox * cell_m, origin[1] + oy * cell_m
    radius = float(np.sqrt(x * x + y * y).max()) if len(ox) else 0.0
    height = float(top[np.isfinite(top)].max()) if np.isfinite(top).any() else 0.0
    return PoseFootprint(
        cell_m=float(cell_m), origin_xy=origin, bottom=bottom, top=top, radius_m=radius, height_m=height,
        cells_xy32=np.column_stack([x, y]).astype(np.float32), cells_bottom=bottom[occupied],
    )


# Side of the cell blocks on which `TableHeightField.free_distance_m` measures distances.
FREE_BLOCK = 2


@dataclass(frozen=True)
class Drop:
    """Where a dropped object comes to rest.

    Attributes
    ----------
    z : lift of the pose frame above the table, metres (0 = resting on the table).
    contact_xy : (K, 2) world x, y of the cells where it touches, metres.
    contact_owner : (K,) int32, what it touches there: 0 table, k object id.
    inside_table : every occupied column lies on the table.
    """

    z: float
    contact_xy: np.ndarray
    contact_owner: np.ndarray
    inside_table: bool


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
        dx, dy = (self._centre(ix) - xy[0])[None, :], (self._centre(iy) - xy[1])[:, None]
        jx = np.clip(np.rint((c * dx + s * dy - fp.origin_xy[0]) / fp.cell_m).astype(np.intp), 0, nx - 1)
        jy = np.clip(np.rint((-s * dx + c * dy - fp.origin_xy[1]) / fp.cell_m).astype(np.intp), 0, ny - 1)
        return ix, iy, fp.top.ravel()[jy * nx + jx]

    def _dilate(self, y0: int, y1: int, x0: int, x1: int) -> None:
        """Refresh the one-cell dilation of rows y0:y1, columns x0:x1: the 3 x 3 maximum of `top`, and the
        owner of the first neighbour (row by row) that holds it."""
        from scipy.ndimage import maximum_filter

        y0, x0 = max(y0, 0), max(x0, 0)
        y1, x1 = min(y1, self.n), min(x1, self.n)
        if y1 <= y0 or x1 <= x0:
            return
        # the window plus one cell on each side, padded as empty where that side is off the table
        wy0, wx0 = max(y0 - 1, 0), max(x0 - 1, 0)
        pad = ((int(y0 == 0), int(y1 == self.n)), (int(x0 == 0), int(x1 == self.n)))
        top = np.pad(self.top[wy0 : min(y1 + 1, self.n), wx0 : min(x1 + 1, self.n)], pad, constant_values=-np.inf)
        owner = np.pad(self.owner[wy0 : min(y1 + 1, self.n), wx0 : min(x1 + 1, self.n)], pad, constant_values=-1)
        h, w = y1 - y0, x1 - x0
        best = maximum_filter(top, size=3, mode="constant", cval=-np.inf)[1 : 1 + h, 1 : 1 + w]
        best_owner = np.empty((h, w), dtype=np.int32)
        for oy, ox in reversed([(oy, ox) for oy in range(3) for ox in range(3)]):  # the first in scan order is written last
            np.copyto(best_owner, owner[oy : oy + h, ox : ox + w], where=top[oy : oy + h, ox : ox + w] == best)
        self.top_dilated[y0:y1, x0:x1] = best
        self.owner_dilated[y0:y1, x0:x1] = best_owner

    def drop(self, fp: PoseFootprint, yaw: float, xy: np.ndarray, clearance_m: float, contact_tol_m: float) -> Drop:
        """Lower the footprint at (xy, yaw) until it rests `clearance_m` above what lies below.

        Every occupied footprint cell is carried to the world and meets the dilated top of the table
        cell it falls in; the dilation covers the table cells that the rotated grid steps over. A drop
        with any column off the table (within a cell of its edge) stops there (``inside_table`` False,
        no contacts). Positions are computed in float32 table-cell units (exact to ~1e-4 cells).
        """
        c, s = np.cos(yaw) / self.cell_m, np.sin(yaw) / self.cell_m
        px, py = fp.cells_xy32[:, 0], fp.cells_xy32[:, 1]
        # u, v: the cells' world x, y in table cells from the table's corner
        u = px * np.float32(c)
        u -= py * np.float32(s)
        u += np.float32((xy[0] + self.half) / self.cell_m)
        v = px * np.float32(s)
        v += py * np.float32(c)
        v += np.float32((xy[1] + self.half) / self.cell_m)
        # the footprint's radius bounds its cells: only a drop near the edge needs their extremes
        near_edge = max(abs(xy[0]), abs(xy[1])) + fp.radius_m > self.half - 1.001 * self.cell_m
        if len(u) == 0 or near_edge and (min(u.min(), v.min()) < 1.0 or max(u.max(), v.max()) > self.n - 1):
            return Drop(z=0.0, contact_xy=np.zeros((0, 2)), contact_owner=np.zeros(0, dtype=np.int32), inside_table=False)
        flat = v.astype(np.intp)
        flat *= self.n
        flat += u.astype(np.intp)
        gap = self.top_dilated.ravel()[flat]
        gap -= fp.cells_bottom
        lift = float(max(gap.max(), 0.0))
        cells = np.unique(flat[gap >= lift - contact_tol_m])
        iy, ix = np.divmod(cells, self.n)
        return Drop(
            z=lift + clearance_m,
            contact_xy=np.column_stack([self._centre(ix), self._centre(iy)]),
            contact_owner=self.owner_dilated.ravel()[cells],
            inside_table=True,
        )

    def free_distance_m(self) -> np.ndarray | None:
        """(n, n) lower bound of every cell centre's distance to the nearest cell covered by an object, metres.

        None if no cell is covered. The transform runs on blocks of `FREE_BLOCK` x `FREE_BLOCK` cells
        (FREE_BLOCK^2 times fewer cells) and subtracts the largest error that can make: two cell
        centres of blocks whose centres are d apart lie at least d - (FREE_BLOCK - 1) sqrt(2) cells apart.
        """
        covered = self.owner_dilated > 0
        if not covered.any():
            return None
        from scipy.ndimage import distance_transform_edt

        k = FREE_BLOCK
        m = -(-self.n // k)
        blocks = np.zeros((m, m), dtype=bool)
        for oy in range(k):
            for ox in range(k):
                part = covered[oy::k, ox::k]
                blocks[: part.shape[0], : part.shape[1]] |= part
        bound = (distance_transform_edt(~blocks) * k - (k - 1) * np.sqrt(2.0)) * self.cell_m
        return np.repeat(np.repeat(bound, k, axis=0), k, axis=1)[: self.n, : self.n]

    def free_spot(self, rng: np.random.Generator, distance: np.ndarray | None, radius_m: float, reach_m: float) -> np.ndarray | None:
        """A random (x, y) within +-reach_m at least radius_m from every object, or None if there is none.

        `distance` comes from `free_distance_m` (None: the table is empty, any point will do).
        """
        if distance is None:
            return rng.uniform(-reach_m, reach_m, size=2)
        lo = int(np.ceil((self.half - reach_m) / self.cell_m))
        hi = self.n - lo
        iy, ix = np.nonzero(distance[lo:hi, lo:hi] >= radius_m)
        if len(ix) == 0:
            return None
        k = int(rng.integers(len(ix)))
        return np.array([self._centre(ix[k] + lo), self._centre(iy[k] + lo)])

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


def centre_supported(contact_xy: np.ndarray, centre_xy: np.ndarray, margin_m: float) -> bool:
    """True if `centre_xy` lies at least `margin_m` inside the convex hull of the contact points."""
    from scipy.spatial import ConvexHull, QhullError

    pts = contact_xy  # distinct grid cell centres
    if len(pts) < 3:
        return False
    if np.any(centre_xy < pts.min(axis=0) + margin_m) or np.any(centre_xy > pts.max(axis=0) - margin_m):
        return False  # outside the contacts' bounding box, so outside their hull: no Qhull needed
    try:
        hull = ConvexHull(pts)
    except QhullError:  # collinear contacts: a knife edge, not a support
        return False
    return bool(np.all(hull.equations[:, :2] @ centre_xy + hull.equations[:, 2] <= -margin_m))
