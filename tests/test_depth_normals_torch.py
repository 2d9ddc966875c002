"""The depth-normal approach in torch (biggrasp.render.depth_normals_torch) against the host's `depth_approach`
at the same pixels: the same float32 axes (equal after the host's rounding to float32; where a rounding
boundary falls between the two float64 results, within 1e-6 rad: `_same_axes` counts those) on planes tilted
0-60 degrees and beyond the tilt limit, a sphere, a box's edges, too few points, noise and rendered s1 scenes;
the closed-form eigenvectors against LAPACK's; the static window's overflow flag."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from biggrasp.network.plan import TABLE_TOLERANCE_M
from biggrasp.render.camera import device_camera_values
from biggrasp.render.depth_normals import depth_approach
from biggrasp.render.depth_normals_torch import (NEAREST_DEPTH_M, approach_values, depth_approach_torch, focal_px, inverse_z_row,
                                                 smallest_eigenvectors, static_half_width)
from test_depth_normals import CAMERA, RADIUS, plane_depth, sphere_depth

DEVICES = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])
TILT = math.pi / 3
RNG_PIXELS = np.random.default_rng(3)
PIXELS = np.stack([RNG_PIXELS.integers(0, 240, 200), RNG_PIXELS.integers(0, 240, 200)], axis=1)  # (u, v), corners and borders among them
PIXELS = np.concatenate([PIXELS, [[0, 0], [239, 239], [0, 239], [239, 0], [120, 0]]])


def _device(depth, pixels, camera=CAMERA, radius=RADIUS, tilt=TILT, half=None, device="cpu", filler=0):
    """depth_approach_torch at `pixels` (u, v), with `filler` extra rows of junk indices after them."""
    half = static_half_width(focal_px(camera), radius) if half is None else half
    flat = np.concatenate([pixels[:, 1] * depth.shape[1] + pixels[:, 0], np.full(filler, -7.5)]).astype(np.float64)
    t = lambda a: torch.from_numpy(np.ascontiguousarray(a)).to(device)  # noqa: E731
    axes, overflow = depth_approach_torch(t(depth.astype(np.float32)), t(flat), t(device_camera_values(camera)), t(inverse_z_row(camera)),
                                          t(approach_values(radius, tilt, camera)), half, TABLE_TOLERANCE_M)
    assert axes.dtype == torch.float32 and axes.shape == (len(flat), 3) and overflow.shape == (len(flat),)
    return axes.cpu().numpy()[: len(pixels)], overflow.cpu().numpy()[: len(pixels)]


def _same_axes(got: np.ndarray, expected: np.ndarray) -> int:
    """Asserts every axis bit-equal, or within 1e-6 rad of it (float32 rounding of float64 results that differ in
    their last bits; near-zero components, which float32 holds to 1e-38, differ so too); returns how many differ."""
    differ = ~(got == expected).all(axis=1)
    g, e = got[differ].astype(np.float64), expected[differ].astype(np.float64)
    angle = np.arctan2(np.linalg.norm(np.cross(g, e), axis=1), np.sum(g * e, axis=1))
    assert (angle <= 1e-6).all(), f"{differ.sum()} axes differ, by up to {angle.max()} rad"
    return int(differ.sum())


def _check(depth, pixels=PIXELS, *, device="cpu", tilt=TILT, radius=RADIUS, foreground=None) -> np.ndarray:
    expected = depth_approach(depth, CAMERA, pixels, radius, tilt, min_height_m=TABLE_TOLERANCE_M)
    got, overflow = _device(depth, pixels, radius=radius, tilt=tilt, device=device, filler=3)
    assert not overflow.any()
    _same_axes(got, expected)
    return expected


def _unit(deg_tilt: float, deg_heading: float) -> np.ndarray:
    t, h = math.radians(deg_tilt), math.radians(deg_heading)
    return np.array([math.sin(t) * math.cos(h), math.sin(t) * math.sin(h), math.cos(t)])


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("tilt_deg", [0, 15, 30, 45, 60, 75])
def test_planes_tilted_0_to_75_degrees_give_the_hosts_axes(tilt_deg, device):
    depth = plane_depth(_unit(tilt_deg, 35.0), np.array([0.0, 0.0, 0.05]))
    pixels = PIXELS[depth[PIXELS[:, 1], PIXELS[:, 0]] >= NEAREST_DEPTH_M]  # a steep plane comes nearer the camera than the window covers
    assert len(pixels) > 150
    expected = _check(depth, pixels, device=device)
    assert (expected[:, 2] > 0).all() and np.abs(np.linalg.norm(expected, axis=1) - 1) .max() < 1e-6
    if tilt_deg > 60:  # beyond the limit: the limit's axes (+z where the plane runs below the table: no foreground)
        fitted = expected[:, 2] < 1.0
        assert fitted.sum() > 50
        np.testing.assert_allclose(expected[fitted, 2], math.cos(TILT), atol=1e-6)


@pytest.mark.parametrize("device", DEVICES)
def test_noisy_planes_and_a_sphere_give_the_hosts_axes(device):
    rng = np.random.default_rng(11)
    for tilt_deg in (0, 20, 50):
        depth = plane_depth(_unit(tilt_deg, 200.0), np.array([0.0, 0.0, 0.04]))
        _check((depth + rng.normal(0, 0.002, depth.shape)).astype(np.float32), device=device)
    sphere = sphere_depth(np.array([0.01, -0.02, 0.06]), 0.06)
    on = np.argwhere(sphere > 0)[::37][:, ::-1]
    _check(sphere, on, device=device, tilt=math.pi / 2 - 1e-3)
    # the sphere over a table: its rim pixels see the table left out (height <= 2 mm)
    table = plane_depth(np.array([0.0, 0.0, 1.0]), np.zeros(3))
    both = np.where(sphere > 0, np.minimum(sphere, table), table).astype(np.float32)
    _check(both, PIXELS, device=device)


@pytest.mark.parametrize("device", DEVICES)
def test_a_boxs_edges_and_corners_give_the_hosts_axes(device):
    c, d = CAMERA.pixel_rays()
    c = c[0]
    # a box 6 x 8 x 5 cm turned 40 degrees about x and 25 about z, its centre 6 cm up: two faces and the edge
    # between them in view, the table around it (ray-box slabs)
    ax, az = math.radians(40.0), math.radians(25.0)
    rx = np.array([[1, 0, 0], [0, math.cos(ax), -math.sin(ax)], [0, math.sin(ax), math.cos(ax)]])
    rz = np.array([[math.cos(az), -math.sin(az), 0], [math.sin(az), math.cos(az), 0], [0, 0, 1]])
    R = rz @ rx
    half = np.array([0.03, 0.04, 0.025])
    oc, dl = (c - np.array([0.01, 0.0, 0.06])) @ R, d @ R
    with np.errstate(divide="ignore", invalid="ignore"):
        t0, t1 = (-half - oc) / dl, (half - oc) / dl
    near, far = np.minimum(t0, t1).max(axis=1), np.maximum(t0, t1).min(axis=1)
    hit = ((near <= far) & (far > 0)).reshape(CAMERA.height, CAMERA.width)
    table = (-c[2] / d[:, 2]).reshape(CAMERA.height, CAMERA.width)
    depth = np.where(hit, near.reshape(hit.shape), table).astype(np.float32)
    on_box = np.argwhere(hit)[::5][:, ::-1]
    expected = _check(depth, np.concatenate([on_box, PIXELS]), device=device)[: len(on_box)]
    # the faces' normals and, near the edge, tilted fits between them: many distinct axes
    assert len(np.unique(np.round(expected, 2), axis=0)) > 20
    _check(depth, on_box, device=device, tilt=1.4)


@pytest.mark.parametrize("device", DEVICES)
def test_too_few_points_and_no_return_give_plus_z(device):
    depth = plane_depth(np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, 0.05]))
    sparse = np.zeros_like(depth)
    sparse[100, 100], sparse[100, 101] = depth[100, 100], depth[100, 101]  # two points: no plane
    sparse[50:53, 50] = depth[50:53, 50]  # three collinear points: a double smallest eigenvalue
    pixels = np.array([[100, 100], [101, 100], [10, 10], [50, 51]])
    expected = depth_approach(sparse, CAMERA, pixels, RADIUS, TILT, min_height_m=TABLE_TOLERANCE_M)
    got, _ = _device(sparse, pixels, device=device)
    np.testing.assert_array_equal(got[:3], [[0, 0, 1]] * 3)
    np.testing.assert_array_equal(expected[:3], [[0, 0, 1]] * 3)
    # collinear points: any normal of the line is right (LAPACK's choice is not defined); the fallback's is unit
    # and orthogonal to the line (here the world's y axis)
    assert abs(np.linalg.norm(got[3]) - 1) < 1e-6 and abs(got[3][1]) < 1e-6
    # a radius of 0: the pixel alone
    np.testing.assert_array_equal(_device(depth, PIXELS[:5], radius=0.0, device=device)[0], [[0, 0, 1]] * 5)


def test_closed_form_eigenvectors_are_lapacks_and_degenerate_ones_are_orthogonal():
    rng = np.random.default_rng(5)
    q, _ = np.linalg.qr(rng.normal(size=(200, 3, 3)))
    values = np.sort(rng.uniform(0, 1, (200, 3)), axis=1) * 10.0 ** rng.uniform(-8, 2, (200, 1))
    values[:50, 0] = 0.0  # exactly planar
    values[50:80, 2] = values[50:80, 1]  # two equal largest: a disc
    a = np.einsum("kij,kj,klj->kil", q, values, q)
    got = smallest_eigenvectors(torch.from_numpy(a)).numpy()
    expected = np.linalg.eigh(a)[1][:, :, 0]
    cos = np.abs(np.sum(got * expected, axis=1))
    np.testing.assert_allclose(cos, 1.0, atol=1e-12)
    # a double smallest eigenvalue (collinear points) and a zero matrix
    line = np.outer([1.0, 2.0, 2.0], [1.0, 2.0, 2.0])[None]
    got = smallest_eigenvectors(torch.from_numpy(np.concatenate([line, np.zeros((1, 3, 3))]))).numpy()
    assert abs(got[0] @ [1.0, 2.0, 2.0]) < 1e-12 and abs(np.linalg.norm(got[0]) - 1) < 1e-12
    np.testing.assert_array_equal(got[1], [0, 0, 1])


@pytest.mark.parametrize("device", DEVICES)
def test_a_candidate_wider_than_the_static_window_is_flagged(device):
    depth = plane_depth(np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, 0.05]))
    own = math.ceil(RADIUS * CAMERA.K[0, 0] / (CAMERA.position[2] - 0.05))  # the pixels' own half-width
    assert static_half_width(focal_px(CAMERA), RADIUS) >= own
    got, overflow = _device(depth, PIXELS, half=own - 1, device=device)
    assert overflow.all()
    got, overflow = _device(depth, PIXELS, half=own, device=device)
    assert not overflow.any()
    empty = depth.copy()
    empty[tuple(PIXELS[:5, ::-1].T)] = 0.0  # no point at the pixel: no window, no overflow
    assert not _device(empty, PIXELS[:5], half=0, device=device)[1].any()
    with pytest.raises(ValueError):
        static_half_width(focal_px(CAMERA), RADIUS, nearest_depth_m=0.0)


@pytest.fixture(scope="module")
def s1_views(builtin_pipeline):
    """Rendered built-in s1 piles (seeds 0-3, as dropped) and noisy depths of them."""
    return [(view, builtin_pipeline.noisy_depth(view, seed)) for seed in range(4) for view in [builtin_pipeline.render(builtin_pipeline.scene(seed))]]


def _well_posed(depth, camera, pixel) -> bool:
    """Whether the host's fit at `pixel` (u, v) has one answer to float64 rounding: the covariance's two smaller
    eigenvalues more than 1e-8 of the largest apart (not collinear points) and the normal more than 1e-6 from
    perpendicular to the camera ray (where its sign is a rounding's choice). Fewer than 3 points: posed (+z)."""
    from biggrasp.render.smoothing import window_radii
    from biggrasp.render.view import RenderedView

    view = RenderedView(depth=depth, mask=depth > 0, object_ids=np.zeros(depth.shape, np.int32), normals=np.zeros((*depth.shape, 3), np.float32),
                        camera=camera)
    u, v = (int(x) for x in pixel)
    at = view.points_world_at(np.array([v]), np.array([u]))
    half = int(window_radii(view, np.nan_to_num(at), RADIUS)[2][0])
    rows, cols = np.mgrid[max(v - half, 0): v + half + 1, max(u - half, 0): u + half + 1]
    inside = (rows < depth.shape[0]) & (cols < depth.shape[1])
    points = view.points_world_at(rows[inside], cols[inside])
    near = points[np.nan_to_num(points[:, 2], nan=-np.inf) > TABLE_TOLERANCE_M]
    near = near[np.sum((near - at[0]) ** 2, axis=1) <= RADIUS * RADIUS]
    if len(near) < 3 or not np.isfinite(at).all():
        return True
    centred = near - near.mean(axis=0)
    values, vectors = np.linalg.eigh(centred.T @ centred)
    ray = (camera.position - at[0]) / np.linalg.norm(camera.position - at[0])
    return bool(values[1] - values[0] > 1e-8 * values[2] and abs(ray @ vectors[:, 0]) > 1e-6)


@pytest.mark.parametrize("device", DEVICES)
def test_rendered_s1_piles_give_the_hosts_axes(s1_views, device):
    """Every well-posed fit (`_well_posed`) the host's; the ill-posed ones (a thin line of points, a wall seen
    edge-on) are few."""
    rng = np.random.default_rng(2)
    total = ill = 0
    for view, noisy in s1_views:
        fg = np.argwhere(view.mask)[:, ::-1]
        pixels = fg[rng.choice(len(fg), 150, replace=False)]
        for depth in (view.depth, noisy.astype(np.float32)):
            expected = depth_approach(depth, view.camera, pixels, RADIUS, TILT, min_height_m=TABLE_TOLERANCE_M)
            got, overflow = _device(depth, pixels, camera=view.camera, device=device)
            assert not overflow.any()
            posed = np.array([_well_posed(depth, view.camera, px) for px in pixels])
            _same_axes(got[posed], expected[posed])
            total += int(posed.sum())
            ill += int((~posed).sum())
    assert ill <= total // 50
