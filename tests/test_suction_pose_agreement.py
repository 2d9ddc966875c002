"""suction: a label at a pose and the picking executor's evaluation at that same pose are the same cup, however
the arm's tool is turned about the approach axis there."""

from __future__ import annotations

import math

import numpy as np
import pytest

from biggrasp.grasps import GraspPoses
from biggrasp.plugins.suction.executor import SuctionExecutor
from biggrasp.plugins.suction.model import lip_frames
from biggrasp.plugins.suction.spec import SuctionSpec
from biggrasp.render.camera import CameraConfig, overhead_camera
from biggrasp.render.raycast import MeshBank
from biggrasp.render.view import render_view
from biggrasp.sim.executor import reached_pose
from biggrasp.sim.scenes import builtin_objects_scene


@pytest.fixture(scope="module")
def labelled(tmp_path_factory):
    scene, _ = builtin_objects_scene([("can", (0.0, 0.0)), ("cube", (0.1, 0.05)), ("torus", (-0.1, -0.05))], cache_dir=tmp_path_factory.mktemp("cups"))
    view = render_view(scene.geometry(MeshBank("cpu")), overhead_camera(CameraConfig(), scene.table_size_m))
    executor = SuctionExecutor(SuctionSpec())
    return scene, executor, executor.model.label(view, scene)


def tcp_poses(poses: GraspPoses, yaw_rad: float) -> np.ndarray:
    """(G, 4, 4) TCP poses at the label poses (z = -approach) with the tool turned `yaw_rad` about the axis."""
    turned = GraspPoses.from_approach(poses.position, poses.approach, yaw_rad)
    R = turned.rotation
    T = np.tile(np.eye(4), (len(poses), 1, 1))
    T[:, :3, :3] = np.stack([R[:, :, 0], -R[:, :, 1], -R[:, :, 2]], axis=-1)
    T[:, :3, 3] = poses.position
    return T


@pytest.mark.parametrize("yaw_deg", [7.0, 100.0, 173.0])
def test_the_executor_at_a_labels_pose_finds_the_labels_seal_whatever_the_tools_yaw(labelled, yaw_deg):
    scene, executor, labels = labelled
    poses = labels.results.poses
    # the executor's reading of the TCP poses (`AttachmentExecutor.grip`: `reached_pose`, then the model at it)
    reached = [reached_pose(T) for T in tcp_poses(poses, math.radians(yaw_deg))]
    at = GraspPoses(np.concatenate([p.position for p in reached]), np.concatenate([p.rotation for p in reached]))
    assert np.allclose(at.position, poses.position) and np.allclose(at.approach, poses.approach, atol=1e-12)
    result = executor.model.evaluate(scene, at)
    mask = labels.mask
    sealed = labels.maps["sealed"][mask] > 0.5
    assert sealed.sum() > 100 and (~sealed).sum() > 100  # seals and edges both in view
    assert np.array_equal(result.contact, sealed)
    assert np.array_equal(result.target, labels.maps["target"][mask])
    assert np.array_equal(result.extras["failure"], labels.maps["seal_failure"][mask])


def test_the_lips_frame_is_set_by_the_approach_alone():
    rng = np.random.default_rng(3)
    a = rng.normal(size=(50, 3)) + [0.0, 0.0, 3.0]
    a /= np.linalg.norm(a, axis=1)[:, None]
    p = rng.uniform(-0.1, 0.1, (50, 3))
    canonical = GraspPoses.from_approach(p, a)
    for yaw in (0.3, 2.0, -1.1):
        frames = lip_frames(GraspPoses.from_approach(p, a, yaw))
        assert np.allclose(frames.rotation, canonical.rotation, atol=1e-12) and np.array_equal(frames.position, p)
