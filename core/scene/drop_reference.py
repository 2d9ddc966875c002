"""Plain NumPy reference of a drop and its support test: what `drop_kernel` computes, done the simple way.

Every footprint cell is carried to the table (no block bounds), the contacts are de-duplicated with
`np.unique`, their centroid is a float64 mean, and the support test asks Qhull. Used by the tests (the
kernel must give the same lift and contacts bit for bit, and the same support answer away from the margin)
and by ``benchmarks/bench_drop.py`` (the two side by side).
"""

from __future__ import annotations

import numpy as np

from biggrasp.scene.heightmap import Drop, PoseFootprint, TableHeightField


def hull_inside_distance(contact_xy: np.ndarray, centre_xy: np.ndarray) -> float:
    """How far `centre_xy` lies inside the convex hull of `contact_xy` (K, 2), metres; negative outside,
    -inf when the contacts span no area (fewer than three, or all on one line)."""
    from scipy.spatial import ConvexHull, QhullError

    if len(contact_xy) < 3:
        return -np.inf
    try:
        hull = ConvexHull(contact_xy)
    except QhullError:
        return -np.inf
    return float(-(hull.equations[:, :2] @ centre_xy + hull.equations[:, 2]).max())


def reference_drop(table: TableHeightField, fp: PoseFootprint, yaw: float, xy: np.ndarray, clearance_m: float,
                   contact_tol_m: float, support_margin_m: float) -> Drop:
    """`TableHeightField.drop`, over every cell of the footprint."""
    if len(fp.cells_bottom) == 0:
        return Drop.off_table()
    c, s = np.float32(np.cos(yaw) / table.cell_m), np.float32(np.sin(yaw) / table.cell_m)
    px, py = fp.cells_xy32[:, 0], fp.cells_xy32[:, 1]
    u = px * c
    u -= py * s
    u += np.float32((xy[0] + table.half) / table.cell_m)
    v = px * s
    v += py * c
    v += np.float32((xy[1] + table.half) / table.cell_m)
    if min(u.min(), v.min()) < 1.0 or max(u.max(), v.max()) > table.n - 1:
        return Drop.off_table()
    flat = v.astype(np.intp) * table.n + u.astype(np.intp)
    gap = table.top_dilated.ravel()[flat] - fp.cells_bottom
    lift = float(max(gap.max(), 0.0))
    cells = np.unique(flat[gap >= lift - contact_tol_m])
    iy, ix = np.divmod(cells, table.n)
    contact_xy = np.column_stack([table._centre(ix), table._centre(iy)])
    owner = table.owner_dilated.ravel()[cells]
    return Drop(
        z=lift + clearance_m,
        contact_xy=contact_xy,
        contact_owner=owner,
        inside_table=True,
        centre_supported=hull_inside_distance(contact_xy, np.asarray(xy, dtype=np.float64)) >= support_margin_m,
        contact_centroid_xy=contact_xy.mean(axis=0) if len(cells) else np.zeros(2),
        supports=tuple(np.unique(owner).tolist()),
    )
