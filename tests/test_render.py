"""Depth rendering: overhead camera geometry, analytic box and sphere, agreement with trimesh + embree,
rotated instances, sensor noise, input checks and determinism."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import trimesh

from biggrasp.objects.sets import ObjectSetConfig
from biggrasp.plugin_manager import load_registry
from biggrasp.render import (
    CameraConfig,
    MeshBank,
    SceneGeometry,
    add_depth_noise,
    cast_grid,
    cast_rays,
    overhead_camera,
    render_view,
)
from biggrasp.render.raycast import MeshInstance, render_pinhole
from biggrasp.scene import ClutterConfig, StackedClutterGenerator, resolve_scene

MESH_ROOT = Path(__file__).resolve().parents[2] / "shared" / "meshes"
HOUSEHOLD = MESH_ROOT / "household"
YCB_NAMES = ("003_cracker_box", "006_mustard_bottle", "011_banana", "013_apple", "025_mug", "048_hammer")
TABLE_M = 0.35
HEIGHT_M = 525.0 * 0.175 / 120.0  # 0.765625 m: the table's half width fills half the image
DEPTH_TOL_M = 1e-5
# Float32 ray/triangle rounding is a few ulp of the 0.77 m camera distance (~6e-8 m) along the surface
# normal; along a ray that grazes a face it grows as 1 / |cos(incidence)|. Only such hits get more slack.
GRAZING_TOL_M = 1e-6


def depth_tolerance(cos_incidence: np.ndarray) -> np.ndarray:
    """Allowed depth difference, metres: 1e-5, relaxed only for rays within ~6 degrees of a face's plane."""
    return np.maximum(DEPTH_TOL_M, GRAZING_TOL_M / np.maximum(np.abs(cos_incidence), 1e-12))


def rotation(rng: np.random.Generator) -> np.ndarray:
    """A uniformly random proper rotation (QR of a Gaussian matrix, signs fixed)."""
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return q


def pose(R: np.ndarray | None = None, t=(0.0, 0.0, 0.0)) -> np.ndarray:
    """(4, 4) rigid transform from a rotation (identity if None) and a translation, metres."""
    T = np.eye(4)
    if R is not None:
        T[:3, :3] = R
    T[:3, 3] = t
    return T


class EmbreeReference:
    """Closest hits by trimesh + embree on the merged world mesh of a scene plus a table quad.

    Embree picks the triangle; the ray parameter is then recomputed in float64 from that triangle's
    plane, so `t` is exact for the triangle embree reports.
    """

    def __init__(self, world_meshes, table_size_m: float) -> None:
        from trimesh.ray.ray_pyembree import RayMeshIntersector

        h = table_size_m / 2.0
        verts = [np.array([[-h, -h, 0.0], [h, -h, 0.0], [h, h, 0.0], [-h, h, 0.0]])]
        faces = [np.array([[0, 1, 2], [0, 2, 3]])]
        owner = [np.zeros(2, dtype=np.int64)]
        local = [np.full(2, -1, dtype=np.int64)]
        offset = 4
        for object_id, v, f in world_meshes:
            verts.append(np.asarray(v, dtype=np.float64))
            faces.append(np.asarray(f) + offset)
            owner.append(np.full(len(f), object_id, dtype=np.int64))
            local.append(np.arange(len(f), dtype=np.int64))
            offset += len(v)
        self.mesh = trimesh.Trimesh(np.vstack(verts), np.vstack(faces), process=False)
        self.owner = np.concatenate(owner)
        self.local_face = np.concatenate(local)
        self.intersector = RayMeshIntersector(self.mesh)

    def cast(self, origins: np.ndarray, directions: np.ndarray) -> dict[str, np.ndarray]:
        """t (inf on a miss, in units of the direction), object_id (-1 miss), normal, face, cos_incidence."""
        tri = self.intersector.intersects_first(origins, directions)
        hit = tri >= 0
        n = len(origins)
        out = {
            "t": np.full(n, np.inf),
            "object_id": np.full(n, -1, dtype=np.int64),
            "normal": np.zeros((n, 3)),
            "face": np.full(n, -1, dtype=np.int64),
            "cos_incidence": np.zeros(n),
        }
        normals = self.mesh.face_normals[tri[hit]]
        p0 = self.mesh.triangles[tri[hit], 0]
        d = directions[hit]
        out["t"][hit] = np.einsum("ij,ij->i", p0 - origins[hit], normals) / np.einsum("ij,ij->i", d, normals)
        out["object_id"][hit] = self.owner[tri[hit]]
        out["normal"][hit] = normals
        out["face"][hit] = self.local_face[tri[hit]]
        out["cos_incidence"][hit] = np.einsum("ij,ij->i", d / np.linalg.norm(d, axis=1, keepdims=True), normals)
        return out


