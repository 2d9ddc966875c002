"""chameleon_dhef: the picking executor evaluates the pad where its label was posed. The arm is sent the label's
gripping step S past the surface point along the label's axis; the executor moves the reached TCP back by the
grasp's depth before evaluating the model, so at the pose a label sends the arm to it finds the label's target and
force (at the TCP itself, S inside the object, the model's search along a tilted axis can lose the surface)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.ndimage import maximum_filter, minimum_filter

from biggrasp.grasps import GraspPoses, approach_frames
from biggrasp.plugins.chameleon_dhef.executor import ChameleonExecutor
from biggrasp.plugins.chameleon_dhef.spec import ChameleonSpec
from biggrasp.render.camera import CameraConfig, overhead_camera
from biggrasp.render.raycast import MeshBank
from biggrasp.render.view import render_view
from biggrasp.sim.executor import grasp_point_pose, reached_pose
from biggrasp.sim.scenes import builtin_objects_scene

# thin walls and overhangs, where a line from S inside the surface leaves the object again
OBJECTS = [("bowl", (0.0, 0.0)), ("cup", (0.1, 0.08)), ("clamp", (-0.1, 0.06)), ("banana", (0.02, -0.1))]


@pytest.fixture(scope="module")
def labelled(tmp_path_factory):
    scene, _ = builtin_objects_scene(OBJECTS, cache_dir=tmp_path_factory.mktemp("pads"))
    view = render_view(scene.geometry(MeshBank("cpu")), overhead_camera(CameraConfig(), scene.table_size_m))
    executor = ChameleonExecutor(ChameleonSpec())
    return scene, executor, executor.model.label(view, scene)


def test_the_executor_at_a_labels_tcp_target_finds_the_labels_target_and_force(labelled):
    scene, executor, labels = labelled
    results, mask = labels.results, labels.mask
    # labels whose 3 x 3 neighbourhood holds 5 N or more on one target: no knife edge to tip over
    force, target = labels.maps["force_z"], labels.maps["target"]
    steady = (minimum_filter(np.where(mask, force, 0.0), size=3) >= 5.0) & (minimum_filter(target, size=3) == maximum_filter(target, size=3))
    index = np.nonzero(steady[mask] & (results.target >= 1))[0]
    assert len(index) > 5000
    grasps = [executor.grasp(results, int(i)) for i in index]
    depth = np.array([g.depth_m for g in grasps])
    assert np.sum(depth > 0.01) > 1000  # the arm goes well past the surface point
    # the TCP poses the arm is sent to (z = -a, the tool turned 40 degrees about the axis), as the executor reads them
    frames = approach_frames(np.array([g.approach for g in grasps]), 0.7)
    tcp = np.tile(np.eye(4), (len(grasps), 1, 1))
    tcp[:, :3, :3] = np.stack([frames[:, :, 0], -frames[:, :, 1], -frames[:, :, 2]], axis=-1)
    tcp[:, :3, 3] = np.array([g.point - g.depth_m * g.approach for g in grasps])
    at = [grasp_point_pose(reached_pose(T), d) for T, d in zip(tcp, depth)]
    result = executor.model.evaluate(scene, GraspPoses(np.concatenate([p.position for p in at]), np.concatenate([p.rotation for p in at])))
    assert np.array_equal(result.target, results.target[index])
    assert np.all(result.contact) and np.allclose(result.force_n, results.force_n[index], rtol=1e-3)


def test_a_grasp_point_pose_is_the_tcp_moved_back_along_its_approach():
    pose = GraspPoses.from_approach(np.array([[0.1, 0.0, 0.05]]), np.array([[0.0, 0.6, 0.8]]))
    back = grasp_point_pose(pose, 0.02)
    assert np.allclose(back.position, [[0.1, 0.012, 0.066]]) and np.array_equal(back.rotation, pose.rotation)
    assert grasp_point_pose(pose, 0.0) is pose
    with pytest.raises(ValueError):
        grasp_point_pose(pose, -0.001)
