"""Height fields of the clutter generator: drops against closed-form boxes, the dilation, free space, the footprint cache."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.ndimage import distance_transform_edt

from biggrasp.scene import heightmap
from biggrasp.scene.heightmap import FREE_BLOCK, TableHeightField, cached_pose_footprint, footprint_from_maps

CELL = 0.0005
CLEARANCE = 0.0002
TOL = 0.0005


def box_footprint(size_x: float, size_y: float, height: float, cell: float = CELL):
    """Footprint of an axis-aligned box resting on z = 0 and centred on the vertical axis."""
    nx, ny = int(round(size_x / cell)) + 2, int(round(size_y / cell)) + 2
    origin = np.array([-(nx - 1) / 2 * cell, -(ny - 1) / 2 * cell])
    bottom = np.zeros((ny, nx), dtype=np.float32)
    top = np.full((ny, nx), np.float32(height))
    bottom[[0, -1], :] = bottom[:, [0, -1]] = np.inf
    top[[0, -1], :] = top[:, [0, -1]] = -np.inf
    return footprint_from_maps(cell, origin, bottom, top)


def test_box_dropped_on_the_empty_table_rests_on_it_with_its_whole_base():
    table = TableHeightField(0.35, CELL)
    fp = box_footprint(0.02, 0.03, 0.01)
    drop = table.drop(fp, 0.3, np.array([0.05, -0.02]), CLEARANCE, TOL)
    assert drop.inside_table and drop.z == pytest.approx(CLEARANCE)
    assert set(drop.contact_owner.tolist()) == {0}
    # The contacts are the table cells under the rotated base: about its area, all within it.
    assert len(drop.contact_xy) == pytest.approx(0.02 * 0.03 / CELL**2, rel=0.08)
    c, s = np.cos(0.3), np.sin(0.3)
    local = (drop.contact_xy - [0.05, -0.02]) @ np.array([[c, -s], [s, c]])
    assert np.all(np.abs(local) <= np.array([0.01, 0.015]) + 1.5 * CELL)
    assert heightmap.centre_supported(drop.contact_xy, np.array([0.05, -0.02]), 0.002)


def test_box_dropped_on_a_placed_box_rests_on_its_top():
    table = TableHeightField(0.35, CELL)
    base = box_footprint(0.06, 0.06, 0.012)
    table.place(base, 0.0, np.array([0.0, 0.0]), CLEARANCE, object_id=1)
    small = box_footprint(0.02, 0.02, 0.005)
    drop = table.drop(small, 0.7, np.array([0.004, 0.003]), CLEARANCE, TOL)
    assert drop.z == pytest.approx(CLEARANCE + 0.012 + CLEARANCE, abs=1e-6)
    assert set(drop.contact_owner.tolist()) == {1}
    # Half on the box, half beside it: it rests on the box's top only, the half off it overhangs.
    edge = table.drop(small, 0.0, np.array([0.03, 0.0]), CLEARANCE, TOL)
    assert edge.z == pytest.approx(CLEARANCE + 0.012 + CLEARANCE, abs=1e-6)
    assert set(edge.contact_owner.tolist()) == {1}
    assert not heightmap.centre_supported(edge.contact_xy, np.array([0.03, 0.0]), 0.002)


def test_drop_with_a_column_off_the_table_is_reported_outside():
    table = TableHeightField(0.35, CELL)
    drop = table.drop(box_footprint(0.04, 0.04, 0.01), 0.0, np.array([0.165, 0.0]), CLEARANCE, TOL)
    assert not drop.inside_table and len(drop.contact_xy) == 0


def test_windowed_dilation_equals_the_dilation_of_the_whole_table():
    """3 x 3 maximum of the heights and the owner of the maximum: of equal heights (ties made on
    purpose) the first neighbour row by row."""
    rng = np.random.default_rng(3)
    table = TableHeightField(0.02, 0.001)
    n = table.n
    for _ in range(60):
        table.top = rng.integers(0, 4, (n, n)).astype(np.float32) * np.float32(0.01)
        table.owner = rng.integers(0, 6, (n, n)).astype(np.int32)
        y0, x0 = rng.integers(-2, n - 1, 2)
        y1, x1 = y0 + rng.integers(1, n + 3), x0 + rng.integers(1, n + 3)
        table._dilate(y0, y1, x0, x1)
        for y in range(max(y0, 0), min(y1, n)):
            for x in range(max(x0, 0), min(x1, n)):
                near = [(j, i) for j in range(y - 1, y + 2) for i in range(x - 1, x + 2) if 0 <= j < n and 0 <= i < n]
                best = max(table.top[j, i] for j, i in near)
                assert table.top_dilated[y, x] == best
                assert table.owner_dilated[y, x] == next(table.owner[j, i] for j, i in near if table.top[j, i] == best)


def test_free_distance_is_a_tight_lower_bound_of_the_exact_distance():
    table = TableHeightField(0.35, CELL)
    for k, (x, y, yaw) in enumerate([(0.05, 0.02, 0.3), (-0.09, -0.06, 1.1), (0.1, -0.1, 2.0)], start=1):
        table.place(box_footprint(0.03, 0.05, 0.01), yaw, np.array([x, y]), CLEARANCE, object_id=k)
    bound = table.free_distance_m()
    exact = distance_transform_edt(table.owner_dilated <= 0) * CELL
    slack = 2 * (FREE_BLOCK - 1) * np.sqrt(2.0) * CELL
    assert bound.shape == exact.shape
    assert np.all(bound <= exact + 1e-12)
    assert np.all(exact - bound <= slack + 1e-12)
    assert TableHeightField(0.35, CELL).free_distance_m() is None


def test_footprints_are_cached_on_disk_and_a_corrupt_entry_is_recomputed(tmp_path, builtin_pipeline, monkeypatch):
    objects = builtin_pipeline.object_set
    model = objects.model(objects.keys()[0], 1.0)
    bank = builtin_pipeline.bank
    first = cached_pose_footprint(bank, model, model.stable_poses[0], CELL, tmp_path)
    (entry,) = (tmp_path / "footprints").iterdir()

    def refuse(*args, **kwargs):
        raise AssertionError("footprint ray-cast again although cached")

    monkeypatch.setattr(heightmap, "pose_footprint", refuse)
    again = cached_pose_footprint(bank, model, model.stable_poses[0], CELL, tmp_path)
    for name in ("bottom", "top", "origin_xy", "cells_xy32", "cells_bottom"):
        np.testing.assert_array_equal(getattr(again, name), getattr(first, name))
    assert (again.radius_m, again.height_m) == (first.radius_m, first.height_m)
    monkeypatch.undo()
    entry.write_bytes(b"not a zip archive")
    fresh = cached_pose_footprint(bank, model, model.stable_poses[0], CELL, tmp_path)
    np.testing.assert_array_equal(fresh.bottom, first.bottom)
    with np.load(entry) as data:  # rewritten whole
        np.testing.assert_array_equal(data["top"], first.top)
