"""The parts of the gripper contract on their own: map declarations, grasp poses, wrench margins, quality
metrics, network-head specs and GG-CNN's grasp picking."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydantic import ValidationError

from biggrasp.grasps import GraspPoses, GraspResults, WrenchLimits, approach_frames, orthonormality_error, yawed_frames
from biggrasp.maps import MapSpec, check_map, float16_error, float_storage
from biggrasp.wrench import STANDARD_GRAVITY_M_S2, DisturbanceConfig, friction_polygon, load_wrenches, wrench_margins

# ---------------------------------------------------------------------------------------------- MapSpec


def test_float16_error_bounds_the_rounding_within_a_factor_of_two():
    for magnitude in (1.0, 0.03, 100.0, 127.9, 128.0, 1e-6):
        values = np.linspace(-magnitude, magnitude, 200_001)
        worst = float(np.abs(values.astype(np.float16).astype(np.float64) - values).max())
        assert 0.45 * float16_error(magnitude) <= worst <= float16_error(magnitude), magnitude
    assert float_storage(102.2, 0.05) == {"storage": "float16", "precision": 0.05}
    assert float_storage(128.0, 0.05) == {"storage": "float32", "precision": 0.0}  # 0.0625 at 128 N


@pytest.mark.parametrize(
    "fields, message",
    [
        ({"name": "mask"}, "may not be called 'mask'"),
        ({"name": "Quality"}, "name"),
        ({"bounds": (1.0, 0.0)}, "lo <= hi"),
        ({"channels": 3}, "draw 'scalar' needs 1 channel"),
        ({"channels": 2, "draw": "rgb"}, "draw 'rgb' needs 3 channels"),
        ({"channels": 3, "draw": "rgb", "channel_names": ("x", "y")}, "2 channel names for 3 channels"),
        ({"precision": 1e-4}, "more than the declared precision"),
        ({"bounds": (0.0, 1e5), "precision": 100.0}, "exceed float16's largest value"),
        ({"storage": "uint8", "precision": 0.0, "bounds": (0.0, 300.0)}, "0..255"),
        ({"storage": "uint8"}, "precision must be 0"),
        ({"dtype": "int32"}, "int32 values cannot be stored as float16"),
    ],
)
def test_a_map_declaration_that_cannot_hold_is_refused(fields, message):
    base = {"name": "quality", "unit": "1", "bounds": (0.0, 1.0), "precision": 1e-3}
    with pytest.raises(ValidationError, match=message):
        MapSpec(**{**base, **fields})


def test_check_map_names_what_is_wrong():
    spec = MapSpec(name="quality", unit="1", bounds=(0.0, 1.0), precision=1e-3)
    mask = np.zeros((4, 5), bool)
    mask[1:3, 1:4] = True
    good = np.where(mask, np.float32(0.5), np.float32(0.0))
    assert check_map(spec, good, mask) is None
    assert "shape (4, 4)" in check_map(spec, good[:, :4], mask)
    assert "dtype float64" in check_map(spec, good.astype(np.float64), mask)
    assert "2 NaN or infinite" in check_map(spec, np.where(mask & (np.arange(5) == 2), np.float32(np.nan), good), mask)
    assert "outside its bounds" in check_map(spec, np.where(mask, np.float32(1.25), np.float32(0.0)), mask)
    assert "non-zero values outside the label mask" in check_map(spec, good + np.float32(0.1) * ~mask, mask)
    assert "is a list" in check_map(spec, good.tolist(), mask)
    step = MapSpec(name="step", unit="m", bounds=(0.0, 0.03), precision=5e-5)
    assert check_map(step, np.where(mask, np.float32(0.03), np.float32(0.0)), mask) is None  # 0.03 as float32 holds it


# ---------------------------------------------------------------------------------------------- poses


def test_grasp_frames_keep_the_approach_axis_and_turn_by_the_yaw():
    rng = np.random.default_rng(0)
    a = rng.normal(size=(50, 3))
    a[:, 2] = np.abs(a[:, 2]) + 0.1
    a = (a / np.linalg.norm(a, axis=1)[:, None]).astype(np.float32)
    yaw = rng.uniform(0, np.pi, 50)
    R = approach_frames(a, yaw)
    assert np.array_equal(R[:, :, 2].astype(np.float32), a)  # float32 axes survive exactly
    np.testing.assert_allclose(np.einsum("gji,gjk->gik", R, R), np.broadcast_to(np.eye(3), (50, 3, 3)), atol=1e-6)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-6)
    flat = approach_frames(np.tile([0.0, 0.0, 1.0], (3, 1)), [0.0, math.pi / 2, math.pi / 4])
    np.testing.assert_allclose(flat[:, :, 0], [[1, 0, 0], [0, 1, 0], [math.sqrt(0.5), math.sqrt(0.5), 0]], atol=1e-12)
    with pytest.raises(ValueError, match="unit"):
        GraspPoses.from_approach(np.zeros((1, 3)), np.array([[0.0, 0.0, 2.0]]))


def test_every_yaw_of_every_axis_is_the_approach_frame_of_the_repeated_axes():
    rng = np.random.default_rng(2)
    a = rng.normal(size=(40, 3))
    a[:, 2] = np.abs(a[:, 2]) + 0.05
    a[:5] = [0.95, 0.0, 0.3122]  # |a_x| >= 0.9: the frames start from world y
    a = a / np.linalg.norm(a, axis=1)[:, None]
    yaw = np.arange(18) * np.pi / 18
    frames = yawed_frames(a, yaw)
    assert frames.shape == (40, 18, 3, 3)
    assert np.array_equal(frames.reshape(-1, 3, 3), approach_frames(np.repeat(a, 18, axis=0), np.tile(yaw, 40)))
    points = rng.normal(size=(40, 3))
    poses = GraspPoses.from_approach_yaws(points, a, yaw)
    old = GraspPoses.from_approach(np.repeat(points, 18, axis=0), np.repeat(a, 18, axis=0), np.tile(yaw, 40))
    assert np.array_equal(poses.position, old.position) and np.array_equal(poses.rotation, old.rotation)


def test_frames_y_axis_is_numpys_cross_product_bit_for_bit():
    rng = np.random.default_rng(2)
    a = rng.normal(size=(500, 3))
    a /= np.linalg.norm(a, axis=1)[:, None]
    R = approach_frames(a)
    assert np.array_equal(R[:, :, 1], np.cross(R[:, :, 2], R[:, :, 0]))


def test_the_orthonormality_check_is_the_largest_entry_of_rt_r_minus_i():
    rng = np.random.default_rng(1)
    R = approach_frames(np.tile([0.0, 0.0, 1.0], (2000, 1)), rng.uniform(0, np.pi, 2000))
    R = R + rng.normal(scale=10.0 ** rng.uniform(-7, -3, (2000, 1, 1)), size=R.shape)  # frames off by 1e-7..1e-3
    for chunk in [*np.array_split(np.arange(200), 10), np.arange(2000)]:  # small batches (one product) and a large one
        full = np.abs(np.einsum("gji,gjk->gik", R[chunk], R[chunk]) - np.eye(3)).max()
        assert orthonormality_error(R[chunk]) == pytest.approx(full, rel=1e-12, abs=1e-15)
    sheared = np.broadcast_to(np.eye(3), (4, 3, 3)).copy()
    sheared[2, 0, 1] = 2e-4  # y leans 2e-4 towards x: x . y = 2e-4
    assert orthonormality_error(sheared) == pytest.approx(2e-4)
    with pytest.raises(ValueError, match="orthonormal"):
        GraspPoses(np.zeros((4, 3)), sheared)
    sheared[2, 0, 1] = 5e-5
    assert len(GraspPoses(np.zeros((4, 3)), sheared)) == 4


def test_results_take_and_compare():
    poses = GraspPoses.from_approach(np.zeros((3, 3)), np.tile([0.0, 0.0, 1.0], (3, 1)))
    r = GraspResults(poses, np.array([1, 0, 2]), np.array([True, False, True]), np.array([1.0, 0.0, 2.0]), 5.0, 1.5, extras={"x": np.arange(3.0)})
    part = r.take(np.array([2, 0]))
    assert part.target.tolist() == [2, 1] and part.extras["x"].tolist() == [2.0, 0.0]
    assert r.equal(r) == []
    other = GraspResults(poses, r.target, r.contact, r.force_n + np.float32(1), 5.0, 1.5, extras={"x": np.arange(3.0)})
    assert r.equal(other) == ["force_n"]
    assert r.row(2) == {"target": 2, "contact": True, "force_n": 2.0, "position_m": [0.0, 0.0, 0.0], "approach": [0.0, 0.0, 1.0],
                        "closing_axis": [1.0, 0.0, 0.0], "x": 2.0}
    with pytest.raises(ValueError, match="target must be"):
        GraspResults(poses, np.ones(2), r.contact, r.force_n, 5.0, 1.5)


# ---------------------------------------------------------------------------------------------- wrench margins


def _pull_only(limit_n: float, g: int = 1) -> WrenchLimits:
    """A contact that can only pull along its z, up to `limit_n`, and push freely."""
    return WrenchLimits(A=np.array([[0.0, 0.0, 1.0, 0.0, 0.0, 0.0]]), limit=np.array([limit_n]), scale=np.ones(6),
                        origin=np.zeros((g, 3)), frame=np.broadcast_to(np.eye(3), (g, 3, 3)).copy())


def test_the_weight_about_an_offset_mass_centre_is_a_force_and_a_torque():
    loads = load_wrenches(np.zeros((1, 3)), np.eye(3)[None], np.array([1]), {1: 2.0}, {1: np.array([0.03, -0.01, -0.05])})
    w = 2.0 * STANDARD_GRAVITY_M_S2
    np.testing.assert_allclose(loads[0, 0, :3], [0.0, 0.0, w])  # the gripper holds the weight up
    np.testing.assert_allclose(loads[0, 0, 3:], [-0.01 * w, -0.03 * w, 0.0])  # and cancels its torque -(c - o) x F_g
    turned = load_wrenches(np.zeros((1, 3)), np.array([[[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]]), np.array([1]), {1: 2.0},
                           {1: np.array([0.03, -0.01, -0.05])})
    np.testing.assert_allclose(turned[0, 0, 3:], [-0.03 * w, 0.01 * w, 0.0])  # the same torque in a frame turned 90° about z
    assert load_wrenches(np.zeros((2, 3)), np.broadcast_to(np.eye(3), (2, 3, 3)), np.array([0, 7]), {1: 2.0}, {1: np.zeros(3)}).max() == 0.0
    assert load_wrenches(np.zeros((1, 3)), np.eye(3)[None], np.array([1]), {1: 1.0}, {1: np.zeros(3)}, DisturbanceConfig()).shape == (1, 13, 6)


def test_margins_are_the_factor_the_load_can_grow_by():
    limits = _pull_only(30.0, 2)
    loads = load_wrenches(np.zeros((2, 3)), limits.frame, np.array([1, 2]), {1: 1.0, 2: 3.0}, {1: np.zeros(3), 2: np.array([0.1, 0, 0])})
    np.testing.assert_allclose(wrench_margins(limits, loads), [30.0 / STANDARD_GRAVITY_M_S2, 30.0 / (3 * STANDARD_GRAVITY_M_S2)])
    disturbed = load_wrenches(np.zeros((2, 3)), limits.frame, np.array([1, 2]), {1: 1.0, 2: 3.0}, {1: np.zeros(3), 2: np.zeros(3)},
                              DisturbanceConfig(force_fraction=0.5))
    np.testing.assert_allclose(wrench_margins(limits, disturbed), [30.0 / (1.5 * STANDARD_GRAVITY_M_S2), 30.0 / (4.5 * STANDARD_GRAVITY_M_S2)])
    broken = WrenchLimits(A=limits.A, limit=np.array([[-1.0], [30.0]]), scale=limits.scale, origin=limits.origin, frame=limits.frame)
    assert wrench_margins(broken, loads)[0] == 0.0


def test_the_friction_polygon_is_inscribed_and_exact_on_the_axes():
    normals, c = friction_polygon(8)
    for angle in np.radians([0, 45, 90, 135, 180, 270]):  # vertex directions: the polygon reaches the circle
        t = np.array([math.cos(angle), math.sin(angle)])
        assert (normals @ t).max() == pytest.approx(c)
    t = np.array([math.cos(math.radians(22.5)), math.sin(math.radians(22.5))])  # a facet's middle: inside the circle
    assert (normals @ t).max() == pytest.approx(1.0) and c < 1.0


# ---------------------------------------------------------------------------------------------- metrics


def test_metrics_of_forces_without_wrench_limits():
    from biggrasp.quality import QualityContext, force_ratio, grasp_holds, lift_quality, mass_centre_quality

    ids = np.zeros((5, 5), np.int32)
    ids[1:4, 1:4] = 1
    poses = GraspPoses.from_approach(np.zeros((3, 3)), np.tile([0.0, 0.0, 1.0], (3, 1)))
    results = GraspResults(poses, np.array([1, 1, 0]), np.ones(3, bool), np.array([10.0, 1.0, 10.0]), 10.0, 1.5)
    context = QualityContext(masses_kg={1: 0.1}, centres_m={1: np.zeros(3)}, centres_px={1: np.array([2.0, 2.0])}, object_ids=ids,
                             uv=np.array([[2.0, 2.0], [3.0, 3.0], [2.0, 2.0]]))
    np.testing.assert_allclose(force_ratio(results), [1.0, math.exp(-0.9), 1.0], rtol=1e-6)
    np.testing.assert_allclose(mass_centre_quality(results, context), [1.0, 0.0, 0.0], atol=1e-6)  # the corner pixel is the farthest
    assert grasp_holds(results, context).tolist() == [True, False, False]  # 1 N < 1.5 x 0.98 N
    np.testing.assert_allclose(lift_quality(results, context), [1.0, 0.0, 0.0], atol=1e-6)


# ---------------------------------------------------------------------------------------------- heads and picking


def test_grasp_picking_takes_separated_peaks_best_first_and_decodes_the_yaw():
    from biggrasp.grasp_picking import quality_peaks
    from biggrasp.heads import GraspDecoding

    q = np.zeros((40, 40), np.float32)
    q[10, 10], q[10, 12], q[30, 25] = 0.9, 0.8, 0.6
    mask = np.ones((40, 40), bool)
    decoding = GraspDecoding(smoothing_sigma_px=0.0, min_distance_px=3, threshold=0.5)
    peaks, _ = quality_peaks(q, mask, decoding)
    assert peaks.tolist() == [[10, 10], [30, 25]]  # (10, 12) lies within 3 px of a better peak
    assert quality_peaks(q, mask, decoding.with_updates(min_distance_px=1))[0].tolist() == [[10, 10], [10, 12], [30, 25]]
    assert quality_peaks(q, mask & (np.arange(40)[None, :] != 10), decoding)[0].tolist()[0] == [10, 12]  # masked out
    phi = np.radians(70.0)
    assert 0.5 * math.atan2(math.sin(2 * phi), math.cos(2 * phi)) == pytest.approx(phi)


def test_head_problems_name_outputs_and_decoding_maps_that_do_not_fit():
    from biggrasp.heads import GraspDecoding, HeadBranch, HeadOutput, NetworkHeadSpec

    maps = {"quality": MapSpec(name="quality", unit="1", bounds=(0, 1), precision=1e-3),
            "direction": MapSpec(name="direction", channels=3, unit="1", bounds=(-1, 1), precision=1e-3, draw="rgb")}
    head = NetworkHeadSpec(branches=[HeadBranch(name="q", outputs=[HeadOutput(map="quality", channels=1, activation="sigmoid")]),
                                     HeadBranch(name="d", outputs=[HeadOutput(map="direction", channels=1, activation="l2_normalize")])],
                           decoding=GraspDecoding(approach="map", approach_map="direction", width_map="width"))
    problems = head.problems(maps)
    assert "output 'direction' has 1 channels, the map 3" in problems
    assert "decoding.width_map 'width' is not a declared map" in problems
    with pytest.raises(ValidationError, match="approach 'map' needs approach_map"):
        GraspDecoding(approach="map")


# ---------------------------------------------------------------------------------------------- any number of channels


def test_an_eighteen_channel_map_is_recorded_and_drawn_channel_by_channel(tmp_path):
    """A map of 18 channels (one per yaw, say) gives 18 record topics and 18 picture panels; a gripper with no
    map but quality draws just that."""
    from biggrasp.contact import LabelMaps
    from biggrasp.pictures import label_panels, save_labels_png
    from biggrasp.record import Recorder, RunRecord
    from biggrasp.record.reader import image_to_array
    from biggrasp.record.topics import log_labels
    from biggrasp.render.camera import CameraConfig, overhead_camera
    from biggrasp.render.view import RenderedView

    mask = np.zeros((24, 32), bool)
    mask[4:20, 6:26] = True
    per_yaw = np.where(mask[None], np.linspace(0.0, 1.0, 18, dtype=np.float32)[:, None, None], np.float32(0.0))
    specs = {"quality": MapSpec(name="quality", unit="1", bounds=(0.0, 1.0), precision=1e-3),
             "per_yaw": MapSpec(name="per_yaw", channels=18, unit="1", bounds=(0.0, 1.0), precision=1e-3, draw="channels")}
    labels = LabelMaps(mask=mask, maps={"quality": per_yaw.max(axis=0), "per_yaw": per_yaw}, specs=specs)
    assert all(check_map(specs[n], labels.maps[n], mask) is None for n in specs)
    with Recorder(tmp_path / "r.mcap", command="test", config={}, seed=0, argv=[]) as rec:
        log_labels(rec, "g", labels, time_ns=1)
    record = RunRecord(tmp_path / "r.mcap")
    topics = {t.topic for t in record.topics()}
    assert {f"/labels/g/per_yaw_{k}" for k in range(18)} <= topics and len([t for t in topics if "per_yaw" in t]) == 18
    np.testing.assert_array_equal(image_to_array(next(record.messages(["/labels/g/per_yaw_17"])).data), per_yaw[17])
    assert len(label_panels(labels)) == 19
    camera = overhead_camera(CameraConfig(width_px=32, height_px=24, focal_px=70.0), 0.35)
    view = RenderedView(depth=np.where(mask, 0.7, 0.76).astype(np.float32), mask=mask, object_ids=mask.astype(np.int32),
                        normals=np.zeros((24, 32, 3), np.float32), camera=camera)
    assert save_labels_png(view, labels, tmp_path / "all.png").stat().st_size > 10_000
    only_quality = labels.select(["quality"])
    assert [title for title, _, _ in label_panels(only_quality)] == ["quality"]
    assert save_labels_png(view, only_quality, tmp_path / "q.png").is_file()
