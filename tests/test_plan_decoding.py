"""Chameleon grasp decoding: top-layer objects first (nothing rests on them), never a grasp that does not hold;
which objects are on top, from the geometry and from the image."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from biggrasp.layers import covered_segments, depth_segments, resting_on, top_layer_ids, top_layer_mask
from biggrasp.network.plan import decode, plan_labels
from biggrasp.plugins.chameleon_dhef.executor import ChameleonExecutor
from biggrasp.plugins.chameleon_dhef.head import chameleon_head
from biggrasp.plugins.chameleon_dhef.spec import ChameleonSpec
from biggrasp.render.camera import CameraConfig, overhead_camera
from biggrasp.render.raycast import MeshBank
from biggrasp.render.view import render_view
from biggrasp.robots.iiwa14 import RobotPlacement
from biggrasp.scene.scene import Scene
from biggrasp.sim.planners import OraclePlanner, make_planner
from biggrasp.sim.scenes import builtin_objects_scene

CUBE_M = 0.057  # the built-in cube's edge
T_WORLD_ROBOT = RobotPlacement().base_T()
DECODING = chameleon_head(ChameleonSpec()).decoding


def moved(scene: Scene, object_id: int, dxyz) -> Scene:
    """`scene` with object `object_id` translated by `dxyz` metres (pose and mass centre)."""
    objects = []
    for obj in scene.document.objects:
        if obj.id == object_id:
            T = np.asarray(obj.pose, dtype=np.float64).copy()
            T[:3, 3] += dxyz
            obj = obj.model_copy(update={"pose": T.tolist(), "centre_of_mass_m": (np.asarray(obj.centre_of_mass_m) + dxyz).tolist()})
        objects.append(obj)
    return Scene(document=scene.document.model_copy(update={"objects": objects}), models=scene.models)


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    """Cube 2 resting on cube 1, 20 mm off its centre (cube 1's top shows beside it); a can standing apart."""
    scene, _ = builtin_objects_scene([("cube", (0.0, 0.0)), ("cube", (0.02, 0.0)), ("can", (-0.09, 0.08))],
                                     cache_dir=tmp_path_factory.mktemp("decoding"))
    scene = moved(scene, 2, np.array([0.0, 0.0, CUBE_M + 2e-4]))
    view = render_view(scene.geometry(MeshBank("cpu")), overhead_camera(CameraConfig(), scene.table_size_m))
    return scene, view


def test_an_object_on_another_covers_it_and_neighbours_side_by_side_do_not(stack, tmp_path):
    scene, _ = stack
    assert resting_on(scene) == {1: {2}, 2: set(), 3: set()}
    assert top_layer_ids(scene) == {2, 3}
    # two cubes touching side by side (0.2 mm apart) and a third lifted 5 mm over the first: nothing rests on anything
    side, _ = builtin_objects_scene([("cube", (0.0, 0.0)), ("cube", (CUBE_M + 2e-4, 0.0)), ("cube", (0.0, 0.1))], cache_dir=tmp_path)
    assert resting_on(side) == {1: set(), 2: set(), 3: set()}
    floating = moved(moved(side, 3, np.array([0.0, -0.1, CUBE_M + 0.005])), 2, np.array([0.0, 0.1, 0.0]))
    assert resting_on(floating)[1] == set()  # 5 mm above is not resting (tolerance 3 mm)


def test_the_image_tells_the_covered_object_too(stack):
    scene, view = stack
    # the instance masks: cube 2 stands higher than cube 1 along their shared border
    by_ids = top_layer_mask(view)
    assert set(np.unique(view.object_ids[by_ids])) == {2, 3}
    # a bare depth image: its regions of continuous depth are the three objects, and the same one is covered
    bare = dataclasses.replace(view, object_ids=np.zeros_like(view.object_ids))
    segments = depth_segments(bare)
    assert len(np.unique(segments[segments > 0])) == 3
    for oid in (1, 2, 3):  # each region is (mostly) one object
        labels, counts = np.unique(segments[view.object_ids == oid], return_counts=True)
        assert counts.max() >= 0.9 * counts.sum() and labels[np.argmax(counts)] > 0
    height = np.nan_to_num(view.points_world()[..., 2], nan=0.0)
    cube1 = int(np.bincount(segments[view.object_ids == 1]).argmax())
    assert covered_segments(segments, height) == {cube1}
    by_depth = top_layer_mask(bare)
    share = {oid: float(by_depth[view.object_ids == oid].mean()) for oid in (1, 2, 3)}
    assert share[1] < 0.1 and share[2] > 0.9 and share[3] > 0.9, share  # but for a few pixels at the jumps


def constructed_maps(view, quality_of: dict[int, float], holds_of: dict[int, float]) -> dict[str, np.ndarray]:
    """Maps with one quality bump per object (peak `quality_of[id]` at the middle of its pixels), a holds flag
    per object (default 1), and the surface normal as the direction."""
    quality = np.zeros(view.mask.shape, np.float32)
    holds = np.zeros(view.mask.shape, np.float32)
    rows, cols = np.mgrid[0 : view.mask.shape[0], 0 : view.mask.shape[1]]
    for oid, q in quality_of.items():
        mine = view.object_ids == oid
        vc, uc = (float(np.median(a)) for a in np.nonzero(mine))
        bump = q * np.exp(-((rows - vc) ** 2 + (cols - uc) ** 2) / (2.0 * 8.0**2))
        quality[mine] = bump[mine]
        holds[mine] = holds_of.get(oid, 1.0)
    direction = np.moveaxis(view.normals, -1, 0).astype(np.float32)
    return {"quality": quality, "direction": direction, "step": np.zeros_like(quality), "holds": holds}


def first_objects(grasps, view) -> list[int]:
    return [int(view.object_ids[g.pixel[1], g.pixel[0]]) for g in grasps]


def test_a_higher_quality_on_a_covered_object_loses_to_a_top_layer_one(stack):
    scene, view = stack
    maps = constructed_maps(view, {1: 0.9, 2: 0.5, 3: 0.3}, {})
    ranked = first_objects(decode(maps, view.mask, view, DECODING, T_WORLD_ROBOT, 20, scene), view)
    assert ranked[0] == 2 and 1 in ranked  # cube 2 first; the covered cube still comes, after every top-layer peak
    assert ranked.index(1) > max(i for i, oid in enumerate(ranked) if oid in (2, 3))
    # the same maps without the preference rank the covered cube first: the preference is what changes it
    plain = DECODING.with_updates(prefer_top_layer=False)
    assert first_objects(decode(maps, view.mask, view, plain, T_WORLD_ROBOT, 20, scene), view)[0] == 1
    # without the scene, the view's own instance masks say the same
    assert first_objects(decode(maps, view.mask, view, DECODING, T_WORLD_ROBOT, 20), view)[0] == 2


def test_a_pixel_predicted_not_to_hold_is_never_proposed(stack):
    scene, view = stack
    maps = constructed_maps(view, {1: 0.4, 2: 0.95, 3: 0.5}, {2: 0.0})  # the best pixels, on top, do not hold
    ranked = first_objects(decode(maps, view.mask, view, DECODING, T_WORLD_ROBOT, 20, scene), view)
    assert ranked and ranked[0] == 3 and 2 not in ranked
    nothing = constructed_maps(view, {1: 0.4, 2: 0.95, 3: 0.5}, {1: 0.0, 2: 0.0, 3: 0.0})
    assert decode(nothing, view.mask, view, DECODING, T_WORLD_ROBOT, 20, scene) == []
    # maps without a holds map (a head that predicts none) are decoded on the quality alone
    del maps["holds"]
    assert first_objects(decode(maps, view.mask, view, DECODING, T_WORLD_ROBOT, 20, scene), view)[0] == 2


def test_the_simulators_labels_of_a_real_stack_are_decoded_top_layer_first_and_holding(stack):
    scene, view = stack
    executor = ChameleonExecutor(ChameleonSpec())
    labels = executor.model.label(view, scene)
    holds = labels.maps["holds"] > 0.5
    assert holds[view.object_ids == 1].any() and (labels.maps["quality"][view.object_ids == 1] > 0).any()  # cube 1 is graspable
    grasps = plan_labels("oracle", labels, view, scene, DECODING, T_WORLD_ROBOT, top=20, seed=0)
    ranked = first_objects(grasps, view)
    assert ranked and ranked[0] in (2, 3)
    top_count = sum(oid in (2, 3) for oid in ranked)
    assert all(oid in (2, 3) for oid in ranked[:top_count])  # every top-layer grasp before any on cube 1
    assert all(holds[g.pixel[1], g.pixel[0]] for g in grasps)
    # the picking simulation's oracle for the chameleon: the best holding pixel on a top-layer object
    planner = make_planner("oracle", "chameleon_dhef")
    assert isinstance(planner, OraclePlanner) and planner.prefer_top_layer
    assert not make_planner("oracle", "suction").prefer_top_layer  # its head's decoding does not ask for it
    choice = planner.choose(view, scene, executor.model, executor, np.random.default_rng(0))
    u, v = choice.grasp.pixel
    assert choice.grasp.object_id in (2, 3) and holds[v, u]
    on_top = np.isin(view.object_ids, [2, 3]) & holds
    assert choice.grasp.quality == pytest.approx(float(labels.maps["quality"][on_top].max()), rel=1e-6)