def assert_agrees_with_embree(t, object_id, normal, face, ref, *, min_id_agreement: float = 0.999) -> None:
    """Depth where both hit the same object, ids, and normals where both hit the same triangle."""
    same = object_id == ref["object_id"]
    assert same.mean() >= min_id_agreement, f"object ids agree on only {same.mean():.5f} of rays"
    both = same & (ref["object_id"] >= 0)
    err = np.abs(t[both] - ref["t"][both])
    tol = depth_tolerance(ref["cos_incidence"][both])
    assert (err < tol).all(), f"worst depth error {err.max():.3g} m (tolerance {tol[err.argmax()]:.3g} m)"
    same_face = both & (face == ref["face"])
    on_objects = both & (ref["object_id"] > 0)
    # A ray through an edge may be reported on either neighbour; that is rare.
    assert (same_face[on_objects]).mean() >= 0.995
    dot = np.einsum("ij,ij->i", normal[same_face], ref["normal"][same_face])
    assert dot.min() > 0.999, f"normals differ by up to {np.degrees(np.arccos(dot.min())):.3f} degrees"


# ---------------------------------------------------------------------------------------------- fixtures


@pytest.fixture(scope="module")
def registry():
    return load_registry()


def generated_scene(registry, config: ObjectSetConfig, seed: int, objects: int = 20):
    object_set = registry.object_set(config.kind).factory(config)
    bank = MeshBank("cpu")
    generator = StackedClutterGenerator(ClutterConfig(table_size_m=TABLE_M, min_objects=objects, max_objects=objects), bank)
    scene = resolve_scene(generator.generate(object_set, seed), registry, object_set)
    return scene, bank


@pytest.fixture(scope="module")
def builtin_scene(registry, tmp_path_factory):
    """A stacked scene of the built-in set, 20 objects tried, seed 7."""
    cache = tmp_path_factory.mktemp("stable_poses")
    return generated_scene(registry, ObjectSetConfig(kind="builtin", cache_dir=cache), seed=7)


@pytest.fixture(scope="module")
def ycb_scene(registry, tmp_path_factory):
    """A stacked scene of real YCB household meshes (16K faces each), 20 objects tried, seed 8 (13 placed, 7 layers).

    Six meshes at three scales: each new mesh costs about a second of stable-pose search with a cold cache.
    """
    if not HOUSEHOLD.is_dir():
        pytest.skip(f"real household meshes not found at {HOUSEHOLD}")
    cache = tmp_path_factory.mktemp("stable_poses_ycb")
    config = ObjectSetConfig(kind="folder", path=HOUSEHOLD, names=YCB_NAMES, cache_dir=cache)
    return generated_scene(registry, config, seed=8)


@pytest.fixture(scope="module")
def camera():
    return overhead_camera(CameraConfig(), TABLE_M)


# ------------------------------------------------------------------------------------------------ camera


def test_overhead_camera_height_makes_the_table_fill_the_image(camera) -> None:
    assert camera.position == pytest.approx([0.0, 0.0, 0.765625], abs=1e-12)
    assert HEIGHT_M == 0.765625
    wide = overhead_camera(CameraConfig(width_px=480, height_px=480), 0.70)
    assert wide.position[2] == pytest.approx(0.765625, abs=1e-12)


def test_table_corners_project_to_the_outer_edges_of_the_corner_pixels(camera) -> None:
    h = TABLE_M / 2.0
    corners = np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])
    uv = camera.project(corners)
    # Pixel centres are integers, so the image spans [-0.5, W - 0.5]: every pixel centre is on the table.
    # World +y is image up (v decreases), world +x is image right.
    lo, hi = -0.5, camera.width - 0.5
    np.testing.assert_allclose(uv, [[lo, lo], [hi, lo], [hi, hi], [lo, hi]], atol=1e-9)


