"""Height fields of the clutter generator: drops against closed-form boxes, the dilation, free space, the footprint cache."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.ndimage import distance_transform_edt

from biggrasp.scene import heightmap
from biggrasp.scene.drop_reference import hull_inside_distance, reference_drop
from biggrasp.scene.heightmap import TABLE_BLOCK, TableHeightField, cached_pose_footprint, footprint_from_maps

CELL = 0.0005
CLEARANCE = 0.0002
TOL = 0.0005
MARGIN = 0.002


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
    drop = table.drop(fp, 0.3, np.array([0.05, -0.02]), CLEARANCE, TOL, MARGIN)
    assert drop.inside_table and drop.z == pytest.approx(CLEARANCE)
    assert set(drop.contact_owner.tolist()) == {0}
    # The contacts are the table cells under the rotated base: about its area, all within it.
    assert len(drop.contact_xy) == pytest.approx(0.02 * 0.03 / CELL**2, rel=0.08)
    c, s = np.cos(0.3), np.sin(0.3)
    local = (drop.contact_xy - [0.05, -0.02]) @ np.array([[c, -s], [s, c]])
    assert np.all(np.abs(local) <= np.array([0.01, 0.015]) + 1.5 * CELL)
    assert drop.centre_supported


def test_box_dropped_on_a_placed_box_rests_on_its_top():
    table = TableHeightField(0.35, CELL)
    base = box_footprint(0.06, 0.06, 0.012)
    table.place(base, 0.0, np.array([0.0, 0.0]), CLEARANCE, object_id=1)
    small = box_footprint(0.02, 0.02, 0.005)
    drop = table.drop(small, 0.7, np.array([0.004, 0.003]), CLEARANCE, TOL, MARGIN)
    assert drop.z == pytest.approx(CLEARANCE + 0.012 + CLEARANCE, abs=1e-6)
    assert set(drop.contact_owner.tolist()) == {1}
    # Half on the box, half beside it: it rests on the box's top only, the half off it overhangs.
    edge = table.drop(small, 0.0, np.array([0.03, 0.0]), CLEARANCE, TOL, MARGIN)
    assert edge.z == pytest.approx(CLEARANCE + 0.012 + CLEARANCE, abs=1e-6)
    assert set(edge.contact_owner.tolist()) == {1}
    assert not edge.centre_supported


def test_drop_with_a_column_off_the_table_is_reported_outside():
    table = TableHeightField(0.35, CELL)
    drop = table.drop(box_footprint(0.04, 0.04, 0.01), 0.0, np.array([0.165, 0.0]), CLEARANCE, TOL, MARGIN)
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
    blocks = table.free_distance_m()
    assert blocks.shape == (-(-table.n // TABLE_BLOCK),) * 2
    bound = np.repeat(np.repeat(blocks, TABLE_BLOCK, axis=0), TABLE_BLOCK, axis=1)[: table.n, : table.n]
    exact = distance_transform_edt(table.owner_dilated <= 0) * CELL
    slack = 2 * (TABLE_BLOCK - 1) * np.sqrt(2.0) * CELL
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


@pytest.fixture(scope="module")
def object_footprints(builtin_pipeline, pose_cache):
    objects = builtin_pipeline.object_set
    fps = []
    for key in objects.keys()[:6]:
        model = objects.model(key, 1.0)
        for pose in model.stable_poses[:2]:
            fps.append(cached_pose_footprint(builtin_pipeline.bank, model, pose, CELL, pose_cache))
    return fps


def test_drop_equals_the_numpy_drop_over_every_cell(object_footprints):
    """The kernel looks only at the blocks that can matter; its lift and contacts are those of all cells, bit for bit,
    on piles of real footprints and at the table's edge."""
    rng = np.random.default_rng(11)
    checked = edge = 0
    for trial in range(6):
        table = TableHeightField(0.3, CELL)
        for k in range(1, 9):
            fp = object_footprints[rng.integers(len(object_footprints))]
            yaw, xy = rng.uniform(0, 2 * np.pi), rng.uniform(-0.06, 0.06, 2)
            drop = table.drop(fp, yaw, xy, CLEARANCE, TOL, MARGIN)
            if drop.inside_table:
                table.place(fp, yaw, xy, drop.z, object_id=k)
        for _ in range(50):
            fp = object_footprints[rng.integers(len(object_footprints))]
            yaw, xy = rng.uniform(0, 2 * np.pi), rng.uniform(-0.12, 0.12, 2)
            expected = reference_drop(table, fp, yaw, xy, CLEARANCE, TOL, MARGIN)
            drop = table.drop(fp, yaw, xy, CLEARANCE, TOL, MARGIN)
            assert drop.inside_table == expected.inside_table
            if not expected.inside_table:
                edge += 1
                continue
            checked += 1
            assert drop.z == expected.z
            np.testing.assert_array_equal(drop.contact_xy, expected.contact_xy)
            np.testing.assert_array_equal(drop.contact_owner, expected.contact_owner)
            assert drop.supports == expected.supports
            np.testing.assert_allclose(drop.contact_centroid_xy, expected.contact_centroid_xy, rtol=0, atol=1e-12)
    assert checked > 150 and edge > 20


