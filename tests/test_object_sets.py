"""Object sets (`biggrasp.objects.sets`), their models, stable resting poses and configuration."""

from __future__ import annotations

import hashlib

import json
import logging
import math
from pathlib import Path

import numpy as np
import pytest
import trimesh
import yaml
from pydantic import ValidationError
from scipy.spatial import ConvexHull

from biggrasp.errors import ConfigError, MeshError
from biggrasp.objects.mesh_io import load_mesh
from biggrasp.objects.model import ObjectSource, mesh_fingerprint
from biggrasp.objects.sets import BuiltinObjectSet, MeshFolderObjectSet, ObjectSetConfig
from biggrasp.objects.stable_poses import canonical_stable_poses, stable_poses

MESHES = Path(__file__).resolve().parents[2] / "shared" / "meshes"
DENSITY = 500.0  # ObjectSetConfig's default, kg/m^3
BOX_SIDES_M = (0.05, 0.08, 0.12)  # three different side lengths


@pytest.fixture(autouse=True)
def _no_home_cache(tmp_path, monkeypatch) -> None:
    """No test may write the stable-pose cache under the user's home."""
    monkeypatch.setenv("BIGGRASP_CACHE_DIR", str(tmp_path / "default_cache"))


def builtin(tmp_path: Path, **fields) -> BuiltinObjectSet:
    return BuiltinObjectSet(ObjectSetConfig.parse({"cache_dir": str(tmp_path / "cache"), **fields}))


def folder_set(tmp_path: Path, folder: Path, **fields) -> MeshFolderObjectSet:
    return MeshFolderObjectSet(
        ObjectSetConfig.parse({"kind": "folder", "path": str(folder), "cache_dir": str(tmp_path / "cache"), **fields})
    )


def mesh_folder(tmp_path: Path) -> Path:
    """A folder with a box (OBJ) and a sphere (PLY) in metres, and a file that is not a mesh."""
    folder = tmp_path / "meshes"
    folder.mkdir()
    trimesh.creation.box(extents=BOX_SIDES_M).export(folder / "brick.obj")
    trimesh.creation.icosphere(subdivisions=2, radius=0.03).export(folder / "ball.ply")
    (folder / "notes.txt").write_text("not a mesh\n")
    return folder


def placed(mesh: trimesh.Trimesh, pose: np.ndarray) -> np.ndarray:
    """(V, 3) vertices of `mesh` after the rigid transform `pose`."""
    return mesh.vertices @ pose[:3, :3].T + pose[:3, 3]


def assert_valid_poses(mesh: trimesh.Trimesh, com: np.ndarray, poses: np.ndarray, probs: np.ndarray) -> None:
    """Proper rotations; lowest vertex at z = 0; centre of mass on the z axis, over the resting face."""
    assert poses.shape == (len(probs), 4, 4) and len(probs) > 0
    assert probs.sum() == pytest.approx(1.0, abs=1e-12)
    assert np.all(np.diff(probs) <= 0), "most probable first"
    for pose in poses:
        R = pose[:3, :3]
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0)
        np.testing.assert_array_equal(pose[3], (0.0, 0.0, 0.0, 1.0))
        v = placed(mesh, pose)
        assert abs(v[:, 2].min()) <= 1e-9
        c = R @ com + pose[:3, 3]
        np.testing.assert_allclose(c[:2], 0.0, atol=1e-9)
        assert c[2] > 0.0
        # The resting face: every vertex touching the plane. The centre of mass must project into it.
        support = v[v[:, 2] < 1e-6][:, :2]
        assert len(support) >= 3
        hull = ConvexHull(support)
        assert np.all(hull.equations[:, :2] @ c[:2] + hull.equations[:, 2] <= 1e-9), "centre of mass outside support"


# --------------------------------------------------------------------------------------------
# stable poses
# --------------------------------------------------------------------------------------------


