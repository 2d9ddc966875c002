"""jaw: the parallel jaw's Warp kernel against its NumPy reference, its grasps against closed forms (a 40 mm bar
across and along, a standing cylinder, a ball's friction cone), its wrench margin, its quality kernel and
labels against the host's wrench resistance, and GG-CNN's grasp picking on its label maps."""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from biggrasp.grasps import GraspPoses, approach_frames
from biggrasp.plugins.jaw.kernel import best_jaw_yaws, evaluate_jaw_yaws, evaluate_jaws
from biggrasp.plugins.jaw.model import JawContactModel, jaw_results
from biggrasp.plugins.jaw.quality import ObjectLoads
from biggrasp.plugins.jaw.reference import evaluate_jaws_reference, label_reference
from biggrasp.plugins.jaw.rules import FINGERS_BLOCKED, NOT_ANTIPODAL, OTHER_OBJECT, PALM
from biggrasp.plugins.jaw.spec import JawSpec
from biggrasp.quality import QualityContext, grasp_holds, wrench_resistance
from biggrasp.wrench import STANDARD_GRAVITY_M_S2, DisturbanceConfig, load_wrenches, wrench_margins
from pad_scenes import field_of, pose, sphere

SPEC = JawSpec()
FIELDS = ("target", "failure", "width_m", "depth_m", "centre", "antipodal", "offset_m")


def agree(k, r) -> None:
    for name in FIELDS:
        assert np.array_equal(getattr(k, name), getattr(r, name)), f"{name}: kernel {getattr(k, name)[:6]}, reference {getattr(r, name)[:6]}"


def jaws(field, points, yaw_deg, spec=SPEC, approach=None):
    """The kernel's grasps at `points` with closing axes at `yaw_deg` from world x, after checking the reference."""
    points = np.atleast_2d(points)
    axes = np.tile([0.0, 0.0, 1.0], (len(points), 1)) if approach is None else np.atleast_2d(approach)
    poses = GraspPoses.from_approach(points, axes, np.radians(np.broadcast_to(yaw_deg, (len(points),))))
    kernel = evaluate_jaws(field, poses.position, poses.rotation, spec)
    agree(kernel, evaluate_jaws_reference(field, poses.position, poses.rotation, spec))
    return kernel, poses


def bar(length_m: float = 0.15, width_m: float = 0.04, height_m: float = 0.03):
    """A bar `width_m` wide (x) and `length_m` long (y) lying on the table."""
    mesh = trimesh.creation.box((width_m, length_m, height_m))
    return field_of([(mesh, pose(mesh=mesh))], half_m=0.1)


def clutter(rng, count: int = 10, half_m: float = 0.06):
    """`count` boxes, cylinders and balls at random on the table, some turned at random: (meshes, their poses)."""
    meshes = []
    for k in range(count):
        kind = k % 3
        if kind == 0:
            m = trimesh.creation.box(rng.uniform(0.01, 0.07, 3))
        elif kind == 1:
            m = trimesh.creation.cylinder(radius=rng.uniform(0.004, 0.03), height=rng.uniform(0.01, 0.06), sections=64)
        else:
            m = trimesh.creation.icosphere(subdivisions=3, radius=rng.uniform(0.008, 0.04))
        T = np.eye(4)
        if rng.random() < 0.5:
            T[:3, :3] = Rotation.random(random_state=int(rng.integers(1 << 30))).as_matrix()
        T[:2, 3] = rng.uniform(-half_m, half_m, 2)
        T[2, 3] = -(m.vertices @ T[:3, :3].T)[:, 2].min()
        meshes.append((m, T))
    return meshes


