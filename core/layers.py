"""Which objects of a pile are on top: those nothing rests on (the ones a grasp planner should try first).

Two ways to tell, the better one when the scene is known:

- `resting_on(scene)`: from the geometry. Every object's lowest and highest surface point of each vertical
  column of a common world grid (ray-cast, the object alone); object B rests on object A where, in some
  column they share, B's lowest point lies within `contact_tol_m` of A's highest one. An object inside a
  bowl rests on the bowl (the bowl's highest surface in those columns is its floor); objects side by side,
  even touching, share no column and rest on nothing of each other.
- `covered_segments(view)`: from the image alone. The view's segments (its instance masks, or, for a bare
  depth image, regions of continuous depth) and their borders: a segment is covered when a neighbouring
  segment stands higher than it, by more than `jump_m`, along their shared border. This is what a camera
  looking down can tell; it also marks an object standing beside a taller one (whose side it borders in
  the image) as covered, which the geometry would not.

`top_layer_mask(view, scene)` turns either into the (H, W) pixels of top-layer objects.
"""

from __future__ import annotations

import numpy as np

from biggrasp.render.view import RenderedView

CONTACT_TOL_M = 0.003  # settled objects rest 0.2 mm apart; the grid's 2 mm columns on a slope add up to ~1 mm more
CELL_M = 0.002
JUMP_M = 0.006  # a step in height the depth noise (2 mm σ, smoothed) does not make
MIN_SEGMENT_PX = 20  # smaller depth regions are edges and specks, not objects


def _columns(bank, obj, model, cell_m: float):
    """(ix0, iy0, bottom, top) of one object on the world grid of `cell_m` (cell (i, j) at (i cell, j cell))."""
    from biggrasp.render.raycast import MeshInstance, SceneGeometry, cast_grid

    T = obj.T
    world = model.vertices @ T[:3, :3].T + T[:3, 3]
    lo, hi = world.min(axis=0), world.max(axis=0)
    ix0, iy0 = int(np.floor(lo[0] / cell_m)), int(np.floor(lo[1] / cell_m))
    nx, ny = int(np.ceil(hi[0] / cell_m)) - ix0 + 1, int(np.ceil(hi[1] / cell_m)) - iy0 + 1
    geometry = SceneGeometry(bank, [MeshInstance(obj.id, model.key, model.vertices, model.faces, T)], table_size_m=None)
    below, above = float(lo[2]) - 0.01, float(hi[2]) + 0.01
    origin = (ix0 * cell_m, iy0 * cell_m)
    t_up, id_up = cast_grid(geometry, origin, cell_m, (ny, nx), below, upward=True)
    t_down, id_down = cast_grid(geometry, origin, cell_m, (ny, nx), above, upward=False)
    bottom = np.where(id_up > 0, below + t_up, np.inf)
    top = np.where(id_down > 0, above - t_down, -np.inf)
    return ix0, iy0, bottom, top


def resting_on(scene, *, cell_m: float = CELL_M, contact_tol_m: float = CONTACT_TOL_M, bank=None) -> dict[int, set[int]]:
    """Object id -> ids of the objects resting on it (see the module docstring), for every object of `scene`
    (a `biggrasp.scene.scene.Scene`, poses in the world frame, metres). `bank`: a `MeshBank` to reuse."""
    from biggrasp.render.raycast import MeshBank

    bank = MeshBank("cpu") if bank is None else bank
    columns = {obj.id: _columns(bank, obj, model, cell_m) for obj, model in zip(scene.document.objects, scene.models)}
    above: dict[int, set[int]] = {oid: set() for oid in columns}
    for a, (ax, ay, _, a_top) in columns.items():
        for b, (bx, by, b_bottom, _) in columns.items():
            if a == b:
                continue
            x0, x1 = max(ax, bx), min(ax + a_top.shape[1], bx + b_bottom.shape[1])
            y0, y1 = max(ay, by), min(ay + a_top.shape[0], by + b_bottom.shape[0])
            if x0 >= x1 or y0 >= y1:
                continue
            top = a_top[y0 - ay : y1 - ay, x0 - ax : x1 - ax]
            bottom = b_bottom[y0 - by : y1 - by, x0 - bx : x1 - bx]
            gap = bottom - top  # inf or nan where either column is empty
            with np.errstate(invalid="ignore"):
                if np.any(np.abs(gap) <= contact_tol_m):
                    above[a].add(b)
    return above


