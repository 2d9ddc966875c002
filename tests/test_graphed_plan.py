"""The static-shape ranking (`biggrasp.grasp_picking.ranked_rows`) and the planner that captures it with the
network in CUDA graphs (`biggrasp.network.graphed_plan`), against the NumPy/SciPy reference decoding: the same
ranked grasps (pixels, scores, values exactly, poses to 1e-12) from the labels and a network's outputs of a
real scene, with filler rows flagged after fewer peaks than K, none at all, ties, the top-layer preference and
the holds gate; on the CPU uncaptured, on CUDA (where present) from the replayed graphs."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from biggrasp import grasp_picking_reference as reference
from biggrasp.errors import NetworkError
from biggrasp.grasp_picking import ranked_rows, unpack_rows
from biggrasp.heads import GraspDecoding
from biggrasp.layers import top_layer_mask
from biggrasp.network import BigNetConfig, bignet
from biggrasp.network.graphed_plan import GraphedPlanner
from biggrasp.network.inference import for_inference
from biggrasp.network.plan import plan_network, planned_grasps
from biggrasp.render.depth_normals import ApproachConfig
from biggrasp.render.view import RenderedView
from biggrasp.robots.iiwa14 import RobotPlacement
from small_scenes import small_scene_pipeline

DEVICES = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])
SLIM = BigNetConfig(encoder_channels=(16, 8, 8))
BASE = RobotPlacement().base_T()


@pytest.fixture(scope="module")
def scene_labels(registry, tmp_path_factory):
    """The 4-6-object built-in scene (seed 4) at 120 x 120, its view, two noisy depths of it, the chameleon's
    labels of it and an untrained slim chameleon network (CPU, eval)."""
    from biggrasp.labelling import label_view, make_contact_model

    pipeline, _ = small_scene_pipeline(registry, tmp_path_factory.mktemp("graphed"))
    scene = pipeline.scene(4)
    view = pipeline.render(scene)
    definition = registry.gripper("chameleon_dhef")
    labels = label_view(definition, make_contact_model(definition, definition.spec_model(), "cpu"), view, scene)
    net = bignet("chameleon_dhef", registry=registry, config=SLIM, seed=1).eval()
    return scene, view, (pipeline.noisy_depth(view, 0), pipeline.noisy_depth(view, 1)), labels, net


@pytest.fixture(autouse=True)
def deterministic_cudnn():
    """cuDNN's deterministic algorithms while a test runs (some transposed-conv ones add with atomics), so that
    an eager call and a replayed graph can be compared bit for bit on CUDA."""
    with torch.backends.cudnn.flags(enabled=True, benchmark=False, deterministic=True):
        yield


def _rows(maps, mask, decoding, preferred=None):
    """ranked_rows of host maps on the CPU, as the planner calls it: (rows, unpacked peaks)."""
    t = {k: torch.from_numpy(np.asarray(v, np.float32)) for k, v in maps.items()}
    holds = t.get(decoding.holds_map) if decoding.holds_map is not None else None
    names = [n for n in (decoding.quality_map,) if n in t]
    rows = ranked_rows(t[decoding.quality_map], torch.from_numpy(mask), decoding,
                       preferred=None if preferred is None else torch.from_numpy(preferred), holds=holds, values=[t[n][None] for n in names])
    return rows, unpack_rows(rows.numpy(), mask.shape[1], {n: 1 for n in names})


def _same_plans(got, expected):
    assert [g.pixel for g in got] == [e.pixel for e in expected]
    for g, e in zip(got, expected):
        assert (g.rank, g.quality, g.score, g.step_m, g.holds, g.depth_m) == (e.rank, e.quality, e.score, e.step_m, e.holds, e.depth_m)
        for name in ("point_world", "direction_world", "point_camera", "direction_camera", "point_robot", "direction_robot"):
            np.testing.assert_allclose(getattr(g, name), getattr(e, name), rtol=0, atol=1e-12)


def _reference_plan(planner, view, scene):
    """The reference decoding of the planner's own maps of its last image, as `plan_network` decodes them."""
    d = planner.decoding
    preferred = top_layer_mask(view, scene) if d.prefer_top_layer else None
    return planned_grasps(reference.pick_grasps(planner.maps(), view.mask, view, d, preferred, extra_maps=("step",)), view, d, BASE)