def test_pixel_rays_project_back_to_their_pixels_at_any_depth(camera) -> None:
    origins, directions = camera.pixel_rays()
    v, u = np.mgrid[0 : camera.height, 0 : camera.width]
    expected = np.stack([u.ravel(), v.ravel()], axis=1).astype(np.float64)
    for depth in (0.1, 0.5, 0.765625):
        points = origins + depth * directions
        np.testing.assert_allclose(camera.project(points), expected, atol=1e-9)
        # Direction camera-frame z is 1: the ray parameter is the depth along the optical axis.
        np.testing.assert_allclose(camera.position[2] - points[:, 2], depth, atol=1e-12)


# ------------------------------------------------------------------------------------------ analytic shapes


def test_empty_table_renders_flat_at_camera_height(camera) -> None:
    view = render_view(SceneGeometry(MeshBank("cpu"), [], TABLE_M), camera)
    np.testing.assert_allclose(view.depth, HEIGHT_M, atol=DEPTH_TOL_M)
    assert (view.object_ids == 0).all() and not view.mask.any()
    np.testing.assert_array_equal(view.normals.reshape(-1, 3), np.tile([0.0, 0.0, 1.0], (view.depth.size, 1)))


def test_pixels_beyond_the_table_have_no_return() -> None:
    # Placed for a 0.4375 m table, the camera is at the same 0.765625 m and sees the 0.35 m table as the
    # middle 240 x 240 pixels (centres 30..269, edges at 29.5 and 269.5); the 30-pixel border sees nothing.
    big = overhead_camera(CameraConfig(width_px=300, height_px=300), TABLE_M * 300 / 240)
    assert big.position[2] == pytest.approx(HEIGHT_M)
    depth, ids, normals = render_pinhole(SceneGeometry(MeshBank("cpu"), [], TABLE_M), big.K, big.T_world_camera, 300, 300)
    inner = np.zeros((300, 300), dtype=bool)
    inner[30:270, 30:270] = True
    assert (ids[inner] == 0).all() and (ids[~inner] == -1).all()
    assert (depth[~inner] == 0).all() and (normals[~inner] == 0).all()


def test_box_top_has_exact_depth_footprint_and_normal(camera) -> None:
    extents = np.array([0.08, 0.06, 0.05])
    centre = np.array([0.03, -0.02, extents[2] / 2.0])  # footprint contains the optical axis: no side is visible
    box = trimesh.creation.box(extents=extents)
    geometry = SceneGeometry(MeshBank("cpu"), [MeshInstance(7, "box", box.vertices, box.faces, pose(t=centre))], TABLE_M)
    view = render_view(geometry, camera)

    top_z = extents[2]
    origins, directions = camera.pixel_rays()
    s = HEIGHT_M - top_z  # ray parameter (= depth) where a pixel ray meets the plane of the top face
    p = (origins + s * directions)[:, :2].reshape(camera.height, camera.width, 2)
    inside = np.abs(p - centre[:2]) - extents[:2] / 2.0  # < 0 inside along each axis, metres
    analytic = (inside < 0).all(axis=-1)
    # Distance of each pixel centre's ray from the rim of the top face, in pixels. Float32 rounding moves
    # the rim by ~1e-5 px, so only centres within 0.05 px (far inside the one-pixel band) may go either way;
    # a half-pixel shift of the pixel grid would fail here.
    edge_m = np.where(analytic, -inside.max(axis=-1), np.linalg.norm(np.maximum(inside, 0.0), axis=-1))
    away = edge_m * camera.K[0, 0] / s > 0.05
    assert analytic.sum() > 1000 and (view.mask[away] == analytic[away]).all()
    np.testing.assert_array_equal(view.object_ids[view.mask], 7)

    np.testing.assert_allclose(view.depth[view.mask], HEIGHT_M - top_z, atol=DEPTH_TOL_M)
    np.testing.assert_allclose(view.normals[view.mask], np.tile([0.0, 0.0, 1.0], (view.mask.sum(), 1)), atol=1e-6)
    table = ~view.mask
    np.testing.assert_allclose(view.depth[table], HEIGHT_M, atol=DEPTH_TOL_M)
    assert (view.object_ids[table] == 0).all()
    np.testing.assert_allclose(view.normals[table], np.tile([0.0, 0.0, 1.0], (table.sum(), 1)), atol=1e-6)


