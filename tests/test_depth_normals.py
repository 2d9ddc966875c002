"""Surface normals of a depth image (biggrasp.render.depth_normals) against closed forms: planes and a sphere
rendered analytically through the s1 camera."""

from __future__ import annotations

import math

import numpy as np
import pytest

from biggrasp.render.camera import CameraConfig, overhead_camera
from biggrasp.render.depth_normals import ApproachConfig, depth_approach, depth_normals

CAMERA = overhead_camera(CameraConfig(), 0.35)  # 240 x 240 px, f = 525 px, 0.766 m above the table
RADIUS = 0.010


def _rays():
    origins, directions = CAMERA.pixel_rays()
    return origins[0], directions  # directions have camera z = 1: a hit's ray parameter is its depth


def plane_depth(normal: np.ndarray, point: np.ndarray) -> np.ndarray:
    """(H, W) depth of the plane through `point` with unit `normal`."""
    c, d = _rays()
    t = np.dot(point - c, normal) / (d @ normal)
    return t.reshape(CAMERA.height, CAMERA.width).astype(np.float32)


def sphere_depth(centre: np.ndarray, radius: float) -> np.ndarray:
    """(H, W) depth of a sphere, 0 where the ray misses it."""
    c, d = _rays()
    oc = c - centre
    a, b, cc = np.sum(d * d, axis=1), 2 * d @ oc, oc @ oc - radius**2
    disc = b * b - 4 * a * cc
    t = np.where(disc > 0, (-b - np.sqrt(np.maximum(disc, 0))) / (2 * a), 0.0)
    return t.reshape(CAMERA.height, CAMERA.width).astype(np.float32)


def points_of(depth: np.ndarray) -> np.ndarray:
    from biggrasp.render.view import RenderedView

    view = RenderedView(depth=depth, mask=depth > 0, object_ids=np.zeros(depth.shape, np.int32), normals=np.zeros((*depth.shape, 3), np.float32),
                        camera=CAMERA)
    return view.points_world()


def angles_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.degrees(np.arccos(np.clip(np.sum(a * b, axis=1) / np.linalg.norm(a, axis=1) / np.linalg.norm(b, axis=1), -1, 1)))


PIXELS = np.array([[30, 40], [120, 120], [200, 60], [70, 210], [180, 190]])


def test_a_tilted_planes_depth_image_gives_its_normal():
    normal = np.array([math.sin(0.5) * math.cos(1.0), math.sin(0.5) * math.sin(1.0), math.cos(0.5)])  # 28.6 deg from vertical
    depth = plane_depth(normal, np.array([0.0, 0.0, 0.05]))
    approach = depth_approach(depth, CAMERA, PIXELS, RADIUS, math.pi / 3, foreground=np.ones(depth.shape, bool))
    np.testing.assert_allclose(approach, np.tile(normal, (len(PIXELS), 1)), atol=1e-5)
    # a plane steeper than the tilt limit is approached at the limit, in its own vertical plane
    # (pixels near the image centre, where the camera sees the 69 deg plane from its front)
    steep = np.array([math.sin(1.2), 0.0, math.cos(1.2)])
    centre = np.array([[120, 120], [110, 130], [125, 100]])
    approach = depth_approach(plane_depth(steep, np.array([0.0, 0.0, 0.05])), CAMERA, centre, RADIUS, math.pi / 3, foreground=np.ones(depth.shape, bool))
    np.testing.assert_allclose(approach, np.tile([math.sin(math.pi / 3), 0.0, math.cos(math.pi / 3)], (len(centre), 1)), atol=1e-5)


def test_normals_face_the_camera_whatever_the_fits_sign():
    normal = np.array([0.3, -0.2, 0.9]) / np.linalg.norm([0.3, -0.2, 0.9])
    depth = plane_depth(normal, np.array([0.0, 0.0, 0.05]))
    found = depth_normals(points_of(depth), np.ones(depth.shape, bool), PIXELS, RADIUS, np.full(len(PIXELS), 8), CAMERA.position)
    np.testing.assert_allclose(found, np.tile(normal, (len(PIXELS), 1)), atol=1e-5)
    below = depth_normals(points_of(depth), np.ones(depth.shape, bool), PIXELS, RADIUS, np.full(len(PIXELS), 8), np.array([0.0, 0.0, -5.0]))
    np.testing.assert_allclose(below, -found, atol=1e-12)


def test_a_spheres_depth_image_gives_radial_normals():
    centre, radius = np.array([0.02, -0.01, 0.04]), 0.04
    depth = sphere_depth(centre, radius)
    points = points_of(depth)
    v, u = np.nonzero(depth > 0)
    radial = (points[v, u] - centre) / radius
    # pixels whose surface faces the camera within 50 deg: their 10 mm neighbourhood lies whole in view
    to_camera = CAMERA.position - points[v, u]
    facing = np.sum(radial * to_camera, axis=1) / np.linalg.norm(to_camera, axis=1) > math.cos(math.radians(50))
    pick = np.random.default_rng(0).choice(np.flatnonzero(facing), 60, replace=False)
    pixels = np.c_[u[pick], v[pick]]
    approach = depth_approach(depth, CAMERA, pixels, RADIUS, math.pi / 2 - 1e-3, foreground=depth > 0)
    # the plane through a 10 mm cap of a 40 mm sphere is its tangent plane to within a degree
    assert angles_deg(approach, radial[pick]).max() < 1.0


