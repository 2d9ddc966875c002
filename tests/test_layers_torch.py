"""The top-layer mask of a view with instance ids in torch (`biggrasp.layers_torch`) against the host's
(`biggrasp.layers.top_layer_mask`, `covered_segments`, `RenderedView.heights_world`): bit for bit on rendered
piles (built-in s1 scenes as dropped and settled, a household one) and on seeded random segments, with the
ids the flags cannot hold ruled out by `ids_fit`; on the CPU and, where present, on CUDA."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from biggrasp.layers import covered_segments, top_layer_mask
from biggrasp.layers_torch import covered_flags, heights, ids_fit, top_layer_mask_of_ids
from biggrasp.render.camera import device_camera_values

DEVICES = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])
SLOTS = 64


def _device_mask(view, device: str, slots: int = SLOTS) -> np.ndarray:
    t = lambda a: torch.from_numpy(np.ascontiguousarray(a)).to(device)  # noqa: E731
    return top_layer_mask_of_ids(t(view.mask), t(view.object_ids), t(view.depth), t(device_camera_values(view.camera)), slots).cpu().numpy()


def _check_view(view, device: str) -> None:
    expected = top_layer_mask(view)
    assert ids_fit(view.object_ids, SLOTS)
    # a pile with something covered and something on top: the rule decides pixels here
    assert expected.any() and (view.mask & ~expected).any()
    assert np.array_equal(_device_mask(view, device), expected)


@pytest.fixture(scope="module")
def settled_views(registry, pose_cache):
    """Two built-in s1 piles (seeds 0, 1) settled by the physics, rendered."""
    from biggrasp.pipeline import PipelineConfig, ScenePipeline

    pipeline = ScenePipeline(PipelineConfig.parse({"objects": {"kind": "builtin", "cache_dir": str(pose_cache)}}), registry)
    return [pipeline.render(pipeline.scene(seed)) for seed in (0, 1)]


@pytest.mark.parametrize("device", DEVICES)
def test_the_torch_mask_is_the_hosts_on_dropped_and_settled_builtin_piles(builtin_pipeline, builtin_scenes, settled_views, device):
    for view in [builtin_pipeline.render(scene) for scene in builtin_scenes] + settled_views:
        _check_view(view, device)


@pytest.mark.parametrize("device", DEVICES)
def test_the_torch_mask_is_the_hosts_on_a_household_pile(registry, pose_cache, shared_meshes, device):
    from biggrasp.pipeline import PipelineConfig, ScenePipeline

    config = PipelineConfig.parse({"objects": {"kind": "folder", "path": str(shared_meshes / "household"), "cache_dir": str(pose_cache)},
                                   "clutter": {"min_objects": 6, "max_objects": 8}, "settle": {"engine": "none"}})
    pipeline = ScenePipeline(config, registry)
    _check_view(pipeline.render(pipeline.scene(0)), device)


@pytest.mark.parametrize("device", DEVICES)
def test_heights_are_the_views_float64_heights_with_no_hit_and_nan_as_zero(builtin_pipeline, builtin_scenes, device):
    view = builtin_pipeline.render(builtin_scenes[0])
    depth = view.depth.copy()
    depth[:3, :5] = 0.0
    depth[5, 7] = -1.0
    depth[6, 8] = np.nan
    view = dataclasses.replace(view, depth=depth)
    got = heights(torch.from_numpy(depth).to(device), torch.from_numpy(device_camera_values(view.camera)).to(device))
    assert got.dtype == torch.float64
    expected = np.nan_to_num(view.heights_world(), nan=0.0)
    assert np.array_equal(got.cpu().numpy(), expected) and expected[0, 0] == 0.0 and expected[6, 8] == 0.0


@pytest.mark.parametrize("device", DEVICES)
def test_covered_flags_are_covered_segments_on_seeded_random_segments(device):
    rng = np.random.default_rng(7)
    for _ in range(20):
        # blocks of ids (some 0, some negative: no segment) with heights stepping by up to 2 jumps
        blocks = rng.integers(-2, 12, size=(6, 7))
        segments = np.kron(blocks, np.ones((5, 4), np.int64))
        height = np.kron(rng.uniform(0.0, 0.012, size=(6, 7)), np.ones((5, 4))) + rng.normal(0.0, 1e-3, segments.shape)
        expected = covered_segments(segments, height)
        flags = covered_flags(torch.from_numpy(segments).to(device), torch.from_numpy(height).to(device), 16).cpu().numpy()
        assert set(np.flatnonzero(flags).tolist()) == expected and 0 < len(expected) < len(set(blocks[blocks > 0].tolist()))


def test_ids_fit_rules_out_ids_the_flags_cannot_hold():
    ids = np.zeros((4, 4), np.int32)
    ids[1, 2] = 63
    assert ids_fit(ids, 64) and not ids_fit(ids, 63)
    wide = ids.astype(np.int64)
    assert ids_fit(wide, 64)
    wide[0, 0] = np.iinfo(np.int32).min - 1  # would wrap around to a positive id as int32
    assert not ids_fit(wide, 64)
    assert not ids_fit(ids.astype(np.float32), 64)


@pytest.mark.parametrize("device", DEVICES)
def test_ids_beyond_the_flags_would_be_wrong_which_ids_fit_tells(builtin_pipeline, builtin_scenes, device):
    """What the planner's host check is for: an id beyond the flags shares the last flag with another id."""
    view = builtin_pipeline.render(builtin_scenes[0])
    expected = top_layer_mask(view)
    covered = int(view.object_ids[view.mask & ~expected][0])
    top = int(view.object_ids[expected][0])
    # distinct labels, so the same segments: a covered object 1, a top one 1000, the others 2 and up
    ids = np.where(view.object_ids == covered, 1, np.where(view.object_ids == top, 1000, np.where(view.object_ids > 0, view.object_ids + 1, 0)))
    relabelled = dataclasses.replace(view, object_ids=ids.astype(np.int32))
    assert np.array_equal(top_layer_mask(relabelled), expected)
    assert ids_fit(relabelled.object_ids, 1001) and np.array_equal(_device_mask(relabelled, device, 1001), expected)
    assert not ids_fit(relabelled.object_ids, 2)
    squeezed = _device_mask(relabelled, device, 2)  # every id from 2 on reads flag 1, the covered object's
    assert not squeezed.any()