def test_sphere_depth_normal_and_silhouette_radius(camera) -> None:
    r = 0.04
    sphere = trimesh.creation.icosphere(subdivisions=5, radius=r)
    # Faceting: every facet lies between the sphere and its insphere of radius r - facet_err.
    facet_err = r - np.abs(np.einsum("ij,ij->i", sphere.triangles[:, 0], sphere.face_normals)).min()
    u0, v0 = 120, 119  # a centre pixel (the optical axis passes between the four middle pixels)
    origins, directions = camera.pixel_rays()
    k = v0 * camera.width + u0
    o, d = origins[k], directions[k]
    s = HEIGHT_M - r  # resting on the table, centre on the ray of pixel (u0, v0)
    c = o + s * d
    geometry = SceneGeometry(MeshBank("cpu"), [MeshInstance(3, "sphere", sphere.vertices, sphere.faces, pose(t=c))], TABLE_M)
    view = render_view(geometry, camera)

    # The ray through the centre meets the sphere |c - o| - r from the camera; its depth is that over |d|,
    # which is h - (c_z + r) up to r ((u0 - cx)^2 + (v0 - cy)^2) / (2 f^2), here 4e-8 m.
    dn = np.linalg.norm(d)
    exact = s - r / dn
    assert exact == pytest.approx(HEIGHT_M - (c[2] + r), abs=1e-7)
    assert exact - 1e-6 <= view.depth[v0, u0] <= s - (r - facet_err) / dn + 1e-6
    n = view.normals[v0, u0]
    assert n[2] > 0.999
    assert np.dot(n, -d / dn) > np.cos(4.0 * np.sqrt(facet_err / r))  # within a few facet angles of the true normal

    expected_px = camera.K[0, 0] * r / (HEIGHT_M - c[2])
    measured_px = np.sqrt(view.mask.sum() / np.pi)
    assert measured_px == pytest.approx(expected_px, abs=1.5)
    cols = np.nonzero(view.mask[v0])[0]
    assert (cols.max() - cols.min() + 1) / 2.0 == pytest.approx(expected_px, abs=1.5)


# ------------------------------------------------------------------------------ agreement with embree


@pytest.fixture(scope="module")
def embree():
    pytest.importorskip("embreex", reason="trimesh's embree ray caster (embreex) is the independent reference")
    return EmbreeReference


def render_and_reference(scene, bank, camera, embree):
    view = render_view(scene.geometry(bank), camera)
    origins, directions = camera.pixel_rays()
    ref = embree(scene.world_meshes(), scene.table_size_m).cast(origins, directions)
    hits = cast_rays(scene.geometry(bank), origins, directions)
    return view, hits, ref


@pytest.mark.parametrize("which", ["builtin_scene", "ycb_scene"])
def test_rendered_view_agrees_with_embree(which, camera, embree, request) -> None:
    scene, bank = request.getfixturevalue(which)
    assert len(scene.document.objects) >= 10
    top = max(v[:, 2].max() for _, v, _ in scene.world_meshes())
    assert top < 0.5 * HEIGHT_M, f"the pile reaches {top:.3f} m, too close to the camera for a useful comparison"
    view, hits, ref = render_and_reference(scene, bank, camera, embree)
    assert (ref["object_id"] >= 0).all()  # the table fills the image: no pixel without a return
    # The view carries no face index; the generic caster on the same rays gives it (and must agree).
    np.testing.assert_array_equal(hits.object_id.reshape(view.shape), view.object_ids)
    np.testing.assert_array_equal(hits.t.reshape(view.shape), view.depth)
    assert_agrees_with_embree(
        view.depth.ravel().astype(np.float64), view.object_ids.ravel(), view.normals.reshape(-1, 3), hits.face, ref
    )
    assert len(np.unique(view.object_ids)) >= 10