@pytest.mark.parametrize("seed", [pytest.param(1, marks=pytest.mark.slow), 2])
def test_kernel_matches_reference_on_random_clutter_yaws_and_tilts(seed):
    rng = np.random.default_rng(seed)
    field = field_of(clutter(rng), half_m=0.14)
    n = 160
    xy = rng.uniform(-0.06, 0.06, (n, 2))
    h, _ = field.sample(xy)
    tilt, heading = rng.uniform(0.0, 0.6, n), rng.uniform(0.0, 2 * np.pi, n)
    axes = np.c_[np.sin(tilt) * np.cos(heading), np.sin(tilt) * np.sin(heading), np.cos(tilt)]
    axes[: n // 2] = (0.0, 0.0, 1.0)
    spec = SPEC.with_updates(friction=float(rng.uniform(0.2, 0.8)), width_samples=int(rng.integers(3, 7)))
    kernel, _ = jaws(field, np.c_[xy, h], rng.uniform(0.0, 180.0, n), spec, axes)
    assert 0 < kernel.graspable.sum() < n
    assert len(np.unique(kernel.failure)) >= 4


def test_kernel_matches_reference_on_a_scenes_pixels_and_every_yaw(builtin_scenes, builtin_pipeline):
    from biggrasp.plugins.jaw.model import scene_heightfield

    scene = builtin_scenes[2]
    view = builtin_pipeline.render(scene)
    field = scene_heightfield(scene, SPEC, builtin_pipeline.bank)
    pick = np.random.default_rng(0).choice(int(view.mask.sum()), size=12, replace=False)
    points = view.points_world()[view.mask][pick]
    model = JawContactModel(SPEC)
    poses = model.poses(points, np.tile(np.float32([0, 0, 1]), (len(points), 1)))
    agree(evaluate_jaws(field, poses.position, poses.rotation, SPEC), evaluate_jaws_reference(field, poses.position, poses.rotation, SPEC))


DEVICES = ["cpu"] + (["cuda"] if __import__("warp").is_cuda_available() else [])


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("seed", [3, 4])
def test_the_quality_kernel_is_the_wrench_resistance_of_the_grasps_results(seed, device):
    """Every grasp's quality from the kernel beside the grasp kernel is `wrench_resistance` on its `GraspResults`
    (bit for bit on the CPU), tilted and yawed, with objects light and heavy, one without a mass."""
    rng = np.random.default_rng(seed)
    meshes = clutter(rng)
    field = field_of(meshes, half_m=0.14)
    n = 4000
    xy = rng.uniform(-0.06, 0.06, (n, 2))
    h, _ = field.sample(xy)
    tilt, heading = rng.uniform(0.0, 0.6, n), rng.uniform(0.0, 2 * np.pi, n)
    axes = np.c_[np.sin(tilt) * np.cos(heading), np.sin(tilt) * np.sin(heading), np.cos(tilt)]
    axes[: n // 2] = (0.0, 0.0, 1.0)
    poses = GraspPoses.from_approach(np.c_[xy, h], axes, rng.uniform(0.0, np.pi, n))
    spec = SPEC.with_updates(friction=float(rng.uniform(0.2, 0.8)), grip_force_n=float(rng.uniform(10.0, 60.0)))
    masses = {k + 1: float(10.0 ** rng.uniform(-3, -0.5)) for k in range(len(meshes) - 1)}  # the last object has no mass
    centres = {k: np.r_[rng.uniform(-0.08, 0.08, 2), rng.uniform(0.0, 0.05)] for k in masses}
    disturbances = DisturbanceConfig(force_fraction=float(rng.uniform(0.0, 0.5)), lever_m=float(rng.uniform(0.0, 0.05)))
    loads = ObjectLoads.of(masses, centres, disturbances)
    grasps = evaluate_jaws(field, poses.position, poses.rotation, spec, device, loads=loads)
    context = QualityContext(masses_kg=masses, centres_m=centres, centres_px={}, object_ids=np.zeros((1, 1), np.int32), uv=np.zeros((n, 2)))
    plain = evaluate_jaws(field, poses.position, poses.rotation, spec, device)
    assert plain.quality is None
    host = wrench_resistance(jaw_results(plain, poses, spec), context, disturbances)
    assert grasps.quality.dtype == np.float32 and grasps.quality.shape == (n,)
    assert 50 < (host > 0).sum() < (grasps.graspable & (grasps.target >= 1)).sum()  # some fail on their loads
    assert np.array_equal(grasps.quality > 0, host > 0)
    if device == "cpu":
        assert np.array_equal(grasps.quality, host)
    else:
        np.testing.assert_allclose(grasps.quality, host, rtol=1e-6, atol=0.0)
    # every yaw of each point, the frames turned by the threads: the same qualities as the host-made poses'
    points, axes, yaw = poses.position[:200], poses.approach[:200], np.arange(18) * np.pi / 18
    yawed = GraspPoses.from_approach_yaws(points, axes, yaw)
    on_host = evaluate_jaws(field, yawed.position, yawed.rotation, spec, device, loads=loads)
    assert (on_host.quality > 0).sum() > 20
    every = evaluate_jaw_yaws(field, points, approach_frames(axes), yaw, spec, device, loads=loads)
    assert np.array_equal(every.quality, on_host.quality)
    # each point's best yaw picked on the device: np.argmax's (the first of equal qualities), its grasp's outputs
    best, angle = best_jaw_yaws(field, points, approach_frames(axes), yaw, spec, loads, device)
    expected = np.argmax(every.quality.reshape(-1, 18), axis=1)
    assert np.array_equal(angle, expected) and len(np.unique(angle)) > 3
    assert (every.quality.reshape(-1, 18) == 0).all(axis=1).any()  # ties at 0: the first yaw
    picked = every.take(np.arange(200) * 18 + expected)
    for name in (*FIELDS, "quality"):
        assert np.array_equal(getattr(best, name), getattr(picked, name)), name


@pytest.mark.parametrize("approach", ["vertical", "normal"])
def test_labels_match_the_host_scored_reference_on_a_window_of_a_scene(approach, builtin_scenes, builtin_pipeline):
    """The labels (their quality on the device, the yaws' frames made once per pixel, results only for the best
    yaw) are the labels of every yaw's results scored on the host, map for map and bit for bit."""
    import dataclasses

    scene = builtin_scenes[1]
    view = builtin_pipeline.render(scene)
    window = np.zeros_like(view.mask)
    window[80:140, 80:160] = True
    view = dataclasses.replace(view, mask=view.mask & window)
    model = JawContactModel(SPEC.with_updates(approach=approach))
    new, old = model.label(view, scene), label_reference(model, view, scene)
    assert view.mask.sum() > 1000 and new.maps["holds"].sum() > 100
    assert {k for k in new.maps if not np.array_equal(new.maps[k], old.maps[k])} == set()
    assert new.results.equal(old.results) == []


@pytest.mark.slow
@pytest.mark.parametrize("case", [("builtin", 0), ("builtin", 2), ("household", 0)])
def test_labels_match_the_host_scored_reference_on_whole_scenes(case, registry, pose_cache, builtin_scenes, builtin_pipeline, request):
    kind, seed = case
    if kind == "builtin":
        pipeline, scene = builtin_pipeline, builtin_scenes[seed]
    else:
        from biggrasp.pipeline import PipelineConfig, ScenePipeline

        meshes = request.getfixturevalue("shared_meshes")
        config = PipelineConfig.parse({"objects": {"kind": "folder", "path": str(meshes / "household"), "cache_dir": str(pose_cache)},
                                       "settle": {"engine": "none"}})
        pipeline = ScenePipeline(config, registry)
        scene = pipeline.scene(seed)
    view = pipeline.render(scene)
    model = JawContactModel(SPEC)
    new, old = model.label(view, scene), label_reference(model, view, scene)
    assert {k for k in new.maps if not np.array_equal(new.maps[k], old.maps[k])} == set()
    assert new.results.equal(old.results) == []


def test_a_40_mm_bar_is_graspable_across_its_short_side():
    grasp, _ = jaws(bar(), [0.0, 0.0, 0.03], 0.0)
    assert grasp.graspable[0] and grasp.target[0] == 1
    assert grasp.width_m[0] == pytest.approx(0.04, abs=2e-4)  # contacts on the bar's walls, to the bisection's 1/32 mm plus the field
    assert grasp.depth_m[0] == pytest.approx(SPEC.grasp_depth_m, abs=1e-7)  # the table is 30 mm down: the tips go the full 20 mm
    assert grasp.antipodal[0] == pytest.approx(1.0, abs=1e-6)
    np.testing.assert_allclose(grasp.centre[0], [0.0, 0.0, 0.03 - SPEC.grasp_depth_m], atol=2e-4)


@pytest.mark.parametrize("length_m", [0.15, 0.1, 0.09])
def test_a_bar_is_not_graspable_along_a_side_longer_than_the_opening(length_m):
    """Closing along the bar's length, the open fingers (85 mm apart) stand on the bar itself."""
    grasp, _ = jaws(bar(length_m), [0.0, 0.0, 0.03], [90.0])
    assert grasp.failure[0] == FINGERS_BLOCKED and not grasp.graspable[0]


def test_a_bar_shorter_than_the_opening_is_graspable_along_its_length():
    grasp, _ = jaws(bar(0.07), [0.0, 0.0, 0.03], 90.0)
    assert grasp.graspable[0] and grasp.width_m[0] == pytest.approx(0.07, abs=2e-4)


def test_a_yawed_grasp_of_a_standing_cylinder_closes_on_its_diameter():
    cyl = trimesh.creation.cylinder(radius=0.015, height=0.05, sections=256)
    field = field_of([(cyl, pose(mesh=cyl))])
    grasp, _ = jaws(field, np.tile([0.0, 0.0, 0.05], (6, 1)), np.linspace(0.0, 150.0, 6))
    assert grasp.graspable.all()
    np.testing.assert_allclose(grasp.width_m, 0.03, atol=2e-4)


@pytest.mark.parametrize("friction", [0.25, 0.45])
def test_a_ball_held_above_its_equator_slips_unless_friction_holds_the_slope(friction):
    """Fingertips 20 mm below the top of a 30 mm ball touch it 10 mm above the equator, where its surface leans
    out by tan β = 10 / sqrt(30² - 10²) = 0.354: antipodal only when μ exceeds that."""
    spec = SPEC.with_updates(friction=friction)
    grasp, _ = jaws(sphere(0.03), [0.0, 0.0, 0.06], 0.0, spec)
    lean = 10.0 / math.sqrt(30.0**2 - 10.0**2)
    assert grasp.antipodal[0] == pytest.approx(1.0 / math.sqrt(1.0 + lean**2), abs=0.01)
    assert grasp.graspable[0] == (friction > lean)
    if friction < lean:
        assert grasp.failure[0] == NOT_ANTIPODAL


def test_fingers_on_a_neighbour_or_a_palm_on_a_tall_one_fail():
    small = trimesh.creation.box((0.03, 0.03, 0.03))
    wide = trimesh.creation.box((0.01, 0.03, 0.03))  # stands where the +x finger closes: the fingers pinch it
    field = field_of([(small, pose(mesh=small)), (wide, pose(mesh=wide, xy=(0.03, 0.0)))])
    pinched, _ = jaws(field, [0.0, 0.0, 0.03], 0.0)
    assert pinched.failure[0] & OTHER_OBJECT
    low = trimesh.creation.box((0.03, 0.03, 0.01))
    tower = trimesh.creation.box((0.006, 0.006, 0.1))  # between the fingers, higher than the palm
    field = field_of([(low, pose(mesh=low)), (tower, pose(mesh=tower, xy=(0.03, 0.0)))])
    palm, _ = jaws(field, [0.0, 0.0, 0.01], 0.0)
    assert palm.failure[0] & PALM


def test_the_fingers_friction_lifts_weight_up_to_two_mu_f():
    """Grasped across its width right above its mass centre, a bar needs only the fingers' pull: the margin is
    2 μ F / (m g)."""
    grasp, poses = jaws(bar(), [0.0, 0.0, 0.03], 0.0)
    results = jaw_results(grasp, poses, SPEC)
    mass = 2.0
    loads = load_wrenches(results.wrench.origin, results.wrench.frame, results.target, {1: mass}, {1: np.array([0.0, 0.0, 0.015])})
    margin = wrench_margins(results.wrench, loads)
    assert margin[0] == pytest.approx(SPEC.pull_force_n / (mass * STANDARD_GRAVITY_M_S2), rel=1e-6)
    context = QualityContext(masses_kg={1: mass}, centres_m={1: np.array([0.0, 0.0, 0.015])}, centres_px={1: np.zeros(2)},
                             object_ids=np.ones((2, 2), np.int32), uv=np.zeros((1, 2)))
    assert grasp_holds(results, context)[0] == (SPEC.pull_force_n / (mass * STANDARD_GRAVITY_M_S2) >= SPEC.safety)
    off = load_wrenches(results.wrench.origin, results.wrench.frame, results.target, {1: mass}, {1: np.array([0.0, 0.05, 0.015])})
    assert wrench_margins(results.wrench, off)[0] < margin[0]  # a mass centre 50 mm along the bar twists the grasp


def test_gg_cnn_picking_on_the_labels_of_a_bar_closes_across_it(tmp_path, registry):
    """Labels of a lone bar (its length along world y), then GG-CNN's picking on them: the best grasps close
    across the bar (yaw 0: cos 2φ = 1) with the bar's width."""
    from biggrasp.grasp_picking import pick_grasps
    from biggrasp.labelling import label_view
    from biggrasp.render.camera import CameraConfig, overhead_camera
    from biggrasp.render.view import render_view
    from biggrasp.scene.single import single_object_scene

    path = tmp_path / "bar.stl"
    trimesh.creation.box((0.04, 0.15, 0.03)).export(path)
    scene = single_object_scene(path)
    model = JawContactModel(SPEC)
    view = render_view(scene.geometry(model.bank), overhead_camera(CameraConfig(width_px=96, height_px=96, focal_px=210.0), scene.table_size_m))
    labels = label_view(registry.gripper("jaw"), model, view, scene)
    head = registry.gripper("jaw").network_head(SPEC)
    ranked = pick_grasps(labels.maps, labels.mask, view, head.decoding)
    assert len(ranked.poses) >= 1
    best = ranked.poses.closing_axis[0]
    assert abs(best[0]) > math.cos(math.radians(10.0))  # across the bar, within one yaw step
    assert ranked.width_m[0] == pytest.approx(0.04, abs=5e-4)
    again = model.evaluate(scene, ranked.poses.take(np.arange(1)))
    assert again.contact[0] and again.extras["width_m"][0] == pytest.approx(0.04, abs=5e-4)
