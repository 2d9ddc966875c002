"""Settling dropped piles with PhysX: at rest under other solver settings, no interpenetration, determinism,
the collapse of a pile built to fall, what the document records, collision models and their cache."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
import trimesh

from biggrasp.errors import ConfigError, DatasetError
from biggrasp.scene import SceneDocument, resolve_scene

from piece_checks import outside_pieces_m
from test_clutter import PENETRATION_M, _pair_penetration, _surface_points, _world_mesh

MOVED_M = 0.005  # the "moved": more than 5 mm in 2 s
PERTURBED = [{"timestep_s": 1.0 / 500.0}, {"friction": 0.5}, {"friction": 0.7}]  # another dt, friction -0.1 and +0.1
STRICT = {"contact_offset_m": 0.004, "sleep_threshold_m2_s2": 1.0e-5}  # and, always, contacts at 4 mm and no sleep above 4.5 mm/s


@pytest.fixture(scope="module")
def pipelines(registry, pose_cache):
    """(settling pipeline, drop-only pipeline) of the default s1 built-in scenes."""
    from biggrasp.pipeline import PipelineConfig, ScenePipeline

    objects = {"kind": "builtin", "cache_dir": str(pose_cache)}
    settled = ScenePipeline(PipelineConfig.parse({"objects": objects}), registry)
    dropped = ScenePipeline(PipelineConfig.parse({"objects": objects, "settle": {"engine": "none"}}), registry)
    return settled, dropped


@pytest.fixture(scope="module")
def settled_scenes(pipelines):
    return [pipelines[0].scene(seed) for seed in (0, 1)]


def _moved_share(pipeline, scenes, changes) -> tuple[int, int]:
    from biggrasp.scene.settle import resimulate

    moved = total = 0
    for sc in scenes:
        motion = resimulate(sc, pipeline.config.settle.with_updates(**STRICT, **changes), pipeline.collision_parts, 2.0)
        moved += int((motion["displacement_m"] > MOVED_M).sum())
        total += len(sc.models)
    return moved, total


@pytest.mark.parametrize("changes", PERTURBED, ids=["dt_1_500", "friction_0.5", "friction_0.7"])
def test_settled_piles_stay_at_rest_under_perturbed_solver_settings(pipelines, settled_scenes, changes):
    moved, total = _moved_share(pipelines[0], settled_scenes, changes)
    assert total >= 10
    assert moved <= 0.1 * total, f"{moved} of {total} objects moved more than 5 mm in 2 s"


def test_the_rest_check_sees_dropped_piles_collapse(pipelines):
    """Control: the same check on the unsettled drops of the same seeds finds most upper objects moving."""
    dropped = [pipelines[1].scene(seed) for seed in (0, 1)]
    moved, total = _moved_share(pipelines[0], dropped, PERTURBED[0])
    assert moved >= 0.3 * total, f"only {moved} of {total} dropped objects moved"


def _check_on_table_without_interpenetration(scenes, samples: int) -> None:
    """True meshes (not collision pieces): no pair deeper than 1 mm inside each other, all on the table."""
    for sc in scenes:
        meshes = [_world_mesh(sc, i) for i in range(len(sc.models))]
        points = [_surface_points(m, samples, seed=i) for i, m in enumerate(meshes)]
        worst = 0.0
        for i, a in enumerate(meshes):
            for j, b in enumerate(meshes):
                if i != j and not (np.any(a.bounds[1] < b.bounds[0] - 1e-3) or np.any(b.bounds[1] < a.bounds[0] - 1e-3)):
                    worst = max(worst, _pair_penetration(a, b, points[i]))
        assert worst <= PENETRATION_M, f"seed {sc.document.seed}: {worst * 1000:.3f} mm"
        half = sc.table_size_m / 2
        for m in meshes:
            assert np.abs(m.vertices[:, :2]).max() <= half
            assert m.vertices[:, 2].min() >= -PENETRATION_M


def test_settled_piles_do_not_interpenetrate_and_stay_on_the_table(settled_scenes):
    _check_on_table_without_interpenetration(settled_scenes, 1500)


def test_same_seed_gives_the_same_settled_document_bit_for_bit(registry, pose_cache, settled_scenes):
    from biggrasp.pipeline import PipelineConfig, ScenePipeline

    fresh = ScenePipeline(PipelineConfig.parse({"objects": {"kind": "builtin", "cache_dir": str(pose_cache)}}), registry)
    assert fresh.scene(1).document.to_json() == settled_scenes[1].document.to_json()


def test_settled_document_records_poses_displacements_engine_and_removals(pipelines, settled_scenes):
    for sc in settled_scenes:
        doc = sc.document
        drop = pipelines[1].scene(doc.seed).document
        record = doc.settle
        assert record.engine == "physx" and record.engine_version.startswith("sapien 3.0.3")
        assert record.parameters == pipelines[0].config.settle.model_dump(mode="json")
        assert 0.0 < record.simulated_s <= record.parameters["max_duration_s"] + record.parameters["timestep_s"]
        assert record.at_rest or record.simulated_s >= record.parameters["max_duration_s"]
        kept = [o.settling.drop_id for o in doc.objects]
        gone = [r.drop_id for r in record.removed]
        assert sorted(kept + gone) == [o.id for o in drop.objects]  # every dropped object kept or removed, once
        assert [o.id for o in doc.objects] == list(range(1, len(doc.objects) + 1))  # renumbered for the renderer
        by_drop = {o.id: o for o in drop.objects}
        for obj in doc.objects:
            before = by_drop[obj.settling.drop_id]
            assert (obj.name, obj.source, obj.scale, obj.mass_kg) == (before.name, before.source, before.scale, before.mass_kg)
            moved = np.linalg.norm(np.subtract(obj.centre_of_mass_m, before.centre_of_mass_m))
            assert obj.settling.displacement_m == pytest.approx(moved, abs=1e-9)
        layer = {0: 0, **{o.id: o.layer for o in doc.objects}}
        for obj in doc.objects:
            assert all(s < obj.id for s in obj.supported_by)  # ordered by layer: supports come first
            assert obj.layer == 1 + max((layer[s] for s in obj.supported_by), default=0)
        assert any(o.settling.displacement_m > MOVED_M for o in doc.objects)  # the piles did move


def test_settled_document_round_trip_reproduces_the_render(tmp_path, pipelines, settled_scenes, registry):
    sc = settled_scenes[0]
    loaded = SceneDocument.load(sc.document.save(tmp_path / "scene.json"))
    assert loaded == sc.document
    rebuilt = resolve_scene(loaded, registry)
    a, b = pipelines[0].render(sc), pipelines[0].render(rebuilt)
    assert np.array_equal(a.depth, b.depth) and np.array_equal(a.object_ids, b.object_ids)
    assert set(np.unique(a.object_ids)) <= set(range(len(sc.models) + 1))


def _two_object_scene(registry, pose_cache, lower: str, upper: str, offset_m: float):
    """`upper` dropped onto the top of `lower` (both scale 1, in their likeliest resting pose), `offset_m` off centre."""
    from biggrasp.objects.sets import ObjectSetConfig
    from biggrasp.scene.document import PlacedObject
    from biggrasp.scene.scene import Scene

    config = ObjectSetConfig.parse({"kind": "builtin", "cache_dir": str(pose_cache)})
    objects = registry.object_set("builtin").factory(config)
    models = (objects.model(lower, 1.0), objects.model(upper, 1.0))
    placed, z = [], 0.0002
    for i, model in enumerate(models):
        T = model.stable_poses[0].copy()
        T[:3, 3] += (offset_m * i, 0.0, z)
        top = (model.vertices @ T[:3, :3].T + T[:3, 3])[:, 2].max()
        placed.append(PlacedObject(id=i + 1, name=model.name, source=model.source, scale=1.0, pose=T.tolist(), mass_kg=model.mass_kg,
                                   centre_of_mass_m=(T[:3, :3] @ model.centre_of_mass + T[:3, 3]).tolist(), layer=i + 1, supported_by=[i]))
        z = top + 0.0002
    document = SceneDocument(generator="test", seed=0, table_size_m=0.35, object_set=config.model_dump(mode="json"), generator_config={}, objects=placed)
    return Scene(document=document, models=models), objects


def test_a_box_on_a_sphere_ends_on_the_table(registry, pose_cache):
    from biggrasp.objects.collision import DecompositionConfig, collision_parts
    from biggrasp.scene.settle import SettleConfig, settle_scene

    scene, objects = _two_object_scene(registry, pose_cache, "ball", "cube", 0.003)
    settled = settle_scene(scene, SettleConfig(), lambda m: collision_parts(objects, m, DecompositionConfig()))
    cube = next(o for o in settled.document.objects if o.name == "cube")
    model = settled.models[settled.document.objects.index(cube)]
    lowest = (model.vertices @ cube.T[:3, :3].T + cube.T[:3, 3])[:, 2].min()
    assert settled.document.settle.at_rest
    assert 0 in cube.supported_by and cube.layer == 1
    assert -PENETRATION_M <= lowest <= 0.001
    assert cube.settling.displacement_m > 0.02  # it fell at least the 3.3 cm radius of the ball


def test_a_cube_on_a_cube_stays_where_it_was_put(registry, pose_cache):
    """The converse: a stable stack barely moves, and keeps its layers and support."""
    from biggrasp.objects.collision import DecompositionConfig, collision_parts
    from biggrasp.scene.settle import SettleConfig, settle_scene

    scene, objects = _two_object_scene(registry, pose_cache, "cube", "cube", 0.003)
    settled = settle_scene(scene, SettleConfig(), lambda m: collision_parts(objects, m, DecompositionConfig()))
    doc = settled.document
    assert [o.settling.drop_id for o in doc.objects] == [1, 2] and doc.settle.removed == []
    assert (doc.objects[0].supported_by, doc.objects[1].supported_by, doc.objects[1].layer) == ([0], [1], 2)
    assert max(o.settling.displacement_m for o in doc.objects) < 0.0005


def test_bodies_get_the_mass_mass_centre_and_inertia_of_the_mesh(registry, pose_cache):
    import sapien
    from sapien import physx

    from biggrasp.objects.collision import DecompositionConfig, collision_parts
    from biggrasp.scene.settle import SettleConfig, _Body, _physx_scene

    scene, objects = _two_object_scene(registry, pose_cache, "mug", "hammer", 0.0)
    config = SettleConfig()
    material = physx.PhysxMaterial(config.friction, config.friction, config.restitution)
    world = _physx_scene(0.35, config, material)
    for obj, model in zip(scene.document.objects, scene.models):
        body = _Body(world, obj, model, collision_parts(objects, model, DecompositionConfig()), material, config).body
        mesh = model.mesh.copy()
        mesh.density = model.density_kg_m3
        assert body.mass == pytest.approx(model.mass_kg, rel=1e-6)
        pose = body.cmass_local_pose
        assert np.allclose(pose.p, model.centre_of_mass, atol=1e-7)
        R = sapien.Pose(q=pose.q).to_transformation_matrix()[:3, :3]
        assert np.allclose(R @ np.diag(body.inertia) @ R.T, mesh.moment_inertia, rtol=1e-4, atol=1e-5 * np.abs(mesh.moment_inertia).max())


def test_enclosing_hull_has_few_vertices_and_contains_every_point():
    from biggrasp.objects.collision import PHYSX_MAX_HULL_VERTICES, enclosing_hull

    sphere = trimesh.creation.icosphere(subdivisions=3, radius=0.03)  # 642 vertices
    hull = enclosing_hull(sphere.vertices)
    assert len(hull) <= PHYSX_MAX_HULL_VERTICES
    from scipy.spatial import ConvexHull

    planes = ConvexHull(hull).equations
    assert (sphere.vertices @ planes[:, :3].T + planes[:, 3] <= 1e-12).all()  # every point inside every face
    assert ConvexHull(hull).volume < 1.08 * sphere.volume  # a little larger (2 % in radius here), not a bounding box
    box = trimesh.creation.box((0.02, 0.03, 0.04))
    assert len(enclosing_hull(box.vertices)) == 8  # few vertices: the hull itself


def test_settle_config_errors_name_the_field():
    from biggrasp.pipeline import PipelineConfig

    with pytest.raises(ConfigError, match=r"settle.friction"):
        PipelineConfig.parse({"settle": {"friction": -0.1}})
    with pytest.raises(ConfigError, match=r"settle.engine"):
        PipelineConfig.parse({"settle": {"engine": "bullet"}})
    with pytest.raises(ConfigError, match=r"settle.timestep_s"):
        PipelineConfig.parse({"settle": {"timestep_s": 0.5}})


def test_a_dataset_refuses_a_rerun_with_other_physics(tmp_path, registry, monkeypatch):
    from biggrasp.data.generate import plan_dataset
    from biggrasp.pipeline import PipelineConfig

    monkeypatch.setenv("BIGGRASP_CACHE_DIR", str(tmp_path / "cache"))
    config = PipelineConfig.parse({"clutter": {"min_objects": 2, "max_objects": 3}})
    layout = plan_dataset(tmp_path / "ds", num_scenes=2, grippers=["chameleon_dhef"], pipeline=config, base_seed=0, scenes_per_shard=2, registry=registry)
    assert layout.pipeline["settle"]["friction"] == 0.6
    other = config.with_updates(settle={"friction": 0.5})
    with pytest.raises(DatasetError, match=r"settle.*friction"):
        plan_dataset(tmp_path / "ds", num_scenes=2, grippers=["chameleon_dhef"], pipeline=other, base_seed=0, scenes_per_shard=2, registry=registry)


def _cli(*args, env=None):
    return subprocess.run([sys.executable, "-m", "biggrasp.cli", *args], capture_output=True, text=True, timeout=600, env=env)


def test_scene_command_settles_by_default_and_settle_none_keeps_the_drop(tmp_path):
    made = _cli("scene", "--out", str(tmp_path / "settled.json"), "--seed", "3")
    assert made.returncode == 0, made.stderr
    kept = _cli("scene", "--out", str(tmp_path / "dropped.json"), "--seed", "3", "--settle", "none")
    assert kept.returncode == 0, kept.stderr
    settled, dropped = SceneDocument.load(tmp_path / "settled.json"), SceneDocument.load(tmp_path / "dropped.json")
    assert settled.settle is not None and all(o.settling is not None for o in settled.objects)
    assert dropped.settle is None and all(o.settling is None for o in dropped.objects)
    assert len(settled.objects) + len(settled.settle.removed) == len(dropped.objects)
    bad = _cli("scene", "--out", str(tmp_path / "x.json"), "--settle", "bullet")
    assert bad.returncode == 2 and "settle.engine" in bad.stderr and "Traceback" not in bad.stderr


@pytest.fixture(scope="module")
def l_block_folder(tmp_path_factory):
    """A folder with one small concave mesh (an L of two boxes), so CoACD takes a second or two."""
    folder = tmp_path_factory.mktemp("l_block")
    a = trimesh.creation.box((0.06, 0.02, 0.02))
    b = trimesh.creation.box((0.02, 0.02, 0.05))
    b.apply_translation((-0.02, 0.0, 0.035))
    trimesh.boolean.union([a, b], engine="manifold").export(folder / "l_block.obj")
    return folder


def test_objects_prepare_decomposes_each_mesh_once_into_the_cache(tmp_path, registry, l_block_folder):
    import os

    from biggrasp.objects.collision import DecompositionConfig, missing_decompositions
    from biggrasp.objects.sets import ObjectSetConfig

    objects = registry.object_set("folder").factory(ObjectSetConfig.parse({"kind": "folder", "path": str(l_block_folder), "cache_dir": str(tmp_path / "cache")}))
    assert missing_decompositions(objects, DecompositionConfig()) == ["l_block"]
    halves = [objects.model(key, 0.5) for key in objects.keys()] * 2  # a scene's models: scaled, one twice
    assert missing_decompositions(objects, DecompositionConfig(), halves) == ["l_block"]
    env = {**os.environ, "BIGGRASP_CACHE_DIR": str(tmp_path / "cache")}
    first = _cli("objects", "prepare", "--objects", str(l_block_folder), "--workers", "1", env=env)
    assert first.returncode == 0, first.stderr
    assert "1 meshes, 1 decomposed, 0 already cached" in " ".join(first.stdout.split())
    entries = list((tmp_path / "cache" / "collision").glob("*.npz"))
    assert len(entries) == 1 and missing_decompositions(objects, DecompositionConfig()) == []
    assert missing_decompositions(objects, DecompositionConfig(), halves) == []  # cached at scale 1, used at any
    again = _cli("objects", "prepare", "--objects", str(l_block_folder), "--workers", "1", env=env)
    assert again.returncode == 0 and "0 decomposed, 1 already cached" in " ".join(again.stdout.split())
    builtin = _cli("objects", "prepare", "--objects", "builtin", env=env)
    assert builtin.returncode == 0 and "nothing to decompose" in builtin.stdout


def test_folder_objects_settle_with_their_cached_decomposition(tmp_path, registry, l_block_folder):
    from biggrasp.objects.collision import DecompositionConfig, cache_path, collision_parts
    from biggrasp.pipeline import PipelineConfig, ScenePipeline

    cache = tmp_path / "cache"
    config = PipelineConfig.parse({"objects": {"kind": "folder", "path": str(l_block_folder), "cache_dir": str(cache)},
                                   "clutter": {"min_objects": 4, "max_objects": 4}})
    pipeline = ScenePipeline(config, registry)
    sc = pipeline.scene(0)
    assert sc.document.settle.at_rest and len(sc.document.objects) + len(sc.document.settle.removed) >= 1
    unit = pipeline.object_set.model("l_block", 1.0)
    assert cache_path(unit.mesh, DecompositionConfig(), cache).is_file()
    whole = collision_parts(pipeline.object_set, unit, DecompositionConfig())
    half = collision_parts(pipeline.object_set, pipeline.object_set.model("l_block", 0.5), DecompositionConfig())
    assert len(whole) >= 2 and all(np.allclose(h, 0.5 * w) for h, w in zip(half, whole))  # concave: several pieces, scaled
    assert outside_pieces_m(unit.mesh.vertices, whole) <= 1e-4  # together the pieces cover the mesh
    pieces = trimesh.util.concatenate([trimesh.convex.convex_hull(p) for p in whole])
    assert pieces.bounds[0] == pytest.approx(unit.mesh.bounds[0], abs=2e-3) and pieces.bounds[1] == pytest.approx(unit.mesh.bounds[1], abs=2e-3)


def test_builtin_collision_pieces_cover_their_mesh(registry, pose_cache):
    from biggrasp.objects.collision import DecompositionConfig, collision_parts
    from biggrasp.objects.sets import ObjectSetConfig

    objects = registry.object_set("builtin").factory(ObjectSetConfig.parse({"kind": "builtin", "cache_dir": str(pose_cache)}))
    for key in ("ball", "mug", "bowl", "clamp"):
        model = objects.model(key, 0.75)
        assert outside_pieces_m(model.vertices, collision_parts(objects, model, DecompositionConfig())) <= 1e-6, key


@pytest.mark.slow
def test_household_piles_settle_at_rest_without_interpenetration(registry, pose_cache, shared_meshes):
    """YCB meshes decomposed by CoACD (the cache under $BIGGRASP_CACHE_DIR is filled on first use)."""
    from biggrasp.pipeline import PipelineConfig, ScenePipeline

    config = PipelineConfig.parse({"objects": {"kind": "folder", "path": str(shared_meshes / "household")}})
    pipeline = ScenePipeline(config, registry)
    scenes = [pipeline.scene(seed) for seed in (4, 5)]
    _check_on_table_without_interpenetration(scenes, 800)
    for changes in PERTURBED:
        moved, total = _moved_share(pipeline, scenes, changes)
        assert moved <= 0.15 * total, f"{changes}: {moved} of {total} moved"


@pytest.mark.slow
def test_many_builtin_piles_stay_at_rest_without_interpenetration(registry, pose_cache):
    from biggrasp.pipeline import PipelineConfig, ScenePipeline

    pipeline = ScenePipeline(PipelineConfig.parse({"objects": {"kind": "builtin", "cache_dir": str(pose_cache)}}), registry)
    scenes = [pipeline.scene(seed) for seed in range(10, 20)]
    assert sum(sc.document.settle.at_rest for sc in scenes) >= 6  # the rest reach the 3 s limit with little motion left
    _check_on_table_without_interpenetration(scenes, 800)
    for changes in PERTURBED:
        moved, total = _moved_share(pipeline, scenes, changes)
        assert moved <= 0.1 * total, f"{changes}: {moved} of {total} moved"
