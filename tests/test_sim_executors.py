"""Every bundled gripper brings its picking executor through the contract's hook, and it satisfies the protocol."""

from __future__ import annotations

import numpy as np
import pytest

from biggrasp.executor import Executor, Grasp, executor_problems
from biggrasp.grasps import GraspPoses
from biggrasp.labelling import GripperError
from biggrasp.sim.benchmark import make_executor
from biggrasp.sim.executor import reached_pose

BUNDLED = ("chameleon_dhef", "suction", "jaw")


@pytest.mark.parametrize("name", BUNDLED)
def test_the_plugin_hook_gives_an_executor(registry, name):
    definition = registry.gripper(name)
    executor = make_executor(definition, definition.spec_model())
    assert isinstance(executor, Executor) and executor_problems(executor) == []
    assert executor.tool.length_m > executor.tool.body_length_m  # the TCP lies beyond the tool body


@pytest.mark.parametrize("name", BUNDLED)
def test_a_labelled_grasp_becomes_a_tcp_target(registry, name, tmp_path):
    from biggrasp.render.camera import CameraConfig, overhead_camera
    from biggrasp.render.raycast import MeshBank
    from biggrasp.render.view import render_view
    from biggrasp.sim.planners import label_pixels
    from biggrasp.sim.scenes import builtin_objects_scene

    scene, _ = builtin_objects_scene([("can", (0.0, 0.0))], cache_dir=tmp_path)
    view = render_view(scene.geometry(MeshBank("cpu")), overhead_camera(CameraConfig(), scene.table_size_m))
    definition = registry.gripper(name)
    spec = definition.spec_model()
    executor = make_executor(definition, spec)
    centre = np.zeros_like(view.mask)
    centre[view.shape[0] // 2, view.shape[1] // 2] = True
    labels = label_pixels(definition.contact_model(spec, "cpu"), view, scene, centre)
    grasp = executor.grasp(labels.results, 0)
    assert isinstance(grasp, Grasp) and grasp.object_id == 1
    assert grasp.point[2] == pytest.approx(0.1, abs=2e-3)  # the can's top, under the image centre
    assert grasp.approach[2] > 0.99 and 0.0 <= grasp.depth_m <= 0.03
    assert (grasp.closing_axis is not None) == (name == "jaw")


def test_the_reached_pose_is_the_tcp_with_the_approach_reversed():
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])  # tool pointing down
    T[:3, 3] = [0.1, 0.2, 0.3]
    pose = reached_pose(T)
    assert isinstance(pose, GraspPoses) and len(pose) == 1
    np.testing.assert_allclose(pose.approach[0], [0.0, 0.0, 1.0])
    np.testing.assert_allclose(pose.closing_axis[0], [1.0, 0.0, 0.0])
    np.testing.assert_allclose(pose.position[0], [0.1, 0.2, 0.3])


class Delegating:
    """A third-party executor: not an `AttachmentExecutor`, it hands every call to one it holds and notes the
    depths it is told."""

    def __init__(self, inner) -> None:
        self.inner = inner
        self.tool = inner.tool
        self.depths: list[float] = []

    def grasp(self, results, index):
        return self.inner.grasp(results, index)

    def prepare(self, world) -> None:
        self.inner.prepare(world)

    def grip(self, world, pose, depth_m):
        self.depths.append(depth_m)
        return self.inner.grip(world, pose, depth_m)

    def holding(self, world, grip) -> bool:
        return self.inner.holding(world, grip)

    def release(self, world, grip) -> None:
        self.inner.release(world, grip)


def test_the_simulation_tells_any_executor_the_grasps_depth(tmp_path):
    from biggrasp.objects.collision import DecompositionConfig, collision_parts
    from biggrasp.plugins.chameleon_dhef.executor import ChameleonExecutor
    from biggrasp.plugins.chameleon_dhef.spec import ChameleonSpec
    from biggrasp.sim import pick_once
    from biggrasp.sim.scenes import builtin_objects_scene

    scene, objects = builtin_objects_scene([("can", (0.0, 0.0))], cache_dir=tmp_path)
    executor = Delegating(ChameleonExecutor(ChameleonSpec()))
    assert executor_problems(executor) == []
    grasp = Grasp(point=np.array([0.0, 0.0, 0.1]), approach=np.array([0.0, 0.0, 1.0]), depth_m=0.012, object_id=1)
    result = pick_once(scene, grasp, executor, lambda model: collision_parts(objects, model, DecompositionConfig()))
    assert executor.depths == [0.012]
    assert result.success, result.detail
    # the pad was evaluated where the label was posed: 12 mm back from the TCP along the approach, on the can's top
    assert result.grip.evaluation["grasp_point_m"][2] == pytest.approx(0.1, abs=2e-3)


def test_an_executor_whose_grip_takes_no_depth_is_refused_by_name(registry):
    import dataclasses

    definition = registry.gripper("suction")

    class TwoArgumentGrip(Delegating):
        def grip(self, world, pose=None):
            return self.inner.grip(world, pose, 0.0)

    old = dataclasses.replace(definition, name="old_suction", executor=lambda spec: TwoArgumentGrip(definition.executor(spec)))
    with pytest.raises(GripperError, match=r"gripper 'old_suction': its executor TwoArgumentGrip does not satisfy biggrasp.executor.Executor: "
                                           r"grip\(world, pose=None\) has no parameter for depth_m"):
        make_executor(old, definition.spec_model())
