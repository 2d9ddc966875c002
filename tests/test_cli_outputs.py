"""Output paths a command would write wrongly: a picture suffix matplotlib cannot write (found only after the
work), an archive name NumPy would change, an output that is another output or an input of the same command
(which it would overwrite), and an output folder or file that is, lies inside or holds a folder the command
reads (a training run and its dataset). Each is refused up front, in one line naming the option and the file,
and the files already there are left as they were. And a rewrite that fails midway leaves the old file."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from biggrasp.cli.main import run as cli_run
from cli_checks import one_error_line, written_dataset


@pytest.fixture(scope="module")
def scene(tmp_path_factory) -> Path:
    """A small dropped (not settled) built-in scene document."""
    d = tmp_path_factory.mktemp("outputs")
    config = d / "pipeline.json"
    config.write_text(json.dumps({"clutter": {"table_size_m": 0.15, "min_objects": 1, "max_objects": 2},
                                  "camera": {"width_px": 64, "height_px": 64, "focal_px": 140.0}, "settle": {"engine": "none"}}))
    assert cli_run(["scene", "--out", str(d / "scene.json"), "--config", str(config), "--seed", "1"]) == 0
    return d / "scene.json"




@pytest.mark.parametrize("command", ["render", "label"])
def test_a_picture_suffix_matplotlib_cannot_write_is_refused_before_any_work(scene, tmp_path, capsys, command):
    gripper = ["--gripper", "jaw"] if command == "label" else []
    line = one_error_line(capsys, [command, str(scene), "--out", str(tmp_path / "v.npz"), "--png", str(tmp_path / "v.txt"), *gripper])
    assert "--png" in line and "v.txt" in line and "'.txt' is no picture format" in line and ".png" in line
    line = one_error_line(capsys, [command, str(scene), "--out", str(tmp_path / "v.npz"), "--png", str(tmp_path / "view"), *gripper])
    assert "no file suffix" in line and "view.png" in line
    assert not list(tmp_path.iterdir())  # nothing written: no arrays, no record
    capsys.readouterr()
    assert cli_run([command, str(scene), "--out", str(tmp_path / "v.npz"), "--png", str(tmp_path / "v.jpg"), *gripper]) == 0
    assert (tmp_path / "v.jpg").stat().st_size > 1000  # another suffix matplotlib writes is accepted


def test_dataset_info_and_evaluate_refuse_the_picture_suffix_before_reading(tmp_path, capsys):
    (tmp_path / "not_read").mkdir()
    line = one_error_line(capsys, ["dataset", "info", str(tmp_path / "not_read"), "--png", str(tmp_path / "samples.txt")])
    assert "--png" in line and "'.txt' is no picture format" in line
    line = one_error_line(capsys, ["evaluate", "--data", str(tmp_path / "not_read"), "--png", str(tmp_path / "fig8.json")])
    assert "--png" in line and "'.json' is no picture format" in line


@pytest.mark.parametrize("command", ["render", "label"])
def test_an_archive_name_numpy_would_change_isone_error_line(scene, tmp_path, capsys, command):
    gripper = ["--gripper", "jaw"] if command == "label" else []
    line = one_error_line(capsys, [command, str(scene), "--out", str(tmp_path / "view.json"), *gripper])
    assert "--out" in line and "view.json.npz" in line and "name a .npz file" in line
    assert not list(tmp_path.iterdir())


def test_an_output_over_the_scene_it_reads_is_refused_and_the_scene_kept(scene, tmp_path, capsys):
    copy = tmp_path / "scene.json"
    copy.write_bytes(scene.read_bytes())
    line = one_error_line(capsys, ["render", str(copy), "--out", str(tmp_path / "v.npz"), "--record", str(copy)])
    assert "--record" in line and "the same file as the scene document" in line
    line = one_error_line(capsys, ["label", str(copy), "--out", str(tmp_path / "l.npz"), "--gripper", "jaw", "--png", str(tmp_path / "l.png"),
                             "--record", str(tmp_path / "l.png")])
    assert "--record" in line and "the same file as --png" in line
    assert copy.read_bytes() == scene.read_bytes()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["scene.json"]


def test_a_scene_named_like_its_record_isone_error_line(tmp_path, capsys):
    line = one_error_line(capsys, ["scene", "--out", str(tmp_path / "s.mcap"), "--settle", "none"])
    assert "the run record (--out with the suffix .mcap)" in line and "the same file as --out" in line
    line = one_error_line(capsys, ["scene", "--out", str(tmp_path / "s.json"), "--record", str(tmp_path / "s.json"), "--settle", "none"])
    assert "--record" in line and "the same file as --out" in line
    assert not list(tmp_path.iterdir())


def test_a_grasp_record_over_its_mesh_isone_error_line(tmp_path, capsys):
    import trimesh

    mesh = tmp_path / "box.stl"
    trimesh.creation.box(extents=(0.04, 0.04, 0.04)).export(mesh)
    before = mesh.read_bytes()
    line = one_error_line(capsys, ["grasp", "--at", "0", "0", "--mesh", str(mesh), "--gripper", "jaw", "--record", str(mesh)])
    assert "--record" in line and "the same file as --mesh" in line
    assert mesh.read_bytes() == before


# ---------------------------------------------------------------------------------------------- whole files or none


def _fail_after_some_bytes(target):
    """A writer that starts writing `target` (a path or an open file), then fails as a full disk does."""
    import errno
    import os

    def write(file, *args, **kwargs):
        name = getattr(file, "name", file)
        handle = file if hasattr(file, "write") else open(file, "wb")
        handle.write(b"PK\x03\x04 the first bytes of an archive")
        handle.flush()
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(name))

    return write


@pytest.mark.parametrize("command", ["render", "label"])
def test_a_failed_rewrite_of_an_npz_output_leaves_the_old_file_and_no_temporary_file(scene, tmp_path, capsys, monkeypatch, command):
    import numpy as np

    gripper = ["--gripper", "jaw"] if command == "label" else []
    out = tmp_path / "v.npz"
    assert cli_run([command, str(scene), "--out", str(out), *gripper]) == 0
    before = out.read_bytes()
    monkeypatch.setattr(np, "savez_compressed", _fail_after_some_bytes(out))
    line = one_error_line(capsys, [command, str(scene), "--out", str(out), *gripper])
    assert "No space left on device" in line
    assert out.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["v.mcap", "v.npz"]  # nothing left under a temporary name


def test_a_failed_rewrite_of_a_scene_document_leaves_the_old_one(tmp_path, capsys, monkeypatch):
    import errno
    import os

    out = tmp_path / "s.json"
    out.write_text('{"the": "scene that was there"}')
    original = Path.write_text

    def write_text(self, data, *args, **kwargs):
        if "s.json" not in self.name:
            return original(self, data, *args, **kwargs)
        original(self, data[: len(data) // 2], *args, **kwargs)
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(self))

    monkeypatch.setattr(Path, "write_text", write_text)
    line = one_error_line(capsys, ["scene", "--out", str(out), "--settle", "none"])
    assert "No space left on device" in line
    assert out.read_text() == '{"the": "scene that was there"}'
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.json", "s.mcap"]


# ---------------------------------------------------------------------------------------------- outputs apart from datasets


@pytest.fixture()
def dataset(tmp_path, labelled) -> Path:
    """The conftest's three labelled scenes written as a dataset in ``tmp_path/ds``."""
    return written_dataset(tmp_path / "ds", *labelled)


