"""Random, centroid and oracle grasp choices on any gripper, labelling only the pixels they need, and a
clutter-removal round."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from biggrasp.errors import ConfigError, NetworkError
from biggrasp.plugins.chameleon_dhef.executor import ChameleonExecutor
from biggrasp.plugins.chameleon_dhef.spec import ChameleonSpec
from biggrasp.render.camera import CameraConfig, overhead_camera
from biggrasp.render.raycast import MeshBank
from biggrasp.render.view import render_view
from biggrasp.sim import REASONS
from biggrasp.sim.planners import CentroidPlanner, OraclePlanner, RandomPlanner, interior, label_pixels, make_planner, top_object
from biggrasp.sim.scenes import builtin_objects_scene


@pytest.fixture(scope="module")
def labelled(tmp_path_factory):
    scene, _ = builtin_objects_scene([("can", (0.0, 0.0)), ("cube", (0.1, 0.05))], cache_dir=tmp_path_factory.mktemp("planners"))
    view = render_view(scene.geometry(MeshBank("cpu")), overhead_camera(CameraConfig(), scene.table_size_m))
    executor = ChameleonExecutor(ChameleonSpec())
    return scene, view, executor, executor.model.label(view, scene)


def test_labelling_a_few_pixels_gives_the_full_labels_there(labelled):
    scene, view, executor, full = labelled
    pixels = np.zeros_like(view.mask)
    v, u = np.nonzero(view.mask)
    pixels[v[::50], u[::50]] = True
    part = label_pixels(executor.model, view, scene, pixels)
    assert part.mask.sum() == pixels.sum() and len(part.results) == pixels.sum()
    for name in ("quality", "step", "force_z", "holds"):
        np.testing.assert_allclose(part.maps[name][pixels], full.maps[name][pixels], rtol=1e-5, atol=1e-6)


def test_centroid_takes_the_best_pixel_near_the_top_objects_mass_centre(labelled):
    scene, view, executor, labels = labelled
    assert top_object(view, scene) == 1  # the can's mass centre (50 mm) is above the cube's (28.5 mm)
    choice = CentroidPlanner().choose(view, scene, executor.model, executor, np.random.default_rng(0))
    grasp = choice.grasp
    assert grasp.object_id == 1
    centre = view.camera.project(np.asarray(scene.centres_of_mass()[1])[None])[0]
    near = (view.object_ids == 1) & (np.hypot(*np.meshgrid(np.arange(view.shape[1]) - centre[0], np.arange(view.shape[0]) - centre[1])) <= 10.0)
    assert choice.labelled == near.sum() < view.mask.sum() / 5  # only the pixels near the mass centre were labelled
    assert np.hypot(grasp.pixel[0] - centre[0], grasp.pixel[1] - centre[1]) <= 10.0
    assert grasp.quality == pytest.approx(float(labels.maps["quality"][near].max()), rel=1e-5)
    assert grasp.point[2] == pytest.approx(0.1, abs=1e-3) and grasp.approach[2] > 0.99


def test_random_labels_one_foreground_pixel_reproducibly(labelled):
    scene, view, executor, _ = labelled
    first = {RandomPlanner().choose(view, scene, executor.model, executor, np.random.default_rng(7)).grasp.pixel for _ in range(3)}
    assert len(first) == 1
    rng = np.random.default_rng(8)
    for _ in range(10):
        choice = RandomPlanner().choose(view, scene, executor.model, executor, rng)
        u, v = choice.grasp.pixel
        assert choice.labelled == 1 and view.mask[v, u] and choice.grasp.object_id == view.object_ids[v, u]


def test_oracle_takes_the_best_holding_pixel_inside_its_holding_region(labelled):
    scene, view, executor, labels = labelled
    holds = labels.maps["holds"] > 0.5
    inner = interior(holds & view.mask, view.object_ids, 2)
    assert 0 < inner.sum() < holds.sum()
    choice = OraclePlanner().choose(view, scene, executor.model, executor, np.random.default_rng(0))
    assert choice.labelled == view.mask.sum()
    assert choice.grasp.quality == pytest.approx(float(labels.maps["quality"][inner].max()), rel=1e-6)
    u, v = choice.grasp.pixel
    assert inner[v, u]
    edge = OraclePlanner(margin_px=0).choose(view, scene, executor.model, executor, np.random.default_rng(0))
    assert edge.grasp.quality == pytest.approx(float(labels.maps["quality"][holds].max()), rel=1e-6)


def test_interior_keeps_the_pixels_a_margin_inside_a_region_of_one_object():
    ids = np.zeros((9, 12), np.int32)
    ids[1:8, 1:6] = 1  # a 7 x 5 block of object 1 beside a 7 x 5 block of object 2, touching
    ids[1:8, 6:11] = 2
    region = ids > 0
    np.testing.assert_array_equal(interior(region, ids, 0), region)
    one = np.zeros_like(region)
    one[2:7, 2:5] = one[2:7, 7:10] = True  # each block less its outer ring: the objects' common edge is an edge too
    np.testing.assert_array_equal(interior(region, ids, 1), one)
    two = np.zeros_like(region)
    two[3:6, 3] = two[3:6, 8] = True
    np.testing.assert_array_equal(interior(region, ids, 2), two)
    assert not interior(region, ids, 3).any()
    border = np.ones((4, 4), bool)  # beyond the image counts as outside
    np.testing.assert_array_equal(interior(border, np.ones((4, 4), np.int32), 1), np.pad(np.ones((2, 2), bool), 1))
    with pytest.raises(ValueError, match="margin_px"):
        interior(region, ids, -1)
    with pytest.raises(ValueError, match="margin_px"):
        OraclePlanner(margin_px=-1)


def test_the_oracle_finds_no_grasp_where_nothing_has_quality(labelled):
    scene, view, executor, _ = labelled

    class Hopeless:  # the chameleon's labels with every quality 0
        def label(self, view, scene):
            labels = executor.model.label(view, scene)
            return labels.replace({"quality": np.zeros_like(labels.maps["quality"])})

    choice = OraclePlanner().choose(view, scene, Hopeless(), executor, np.random.default_rng(0))
    assert choice.grasp is None and choice.labelled == view.mask.sum()


def test_nothing_in_view_gives_no_grasp(labelled):
    scene, view, executor, _ = labelled
    empty = dataclasses.replace(view, mask=np.zeros_like(view.mask), object_ids=np.zeros_like(view.object_ids))
    for planner in (RandomPlanner(), CentroidPlanner(), OraclePlanner()):
        choice = planner.choose(empty, scene, executor.model, executor, np.random.default_rng(0))
        assert choice.grasp is None and choice.labelled == 0


@pytest.fixture(scope="module")
def checkpoints(tmp_path_factory, registry):
    """Slim random-weight BIG-Nets for the chameleon and the jaw, saved as checkpoints."""
    from biggrasp.network import BigNetConfig, bignet
    from biggrasp.network.checkpoint import save_checkpoint

    d = tmp_path_factory.mktemp("bignet")
    slim = BigNetConfig(encoder_channels=(16, 8, 8))
    save_checkpoint(d / "chameleon", bignet("chameleon_dhef", registry=registry, config=slim, seed=1).eval())
    save_checkpoint(d / "jaw", bignet("jaw", registry=registry, config=slim, seed=1).eval())
    return d


def test_bignet_takes_the_networks_pose_and_step_and_labels_one_pixel(labelled, checkpoints):
    from biggrasp.grasp_picking import pick_grasps
    from biggrasp.network.plan import network_maps

    scene, view, executor, _ = labelled
    planner = make_planner(f"bignet:{checkpoints / 'chameleon.safetensors'}", "chameleon_dhef", approach="network")
    choice = planner.choose(view, scene, executor.model, executor, np.random.default_rng(0))
    maps = network_maps(planner.network, view.depth)
    best = pick_grasps(maps, view.mask, view, planner.network.head.decoding.with_updates(max_grasps=1))
    u, v = (int(x) for x in best.pixels[0])
    grasp = choice.grasp
    assert choice.labelled == 1 and grasp.pixel == (u, v) and view.mask[v, u] and grasp.object_id == view.object_ids[v, u]
    np.testing.assert_allclose(grasp.approach, best.poses.approach[0], atol=1e-6)  # the network's direction, not the label's
    assert grasp.depth_m == pytest.approx(max(float(maps["step"][v, u]), 0.0), abs=1e-7)  # and its gripping step
    assert grasp.quality == pytest.approx(float(best.quality[0]), rel=1e-6)
    # the same choice on every call: the network has no randomness at inference
    again = planner.choose(view, scene, executor.model, executor, np.random.default_rng(5)).grasp
    assert again.pixel == grasp.pixel and np.array_equal(again.point, grasp.point)


def test_bignet_refuses_another_grippers_checkpoint_and_finds_nothing_in_an_empty_view(labelled, checkpoints):
    scene, view, executor, _ = labelled
    with pytest.raises(ConfigError, match="trained for gripper 'jaw', not 'chameleon_dhef'"):
        make_planner(f"bignet:{checkpoints / 'jaw.safetensors'}", "chameleon_dhef")
    empty = dataclasses.replace(view, mask=np.zeros_like(view.mask), object_ids=np.zeros_like(view.object_ids))
    choice = make_planner(f"bignet:{checkpoints / 'chameleon.safetensors'}").choose(empty, scene, executor.model, executor, np.random.default_rng(0))
    assert choice.grasp is None and choice.labelled == 0


def test_planner_names():
    assert [make_planner(n).name for n in ("random", "centroid", "oracle")] == ["random", "centroid", "oracle"]
    with pytest.raises(ConfigError, match="needs a trained BIG-Net checkpoint"):
        make_planner("bignet")
    with pytest.raises(NetworkError, match="no such checkpoint"):
        make_planner("bignet:no/such/model.safetensors")
    with pytest.raises(ConfigError, match="unknown planner 'best'; choose from random, centroid, oracle, bignet \\(the gripper's shipped model\\) or bignet:CKPT"):
        make_planner("best")


def test_the_oracle_reads_the_head_decoding_from_the_callers_registry(registry, monkeypatch):
    import biggrasp.plugin_manager

    def no_reload():
        raise AssertionError("make_planner loaded a fresh plugin registry although it was given one")

    monkeypatch.setattr(biggrasp.plugin_manager, "load_registry", no_reload)
    assert make_planner("oracle", "chameleon_dhef", registry).prefer_top_layer  # the chameleon's head asks for it
    assert not make_planner("oracle", "suction", registry).prefer_top_layer
    with pytest.raises(AssertionError, match="fresh plugin registry"):
        make_planner("oracle", "chameleon_dhef")  # without one it still loads its own


@pytest.mark.slow
def test_a_clutter_removal_round_on_a_settled_pile(registry, pose_cache):
    from biggrasp.pipeline import PipelineConfig, ScenePipeline
    from biggrasp.sim.rounds import declutter_round

    pipeline = ScenePipeline(PipelineConfig.for_scenario("s1", objects={"kind": "builtin", "cache_dir": str(pose_cache)}), registry)
    scene = pipeline.scene(1)
    executor = ChameleonExecutor(ChameleonSpec())
    result = declutter_round(pipeline, scene, executor.model, executor, CentroidPlanner(), seed=1)
    assert result.attempts and all(a.result.reason in REASONS for a in result.attempts)
    assert result.successes >= 1 and result.removed <= result.objects
    assert result.end in ("clear", "two failures", "no grasp", "attempt limit")
    assert all(result.seconds[s] > 0 for s in ("rendering", "labelling", "planning", "physics"))


def test_bignet_with_the_depth_approach_takes_the_depth_images_normal_at_the_networks_pixel(labelled, checkpoints):
    from biggrasp.network.plan import depth_view
    from biggrasp.render.depth_normals import ApproachConfig, depth_approach

    scene, view, executor, labels = labelled
    checkpoint = f"bignet:{checkpoints / 'chameleon.safetensors'}"
    rng = np.random.default_rng(0)
    network = make_planner(checkpoint, "chameleon_dhef", approach="network").choose(view, scene, executor.model, executor, rng).grasp
    depth = make_planner(checkpoint, "chameleon_dhef", approach="depth").choose(view, scene, executor.model, executor, rng).grasp
    assert depth.pixel == network.pixel and depth.depth_m == network.depth_m  # the same pixel and predicted step
    u, v = depth.pixel
    config = ApproachConfig()
    expected = depth_approach(view.depth, view.camera, np.array([[u, v]]), config.radius_m, config.max_tilt_rad,
                              foreground=depth_view(view.depth, view.camera).mask)[0]  # the rule of plan's depth images
    np.testing.assert_allclose(depth.approach, expected, atol=1e-6)
    # the depth image's normal is the labels' (rendered normals of the pixel's object, same radius) within a few degrees
    label_axis = np.asarray(labels.maps["approach"][:, v, u], dtype=np.float64)
    assert np.degrees(np.arccos(np.clip(np.dot(depth.approach, label_axis), -1, 1))) < 5.0
    assert np.degrees(np.arccos(np.clip(np.dot(network.approach, depth.approach), -1, 1))) > 1.0  # a random network's axis is another


def test_the_depth_approach_is_refused_where_it_does_not_apply(checkpoints):
    with pytest.raises(ConfigError, match="bignet planner"):
        make_planner("centroid", "chameleon_dhef", approach="depth")
    with pytest.raises(ConfigError, match="yaw"):
        make_planner(f"bignet:{checkpoints / 'jaw.safetensors'}", "jaw", approach="depth")
    with pytest.raises(ConfigError, match="source"):
        make_planner(f"bignet:{checkpoints / 'chameleon.safetensors'}", "chameleon_dhef", approach="labels")


def test_a_pile_is_unchanged_while_no_object_moves_2_mm_or_turns_2_degrees():
    from biggrasp.sim.rounds import pile_unchanged

    def turned(degrees: float, shift=(0.0, 0.0, 0.0)) -> np.ndarray:
        c, s = np.cos(np.radians(degrees)), np.sin(np.radians(degrees))
        T = np.eye(4)
        T[:3, :3] = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
        T[:3, 3] = np.add([0.1, 0.0, 0.05], shift)
        return T

    before = {1: turned(30.0), 2: turned(0.0, (0.2, 0.0, 0.0))}
    assert pile_unchanged(before, {1: turned(31.9), 2: turned(0.0, (0.2, 0.0019, 0.0))})
    assert not pile_unchanged(before, {1: turned(32.1), 2: before[2]})
    assert not pile_unchanged(before, {1: before[1], 2: turned(0.0, (0.2, 0.0, 0.0021))})
    assert not pile_unchanged(before, {1: before[1]})  # an object gone (picked or fallen off)


def test_planners_keep_off_the_spot_of_a_grasp_that_failed_on_the_same_pile(labelled):
    from biggrasp.sim.rounds import RETRY_DISTANCE_M, retry_exclusion, still_failed

    scene, view, executor, labels = labelled
    rng = np.random.default_rng(0)
    assert retry_exclusion(view, []) is None
    for planner in (OraclePlanner(), CentroidPlanner()):
        first = planner.choose(view, scene, executor.model, executor, rng).grasp
        # a failure that moved nothing is remembered; after a success or where the pile moved, none is
        poses = {1: np.eye(4), 2: np.eye(4)}
        moved = {1: np.eye(4), 2: np.eye(4) + np.pad(np.full((3, 1), 0.01), ((0, 1), (3, 0)))}
        failed = still_failed([], first, False, poses, poses)
        assert failed == [first] and still_failed(failed, first, True, poses, poses) == [] and still_failed(failed, first, False, poses, moved) == []
        exclude = retry_exclusion(view, failed)
        points = view.points_world()
        near = np.linalg.norm(points - first.point, axis=-1) <= RETRY_DISTANCE_M
        np.testing.assert_array_equal(exclude, near & (view.object_ids == first.object_id))
        assert exclude[first.pixel[1], first.pixel[0]] and exclude.sum() > 20  # the pixel and the disc around it on its object
        again = planner.choose(view, scene, executor.model, executor, rng, exclude=exclude).grasp
        u, v = again.pixel
        assert not exclude[v, u] and np.linalg.norm(again.point - first.point) > RETRY_DISTANCE_M - 1e-3
    # the random planner draws from the pixels left
    exclude = view.mask.copy()
    v, u = np.nonzero(view.mask)
    exclude[v[7], u[7]] = False
    assert RandomPlanner().choose(view, scene, executor.model, executor, rng, exclude=exclude).grasp.pixel == (int(u[7]), int(v[7]))
    assert OraclePlanner().choose(view, scene, executor.model, executor, rng, exclude=view.mask).grasp is None
    with pytest.raises(ValueError, match="exclude must be"):
        RandomPlanner().choose(view, scene, executor.model, executor, rng, exclude=np.zeros((3, 3), bool))


def test_a_round_does_not_try_a_grasp_again_on_the_pile_it_failed_on(registry, pose_cache):
    """The demo's pile for the suction cup, every chosen grasp attempted: the oracle's second grasp is out of
    reach (nothing moves); the attempt after it is another grasp, away from that one."""
    from biggrasp.pipeline import ScenePipeline
    from biggrasp.plugins.suction.executor import SuctionExecutor
    from biggrasp.plugins.suction.spec import SuctionSpec
    from biggrasp.sim.benchmark import pile_pipeline_config
    from biggrasp.sim.rounds import RETRY_DISTANCE_M, declutter_round

    pipeline = ScenePipeline(pile_pipeline_config({"kind": "builtin", "cache_dir": str(pose_cache)}, "stacked", 4, "cpu"), registry)
    executor = SuctionExecutor(SuctionSpec())
    result = declutter_round(pipeline, pipeline.scene(0), executor.model, executor, OraclePlanner(), seed=0, replans=0)  # every choice attempted
    reasons = [a.result.reason for a in result.attempts]
    assert "unreachable" in reasons, reasons
    for before, after in zip(result.attempts, result.attempts[1:]):
        if before.result.reason == "unreachable":
            a, b = before.result.grasp, after.result.grasp
            assert np.linalg.norm(np.asarray(a.point) - np.asarray(b.point)) > RETRY_DISTANCE_M - 1e-3 or a.object_id != b.object_id


def test_an_unreachable_grasp_keeps_the_planner_off_its_objects_surface_facing_the_same_way(labelled):
    from biggrasp.robots.motion import COLLISION, UNREACHABLE
    from biggrasp.sim.rounds import FACING_RAD, RETRY_DISTANCE_M, PileMemory, Rejected, retry_exclusion, turned_down_exclusion

    scene, view, executor, labels = labelled
    rng = np.random.default_rng(0)
    first = OraclePlanner().choose(view, scene, executor.model, executor, rng).grasp  # on a flat top: every pixel there faces up
    near = retry_exclusion(view, [first])
    colliding = turned_down_exclusion(view, [Rejected(first, COLLISION, "approach", "touches")])
    np.testing.assert_array_equal(colliding, near)  # a colliding approach: its spot only
    unreachable = turned_down_exclusion(view, [Rejected(first, UNREACHABLE, "pre-grasp", "no configuration")])
    facing = (view.normals.astype(np.float64) @ first.approach >= np.cos(FACING_RAD)) & (view.object_ids == first.object_id)
    np.testing.assert_array_equal(unreachable, near | facing)
    assert facing.sum() > 5 * near.sum() and not (unreachable & (view.object_ids != first.object_id)).any()
    again = OraclePlanner().choose(view, scene, executor.model, executor, rng, exclude=unreachable).grasp
    u, v = again.pixel
    assert not unreachable[v, u] and (again.object_id != first.object_id or np.dot(again.approach, first.approach) < np.cos(FACING_RAD) + 0.05)
    # remembered until the pile changes or a pick succeeds; a failed attempt's own grasp keeps its spot off
    poses = {1: np.eye(4)}
    memory = PileMemory().after(again, [Rejected(first, UNREACHABLE, "pre-grasp", "")], False, poses, poses)
    np.testing.assert_array_equal(memory.exclusion(view), unreachable | retry_exclusion(view, [again]))
    assert memory.after(again, [], True, poses, poses) == PileMemory() and PileMemory().exclusion(view) is None
    moved = {1: np.eye(4) + np.pad(np.full((3, 1), 0.01), ((0, 1), (3, 0)))}
    assert memory.after(again, [], False, poses, moved) == PileMemory()
    assert np.linalg.norm(again.point - first.point) > RETRY_DISTANCE_M - 1e-3 or again.object_id != first.object_id