def test_support_test_agrees_with_qhull_on_pillars():
    """A plate dropped onto random pillars touches only their tops: the kernel's hull test (row ends, monotone
    chain) against Qhull's on the same contact cells."""
    rng = np.random.default_rng(5)
    plate = box_footprint(0.06, 0.05, 0.004)
    answers = {True: 0, False: 0}
    for trial in range(150):
        table = TableHeightField(0.12, CELL)
        for k in range(1, rng.integers(1, 6) + 1):
            side = rng.uniform(0.002, 0.012)
            table.place(box_footprint(side, side * rng.uniform(0.5, 2.0), 0.02), rng.uniform(0, np.pi), rng.uniform(-0.025, 0.025, 2), 0.0, object_id=k)
        xy = rng.uniform(-0.01, 0.01, 2)
        drop = table.drop(plate, rng.uniform(0, np.pi), xy, CLEARANCE, TOL, MARGIN)
        inside = hull_inside_distance(drop.contact_xy, xy)
        if abs(inside - MARGIN) > 1e-9:  # Qhull's and the kernel's rounding may differ on the margin itself
            expected = bool(inside >= MARGIN)
            assert drop.centre_supported == expected, f"trial {trial}: {len(drop.contact_xy)} contacts"
            answers[expected] += 1
    assert answers[True] > 15 and answers[False] > 15


def test_free_spots_are_admissible_and_every_admissible_cell_is_drawn():
    table = TableHeightField(0.04, 0.001)
    table.place(box_footprint(0.008, 0.012, 0.01, cell=0.001), 0.4, np.array([0.004, -0.003]), 0.0, object_id=1)
    distance = table.free_distance_m()
    radius, reach = 0.006, 0.015
    block = np.repeat(np.repeat(distance, TABLE_BLOCK, axis=0), TABLE_BLOCK, axis=1)[: table.n, : table.n]
    centres = table._centre(np.arange(table.n))
    in_reach = np.abs(centres) <= reach + 1e-12
    admissible = (block >= radius) & in_reach[:, None] & in_reach[None, :]
    rng = np.random.default_rng(0)
    counts = np.zeros_like(block, dtype=int)
    for _ in range(4000):
        x, y = table.free_spot(rng, distance, radius, reach)
        ix, iy = int(round((x + table.half) / table.cell_m - 0.5)), int(round((y + table.half) / table.cell_m - 0.5))
        assert admissible[iy, ix]
        counts[iy, ix] += 1
    expected = 4000 / admissible.sum()
    assert counts[admissible].min() > 0 and abs(counts[admissible].mean() - expected) < 1e-9
    assert counts[admissible].max() < 3 * expected
    assert table.free_spot(rng, distance, 1.0, reach) is None