def test_icosahedron_has_20_equally_likely_poses() -> None:
    ico = trimesh.creation.icosahedron()
    poses, probs = canonical_stable_poses(ico, ico.center_mass)
    assert len(poses) == 20
    assert probs.sum() == pytest.approx(1.0)
    np.testing.assert_allclose(probs, 1 / 20, rtol=1e-9)
    # 20 different resting faces: 20 different down directions in the mesh frame.
    down = poses[:, 2, :3]  # R^T (0, 0, 1) for each pose, rows of R
    assert len(np.unique(np.round(down, 6), axis=0)) == 20


def test_box_has_6_poses_most_probable_on_largest_face() -> None:
    brick = trimesh.creation.box(extents=BOX_SIDES_M)
    poses, probs = canonical_stable_poses(brick, brick.center_mass)
    assert len(poses) == 6
    assert probs.sum() == pytest.approx(1.0)
    heights = sorted(round(float(np.ptp(placed(brick, p)[:, 2])), 9) for p in poses)
    assert heights == sorted(2 * list(BOX_SIDES_M))  # each face once, in two opposite poses per side
    top = placed(brick, poses[0])
    assert np.ptp(top[:, 2]) == pytest.approx(min(BOX_SIDES_M))  # lies on the 80 x 120 mm face
    assert ConvexHull(top[top[:, 2] < 1e-6][:, :2]).volume == pytest.approx(BOX_SIDES_M[1] * BOX_SIDES_M[2])
    # Opposite faces are equally likely; the larger the face, the likelier.
    np.testing.assert_allclose(probs[0::2], probs[1::2])
    assert probs[0] > probs[2] > probs[4]


@pytest.mark.parametrize(
    "name, make",
    [
        ("icosahedron", trimesh.creation.icosahedron),
        ("box", lambda: trimesh.creation.box(extents=BOX_SIDES_M)),
        ("offset_box", lambda: trimesh.creation.box(extents=BOX_SIDES_M).apply_translation((0.3, -0.2, 0.1))),
        ("cylinder", lambda: trimesh.creation.cylinder(radius=0.03, height=0.1, sections=24)),
        ("capsule", lambda: trimesh.creation.capsule(height=0.08, radius=0.02, count=(12, 12))),
    ],
)
def test_every_pose_rests_on_the_plane_with_com_over_support(name, make) -> None:
    mesh = make()
    poses, probs = canonical_stable_poses(mesh, mesh.center_mass)
    assert_valid_poses(mesh, mesh.center_mass, poses, probs)


def test_off_centre_mass_changes_the_poses_and_stays_supported() -> None:
    # A cube weighted towards one face rests on that face most often.
    cube = trimesh.creation.box(extents=(0.06, 0.06, 0.06))
    com = np.array([0.0, 0.0, -0.025])
    poses, probs = canonical_stable_poses(cube, com)
    assert_valid_poses(cube, com, poses, probs)
    assert (poses[0][:3, :3] @ com + poses[0][:3, 3])[2] == pytest.approx(0.005)


def test_cache_written_under_mesh_and_mass_centre_sha(tmp_path) -> None:
    brick = trimesh.creation.box(extents=BOX_SIDES_M)
    poses, probs = stable_poses(brick, brick.center_mass, 1.0, tmp_path)
    key = hashlib.sha256(mesh_fingerprint(brick).encode() + np.asarray(brick.center_mass, dtype=np.float64).tobytes())
    path = tmp_path / "stable_poses" / f"{key.hexdigest()}.npz"
    assert sorted(p.name for p in (tmp_path / "stable_poses").iterdir()) == [path.name]
    with np.load(path) as data:
        np.testing.assert_array_equal(data["poses"], poses)
        np.testing.assert_array_equal(data["probabilities"], probs)
    assert path.stat().st_mode & 0o777 == 0o644


def test_cache_entry_depends_on_the_mass_centre(tmp_path) -> None:
    brick = trimesh.creation.box(extents=BOX_SIDES_M)
    stable_poses(brick, brick.center_mass, 1.0, tmp_path)
    stable_poses(brick, brick.center_mass + np.array([0.001, 0.0, 0.0]), 1.0, tmp_path)
    assert len(list((tmp_path / "stable_poses").iterdir())) == 2


