"""A dataset damaged on disk after it was written: a shard file deleted, or left empty (0 bytes, as a copy or a
crash can leave it). zarr reads both as an unwritten shard, every value 0, without an error; every reader
(a scene, the preloaded training data, `dataset verify`, `train`, `evaluate`) must name the file instead. And
an error raised in a DataLoader worker process reaches the user as its own one line, not torch's re-raise
with the worker's traceback in it."""

from __future__ import annotations

import numpy as np
import pytest

from biggrasp.data import verify
from biggrasp.data.stores import read_scene, shard_file
from biggrasp.errors import DatasetError
from cli_checks import one_error_line, written_dataset

DEPTH_SHARD_1 = shard_file("scenes.zarr", "depth", 3, 1)  # scene 2 of the fixture's 3 (shards of 2 scenes)
QUALITY_SHARD_0 = shard_file("labels/chameleon_dhef.zarr", "quality", 3, 0)

pytestmark = pytest.mark.usefixtures("one_torch_thread")  # see conftest


@pytest.fixture()
def dataset(tmp_path, labelled):
    return written_dataset(tmp_path / "ds", *labelled)


def test_an_empty_shard_file_is_named_not_read_as_zeros(dataset):
    assert read_scene(dataset, 2).depth.max() > 0
    (dataset / DEPTH_SHARD_1).write_bytes(b"")
    with pytest.raises(DatasetError, match=f"scene 2 \\(shard 1\\): shard file {DEPTH_SHARD_1} is empty \\(0 bytes\\)"):
        read_scene(dataset, 2)
    assert read_scene(dataset, 0).depth.max() > 0  # the other shard reads as before
    assert any(f"shard file {DEPTH_SHARD_1} is empty (0 bytes)" in p for p in verify(dataset))


@pytest.mark.parametrize("damage", ["deleted", "empty"])
def test_preloading_names_a_deleted_or_empty_shard_file(dataset, damage):
    from biggrasp.network.preload import preload_splits

    import torch

    path = dataset / QUALITY_SHARD_0
    path.unlink() if damage == "deleted" else path.write_bytes(b"")
    splits = {"train": np.arange(3)}
    with pytest.raises(DatasetError, match=f"shard 0 \\(scenes 0..1\\): shard file {QUALITY_SHARD_0} is (missing|empty \\(0 bytes\\))"):
        preload_splits(dataset, "chameleon_dhef", ["quality"], splits, torch.device("cpu"), threads=1)


@pytest.mark.parametrize("preload", ["none", "host"])
def test_train_refuses_an_empty_shard_file_naming_it(dataset, tmp_path, capsys, preload):
    (dataset / QUALITY_SHARD_0).write_bytes(b"")
    line = one_error_line(capsys, ["train", "--data", str(dataset), "--gripper", "chameleon_dhef", "--out", str(tmp_path / "run"),
                                    "--epochs", "1", "--batch", "1", "--max-steps", "1", "--workers", "0", "--preload", preload])
    assert f"shard file {QUALITY_SHARD_0} is empty (0 bytes)" in line
    assert not (tmp_path / "run" / "model.safetensors").exists()


@pytest.mark.parametrize("damage", ["empty", "flipped"])
def test_evaluate_with_loader_processes_prints_the_workers_error_alone(dataset, tmp_path, capsys, damage):
    path = dataset / DEPTH_SHARD_1
    data = bytearray(path.read_bytes())
    data[len(data) // 3] ^= 0xFF
    path.write_bytes(b"" if damage == "empty" else bytes(data))
    line = one_error_line(capsys, ["evaluate", "--data", str(dataset), "--workers", "1", "--batch", "1", "--record", str(tmp_path / "e.mcap")])
    problem = f"shard file {DEPTH_SHARD_1} is empty (0 bytes)" if damage == "empty" else "is corrupt (ValueError: Stored and computed checksum do not match"
    assert line.startswith(f"error: {dataset}: scenes.zarr/depth: scene 2 (shard 1)") and problem in line
    assert "DataLoader worker" not in line


def test_an_array_without_its_metadata_is_named_not_a_key_error(dataset, capsys):
    (dataset / "labels" / "chameleon_dhef.zarr" / "quality" / "zarr.json").unlink()
    line = one_error_line(capsys, ["dataset", "info", str(dataset)])
    assert line == (f"error: {dataset}: store labels/chameleon_dhef.zarr: array 'quality' is missing "
                    "(no labels/chameleon_dhef.zarr/quality/zarr.json)")
    assert verify(dataset) == [line.removeprefix("error: ")]
