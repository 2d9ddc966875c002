"""The picking simulation's world: the pile as the settle stage builds it, the arm following trajectories."""

from __future__ import annotations

import numpy as np
import pytest

from biggrasp.objects.collision import DecompositionConfig, collision_parts
from biggrasp.robots.iiwa14 import RobotPlacement, ToolConfig
from biggrasp.robots.kinematics import REST_POSTURE, ArmKinematics
from biggrasp.robots.motion import timed
from biggrasp.sim.scenes import builtin_objects_scene
from biggrasp.sim.world import SimWorld


@pytest.fixture(scope="module")
def pile(tmp_path_factory):
    scene, objects = builtin_objects_scene([("can", (0.0, 0.0)), ("cube", (0.1, 0.05)), ("soap_bar", (-0.08, -0.08)), ("tuna_can", (0.08, -0.1))], cache_dir=tmp_path_factory.mktemp("sim_world"))
    return scene, (lambda model: collision_parts(objects, model, DecompositionConfig()))


def test_objects_are_the_settle_stage_bodies(pile):
    scene, parts = pile
    world = SimWorld(scene, parts, ToolConfig(), RobotPlacement(), REST_POSTURE)
    for obj, model in zip(scene.document.objects, scene.models):
        body = world.bodies[obj.id]
        assert body.body.mass == pytest.approx(model.mass_kg, rel=1e-6)
        assert len(body.body.collision_shapes) == len(parts(model))
        np.testing.assert_allclose(body.T(), obj.T, atol=1e-6)


def test_objects_at_rest_stay_put_with_the_arm_beside_them(pile):
    scene, parts = pile
    world = SimWorld(scene, parts, ToolConfig(), RobotPlacement(), REST_POSTURE)
    world.set_robot(np.array([0.0, 0.2, 0.0, -1.6, 0.0, 1.0, 0.0]))  # over the base side, clear of the objects
    world.hold(1.0)
    now = world.scene()
    for before, after in zip(scene.document.objects, now.document.objects):
        assert np.linalg.norm(np.asarray(after.centre_of_mass_m) - np.asarray(before.centre_of_mass_m)) < 1e-3
    assert world.time_s == pytest.approx(1.0)


def test_the_arm_tracks_a_joint_trajectory_and_reports_the_pose_reached(pile):
    scene, parts = pile
    kinematics = ArmKinematics(ToolConfig())
    world = SimWorld(scene, parts, ToolConfig(), RobotPlacement(), REST_POSTURE)
    goal = REST_POSTURE + np.array([0.4, -0.3, 0.3, 0.3, -0.3, -0.3, 0.5])
    trajectory = timed(np.array([REST_POSTURE, goal]), kinematics.limits.velocity, speed_fraction=0.8, min_duration_s=0.2)
    done = world.follow(trajectory)
    assert done.tracked and done.max_tracking_error_rad < 5e-3
    np.testing.assert_allclose(done.q, goal, atol=1e-3)
    # The TCP that SAPIEN reports is the one Pinocchio computes for the reached joints (one URDF, two engines).
    expected = RobotPlacement().base_T() @ kinematics.tcp_pose(done.q)
    np.testing.assert_allclose(done.tcp_T[:3, 3], expected[:3, 3], atol=1e-4)
    np.testing.assert_allclose(done.tcp_T[:3, :3], expected[:3, :3], atol=1e-4)


def test_a_monitor_stops_a_segment(pile):
    scene, parts = pile
    kinematics = ArmKinematics(ToolConfig())
    world = SimWorld(scene, parts, ToolConfig(), RobotPlacement(), REST_POSTURE)
    trajectory = timed(np.array([REST_POSTURE, REST_POSTURE + 0.3]), kinematics.limits.velocity, speed_fraction=0.5, min_duration_s=0.5)
    calls = []

    def monitor() -> str:
        calls.append(world.time_s)
        return "stop" if len(calls) == 10 else ""

    done = world.follow(trajectory, monitor)
    assert done.stopped == "stop" and done.steps == 10


def test_removed_objects_leave_the_scene(pile):
    scene, parts = pile
    world = SimWorld(scene, parts, ToolConfig(), RobotPlacement(), REST_POSTURE)
    world.remove(2)
    assert [o.id for o in world.scene().document.objects] == [1, 3, 4]
    assert len(world.scene().models) == 3


@pytest.mark.slow
def test_a_settled_pile_stands_in_the_picking_world(registry, pose_cache):
    from biggrasp.pipeline import PipelineConfig, ScenePipeline

    pipeline = ScenePipeline(PipelineConfig.for_scenario("s1", objects={"kind": "builtin", "cache_dir": str(pose_cache)}), registry)
    moved = total = 0
    for seed in range(3):
        scene = pipeline.scene(seed)
        world = SimWorld(scene, pipeline.collision_parts, ToolConfig(), RobotPlacement(), np.array([0.0, 0.2, 0.0, -1.6, 0.0, 1.0, 0.0]))
        world.hold(2.0)
        for before, after in zip(scene.document.objects, world.scene().document.objects):
            total += 1
            moved += np.linalg.norm(np.asarray(after.centre_of_mass_m) - np.asarray(before.centre_of_mass_m)) > 0.005
    assert total > 20 and moved / total <= 0.05


def test_a_pile_at_rest_takes_one_window_of_the_rest_test(pile):
    scene, parts = pile
    world = SimWorld(scene, parts, ToolConfig(), RobotPlacement(), REST_POSTURE)
    physics = world.config.physics
    assert world.come_to_rest(2.0)
    window = int(np.ceil(physics.rest_duration_s / physics.timestep_s - 1e-9))
    assert world.time_s == pytest.approx(window * physics.timestep_s)


def test_a_pushed_object_is_waited_for_until_it_rests(pile):
    scene, parts = pile
    world = SimWorld(scene, parts, ToolConfig(), RobotPlacement(), REST_POSTURE)
    physics = world.config.physics
    window_s = np.ceil(physics.rest_duration_s / physics.timestep_s - 1e-9) * physics.timestep_s
    can = world.bodies[1]
    can.body.set_linear_velocity(np.array([0.0, 1.0, 0.0], dtype=np.float32))  # slides towards the free +y side
    assert not world.come_to_rest(0.02)  # still sliding after a short limit
    start, t_start = world.centre_of_mass(1), world.time_s
    assert world.come_to_rest(3.0)
    assert world.time_s - t_start > 1.5 * window_s  # more than the one window a pile at rest takes
    assert np.linalg.norm(world.centre_of_mass(1)[:2] - start[:2]) > 0.02  # it slid on while waited for
    assert np.linalg.norm(np.asarray(can.body.linear_velocity)) < physics.rest_linear_speed_m_s


def test_an_object_falling_off_the_table_is_not_waited_for(pile):
    scene, parts = pile
    world = SimWorld(scene, parts, ToolConfig(), RobotPlacement(), REST_POSTURE)
    cube = world.bodies[2]
    T = cube.T()
    T[:3, 3] = (world.document.table_size_m, 0.0, -0.2)  # beside and below the table: it falls for ever
    from biggrasp.scene.settle import _sapien_pose

    cube.entity.set_pose(_sapien_pose(T))
    physics = world.config.physics
    assert world.come_to_rest(2.0)
    window = int(np.ceil(physics.rest_duration_s / physics.timestep_s - 1e-9))
    assert world.time_s == pytest.approx(window * physics.timestep_s)