def test_cache_is_reused_not_recomputed(tmp_path, monkeypatch) -> None:
    brick = trimesh.creation.box(extents=BOX_SIDES_M)
    first = stable_poses(brick, brick.center_mass, 1.0, tmp_path)

    def refuse(*args, **kwargs):
        raise AssertionError("stable poses recomputed although cached")

    monkeypatch.setattr(trimesh.poses, "compute_stable_poses", refuse)
    again = stable_poses(brick.copy(), brick.center_mass, 1.0, tmp_path)  # same geometry, another object
    np.testing.assert_array_equal(again[0], first[0])
    np.testing.assert_array_equal(again[1], first[1])


@pytest.mark.parametrize("damage", ["garbage", "truncated", "wrong_keys"])
def test_corrupt_cache_is_recomputed_with_a_warning(tmp_path, caplog, damage) -> None:
    brick = trimesh.creation.box(extents=BOX_SIDES_M)
    fresh = canonical_stable_poses(brick, brick.center_mass)
    stable_poses(brick, brick.center_mass, 1.0, tmp_path)
    (path,) = (tmp_path / "stable_poses").iterdir()
    if damage == "garbage":
        path.write_bytes(b"this is not an npz archive")
    elif damage == "truncated":
        path.write_bytes(path.read_bytes()[:100])
    else:
        np.savez(path, something_else=np.zeros(3))
    caplog.set_level(logging.WARNING, logger="biggrasp.objects.stable_poses")
    poses, probs = stable_poses(brick, brick.center_mass, 1.0, tmp_path)
    np.testing.assert_array_equal(poses, fresh[0])
    np.testing.assert_array_equal(probs, fresh[1])
    (message,) = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert str(path) in message and "recomputing" in message
    with np.load(path) as data:  # rewritten whole
        np.testing.assert_array_equal(data["poses"], fresh[0])
    assert [p.name for p in path.parent.iterdir()] == [path.name]  # no temporary files left


def test_no_cache_dir_writes_nothing(tmp_path) -> None:
    brick = trimesh.creation.box(extents=BOX_SIDES_M)
    poses, _ = stable_poses(brick, brick.center_mass, 1.0, None)
    assert len(poses) == 6
    assert not (tmp_path / "default_cache").exists()


def test_scaled_poses_are_unscaled_rotations_with_scaled_translations(tmp_path) -> None:
    objects = builtin(tmp_path)
    one, half = objects.model("mug", 1.0), objects.model("mug", 0.5)
    np.testing.assert_array_equal(half.stable_probabilities, one.stable_probabilities)
    np.testing.assert_array_equal(half.stable_poses[:, :3, :3], one.stable_poses[:, :3, :3])
    np.testing.assert_allclose(half.stable_poses[:, :3, 3], 0.5 * one.stable_poses[:, :3, 3], rtol=0, atol=1e-15)
    assert_valid_poses(half.mesh, half.centre_of_mass, half.stable_poses, half.stable_probabilities)
    # One cache entry (the unscaled mesh) serves both scales.
    assert len(list((tmp_path / "cache" / "stable_poses").iterdir())) == 1


@pytest.mark.slow
@pytest.mark.parametrize("name", ["apple", "banana", "bowl", "clamp", "drill", "mug", "spatula", "torus", "wrench"])
def test_builtin_model_poses_rest_on_the_plane(tmp_path, name) -> None:
    model = builtin(tmp_path).model(name, 1.0)
    assert_valid_poses(model.mesh, model.centre_of_mass, model.stable_poses, model.stable_probabilities)


def shared_mesh_files() -> list:
    files = sorted(MESHES.glob("*/*.obj"))
    if not files:
        return [pytest.param(None, marks=pytest.mark.skip(reason=f"shared meshes not found under {MESHES}"))]
    return [pytest.param(f, id=f.stem) for f in files]


@pytest.mark.slow
@pytest.mark.parametrize("path", shared_mesh_files())
def test_shared_mesh_poses_rest_on_the_plane(path) -> None:
    mesh = load_mesh(path)
    poses, probs = canonical_stable_poses(mesh, mesh.center_mass)
    assert_valid_poses(mesh, mesh.center_mass, poses, probs)