@pytest.mark.parametrize("prefer", [False, True])
def test_rows_have_static_shape_peaks_first_then_flagged_filler(scene_labels, prefer):
    scene, view, _, labels, _ = scene_labels
    preferred = top_layer_mask(view, scene) if prefer else None
    decoding = GraspDecoding(holds_map="holds", max_grasps=400)  # more than the peaks there are: filler rows follow them
    rows, (picked, scores, values) = _rows(labels.maps, labels.mask, decoding, preferred)
    expected, expected_scores = reference.ranked_pixels(labels.maps, labels.mask, decoding, preferred)
    assert 0 < len(expected) < 400 and rows.shape[0] == 400
    flags = rows[:, 1].numpy()
    assert np.all(flags[: len(expected)] == 1) and np.all(flags[len(expected):] == 0)
    assert np.array_equal(picked, expected) and np.array_equal(scores, expected_scores)
    assert np.array_equal(values["quality"], np.asarray(labels.maps["quality"], np.float64)[expected[:, 0], expected[:, 1]])
    # the shape does not depend on the values: no peak at all gives as many rows, every one filler
    empty, (none, _, _) = _rows(labels.maps, np.zeros_like(labels.mask), decoding, preferred)
    assert empty.shape == rows.shape and not empty[:, 1].any() and len(none) == 0


def test_the_holds_gate_drops_the_best_peak_as_the_reference_does(scene_labels):
    _, _, _, labels, _ = scene_labels
    decoding = GraspDecoding(holds_map="holds", max_grasps=5)
    quality = np.asarray(labels.maps["quality"], np.float32)
    holds = np.ones_like(quality)
    _, (open_picks, _, _) = _rows({"quality": quality, "holds": holds}, labels.mask, decoding)
    v, u = open_picks[0]
    holds[v, u] = 0.49  # below HOLDS_THRESHOLD: the best pixel is no longer a candidate
    maps = {"quality": quality, "holds": holds}
    _, (picked, scores, _) = _rows(maps, labels.mask, decoding)
    expected, expected_scores = reference.ranked_pixels(maps, labels.mask, decoding)
    assert [v, u] not in picked.tolist() and np.array_equal(picked, expected) and np.array_equal(scores, expected_scores)


def test_ties_rank_row_major_and_a_preferred_lower_peak_comes_first():
    q = np.zeros((30, 30), np.float32)
    q[[20, 5, 5, 12], [3, 25, 4, 14]] = 0.75  # four equal isolated peaks, not in row-major order
    q[25, 25] = 0.9  # the best, outside the preferred pixels
    mask = np.ones_like(q, bool)
    decoding = GraspDecoding(smoothing_sigma_px=0.0, min_distance_px=2, threshold=0.1, max_grasps=8)
    _, (picked, scores, _) = _rows({"quality": q}, mask, decoding)
    assert picked.tolist() == [[25, 25], [5, 4], [5, 25], [12, 14], [20, 3]] and scores[0] == np.float32(0.9)
    preferred = np.zeros_like(mask)
    preferred[:15] = True
    rows, (picked, _, _) = _rows({"quality": q}, mask, decoding, preferred)
    assert picked.tolist() == [[5, 4], [5, 25], [12, 14], [25, 25], [20, 3]]
    assert picked.tolist() == reference.ranked_pixels({"quality": q}, mask, decoding, preferred)[0].tolist()
    assert rows.shape[0] == 8 and rows[:, 1].tolist() == [1] * 5 + [0] * 3


@pytest.mark.parametrize("device, dtype", [("cpu", torch.float32)] + ([("cuda", torch.float32), ("cuda", torch.bfloat16)] if "cuda" in DEVICES else []))
def test_planner_gives_the_reference_decoding_of_its_maps_and_plan_networks_grasps(scene_labels, device, dtype):
    scene, view, depths, _, net = scene_labels
    model = for_inference(net, device=device).to(dtype)
    planner = GraphedPlanner(model, view.shape, top=5)
    assert planner.captured == (device == "cuda")
    along_network = ApproachConfig(source="network")
    for depth in (*depths, depths[0]):  # each image replaces the last in the static buffers
        got = planner.plan(view, BASE, depth=depth, scene=scene, approach=along_network)
        assert len(got) == 5
        _same_plans(got, _reference_plan(planner, view, scene))
        _same_plans(got, plan_network(model, view, BASE, top=5, depth=depth, scene=scene, approach=along_network))
        # the default approach (the chameleon's: the depth image's normal) as plan_network's, the same pixels
        by_default = planner.plan(view, BASE, depth=depth, scene=scene)
        assert planner.approach_path == "device"
        _same_depth_plans(by_default, plan_network(model, view, BASE, top=5, depth=depth, scene=scene))
        assert [g.pixel for g in by_default] == [g.pixel for g in got]
        assert any(not np.allclose(a.direction_world, b.direction_world) for a, b in zip(by_default, got))
    # without the scene, the view's own top layer (as plan_network finds it)
    _same_depth_plans(planner.plan(view, BASE, depth=depths[1]), plan_network(model, view, BASE, top=5, depth=depths[1]))


