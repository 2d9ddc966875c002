"""ArmReach: the arm's motions to a grasp against the objects where they were last placed."""

from __future__ import annotations

import numpy as np
import pytest

from biggrasp.objects.collision import DecompositionConfig, collision_parts
from biggrasp.robots.iiwa14 import ToolConfig
from biggrasp.robots.motion import COLLISION, MotionFailure
from biggrasp.sim.reach import ArmReach
from biggrasp.sim.scenes import builtin_objects_scene

UP = np.array([0.0, 0.0, 1.0])


@pytest.fixture(scope="module")
def can(tmp_path_factory):
    scene, objects = builtin_objects_scene([("can", (0.0, 0.0))], cache_dir=tmp_path_factory.mktemp("reach"))
    return scene, (lambda model: collision_parts(objects, model, DecompositionConfig()))


def test_an_object_placed_elsewhere_no_longer_blocks_the_approach(can):
    scene, parts_of = can
    reach = ArmReach(ToolConfig(), scene=scene, parts_of=parts_of)
    point = np.array([0.0, 0.0, 0.05])  # inside the can, every object an obstacle (target 0): the approach runs into it
    blocked = reach.check(point, UP, 0.0, 0)
    assert isinstance(blocked, MotionFailure) and blocked.reason == COLLISION
    moved = np.asarray(scene.document.objects[0].T).copy()
    moved[:2, 3] += 0.12
    reach.place({1: (scene.models[0], moved)})
    assert not isinstance(reach.check(point, UP, 0.0, 0), MotionFailure)


def test_the_motions_start_from_the_joints_given(can):
    scene, parts_of = can
    reach = ArmReach(ToolConfig(), scene=scene, parts_of=parts_of)
    point = np.array([0.1, 0.1, 0.0])
    from_home = reach.check(point, UP)
    q_start = reach.q_home + 0.05
    from_elsewhere = reach.check(point, UP, q_start=q_start)
    np.testing.assert_allclose(from_home.to_pregrasp.waypoints[0], reach.q_home)
    np.testing.assert_allclose(from_elsewhere.to_pregrasp.waypoints[0], q_start)


def test_objects_are_placed_only_with_a_scene(can):
    scene, _ = can
    with pytest.raises(ValueError, match="given a scene"):
        ArmReach(ToolConfig()).place({1: (scene.models[0], np.eye(4))})