# --------------------------------------------------------------------------------------------
# built-in object set
# --------------------------------------------------------------------------------------------


def test_builtin_set_lists_at_least_15_objects(tmp_path) -> None:
    names = builtin(tmp_path).keys()
    assert len(names) == len(set(names)) >= 15
    assert {"box", "can", "mug"} <= set(names)


def test_builtin_names_select_objects(tmp_path) -> None:
    assert builtin(tmp_path, names=["mug", "can"]).keys() == ("mug", "can")


def test_unknown_builtin_name_lists_available(tmp_path) -> None:
    objects = builtin(tmp_path, names=["nope"])
    with pytest.raises(ConfigError) as info:
        objects.keys()
    message = str(info.value)
    assert "'nope'" in message and "available" in message
    assert all(name in message for name in builtin(tmp_path).keys())


def test_box_mass_is_density_times_its_volume(tmp_path) -> None:
    model = builtin(tmp_path).model("box", 0.5)
    length, width, height = 0.19, 0.065, 0.24  # make_box defaults
    assert model.mass_kg == pytest.approx(DENSITY * length * width * height * 0.5**3, rel=1e-6)
    assert model.mass_kg == pytest.approx(DENSITY * model.mesh.volume, rel=1e-12)
    np.testing.assert_allclose(model.mesh.extents, (0.5 * length, 0.5 * width, 0.5 * height), rtol=1e-6)


def test_can_mass_is_density_times_prism_volume(tmp_path) -> None:
    model = builtin(tmp_path).model("can", 0.5)
    r, h, n = 0.5 * 0.033, 0.5 * 0.1, 48  # make_can defaults, scaled
    prism = n / 2 * math.sin(2 * math.pi / n) * r**2 * h
    assert model.mass_kg == pytest.approx(DENSITY * prism, rel=1e-6)


def test_density_sets_the_mass(tmp_path) -> None:
    light = builtin(tmp_path).model("can", 1.0)
    heavy = builtin(tmp_path, density_kg_m3=1000.0).model("can", 1.0)
    assert heavy.density_kg_m3 == 1000.0
    assert heavy.mass_kg == pytest.approx(2 * light.mass_kg, rel=1e-12)


def test_centre_of_mass_is_trimesh_centre_scaled(tmp_path) -> None:
    objects = builtin(tmp_path)
    one, half = objects.model("mug", 1.0), objects.model("mug", 0.5)
    np.testing.assert_allclose(one.centre_of_mass, one.mesh.center_mass, atol=1e-12)
    np.testing.assert_allclose(half.centre_of_mass, 0.5 * one.mesh.center_mass, atol=1e-12)
    np.testing.assert_allclose(half.centre_of_mass, half.mesh.center_mass, atol=1e-9)


def test_half_scale_has_one_eighth_the_mass(tmp_path) -> None:
    objects = builtin(tmp_path)
    one, half = objects.model("mug", 1.0), objects.model("mug", 0.5)
    assert half.mass_kg == pytest.approx(one.mass_kg / 8, rel=1e-9)
    np.testing.assert_allclose(half.mesh.extents, 0.5 * one.mesh.extents, rtol=1e-12)
    assert len(half.convex_parts) == len(one.convex_parts) > 1
    np.testing.assert_allclose(half.convex_parts[0].vertices, 0.5 * one.convex_parts[0].vertices, rtol=1e-12)


def test_models_are_memoised(tmp_path) -> None:
    objects = builtin(tmp_path)
    model = objects.model("can", 0.5)
    assert objects.model("can", 0.5) is model
    assert objects.load(ObjectSource(object_set="builtin", key="can"), 0.5) is model
    assert objects.model("can", 1.0) is not model


def test_recipe_params_build_a_different_object(tmp_path) -> None:
    objects = builtin(tmp_path)
    tall = objects.load(ObjectSource(object_set="builtin", key="box", params={"height_m": 0.3}), 1.0)
    assert tall.mesh.extents[2] == pytest.approx(0.3)
    assert tall is not objects.model("box", 1.0)


