"""Merged collision pieces of built-in objects: fewer pieces, still covering the object, reaching at most the
allowed fill outside it, closed-form merges, the cache, and datasets that tell the collision models apart."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import trimesh
from scipy.spatial import ConvexHull

from biggrasp.errors import DatasetError
from biggrasp.objects.collision import DecompositionConfig, builtin_pieces, collision_parts
from biggrasp.objects.piece_merge import merge_convex_parts
from piece_checks import outside_pieces_m


@pytest.fixture(scope="module")
def builtin_objects(registry, pose_cache):
    from biggrasp.objects.sets import ObjectSetConfig

    return registry.object_set("builtin").factory(ObjectSetConfig.parse({"kind": "builtin", "cache_dir": str(pose_cache)}))


def _reach_outside_m(model, pieces, samples_per_piece: int = 800) -> float:
    """How far the pieces reach outside the object: the largest Euclidean distance to the mesh surface of
    points sampled on every piece (that is not inside one part) that lie in none of the object's convex parts."""
    planes = [ConvexHull(p.vertices).equations for p in model.convex_parts]
    worst = 0.0
    for k, vertices in enumerate(pieces):
        if any((vertices @ e[:, :3].T + e[:, 3]).max() <= 1e-9 for e in planes):
            continue  # a part as it was (or inside one): nothing outside the object
        points, _ = trimesh.sample.sample_surface(trimesh.convex.convex_hull(vertices), samples_per_piece, seed=k)
        inside = np.zeros(len(points), dtype=bool)
        for e in planes:
            inside |= (points @ e[:, :3].T + e[:, 3]).max(axis=1) <= 1e-9
        if (~inside).any():
            _, distance, _ = trimesh.proximity.closest_point(model.mesh, points[~inside])
            worst = max(worst, float(distance.max()))
    return worst


@pytest.mark.parametrize("name", ["bowl", "mug", "cup", "torus"])
def test_merged_pieces_are_fewer_cover_the_mesh_and_reach_at_most_the_fill_outside_it(builtin_objects, name):
    config = DecompositionConfig()
    model = builtin_objects.model(name, 0.75)
    pieces = collision_parts(builtin_objects, model, config)
    parts = collision_parts(builtin_objects, model, config.with_updates(builtin_pieces="parts"))
    assert len(parts) == len(model.convex_parts)
    assert len(pieces) < 0.75 * len(parts)
    assert outside_pieces_m(model.vertices, pieces) <= 1e-6  # the mesh carries float32 precision (manifold3d)
    fill = config.merge_fill_m * model.scale
    # the fill is measured on samples about 1.5 mm apart (2 mm at scale 1): allow 5 % on top
    assert _reach_outside_m(model, pieces) <= 1.05 * fill


def test_the_same_object_at_another_scale_has_the_same_pieces_scaled(builtin_objects):
    config = DecompositionConfig()
    half = collision_parts(builtin_objects, builtin_objects.model("mug", 0.5), config)
    whole = collision_parts(builtin_objects, builtin_objects.model("mug", 1.0), config)
    assert len(half) == len(whole)
    assert all(np.allclose(h, 0.5 * w, atol=1e-9) for h, w in zip(half, whole))


def _box(lo, hi) -> np.ndarray:
    return np.array([[hi[i] if (k >> i) & 1 else lo[i] for i in range(3)] for k in range(8)], dtype=np.float64)


def test_two_boxes_sharing_a_face_merge_into_one_box_and_an_l_does_not():
    side_by_side = merge_convex_parts([_box((0, 0, 0), (0.05, 0.02, 0.01)), _box((0.05, 0, 0), (0.08, 0.02, 0.01))], 0.0, 0.002)
    assert len(side_by_side) == 1
    assert ConvexHull(side_by_side[0]).volume == pytest.approx(0.08 * 0.02 * 0.01, rel=1e-9)
    # an L of two 50 x 10 mm bars: their hull fills the corner by far more than 1 mm
    ell = merge_convex_parts([_box((0, 0, 0), (0.05, 0.01, 0.01)), _box((0, 0.01, 0), (0.01, 0.05, 0.01))], 0.001, 0.002)
    assert len(ell) == 2