def _files(folder: Path) -> dict[str, int]:
    return {str(p.relative_to(folder)): p.stat().st_size for p in sorted(folder.rglob("*"))}


TRAIN = ["--gripper", "chameleon_dhef", "--epochs", "1", "--batch", "1", "--max-steps", "1", "--workers", "0", "--val-scenes", "1"]


@pytest.mark.parametrize("where, relation", [("ds", "is"), ("ds/run", "lies inside"), (".", "holds")])
@pytest.mark.usefixtures("one_torch_thread")
def test_train_refuses_a_run_folder_that_overlaps_its_dataset_before_any_work(dataset, tmp_path, capsys, where, relation):
    before = _files(tmp_path)
    out = tmp_path / where
    line = one_error_line(capsys, ["train", "--data", str(dataset), "--out", str(out), *TRAIN])
    assert f"--out {out}: {relation} the dataset folder --data {dataset}" in line and "name a run folder apart from the dataset" in line
    assert _files(tmp_path) == before


@pytest.mark.usefixtures("one_torch_thread")
def test_evaluate_refuses_a_record_or_picture_inside_a_dataset(dataset, tmp_path, capsys, monkeypatch):
    before = _files(dataset)
    line = one_error_line(capsys, ["evaluate", "--data", str(dataset), "--gripper", "chameleon_dhef", "--record", str(dataset / "e.mcap")])
    assert f"--record {dataset / 'e.mcap'}: lies inside the dataset folder --data {dataset}" in line
    line = one_error_line(capsys, ["evaluate", "--data", str(dataset), "--gripper", "chameleon_dhef", "--record", str(tmp_path / "e.mcap"),
                             "--png", str(dataset / "labels" / "fig8.png")])
    assert f"--png {dataset / 'labels' / 'fig8.png'}: lies inside the dataset folder --data {dataset}" in line
    monkeypatch.chdir(dataset)  # a shipped model's record goes into the current directory by default
    line = one_error_line(capsys, ["evaluate", "--data", ".", "--gripper", "chameleon_dhef"])
    assert "the run record (its default place)" in line and "evaluate-chameleon_dhef.mcap: lies inside the dataset folder --data ." in line
    assert _files(dataset) == before and not (tmp_path / "e.mcap").exists()