def test_source_of_another_kind_is_refused(tmp_path) -> None:
    with pytest.raises(ConfigError, match="'builtin' cannot load an object of set 'folder'"):
        builtin(tmp_path).load(ObjectSource(object_set="folder", key="mug.obj"), 1.0)


def test_non_positive_scale_is_refused(tmp_path) -> None:
    with pytest.raises(ConfigError, match="scale must be > 0"):
        builtin(tmp_path).model("can", 0.0)


def test_bad_recipe_parameter_is_a_config_error(tmp_path) -> None:
    with pytest.raises(ConfigError, match="'can'.*radius_m"):
        builtin(tmp_path).load(ObjectSource(object_set="builtin", key="can", params={"radius_m": -1.0}), 1.0)


def test_describe_is_json_ready(tmp_path) -> None:
    summary = builtin(tmp_path).model("can", 0.5).describe()
    assert json.loads(json.dumps(summary)) == summary
    assert summary["name"] == "can" and summary["scale"] == 0.5 and summary["stable_poses"] > 0


# --------------------------------------------------------------------------------------------
# mesh-folder object set
# --------------------------------------------------------------------------------------------


def test_folder_set_lists_mesh_stems(tmp_path) -> None:
    objects = folder_set(tmp_path, mesh_folder(tmp_path))
    assert objects.keys() == ("ball", "brick")


def test_folder_model_has_file_mesh_and_mass(tmp_path) -> None:
    objects = folder_set(tmp_path, mesh_folder(tmp_path))
    model = objects.model("brick", 0.5)
    assert model.name == "brick" and model.convex_parts == ()
    assert model.mass_kg == pytest.approx(DENSITY * math.prod(BOX_SIDES_M) / 8, rel=1e-9)
    assert model.source.sha256 is not None and Path(model.source.key).name == "brick.obj"
    assert len(model.stable_poses) == 6


def test_folder_names_select_and_unknown_is_refused(tmp_path) -> None:
    folder = mesh_folder(tmp_path)
    assert folder_set(tmp_path, folder, names=["brick"]).keys() == ("brick",)
    with pytest.raises(ConfigError, match=r"\['mug'\]"):
        folder_set(tmp_path, folder, names=["mug"]).keys()


def test_missing_folder_is_refused(tmp_path) -> None:
    missing = tmp_path / "no_such_folder"
    with pytest.raises(ConfigError, match="does not exist") as info:
        folder_set(tmp_path, missing)
    assert str(missing) in str(info.value)


def test_folder_without_meshes_is_refused(tmp_path) -> None:
    empty = tmp_path / "empty"
    empty.mkdir()
    (empty / "readme.txt").write_text("no meshes here\n")
    with pytest.raises(ConfigError, match="holds no") as info:
        folder_set(tmp_path, empty)
    assert str(empty) in str(info.value)


def test_a_link_to_a_mesh_that_is_gone_is_refused_not_left_out(tmp_path, capsys) -> None:
    from biggrasp.cli.main import run

    folder = mesh_folder(tmp_path)
    assert folder_set(tmp_path, folder).keys()
    (folder / "mug.stl").symlink_to(tmp_path / "moved" / "mug.stl")
    with pytest.raises(MeshError, match=f"mug.stl: a link to {tmp_path / 'moved' / 'mug.stl'}, which does not exist"):
        folder_set(tmp_path, folder)
    assert run(["scene", "--out", str(tmp_path / "s.json"), "--objects", str(folder), "--settle", "none"]) == 2
    err = capsys.readouterr().err
    assert err.count("error:") == 1 and "mug.stl: a link to" in err and not (tmp_path / "s.json").exists()


def test_folder_files_sharing_a_name_are_refused_when_drawn(tmp_path) -> None:
    folder = mesh_folder(tmp_path)
    trimesh.creation.box(extents=(0.02, 0.02, 0.02)).export(folder / "brick.stl")
    objects = folder_set(tmp_path, folder)
    for draw in (objects.keys, lambda: objects.source("brick")):
        with pytest.raises(ConfigError, match="share a name") as info:
            draw()
        assert "brick.obj" in str(info.value) and "brick.stl" in str(info.value)