def test_background_pixels_are_left_out():
    # a ramp rising at 30 deg from the table line x = 0: z = tan(30 deg) x for x > 0, the table (z = 0) elsewhere
    ramp = np.array([-math.sin(math.radians(30)), 0.0, math.cos(math.radians(30))])
    on_ramp = plane_depth(ramp, np.zeros(3))
    table = plane_depth(np.array([0.0, 0.0, 1.0]), np.zeros(3))
    depth = np.minimum(on_ramp, table)  # the nearer surface is the one seen
    height = points_of(depth)[..., 2]
    foreground = height > 0.002
    # pixels on the ramp 4 mm from its foot (2.3 mm high): the table lies within 10 mm of their points
    foot = CAMERA.project(np.array([[0.004, y, math.tan(math.radians(30)) * 0.004] for y in (-0.05, 0.0, 0.05)]))
    pixels = np.rint(foot).astype(int)
    assert foreground[pixels[:, 1], pixels[:, 0]].all()
    alone = depth_approach(depth, CAMERA, pixels, RADIUS, math.pi / 3, foreground=foreground)
    assert angles_deg(alone, np.tile(ramp, (3, 1))).max() < 0.5
    # the same foreground by the height rule, back-projecting only the windows
    np.testing.assert_array_equal(depth_approach(depth, CAMERA, pixels, RADIUS, math.pi / 3, min_height_m=0.002), alone)
    with_table = depth_approach(depth, CAMERA, pixels, RADIUS, math.pi / 3, foreground=np.ones(depth.shape, bool))
    assert angles_deg(with_table, np.tile(ramp, (3, 1))).min() > 2.5  # the table tilts it towards vertical


def test_too_few_neighbours_give_no_normal_and_a_vertical_approach():
    depth = plane_depth(np.array([0.0, 0.6, 0.8]), np.array([0.0, 0.0, 0.05]))
    foreground = np.zeros(depth.shape, bool)
    foreground[100, 100] = foreground[100, 101] = True
    pixels = np.array([[100, 100], [10, 10]])
    assert not depth_normals(points_of(depth), foreground, pixels, RADIUS, np.array([8, 8]), CAMERA.position).any()
    np.testing.assert_array_equal(depth_approach(depth, CAMERA, pixels, RADIUS, math.pi / 3, foreground=foreground), [[0, 0, 1], [0, 0, 1]])
    # a pixel without a return has no point, so no normal either
    depth[50, 50] = 0.0
    assert not depth_normals(points_of(depth), np.ones(depth.shape, bool), np.array([[50, 50]]), RADIUS, np.array([8]), CAMERA.position).any()


def test_noisy_depth_still_gives_the_plane_within_a_few_degrees():
    normal = np.array([0.0, math.sin(0.4), math.cos(0.4)])
    depth = plane_depth(normal, np.array([0.0, 0.0, 0.05]))
    noisy = depth + np.random.default_rng(3).normal(0.0, 0.002, depth.shape).astype(np.float32)  # the paper's 2 mm sensor noise
    approach = depth_approach(noisy, CAMERA, PIXELS, RADIUS, math.pi / 3, foreground=np.ones(depth.shape, bool))
    assert angles_deg(approach, np.tile(normal, (len(PIXELS), 1))).max() < 8.0


def test_bad_arguments_are_refused():
    depth = plane_depth(np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, 0.05]))
    with pytest.raises(ValueError, match="points must be"):
        depth_normals(points_of(depth)[..., :2], np.ones(depth.shape, bool), PIXELS, RADIUS, np.full(5, 8), CAMERA.position)
    with pytest.raises(ValueError, match="half_window_px"):
        depth_normals(points_of(depth), np.ones(depth.shape, bool), PIXELS, RADIUS, np.full(4, 8), CAMERA.position)
    with pytest.raises(ValueError, match="camera takes"):
        depth_approach(depth[:100], CAMERA, PIXELS, RADIUS, 1.0, foreground=np.ones((100, 240), bool))
    with pytest.raises(ValueError, match="one of min_height_m and foreground"):
        depth_approach(depth, CAMERA, PIXELS, RADIUS, 1.0)
    with pytest.raises(ValueError, match="must lie in"):
        depth_approach(depth, CAMERA, np.array([[240, 3]]), RADIUS, 1.0, min_height_m=0.002)
    with pytest.raises(Exception, match="source"):
        ApproachConfig.parse({"source": "labels"})