@pytest.mark.parametrize("device", DEVICES)
def test_planner_finds_the_views_top_layer_on_the_device_where_it_can_and_on_the_host_otherwise(scene_labels, device):
    scene, view, depths, _, net = scene_labels
    model = for_inference(net, device=device)
    assert (view.mask & ~top_layer_mask(view)).any() and top_layer_mask(view).any()  # the mask decides pixels here
    bare = dataclasses.replace(view, object_ids=np.zeros_like(view.object_ids))  # a depth image alone: segmented on the host
    planner = GraphedPlanner(model, view.shape, top=5)
    few_slots = GraphedPlanner(model, view.shape, top=5, id_slots=int(view.object_ids.max()))
    cases = [(planner, view, depths[0], None, "device"), (planner, view, None, None, "device"),  # None: the view's own depth
             (planner, view, depths[1], scene, "host (scene)"), (planner, bare, depths[1], None, "host (no instance ids)"),
             (few_slots, view, depths[0], None, f"host (ids beyond id_slots={int(view.object_ids.max())})"),
             (planner, view, depths[1], None, "device")]  # after host calls, the device's again on the same buffers
    along_network = ApproachConfig(source="network")  # as the reference decoding poses them
    for p, v, depth, sc, path in cases:
        got = p.plan(v, BASE, depth=depth, scene=sc, approach=along_network)
        assert p.top_layer_path == path
        assert np.array_equal(p.preferred(), top_layer_mask(v, sc))
        assert len(got) == 5
        _same_plans(got, plan_network(model, v, BASE, top=5, depth=depth, scene=sc, approach=along_network))
        _same_plans(got, _reference_plan(p, v, sc))


def _same_depth_plans(got, expected):
    """The same grasps but for the approach axes, which are the host's to 1e-6 (`depth_approach_torch`'s float32
    axes are the host's, or within float32 rounding of them)."""
    assert [g.pixel for g in got] == [e.pixel for e in expected]
    for g, e in zip(got, expected):
        assert (g.rank, g.quality, g.score, g.step_m, g.holds, g.depth_m) == (e.rank, e.quality, e.score, e.step_m, e.holds, e.depth_m)
        for name in ("point_world", "point_camera", "point_robot", "network_direction_world"):
            np.testing.assert_allclose(getattr(g, name), getattr(e, name), rtol=0, atol=1e-12)
        for name in ("direction_world", "direction_camera", "direction_robot"):
            np.testing.assert_allclose(getattr(g, name), getattr(e, name), rtol=0, atol=1e-6)


@pytest.mark.parametrize("device", DEVICES)
def test_planner_computes_the_depth_normal_approach_on_the_device_and_on_the_host_past_its_window(scene_labels, device):
    scene, view, depths, _, net = scene_labels
    model = for_inference(net, device=device)
    planner = GraphedPlanner(model, view.shape, top=12, camera=view.camera)
    assert planner.device_approach and planner.approach_half_px == 8  # ceil(0.010 m 262.5 px / 0.35 m)
    configs = [ApproachConfig(), ApproachConfig(source="depth", radius_m=0.006, max_tilt_rad=0.4), ApproachConfig(radius_m=0.0)]
    for depth in (*depths, None):
        for along in configs:  # each call's radius and tilt go in as the graph's static inputs
            got = planner.plan(view, BASE, depth=depth, scene=scene, approach=along)
            assert planner.approach_path == "device" and len(got) == 12
            _same_depth_plans(got, plan_network(model, view, BASE, top=12, depth=depth, scene=scene, approach=along))
        tilted = [np.degrees(np.arccos(g.direction_world[2])) for g in planner.plan(view, BASE, depth=depth, approach=configs[1])]
        assert max(tilted) > 5.0 and max(tilted) < np.degrees(0.4) + 1e-4  # the normals tilt, at most to the limit
    assert planner.plan(view, BASE, depth=depths[0], approach=ApproachConfig(source="network")) and planner.approach_path == "network"
    # a radius wider than the window covers, or a window too small for the pile's depths: the host's approach, exactly
    wide = ApproachConfig(radius_m=0.03)
    _same_plans(planner.plan(view, BASE, depth=depths[0], approach=wide), plan_network(model, view, BASE, top=12, depth=depths[0], approach=wide))
    assert planner.approach_path == "host (window beyond 8 px)"
    narrow = GraphedPlanner(model, view.shape, top=12, camera=view.camera, nearest_depth_m=5.0)
    assert narrow.approach_half_px == 1
    _same_plans(narrow.plan(view, BASE, depth=depths[1]), plan_network(model, view, BASE, top=12, depth=depths[1]))
    assert narrow.approach_path == "host (window beyond 1 px)"
    # after a host call, the device's again on the same buffers
    _same_depth_plans(planner.plan(view, BASE, depth=depths[1]), plan_network(model, view, BASE, top=12, depth=depths[1]))
    assert planner.approach_path == "device"