def test_a_file_is_loaded_by_path_despite_a_namesake(tmp_path) -> None:
    """`grasp --mesh d/brick.stl` must not fail because d/brick.obj exists too."""
    from biggrasp.files import file_sha256
    from biggrasp.objects.model import ObjectSource

    folder = mesh_folder(tmp_path)
    stl = folder / "brick.stl"
    trimesh.creation.box(extents=(0.02, 0.03, 0.04)).export(stl)
    model = folder_set(tmp_path, folder).load(ObjectSource(object_set="folder", key=str(stl), sha256=file_sha256(stl)), 1.0)
    assert np.allclose(sorted(model.mesh.extents), (0.02, 0.03, 0.04))


def test_changed_file_is_refused(tmp_path) -> None:
    folder = mesh_folder(tmp_path)
    source = folder_set(tmp_path, folder).source("brick")
    trimesh.creation.box(extents=(0.05, 0.08, 0.13)).export(folder / "brick.obj")
    with pytest.raises(MeshError, match="changed") as info:
        folder_set(tmp_path, folder).load(source, 1.0)
    assert "brick.obj" in str(info.value)


def test_deleted_file_is_refused(tmp_path) -> None:
    folder = mesh_folder(tmp_path)
    source = folder_set(tmp_path, folder).source("ball")
    (folder / "ball.ply").unlink()
    with pytest.raises(MeshError, match="no longer exists"):
        folder_set(tmp_path, tmp_path / "meshes").load(source, 1.0)


def test_folder_set_refuses_builtin_source(tmp_path) -> None:
    with pytest.raises(ConfigError, match="'folder' cannot load an object of set 'builtin'"):
        folder_set(tmp_path, mesh_folder(tmp_path)).load(ObjectSource(object_set="builtin", key="can"), 1.0)


def test_shared_mesh_folder_model_matches_manifest(tmp_path) -> None:
    manifest = MESHES / "manifest.json"
    if not manifest.is_file():
        pytest.skip(f"shared meshes not found: no {manifest}")
    entry = next(e for e in json.loads(manifest.read_text()) if e["name"] == "bar_clamp")
    model = folder_set(tmp_path, MESHES / "adversarial", names=["bar_clamp"]).model("bar_clamp", 0.75)
    assert model.source.sha256 == entry["sha256"]
    assert model.mass_kg == pytest.approx(DENSITY * entry["volume_m3"] * 0.75**3, rel=0.01)
    assert_valid_poses(model.mesh, model.centre_of_mass, model.stable_poses, model.stable_probabilities)


# --------------------------------------------------------------------------------------------
# configuration
# --------------------------------------------------------------------------------------------


def test_defaults_are_the_paper_scales() -> None:
    config = ObjectSetConfig.parse({})
    assert config.kind == "builtin" and config.scales == (0.5, 0.75, 1.0)


@pytest.mark.parametrize("scales", [[0], [0.5, 11.0], [-1.0]])
def test_scale_out_of_range_names_field_and_range(scales) -> None:
    with pytest.raises(ConfigError) as info:
        ObjectSetConfig.parse({"scales": scales})
    message = str(info.value)
    assert "ObjectSetConfig.scales" in message and "[0.05, 10]" in message


def test_empty_scales_are_refused() -> None:
    with pytest.raises(ConfigError, match="scales"):
        ObjectSetConfig.parse({"scales": []})


def test_density_out_of_range_names_field() -> None:
    with pytest.raises(ConfigError, match="density_kg_m3.*greater than 1"):
        ObjectSetConfig.parse({"density_kg_m3": 0})


def test_unknown_key_is_named() -> None:
    with pytest.raises(ConfigError, match="ObjectSetConfig.colour: Extra inputs are not permitted"):
        ObjectSetConfig.parse({"colour": "red"})


def test_folder_kind_needs_a_path() -> None:
    with pytest.raises(ConfigError, match="kind 'folder' needs a path"):
        ObjectSetConfig.parse({"kind": "folder"})


def test_config_is_immutable() -> None:
    config = ObjectSetConfig.parse({})
    with pytest.raises(ValidationError, match="frozen"):
        config.kind = "folder"  # type: ignore[misc]


