"""Height fields keep walls where they stand: located by horizontal rays, sampled by marching squares,
and the Warp sampler equals the NumPy one bit for bit."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
import warp as wp

from biggrasp.objects.model import mesh_fingerprint
from biggrasp.render.heightfield import FieldArrays, HeightField, render_heightfield, sample_field_slope
from biggrasp.render.raycast import MeshBank, MeshInstance, SceneGeometry

CELL_M = 0.0005


def field_of(meshes, half_m=0.03, cell_m=CELL_M) -> HeightField:
    """The height field of meshes given as (mesh, pose) standing on a table."""
    bank = MeshBank("cpu")
    instances = [MeshInstance(i + 1, mesh_fingerprint(m), m.vertices, m.faces, T) for i, (m, T) in enumerate(meshes)]
    return render_heightfield(SceneGeometry(bank, instances, 0.35), (-half_m, -half_m), (half_m, half_m), cell_m)


def standing(mesh: trimesh.Trimesh) -> tuple[trimesh.Trimesh, np.ndarray]:
    T = np.eye(4)
    T[2, 3] = -mesh.bounds[0, 2]
    return mesh, T


def wall_radius(field: HeightField, theta: float, r_max: float, mid_height: float) -> float:
    """Where the height falls below `mid_height` along the ray at angle theta, by bisection (metres)."""
    u = np.array([np.cos(theta), np.sin(theta)])
    lo, hi = 0.0, r_max
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        h, _ = field.sample((mid * u)[None])
        lo, hi = (mid, hi) if h[0] > mid_height else (lo, mid)
    return lo


@pytest.mark.parametrize("radius_m", [0.004, 0.0043, 0.006, 0.010])
def test_a_cylinder_wall_stands_within_fifteen_micrometres_of_the_mesh(radius_m: float) -> None:
    field = field_of([standing(trimesh.creation.cylinder(radius=radius_m, height=0.04, sections=512))])
    assert np.isfinite(field.wall_x).sum() > 10 and np.isfinite(field.wall_y).sum() > 10
    errors = [wall_radius(field, t, radius_m + 0.004, 0.02) - radius_m for t in np.linspace(0, 2 * np.pi, 97)[:-1]]
    assert np.max(np.abs(errors)) < 1.5e-5, np.max(np.abs(errors))


def test_without_located_walls_a_wall_sits_midway_between_samples() -> None:
    """The fallback rule: an edge crossing without a cast fraction is where the edge reaches mid height."""
    field = field_of([standing(trimesh.creation.box((0.0102, 0.04, 0.03)))])
    plain = HeightField(field.height, field.owner, field.origin_xy, field.cell_m)
    # box faces at x = +-5.1 mm: samples at 5.0 (inside) and 5.5 mm (outside)
    r_exact = wall_radius(field, 0.0, 0.012, 0.015)
    r_plain = wall_radius(plain, 0.0, 0.012, 0.015)
    assert r_exact == pytest.approx(0.0051, abs=1.5e-5)
    assert r_plain == pytest.approx(0.00525, abs=1.5e-5)


def test_owner_follows_the_side_of_the_wall() -> None:
    field = field_of([standing(trimesh.creation.box((0.0102, 0.04, 0.03)))])
    h, owner = field.sample(np.array([[0.00505, 0.0], [0.00515, 0.0]]))
    assert h[0] == pytest.approx(0.03, abs=1e-6) and owner[0] == 1
    assert h[1] == pytest.approx(0.0, abs=1e-6) and owner[1] == 0


def test_gradient_is_the_slope_of_a_tilted_plane() -> None:
    from scipy.spatial.transform import Rotation

    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("y", 20, degrees=True).as_matrix()
    T[2, 3] = 0.05
    field = field_of([(trimesh.creation.box((0.1, 0.1, 0.02)), T)])
    _, _, gx, gy = field.sample_slope(np.array([[0.003, -0.002], [-0.004, 0.006]]))
    assert np.allclose(gx, -np.tan(np.radians(20)), atol=1e-3) and np.allclose(gy, 0.0, atol=1e-3)


@wp.kernel
def _sample_kernel(f: FieldArrays, points: wp.array(dtype=wp.vec2), height: wp.array(dtype=float), owner: wp.array(dtype=wp.int32), gx: wp.array(dtype=float), gy: wp.array(dtype=float)):
    i = wp.tid()
    h, o, sx, sy = sample_field_slope(f, points[i][0], points[i][1])
    height[i] = h
    owner[i] = o
    gx[i] = sx
    gy[i] = sy


def assert_warp_samples_equal(field: HeightField, points: np.ndarray, ref) -> None:
    """The Warp sampler at `points` (N, 2) gives `ref` (`field.sample_slope(points)`) bit for bit."""
    outs = [wp.zeros(len(points), dtype=float), wp.zeros(len(points), dtype=wp.int32), wp.zeros(len(points), dtype=float), wp.zeros(len(points), dtype=float)]
    wp.launch(_sample_kernel, dim=len(points), inputs=[field.kernel_arrays("cpu"), wp.array(points, dtype=wp.vec2)], outputs=outs, device="cpu")
    for name, mine, theirs in zip(("height", "owner", "dh/dx", "dh/dy"), ref, outs):
        assert np.array_equal(mine, theirs.numpy()), name


@pytest.mark.parametrize("seed", [0, 1])
def test_warp_sampler_equals_numpy_bit_for_bit(seed: int) -> None:
    """Random blocky fields with random wall fractions (saddles included), points inside and around."""
    rng = np.random.default_rng(seed)
    n = 60
    height = np.zeros((n, n), np.float32)
    owner = np.zeros((n, n), np.int32)
    for k in range(1, 15):
        x0, y0 = rng.integers(0, n - 5, 2)
        w, h = rng.integers(1, 12, 2)
        height[y0 : y0 + h, x0 : x0 + w] = rng.uniform(0.002, 0.05)
        owner[y0 : y0 + h, x0 : x0 + w] = k
    height += rng.uniform(0, 0.0004, height.shape).astype(np.float32)
    wall_x = np.where(rng.random((n, n - 1)) < 0.5, rng.random((n, n - 1)), np.nan).astype(np.float32)
    wall_y = np.where(rng.random((n - 1, n)) < 0.5, rng.random((n - 1, n)), np.nan).astype(np.float32)
    field = HeightField(height, owner, np.array([-0.01, -0.01]), CELL_M, wall_x, wall_y)
    points = rng.uniform(-0.011, 0.021, (100_000, 2)).astype(np.float32)
    ref = field.sample_slope(points)
    wp.init()
    assert_warp_samples_equal(field, points, ref)


@pytest.mark.parametrize("shape", [(1, 1), (1, 7), (7, 1), (2, 2), (3, 9)])
def test_warp_sampler_equals_numpy_on_grids_one_or_two_cells_wide(shape: tuple[int, int]) -> None:
    """The kernel reads each cell's four heights as one quad, with indices clamped at the grid's last row and
    column; a grid of one row or column has quads that repeat a sample, and must still sample as NumPy does."""
    rng = np.random.default_rng(sum(shape))
    ny, nx = shape
    height = rng.choice(np.float32([0.0, 0.001, 0.02]), size=shape).astype(np.float32)
    owner = rng.integers(0, 4, size=shape).astype(np.int32)
    wall_x = rng.random((ny, nx - 1)).astype(np.float32)
    wall_y = rng.random((ny - 1, nx)).astype(np.float32)
    field = HeightField(height, owner, np.array([0.0, 0.0]), CELL_M, wall_x, wall_y)
    points = rng.uniform(-0.2 * CELL_M, (np.array([nx, ny]) - 0.8) * CELL_M, (5_000, 2)).astype(np.float32)
    ref = field.sample_slope(points)
    assert_warp_samples_equal(field, points, ref)


def test_outside_the_grid_reads_the_table_plane_and_no_owner() -> None:
    field = field_of([standing(trimesh.creation.box((0.01, 0.01, 0.01)))], half_m=0.01)
    h, owner = field.sample(np.array([[0.02, 0.0], [0.0, -0.05]]))
    assert np.all(h == 0) and np.all(owner == -1)