@pytest.mark.parametrize("device", DEVICES)
def test_planner_of_a_head_without_top_layer_or_holds_reads_its_angle_and_width_maps(registry, scene_labels, device):
    _, view, depths, _, _ = scene_labels
    model = for_inference(bignet("jaw", registry=registry, config=SLIM, seed=1), device=device)
    planner = GraphedPlanner(model, view.shape, top=8)
    assert list(planner.channels) == ["quality", "cos2phi", "sin2phi", "width"] and planner.decoding.max_grasps == 8
    got = planner.plan(view, BASE, depth=depths[0])
    assert len(got) > 0
    _same_plans(got, _reference_plan(planner, view, None))
    _same_plans(got, plan_network(model, view, BASE, top=8, depth=depths[0]))


@pytest.mark.parametrize("device", DEVICES)
def test_planner_finds_no_grasp_on_an_empty_table(scene_labels, device):
    _, view, depths, _, net = scene_labels
    planner = GraphedPlanner(for_inference(net, device=device), view.shape, top=5)
    empty = RenderedView(depth=view.depth, mask=np.zeros_like(view.mask), object_ids=np.zeros_like(view.object_ids), normals=view.normals,
                         camera=view.camera)
    assert planner.plan(empty, BASE, depth=depths[0]) == []
    assert len(planner.plan(view, BASE, depth=depths[0])) == 5  # and the next image plans as usual


def test_planner_refuses_other_images_and_modules(scene_labels):
    _, view, depths, _, net = scene_labels
    planner = GraphedPlanner(for_inference(net), view.shape, top=5)
    with pytest.raises(NetworkError, match="captured for 120 x 120"):
        planner.plan(view, BASE, depth=depths[0][:64])
    with pytest.raises(NetworkError, match="multiples of 8"):
        GraphedPlanner(for_inference(net), (100, 120), top=5)
    with pytest.raises(NetworkError, match="BigNet"):
        GraphedPlanner(torch.nn.Conv2d(1, 1, 3), view.shape, top=5)


def test_branch_streams_are_refused_off_cuda(scene_labels):
    _, view, depths, _, net = scene_labels
    model = for_inference(net)
    x = torch.from_numpy(depths[0][None, None].astype(np.float32))
    with pytest.raises(NetworkError, match="one CUDA stream per branch"):
        model(x, streams=[object()] * len(model.branches))
    with pytest.raises(NetworkError, match="branch_streams needs a network on CUDA"):
        GraphedPlanner(model, view.shape, top=5, branch_streams=True)


@pytest.mark.skipif("cuda" not in DEVICES, reason="branch streams run on CUDA")
@pytest.mark.parametrize("dtype", [torch.float32, torch.bfloat16])
def test_branch_streams_give_the_same_maps_and_grasps(scene_labels, dtype):
    scene, view, depths, _, net = scene_labels
    model = for_inference(net, device="cuda").to(dtype)
    streams = [torch.cuda.Stream() for _ in model.branches]
    x = torch.from_numpy(depths[0][None, None].astype(np.float32)).to("cuda", dtype).contiguous(memory_format=torch.channels_last)
    with torch.no_grad():
        plain, split = model(x), model(x, streams=streams)
    assert all(torch.equal(plain[k], split[k]) for k in plain)
    planner = GraphedPlanner(model, view.shape, top=5, branch_streams=True)
    assert planner.captured
    for depth in depths:
        _same_plans(planner.plan(view, BASE, depth=depth, scene=scene), plan_network(model, view, BASE, top=5, depth=depth, scene=scene))