FULL = {
    "kind": "folder",
    "path": "/data/meshes",
    "names": ["025_mug", "bar_clamp"],
    "scales": [0.5, 1.0],
    "density_kg_m3": 700.0,
    "cache_dir": "/data/cache",
}


@pytest.mark.parametrize("suffix", [".yaml", ".yml", ".json"])
def test_from_file_round_trips(tmp_path, suffix) -> None:
    config = ObjectSetConfig.parse(FULL)
    path = tmp_path / f"objects{suffix}"
    dumped = config.model_dump(mode="json")
    path.write_text(json.dumps(dumped) if suffix == ".json" else yaml.safe_dump(dumped))
    loaded = ObjectSetConfig.from_file(path)
    assert loaded == config
    assert loaded.path == Path("/data/meshes") and loaded.names == ("025_mug", "bar_clamp")


def test_bad_yaml_names_the_file(tmp_path) -> None:
    path = tmp_path / "broken.yaml"
    path.write_text("scales: [0.5, 1.0\nkind: builtin\n")
    with pytest.raises(ConfigError, match="not valid YAML") as info:
        ObjectSetConfig.from_file(path)
    assert str(path) in str(info.value)


def test_bad_json_names_the_file(tmp_path) -> None:
    path = tmp_path / "broken.json"
    path.write_text('{"scales": [0.5,')
    with pytest.raises(ConfigError, match="not valid YAML/JSON") as info:
        ObjectSetConfig.from_file(path)
    assert str(path) in str(info.value)


def test_yaml_that_is_not_a_mapping_is_refused(tmp_path) -> None:
    path = tmp_path / "list.yaml"
    path.write_text("- 0.5\n- 1.0\n")
    with pytest.raises(ConfigError, match="expected a mapping"):
        ObjectSetConfig.from_file(path)


def test_invalid_field_in_file_names_file_and_field(tmp_path) -> None:
    path = tmp_path / "objects.yaml"
    path.write_text("scales: [0]\n")
    with pytest.raises(ConfigError) as info:
        ObjectSetConfig.from_file(path)
    assert str(path) in str(info.value) and "scales" in str(info.value)


def test_missing_config_file_is_refused(tmp_path) -> None:
    with pytest.raises(ConfigError, match="cannot read config file"):
        ObjectSetConfig.from_file(tmp_path / "absent.yaml")


@pytest.mark.parametrize("name", ["household", "adversarial"])
def test_named_mesh_collections_resolve_under_the_mesh_root(tmp_path, monkeypatch, name) -> None:
    from biggrasp.pipeline import objects_config

    (tmp_path / name).mkdir()
    monkeypatch.setenv("BIGGRASP_MESH_ROOT", str(tmp_path))
    config = objects_config(name, scales=(1.0,))
    assert config.kind == "folder" and Path(config.path) == (tmp_path / name).resolve()
    assert config.scales == (1.0,)


def test_named_mesh_collection_without_its_folder_says_how_to_point_at_it(tmp_path, monkeypatch) -> None:
    from biggrasp.pipeline import objects_config

    monkeypatch.setenv("BIGGRASP_MESH_ROOT", str(tmp_path))
    with pytest.raises(ConfigError, match=r"household.*BIGGRASP_MESH_ROOT=.*set BIGGRASP_MESH_ROOT"):
        objects_config("household")
    with pytest.raises(ConfigError, match="'builtin', 'household', 'adversarial' or an existing folder"):
        objects_config(str(tmp_path / "nowhere"))


def test_household_defaults_to_the_shared_meshes_beside_the_checkout(shared_meshes, monkeypatch) -> None:
    from biggrasp.pipeline import objects_config

    monkeypatch.delenv("BIGGRASP_MESH_ROOT", raising=False)
    monkeypatch.chdir(Path(__file__).resolve().parents[1])  # the checkout, beside ../shared
    config = objects_config("household")
    assert Path(config.path) == (shared_meshes / "household").resolve()
    assert len(MeshFolderObjectSet(config).keys()) == 29
