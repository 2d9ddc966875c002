"""biggrasp.grasp_order: a batch's spatial order (Z-order of grid cells), and its gather and scatter."""

from __future__ import annotations

import numpy as np
import pytest
import warp as wp

from biggrasp.grasp_order import gather, scatter, spatial_order


def _morton(ix: np.ndarray, iy: np.ndarray) -> np.ndarray:
    key = np.zeros(len(ix), np.int64)
    for bit in range(15):
        key |= ((ix >> bit) & 1) << (2 * bit) | ((iy >> bit) & 1) << (2 * bit + 1)
    return key


def test_grasps_come_in_z_order_of_their_cells_and_go_back_in_the_order_given():
    wp.init()
    rng = np.random.default_rng(0)
    cell, origin, shape = 0.0005, (-0.2, -0.1), (400, 800)  # 0.2 x 0.4 m
    points = np.c_[rng.uniform(-0.25, 0.25, 2000), rng.uniform(-0.15, 0.15, 2000), rng.uniform(0.0, 0.1, 2000)].astype(np.float32)
    points[:50] = points[50]  # fifty grasps in one cell: they keep their order
    wp_points = wp.array(points, dtype=wp.vec3, device="cpu")
    order = spatial_order(wp_points, origin, cell, shape).numpy()
    assert sorted(order.tolist()) == list(range(len(points)))
    ix = np.clip(np.floor((points[:, 0] - np.float32(origin[0])) * np.float32(1 / cell)).astype(np.int64), 0, shape[1] - 1)
    iy = np.clip(np.floor((points[:, 1] - np.float32(origin[1])) * np.float32(1 / cell)).astype(np.int64), 0, shape[0] - 1)
    keys = _morton(ix, iy)[order]
    assert np.all(np.diff(keys) >= 0)  # points off the grid count as its edge cells
    np.testing.assert_array_equal(order, np.lexsort((np.arange(len(points)), _morton(ix, iy))))  # stable
    # neighbours: consecutive grasps of the sorted batch lie closer than consecutive grasps of the batch as given
    def mean_step(p):
        return np.linalg.norm(np.diff(p[:, :2], axis=0), axis=1).mean()

    assert mean_step(points[order]) < 0.2 * mean_step(points)
    wp_order = wp.array(order, dtype=wp.int32, device="cpu")
    sorted_points = gather(wp_points, wp_order).numpy()
    np.testing.assert_array_equal(sorted_points, points[order])
    np.testing.assert_array_equal(scatter(wp.array(sorted_points, dtype=wp.vec3, device="cpu"), wp_order).numpy(), points)
    values = rng.normal(size=len(points)).astype(np.float32)
    back = scatter(wp.array(values[order], dtype=wp.float32, device="cpu"), wp_order).numpy()
    np.testing.assert_array_equal(back, values)
    ids = np.arange(len(points), dtype=np.int32)
    np.testing.assert_array_equal(scatter(wp.array(ids[order], dtype=wp.int32, device="cpu"), wp_order).numpy(), ids)


def test_an_empty_batch_and_bad_grids():
    wp.init()
    empty = wp.empty(0, dtype=wp.vec3, device="cpu")
    assert spatial_order(empty, (0.0, 0.0), 0.001, (10, 10)).shape == (0,)
    with pytest.raises(ValueError, match="cell_m"):
        spatial_order(empty, (0.0, 0.0), 0.0, (10, 10))
    with pytest.raises(ValueError, match="at most"):
        spatial_order(empty, (0.0, 0.0), 0.001, (10, 40000))
    with pytest.raises(ValueError, match="float32, int32 or vec3"):
        scatter(wp.empty(3, dtype=wp.float64, device="cpu"), wp.zeros(3, dtype=wp.int32, device="cpu"))
