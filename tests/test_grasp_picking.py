"""Grasp picking in torch on the maps' device against its NumPy/SciPy reference (`biggrasp.grasp_picking_reference`):
the smoothing and the neighbourhood maximum bit for bit, ties ranked in row-major order, and the same ranked
grasps (exact pixels and scores, poses within float rounding) from the labels and from a network's outputs of
a real scene, for every gripper, with and without the top-layer preference; the planning path (`decode`)
alike."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.ndimage import gaussian_filter, maximum_filter

from biggrasp import grasp_picking_reference as reference
from biggrasp.grasp_picking import _gaussian_smooth, _neighbourhood_max, pick_grasps, quality_peaks, ranked_pixels
from biggrasp.heads import GraspDecoding
from biggrasp.layers import top_layer_mask
from biggrasp.network import BigNetConfig, bignet
from biggrasp.network.plan import decode, network_outputs, planned_grasps
from biggrasp.robots.iiwa14 import RobotPlacement
from small_scenes import SIZE_PX, small_scene_pipeline

DEVICES = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])
GRIPPERS = ("chameleon_dhef", "jaw", "suction")
SLIM = BigNetConfig(encoder_channels=(16, 8, 8))


@pytest.mark.parametrize("as_conv", [False, True])
@pytest.mark.parametrize("sigma", [0.7, 2.0, 3.3])
def test_smoothing_is_scipys_gaussian_filter_bit_for_bit(sigma, as_conv):
    rng = np.random.default_rng(3)
    # sparse values (a masked map's zeros), and a 5 x 7 plane narrower than the kernel (mirrored more than once)
    q = (rng.random((2, 61, 47)) * (rng.random((2, 61, 47)) > 0.4)).astype(np.float32)
    small = rng.random((1, 5, 7)).astype(np.float32)
    for planes in (q, small):
        got = _gaussian_smooth(torch.from_numpy(planes), sigma, as_conv=as_conv).numpy()
        expected = np.stack([gaussian_filter(p, sigma) for p in planes])
        assert got.dtype == np.float32 and np.array_equal(got, expected)


def test_neighbourhood_maximum_is_scipys_maximum_filter():
    x = np.random.default_rng(4).random((2, 33, 29)).astype(np.float32)
    for d in (1, 5, 20):
        expected = np.stack([maximum_filter(p, size=2 * d + 1, mode="constant", cval=-np.inf) for p in x])
        assert np.array_equal(_neighbourhood_max(torch.from_numpy(x), d).numpy(), expected)


def test_equal_peaks_rank_in_row_major_order_a_negative_zero_among_the_zeros():
    q = np.zeros((30, 30), np.float32)
    q[[20, 5, 5, 12], [3, 25, 4, 14]] = 0.75  # four equal isolated peaks, not in row-major order
    q[25, 25] = -0.0
    decoding = GraspDecoding(smoothing_sigma_px=0.0, min_distance_px=2, threshold=0.0)
    mask = np.ones_like(q, bool)
    picked, scores = quality_peaks(q, mask, decoding)
    expected, _ = reference.quality_peaks(q, mask, decoding)
    assert picked.tolist() == expected.tolist() and picked[:4].tolist() == [[5, 4], [5, 25], [12, 14], [20, 3]]
    assert np.all(scores[:4] == np.float32(0.75))
    # with the threshold at 0 the flat zeros are peaks too (as in the reference): all there, best first, row-major
    full = decoding.with_updates(max_grasps=10000)
    assert quality_peaks(q, mask, full)[0].tolist() == reference.quality_peaks(q, mask, full)[0].tolist()


def test_maps_of_the_wrong_shape_are_refused():
    decoding = GraspDecoding()
    with pytest.raises(ValueError, match="quality map"):
        ranked_pixels({"quality": np.zeros((2, 8, 8), np.float32)}, np.ones((8, 8), bool), decoding)
    with pytest.raises(ValueError, match="mask has shape"):
        ranked_pixels({"quality": np.zeros((8, 8), np.float32)}, np.ones((8, 9), bool), decoding)
    with pytest.raises(ValueError, match="preferred has shape"):
        ranked_pixels({"quality": np.zeros((8, 8), np.float32)}, np.ones((8, 8), bool), decoding, np.ones((4, 4), bool))


@pytest.fixture(scope="module")
def scene_maps(registry, tmp_path_factory):
    """A 4-6-object built-in scene (seed 4, as dropped) at 120 x 120, its view, and per gripper its decoding,
    its labels and an untrained slim network's outputs of the view's depth (CPU tensors)."""
    from biggrasp.labelling import label_view, make_contact_model
    pipeline, _ = small_scene_pipeline(registry, tmp_path_factory.mktemp("poses"))
    scene = pipeline.scene(4)
    view = pipeline.render(scene)
    per_gripper = {}
    for gripper in GRIPPERS:
        definition = registry.gripper(gripper)
        model = make_contact_model(definition, definition.spec_model(), "cpu")
        labels = label_view(definition, model, view, scene)
        net = bignet(gripper, registry=registry, config=SLIM, seed=1).eval()
        per_gripper[gripper] = (net.head.decoding, labels, net, network_outputs(net, view.depth))
    return scene, view, per_gripper


def _same(got, expected):
    assert np.array_equal(got.pixels, expected.pixels)
    assert np.array_equal(got.scores, expected.scores) and np.array_equal(got.quality, expected.quality)
    np.testing.assert_allclose(got.poses.position, expected.poses.position, rtol=0, atol=1e-12)
    np.testing.assert_allclose(got.poses.approach, expected.poses.approach, rtol=0, atol=1e-12)
    np.testing.assert_allclose(got.poses.closing_axis, expected.poses.closing_axis, rtol=0, atol=1e-12)
    assert (got.width_m is None) == (expected.width_m is None)
    if got.width_m is not None:
        assert np.array_equal(got.width_m, expected.width_m)
    assert set(got.values) == set(expected.values)
    for name in got.values:
        np.testing.assert_allclose(got.values[name], expected.values[name], rtol=0, atol=1e-12)


@pytest.mark.parametrize("prefer", [False, True])
@pytest.mark.parametrize("gripper", GRIPPERS)
def test_label_maps_give_the_references_ranked_grasps(scene_maps, gripper, prefer):
    scene, view, per_gripper = scene_maps
    decoding, labels, _, _ = per_gripper[gripper]
    preferred = top_layer_mask(view, scene) if prefer else None
    got = pick_grasps(labels.maps, labels.mask, view, decoding, preferred)
    expected = reference.pick_grasps(labels.maps, labels.mask, view, decoding, preferred)
    assert len(expected.pixels) > 0
    _same(got, expected)


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("gripper", GRIPPERS)
def test_network_outputs_on_their_device_give_the_references_ranked_grasps(scene_maps, gripper, device):
    scene, view, per_gripper = scene_maps
    decoding, _, _, outputs = per_gripper[gripper]
    host = {name: t.numpy() for name, t in outputs.items()}
    on_device = {name: t.to(device) for name, t in outputs.items()}
    # the head's decoding, then one that keeps every peak (threshold 0) to compare a long ranking
    for d in (decoding, decoding.with_updates(threshold=0.0, max_grasps=500)):
        for preferred in (None, top_layer_mask(view, scene)):
            expected = reference.pick_grasps(host, view.mask, view, d, preferred, extra_maps=("step",))
            assert len(expected.pixels) > 0
            _same(pick_grasps(on_device, view.mask, view, d, preferred, extra_maps=("step",)), expected)


@pytest.mark.parametrize("device", DEVICES)
def test_planning_decodes_tensors_as_the_reference_does(scene_maps, device):
    scene, view, per_gripper = scene_maps
    decoding, _, _, outputs = per_gripper["chameleon_dhef"]
    base = RobotPlacement().base_T()
    got = decode({name: t.to(device) for name, t in outputs.items()}, view.mask, view, decoding, base, 5, scene)
    top5 = decoding.with_updates(max_grasps=5)
    host = {name: t.numpy() for name, t in outputs.items()}
    expected = planned_grasps(reference.pick_grasps(host, view.mask, view, top5, top_layer_mask(view, scene), extra_maps=("step",)),
                              view, decoding, base)
    assert len(expected) == 5 and [g.pixel for g in got] == [g.pixel for g in expected]
    for g, e in zip(got, expected):
        assert (g.quality, g.score, g.step_m, g.holds, g.depth_m) == (e.quality, e.score, e.step_m, e.holds, e.depth_m)
        np.testing.assert_allclose(g.point_robot, e.point_robot, rtol=0, atol=1e-12)
        np.testing.assert_allclose(g.direction_camera, e.direction_camera, rtol=0, atol=1e-12)