def top_layer_ids(scene, **kwargs) -> set[int]:
    """Ids of the objects of `scene` nothing rests on (`resting_on`'s keyword arguments pass through)."""
    return {oid for oid, others in resting_on(scene, **kwargs).items() if not others}


def depth_segments(view: RenderedView, *, jump_m: float = JUMP_M, smoothing_px: float = 1.5, min_pixels: int = MIN_SEGMENT_PX) -> np.ndarray:
    """(H, W) int32 regions of continuous height in the view's foreground (0 elsewhere): pixels joined where
    neighbouring heights (smoothed by a Gaussian of `smoothing_px`) differ by at most `jump_m`; the pixels at a
    jump go to the nearest region; regions under `min_pixels` are dropped."""
    from scipy.ndimage import distance_transform_edt, gaussian_filter, label

    mask = view.mask
    height = np.nan_to_num(view.heights_world(), nan=0.0)
    if smoothing_px > 0:
        weight = gaussian_filter(mask.astype(np.float64), smoothing_px)
        height = np.where(mask, gaussian_filter(np.where(mask, height, 0.0), smoothing_px) / np.maximum(weight, 1e-9), 0.0)
    edge = np.zeros_like(mask)
    for axis in (0, 1):
        a = [slice(None)] * 2
        b = [slice(None)] * 2
        a[axis], b[axis] = slice(None, -1), slice(1, None)
        jump = (np.abs(height[tuple(b)] - height[tuple(a)]) > jump_m) & mask[tuple(a)] & mask[tuple(b)]
        edge[tuple(a)] |= jump
        edge[tuple(b)] |= jump
    interior = mask & ~edge
    labels, count = label(interior)
    if count:
        sizes = np.bincount(labels.ravel(), minlength=count + 1)
        labels[sizes[labels] < min_pixels] = 0
    if not (labels > 0).any():
        return np.zeros(mask.shape, np.int32)
    _, (iv, iu) = distance_transform_edt(labels == 0, return_indices=True)
    return np.where(mask, labels[iv, iu], 0).astype(np.int32)


def covered_segments(segments: np.ndarray, height: np.ndarray, *, jump_m: float = JUMP_M) -> set[int]:
    """Segments (of (H, W) int labels, 0 background) that a neighbouring segment borders from above: somewhere
    along their shared border (4-neighbours) the other stands more than `jump_m` higher. `height`: (H, W)
    metres above the table."""
    covered: set[int] = set()
    for axis in (0, 1):
        a = [slice(None)] * 2
        b = [slice(None)] * 2
        a[axis], b[axis] = slice(None, -1), slice(1, None)
        sa, sb = segments[tuple(a)], segments[tuple(b)]
        ha, hb = height[tuple(a)], height[tuple(b)]
        border = (sa != sb) & (sa > 0) & (sb > 0)
        with np.errstate(invalid="ignore"):
            covered |= set(np.unique(sa[border & (hb - ha > jump_m)]).tolist())
            covered |= set(np.unique(sb[border & (ha - hb > jump_m)]).tolist())
    return covered


def top_layer_mask(view: RenderedView, scene=None) -> np.ndarray:
    """(H, W) bool: the foreground pixels of top-layer objects. With `scene` (the pile the view shows, its ids
    those of ``view.object_ids``): the objects nothing rests on (`resting_on`); without it, the view's own
    instance masks when it has them, else its depth regions, less the covered ones (`covered_segments`)."""
    if scene is not None:
        return view.mask & np.isin(view.object_ids, sorted(top_layer_ids(scene)))
    if (view.object_ids[view.mask] > 0).any():
        segments = np.where(view.mask, view.object_ids, 0)
    else:
        segments = depth_segments(view)
    height = np.nan_to_num(view.heights_world(), nan=0.0)
    covered = covered_segments(segments, height)
    return view.mask & (segments > 0) & ~np.isin(segments, sorted(covered))