def _ring_segment(r_in: float, r_out: float, a0: float, a1: float, height: float) -> np.ndarray:
    return np.array([(r * math.cos(a), r * math.sin(a), z) for r in (r_in, r_out) for a in (a0, a1) for z in (0.0, height)])


def test_two_wall_segments_merge_exactly_when_the_chord_fill_is_allowed():
    """Two segments of a thick-walled ring, each spanning α: their hull's inner face is the chord over 2α, which
    lies r_in cos(α/2) (1 - cos α) inside the two inner faces where they meet."""
    r_in, alpha = 0.04, math.radians(10.0)
    fill = r_in * math.cos(alpha / 2) * (1 - math.cos(alpha))  # 0.608 mm
    parts = [_ring_segment(r_in, r_in + 0.004, 0.0, alpha, 0.05), _ring_segment(r_in, r_in + 0.004, alpha, 2 * alpha, 0.05)]
    assert len(merge_convex_parts(parts, 1.02 * fill, 0.002)) == 1
    assert len(merge_convex_parts(parts, 0.98 * fill, 0.002)) == 2


def test_merged_pieces_are_cached_and_read_back(builtin_objects, tmp_path, monkeypatch):
    import biggrasp.objects.piece_merge as piece_merge

    model = builtin_objects.model("cup", 1.0)
    first = builtin_pieces(model, DecompositionConfig(), tmp_path)
    assert len(list((tmp_path / "collision").glob("merged-*.npz"))) == 1

    def refuse(*args, **kwargs):
        raise AssertionError("merged again instead of read from the cache")

    monkeypatch.setattr(piece_merge, "merge_convex_parts", refuse)
    again = builtin_pieces(model, DecompositionConfig(), tmp_path)
    assert len(again) == len(first) and all(np.array_equal(a, b) for a, b in zip(again, first))
    other = builtin_pieces(model, DecompositionConfig(builtin_pieces="parts"), tmp_path)  # no merge, no cache
    assert len(other) == len(model.convex_parts)


def test_coacd_cache_keys_do_not_depend_on_the_builtin_settings():
    mesh = trimesh.creation.box((0.05, 0.04, 0.03))
    assert DecompositionConfig().cache_key(mesh) == DecompositionConfig(builtin_pieces="parts", merge_fill_m=0.002).cache_key(mesh)


def test_a_dataset_made_with_other_collision_pieces_is_refused(tmp_path, registry, monkeypatch):
    from biggrasp.data.generate import plan_dataset
    from biggrasp.pipeline import PipelineConfig

    monkeypatch.setenv("BIGGRASP_CACHE_DIR", str(tmp_path / "cache"))
    config = PipelineConfig.parse({"clutter": {"min_objects": 2, "max_objects": 3}})

    def plan(pipeline):
        return plan_dataset(tmp_path / "ds", num_scenes=2, grippers=["chameleon_dhef"], pipeline=pipeline, base_seed=0, scenes_per_shard=2, registry=registry)

    layout = plan(config)
    assert layout.pipeline["settle"]["decomposition"]["builtin_pieces"] == "merged-1"
    parts = config.with_updates(settle={"decomposition": {"builtin_pieces": "parts"}})
    with pytest.raises(DatasetError, match=r"builtin_pieces"):
        plan(parts)
    # a dataset written before the pieces were merged records no such field: refused as well
    path = tmp_path / "ds" / "dataset.json"
    old = json.loads(path.read_text())
    for field in ("builtin_pieces", "merge_fill_m"):
        del old["pipeline"]["settle"]["decomposition"][field]
    path.write_text(json.dumps(old))
    with pytest.raises(DatasetError, match=r"builtin_pieces"):
        plan(config)


def test_a_settled_document_records_the_collision_pieces(registry, pose_cache):
    from biggrasp.pipeline import PipelineConfig, ScenePipeline

    config = PipelineConfig.parse({"objects": {"kind": "builtin", "cache_dir": str(pose_cache)}, "clutter": {"min_objects": 3, "max_objects": 3}})
    scene = ScenePipeline(config, registry).scene(5)
    decomposition = scene.document.settle.parameters["decomposition"]
    assert decomposition["builtin_pieces"] == "merged-1" and decomposition["merge_fill_m"] == 0.001