def test_cast_rays_with_random_rays_agrees_with_embree(builtin_scene, embree) -> None:
    scene, bank = builtin_scene
    rng = np.random.default_rng(11)
    n = 20000
    # Origins on a shell around the scene, aimed at random points of the clutter; a quarter point up and miss.
    up = rng.normal(size=(n, 3))
    up[:, 2] = np.abs(up[:, 2]) + 0.3
    origins = np.array([0.0, 0.0, 0.05]) + 0.5 * up / np.linalg.norm(up, axis=1, keepdims=True)
    targets = rng.uniform([-0.18, -0.18, 0.0], [0.18, 0.18, 0.12], size=(n, 3))
    directions = (targets - origins) * rng.uniform(0.2, 5.0, size=(n, 1))  # any length: t is in its units
    directions[: n // 4] *= -1.0
    hits = cast_rays(scene.geometry(bank), origins, directions)
    ref = embree(scene.world_meshes(), scene.table_size_m).cast(origins, directions)
    assert (hits.object_id[: n // 4] == -1).all()
    miss = hits.object_id == -1
    assert np.isinf(hits.t[miss]).all() and (hits.face[miss] == -1).all() and (hits.normal[miss] == 0).all()
    assert (hits.face[hits.object_id == 0] == -1).all()
    assert (hits.object_id > 0).mean() > 0.2
    assert_agrees_with_embree(hits.t.astype(np.float64), hits.object_id, hits.normal, hits.face, ref)


def test_pinhole_render_equals_cast_rays_on_the_pixel_rays(camera) -> None:
    """The image kernel (instances binned per pixel tile) and the generic caster (every instance) see the
    same thing, also for a box reaching behind the camera and boxes projecting past the image border."""
    rng = np.random.default_rng(2)
    instances = [
        # 1.2 m tall, through the camera's plane beside it: its projection is unbounded.
        MeshInstance(1, "pillar", *_box_arrays((0.03, 0.03, 1.2)), pose(t=(0.1, 0.05, 0.6))),
        # On a table corner and 0.2 m tall: its top projects outside the image.
        MeshInstance(2, "corner", *_box_arrays((0.06, 0.06, 0.2)), pose(t=(0.15, -0.15, 0.1))),
    ]
    for k in range(3, 15):  # rotated boxes of various sizes, many straddling 16-pixel tile borders
        extents = rng.uniform(0.01, 0.08, size=3)
        T = pose(rotation(rng), (*rng.uniform(-0.15, 0.15, size=2), rng.uniform(0.03, 0.25)))
        instances.append(MeshInstance(k, f"box{k}", *_box_arrays(extents), T))
    geometry = SceneGeometry(MeshBank("cpu"), instances, TABLE_M)
    depth, ids, normals = render_pinhole(geometry, camera.K, camera.T_world_camera, camera.width, camera.height)
    hits = cast_rays(geometry, *camera.pixel_rays())
    assert len(np.unique(ids)) == 15
    np.testing.assert_array_equal(ids.ravel(), hits.object_id)
    np.testing.assert_array_equal(depth.ravel(), np.where(hits.object_id >= 0, hits.t, 0.0))
    np.testing.assert_array_equal(normals.reshape(-1, 3), hits.normal)


@pytest.mark.parametrize("upward", [False, True])
def test_grid_cast_equals_cast_rays_bit_for_bit(upward) -> None:
    """The tile-binned vertical caster gives exactly the generic caster's hits, for grids that start
    off the table, straddle tile borders and have boxes larger than a tile."""
    rng = np.random.default_rng(5)
    instances = []
    for k in range(1, 13):
        extents = rng.uniform(0.005, 0.09, size=3)
        T = pose(rotation(rng), (*rng.uniform(-0.16, 0.16, size=2), rng.uniform(0.01, 0.2)))
        instances.append(MeshInstance(k, f"box{k}", *_box_arrays(extents), T))
    # from below, the table would hide everything: cast up at the objects alone
    geometry = SceneGeometry(MeshBank("cpu"), instances, None if upward else TABLE_M)
    lo, cell, shape = (-0.2013, -0.1871), 0.0013, (291, 317)
    z0 = -0.3 if upward else 2.0
    t, ids = cast_grid(geometry, lo, cell, shape, z0, upward=upward)
    gy, gx = np.mgrid[0 : shape[0], 0 : shape[1]]
    origins = np.column_stack([lo[0] + gx.ravel() * cell, lo[1] + gy.ravel() * cell, np.full(gx.size, z0)])
    hits = cast_rays(geometry, origins, np.tile([0.0, 0.0, 1.0 if upward else -1.0], (gx.size, 1)))
    assert t.shape == ids.shape == shape and len(np.unique(ids)) >= 10
    np.testing.assert_array_equal(ids.ravel(), hits.object_id)
    np.testing.assert_array_equal(t.ravel(), hits.t)


def test_grid_cast_rejects_an_empty_grid() -> None:
    geometry = SceneGeometry(MeshBank("cpu"), [], TABLE_M)
    with pytest.raises(ValueError, match="non-empty grid"):
        cast_grid(geometry, (0.0, 0.0), 0.001, (0, 5), 1.0, upward=False)


def _box_arrays(extents) -> tuple[np.ndarray, np.ndarray]:
    box = trimesh.creation.box(extents=extents)
    return np.asarray(box.vertices), np.asarray(box.faces)


def test_rotated_instance_renders_like_the_pre_transformed_mesh(camera) -> None:
    from biggrasp.objects.shapes import build_shape

    mesh = build_shape("mug").mesh  # asymmetric: a wrong rotation changes the image
    rng = np.random.default_rng(5)
    for trial in range(3):
        T = pose(rotation(rng), (*rng.uniform(-0.08, 0.08, size=2), 0.12))
        moved = mesh.vertices @ T[:3, :3].T + T[:3, 3]
        bank = MeshBank("cpu")
        a = render_view(SceneGeometry(bank, [MeshInstance(1, "mug", mesh.vertices, mesh.faces, T)], TABLE_M), camera)
        b = render_view(SceneGeometry(bank, [MeshInstance(1, f"moved{trial}", moved, mesh.faces, np.eye(4))], TABLE_M), camera)
        assert a.mask.sum() > 500
        assert (a.mask != b.mask).sum() <= 0.002 * a.mask.sum()
        both = a.mask & b.mask
        err = np.abs(a.depth[both] - b.depth[both])
        assert err.max() < DEPTH_TOL_M, f"trial {trial}: depth differs by up to {err.max():.3g} m"
        assert np.median(err) < 1e-6


# ------------------------------------------------------------------------------------------------- noise


def noise_input() -> np.ndarray:
    depth = np.random.default_rng(0).uniform(0.5, 0.8, size=(240, 240)).astype(np.float32)
    depth[100:140, :] = 0.0
    return depth


def test_depth_noise_is_seeded() -> None:
    depth = noise_input()
    a = add_depth_noise(depth, 0.002, seed=1)
    np.testing.assert_array_equal(a, add_depth_noise(depth, 0.002, seed=1))
    assert not np.array_equal(a, add_depth_noise(depth, 0.002, seed=2))
    assert a.dtype == np.float32 and a.shape == depth.shape and a is not depth


def test_depth_noise_keeps_missing_pixels_at_zero() -> None:
    depth = noise_input()
    noisy = add_depth_noise(depth, 0.002, seed=3)
    assert (noisy[depth == 0] == 0).all()
    assert (noisy[depth > 0] != depth[depth > 0]).mean() > 0.99


def test_depth_noise_has_the_requested_std_and_zero_mean() -> None:
    depth = noise_input()
    sigma = 0.002
    delta = (add_depth_noise(depth, sigma, seed=4) - depth)[depth > 0].astype(np.float64)
    assert delta.std() == pytest.approx(sigma, rel=0.05)
    assert abs(delta.mean()) < 4.0 * sigma / np.sqrt(delta.size)
    np.testing.assert_array_equal(add_depth_noise(depth, 0.0, seed=4), depth)


@pytest.mark.parametrize(
    "depth, sigma",
    [
        (np.zeros((8, 8), dtype=np.float64), 0.002),
        (np.zeros((8, 8, 1), dtype=np.float32), 0.002),
        (np.zeros(8, dtype=np.float32), 0.002),
        (np.zeros((8, 8), dtype=np.float32), -0.001),
    ],
    ids=["float64", "3d", "1d", "negative-sigma"],
)
def test_depth_noise_rejects_bad_input(depth, sigma) -> None:
    with pytest.raises(ValueError):
        add_depth_noise(depth, sigma, seed=0)


# ------------------------------------------------------------------------------------------------ errors


def box_instance(object_id: int, T: np.ndarray | None = None) -> MeshInstance:
    box = trimesh.creation.box(extents=(0.05, 0.03, 0.02))
    return MeshInstance(object_id, "box", box.vertices, box.faces, np.eye(4) if T is None else T)


@pytest.mark.parametrize("ids", [[1, 1], [0], [2, -1]], ids=["duplicate", "zero", "negative"])
def test_scene_geometry_rejects_bad_object_ids(ids) -> None:
    with pytest.raises(ValueError, match="object ids"):
        SceneGeometry(MeshBank("cpu"), [box_instance(i) for i in ids], TABLE_M)


def _scaled() -> np.ndarray:
    return np.diag([2.0, 1.0, 1.0, 1.0])


def _sheared() -> np.ndarray:
    T = np.eye(4)
    T[0, 1] = 0.1
    return T


def _mirrored() -> np.ndarray:
    return np.diag([1.0, 1.0, -1.0, 1.0])


def _projective() -> np.ndarray:
    T = np.eye(4)
    T[3, 0] = 0.5
    return T


def _nan() -> np.ndarray:
    T = np.eye(4)
    T[0, 3] = np.nan
    return T


@pytest.mark.parametrize(
    "make_pose", [_scaled, _sheared, _mirrored, _projective, _nan, lambda: np.eye(3)],
    ids=["scaled", "sheared", "mirrored", "projective-row", "nan", "3x3"],
)
def test_scene_geometry_rejects_non_rigid_poses(make_pose) -> None:
    with pytest.raises(ValueError, match="rigid"):
        SceneGeometry(MeshBank("cpu"), [box_instance(1, make_pose())], TABLE_M)


@pytest.mark.parametrize(
    "faces",
    [np.zeros((0, 3), dtype=np.int64), np.array([[0, 1]]), np.array([[0, 1, 8]]), np.array([[0, -1, 2]])],
    ids=["empty", "two-columns", "index-too-large", "negative-index"],
)
def test_mesh_bank_rejects_bad_faces_naming_the_mesh(faces) -> None:
    vertices = np.eye(3) * 0.01
    with pytest.raises(ValueError, match="my_mesh"):
        MeshBank("cpu").get("my_mesh", vertices, faces)


def test_mesh_bank_builds_each_key_once() -> None:
    bank = MeshBank("cpu")
    box = trimesh.creation.box(extents=(0.05, 0.03, 0.02))
    first = bank.get("box", box.vertices, box.faces)
    assert bank.get("box", box.vertices, box.faces) is first and len(bank) == 1


@pytest.mark.parametrize(
    "origins, directions",
    [
        (np.zeros((4, 3)), np.ones((5, 3))),
        (np.zeros((4, 2)), np.ones((4, 2))),
        (np.zeros(3), np.ones(3)),
        (np.full((4, 3), np.nan), np.ones((4, 3))),
    ],
    ids=["different-lengths", "two-columns", "1d", "nan"],
)
def test_cast_rays_rejects_bad_rays(origins, directions) -> None:
    geometry = SceneGeometry(MeshBank("cpu"), [box_instance(1)], TABLE_M)
    with pytest.raises(ValueError):
        cast_rays(geometry, origins, directions)


# ------------------------------------------------------------------------------------------- determinism


def test_rendering_twice_gives_identical_arrays(builtin_scene, camera) -> None:
    scene, bank = builtin_scene
    a = render_view(scene.geometry(bank), camera)
    b = render_view(scene.geometry(bank), camera)
    c = render_view(scene.geometry(MeshBank("cpu")), camera)  # fresh BVHs too
    for other in (b, c):
        np.testing.assert_array_equal(a.depth, other.depth)
        np.testing.assert_array_equal(a.object_ids, other.object_ids)
        np.testing.assert_array_equal(a.normals, other.normals)
        np.testing.assert_array_equal(a.mask, other.mask)


def test_world_points_of_some_pixels_and_heights_are_those_of_every_pixels_points(builtin_scene) -> None:
    scene, bank = builtin_scene
    # a tilted camera, so that the height mixes all three camera axes
    tilted = overhead_camera(CameraConfig(), TABLE_M)
    T = tilted.T_world_camera.copy()
    c, s = np.cos(0.3), np.sin(0.3)
    T[:3, :3] = T[:3, :3] @ np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])
    view = render_view(scene.geometry(bank), dataclasses.replace(tilted, T_world_camera=T))
    points = view.points_world()
    assert (view.depth <= 0).any() and np.isnan(points[view.depth <= 0]).all()  # it sees past the table
    v, u = np.nonzero(np.ones(view.depth.shape, bool))
    v, u = v[::37], u[::37]
    np.testing.assert_array_equal(view.points_world_at(v, u), points[v, u])
    height = view.heights_world()
    np.testing.assert_array_equal(np.isnan(height), np.isnan(points[..., 2]))
    np.testing.assert_allclose(height, points[..., 2], rtol=0, atol=1e-12)
