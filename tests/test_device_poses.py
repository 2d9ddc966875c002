"""device_poses: the suction and jaw kernels check the poses they read (no NumPy pass on the host) and report
bad ones with the errors `frame_arrays` gives, naming the first bad pose; good poses are read exactly as the
float32 frames the NumPy references compute with."""

from __future__ import annotations

import numpy as np
import pytest
import warp as wp

from biggrasp.grasps import GraspPoses, frame_arrays
from biggrasp.plugins.jaw.kernel import evaluate_jaws
from biggrasp.plugins.jaw.reference import evaluate_jaws_reference
from biggrasp.plugins.jaw.spec import JawSpec
from biggrasp.plugins.suction.kernel import evaluate_cups
from biggrasp.plugins.suction.reference import evaluate_cups_reference
from biggrasp.plugins.suction.spec import SuctionSpec
from biggrasp.stage_times import StageTimes
from pad_scenes import plate

wp.init()
DEVICES = ["cpu"] + (["cuda"] if wp.is_cuda_available() else [])
LAUNCHERS = {"suction": (evaluate_cups, evaluate_cups_reference, SuctionSpec()), "jaw": (evaluate_jaws, evaluate_jaws_reference, JawSpec())}


def poses_on_plate(n: int, seed: int = 0) -> GraspPoses:
    """n tilted, yawed poses over the middle of a flat plate."""
    rng = np.random.default_rng(seed)
    _, centre, _ = plate()
    axes = rng.normal(size=(n, 3)) * [0.2, 0.2, 0.0] + [0.0, 0.0, 1.0]
    axes /= np.linalg.norm(axes, axis=1)[:, None]
    return GraspPoses.from_approach(centre + rng.uniform(-0.02, 0.02, (n, 3)) * [1, 1, 0], axes, rng.uniform(0, np.pi, n))


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("gripper", sorted(LAUNCHERS))
def test_bad_poses_are_reported_by_the_first_bad_index_with_the_errors_of_frame_arrays(gripper, device):
    launch, _, spec = LAUNCHERS[gripper]
    field = plate()[0]
    good = poses_on_plate(40)
    for index, value, message in ((7, np.nan, "must be finite"), (3, 1e300, "must be finite"), (5, -1.0, "must point up"), (6, 0.0, "must point up")):
        rotation = good.rotation.copy()
        rotation[[index, index + 20], 2, 2] = value  # two bad poses: the first is the one named
        with pytest.raises(ValueError, match=message), np.errstate(over="ignore"):
            frame_arrays(good.position, rotation)  # what the references (and the launchers before) say
        with pytest.raises(ValueError, match=f"{message}.*pose {index} of 40"):
            launch(field, good.position, rotation, spec, device)
    position = good.position.copy()
    position[9, 0] = np.inf
    with pytest.raises(ValueError, match="must be finite.*pose 9 of 40"):
        launch(field, position, good.rotation, spec, device)
    rotation = good.rotation.copy()
    rotation[2, 2, 2] = -1.0
    rotation[30, 0, 0] = np.nan
    with pytest.raises(ValueError, match="must be finite.*pose 30 of 40"):  # as frame_arrays: non-finite poses first
        launch(field, good.position, rotation, spec, device)
    for position, rotation in ((good.position[:, :2], good.rotation), (good.position, good.rotation[:-1])):
        with pytest.raises(ValueError, match=r"points must be \(G, 3\) and rotations \(G, 3, 3\)"):
            launch(field, position, rotation, spec, device)


@pytest.mark.parametrize("gripper", sorted(LAUNCHERS))
def test_float32_and_float64_poses_give_the_references_results_and_no_poses_give_empty_ones(gripper):
    launch, reference, spec = LAUNCHERS[gripper]
    field = plate()[0]
    good = poses_on_plate(60, seed=3)
    expected = reference(field, good.position, good.rotation, spec)
    for position, rotation in ((good.position, good.rotation), (good.position.astype(np.float32), good.rotation.astype(np.float32)),
                               (np.asfortranarray(good.position), good.rotation.transpose(0, 2, 1).copy().transpose(0, 2, 1))):
        got = launch(field, position, rotation, spec, "cpu")
        for name in ("target", "failure", "centre"):
            assert np.array_equal(getattr(got, name), getattr(expected, name)), name
    assert len(np.unique(expected.failure)) > 1, "the poses should meet different outcomes"
    empty = launch(field, np.zeros((0, 3)), np.zeros((0, 3, 3)), spec, "cpu")
    assert empty.target.shape == (0,) and empty.failure.shape == (0,) and empty.centre.shape == (0, 3)


@pytest.mark.parametrize("gripper", sorted(LAUNCHERS))
def test_stage_times_split_a_call_without_changing_its_results(gripper):
    launch, _, spec = LAUNCHERS[gripper]
    field = plate()[0]
    good = poses_on_plate(30, seed=5)
    stages = StageTimes("cpu")
    timed = launch(field, good.position, good.rotation, spec, "cpu", stages=stages)
    plain = launch(field, good.position, good.rotation, spec, "cpu")
    assert list(stages.seconds) == ["poses in", "outputs", "field in", "kernel", "results out"]
    assert all(s >= 0 for s in stages.seconds.values()) and stages.total_s > 0
    assert np.array_equal(timed.failure, plain.failure) and np.array_equal(timed.centre, plain.centre)


@pytest.mark.parametrize("device", DEVICES)
def test_every_yaw_of_every_point_is_read_as_the_host_made_poses_and_bad_ones_are_named(device):
    """The jaw's label poses made by the threads from yaw-0 frames (`upload_yaw_poses`) give the grasps of the
    poses `GraspPoses.from_approach_yaws` makes, and a frame pointing down or not finite is named by its first pose."""
    from biggrasp.grasps import approach_frames
    from biggrasp.plugins.jaw.kernel import evaluate_jaw_yaws

    spec = JawSpec()
    field = plate()[0]
    base = poses_on_plate(30, seed=7)
    yaw = np.arange(6) * np.pi / 6
    poses = GraspPoses.from_approach_yaws(base.position, base.approach, yaw)
    frames = approach_frames(base.approach)
    got = evaluate_jaw_yaws(field, base.position, frames, yaw, spec, device)
    expected = evaluate_jaws(field, poses.position, poses.rotation, spec, device)
    for name in ("target", "failure", "width_m", "depth_m", "centre", "antipodal", "offset_m"):
        assert np.array_equal(getattr(got, name), getattr(expected, name)), name
    assert len(np.unique(expected.failure)) > 1
    down = frames.copy()
    down[[4, 9], 2, 2] = -0.5  # points 4 and 9: poses 24.. and 54..
    with pytest.raises(ValueError, match="must point up.*pose 24 of 180"):
        evaluate_jaw_yaws(field, base.position, down, yaw, spec, device)
    position = base.position.copy()
    position[2, 1] = np.nan
    with pytest.raises(ValueError, match="must be finite.*pose 12 of 180"):
        evaluate_jaw_yaws(field, position, frames, yaw, spec, device)
    with pytest.raises(ValueError, match=r"points must be \(P, 3\), frames \(P, 3, 3\) and yaws \(K,\)"):
        evaluate_jaw_yaws(field, base.position, frames[:-1], yaw, spec, device)
    empty = evaluate_jaw_yaws(field, np.zeros((0, 3)), np.zeros((0, 3, 3)), yaw, spec, device)
    assert empty.target.shape == (0,)