@pytest.mark.usefixtures("one_torch_thread")
def test_export_model_refuses_an_output_inside_a_dataset_it_measures(dataset, tmp_path, capsys):
    from biggrasp.models import models_dir

    shipped = models_dir() / "chameleon_dhef.safetensors"
    before = _files(dataset)
    line = one_error_line(capsys, ["export-model", str(shipped), "--out", str(dataset / "model"), "--data", str(dataset), "--scenes", "1"])
    assert f"--out {dataset / 'model'}: lies inside the dataset folder --data {dataset}" in line
    line = one_error_line(capsys, ["export-model", str(shipped), "--out", str(tmp_path / "model"), "--data", str(dataset), "--scenes", "1",
                             "--card-md", str(dataset / "card.md")])
    assert f"--card-md {dataset / 'card.md'}: lies inside the dataset folder --data {dataset}" in line
    assert _files(dataset) == before and not (tmp_path / "model").exists()


@pytest.mark.parametrize("where, relation", [("meshes", "is"), ("meshes/ds", "lies inside"), (".", "holds")])
def test_generate_refuses_a_dataset_folder_that_overlaps_its_mesh_folder(tmp_path, capsys, where, relation):
    import trimesh

    meshes = tmp_path / "meshes"
    meshes.mkdir()
    trimesh.creation.box(extents=(0.04, 0.05, 0.06)).export(meshes / "box.stl")
    before = _files(tmp_path)
    out = tmp_path / where
    line = one_error_line(capsys, ["generate", "--out", str(out), "--objects", str(meshes), "--scenes", "1", "--grippers", "jaw", "--settle", "none",
                             "--workers", "1"])
    assert f"--out {out}: {relation} the mesh folder of --objects {meshes}" in line
    assert _files(tmp_path) == before


GENERATE = ["--scenes", "1", "--grippers", "jaw", "--settle", "none", "--workers", "1"]


@pytest.mark.parametrize("where, relation", [("cfg/pipeline.json", "is"), ("cfg", "holds")])
def test_generate_refuses_a_dataset_folder_that_is_or_holds_its_config_file(tmp_path, capsys, monkeypatch, where, relation):
    monkeypatch.setenv("BIGGRASP_CACHE_DIR", str(tmp_path / "cache"))
    config = tmp_path / "cfg" / "pipeline.json"
    config.parent.mkdir()
    config.write_text(json.dumps({"settle": {"engine": "none"}}))
    before = _files(tmp_path)
    out = tmp_path / where
    line = one_error_line(capsys, ["generate", "--out", str(out), "--config", str(config), *GENERATE])
    assert f"--out {out}: {relation} the --config file {config}" in line
    assert _files(tmp_path) == before


@pytest.mark.parametrize("where, relation", [("cache", "is"), ("cache/ds", "lies inside"), (".", "holds")])
@pytest.mark.parametrize("source", ["config", "environment"])
def test_generate_refuses_a_dataset_folder_that_overlaps_the_objects_cache_folder(tmp_path, capsys, monkeypatch, where, relation, source):
    root = tmp_path / "work"  # the cache and every --out tried; the config file and the other cache lie beside it
    cache = root / "cache"
    cache.mkdir(parents=True)
    config = tmp_path / "pipeline.json"
    if source == "config":
        monkeypatch.setenv("BIGGRASP_CACHE_DIR", str(tmp_path / "other-cache"))
        config.write_text(json.dumps({"objects": {"cache_dir": str(cache)}, "settle": {"engine": "none"}}))
        whose = "objects.cache_dir of --config"
    else:
        monkeypatch.setenv("BIGGRASP_CACHE_DIR", str(cache))
        config.write_text(json.dumps({"settle": {"engine": "none"}}))
        whose = "$BIGGRASP_CACHE_DIR"
    before = _files(tmp_path)
    out = root / where
    line = one_error_line(capsys, ["generate", "--out", str(out), "--config", str(config), *GENERATE])
    assert f"--out {out}: {relation} the objects' cache folder ({whose}) {cache}" in line
    assert _files(tmp_path) == before
