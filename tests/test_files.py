"""biggrasp.files: whole-file writes (write_atomic, save_npz)."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

from biggrasp.files import save_npz, write_atomic


def test_write_atomic_replaces_the_file_keeping_its_mode(tmp_path):
    path = tmp_path / "a.json"
    path.write_text("old")
    os.chmod(path, 0o640)
    assert write_atomic(path, lambda tmp: tmp.write_text("new")) == path
    assert path.read_text() == "new" and (path.stat().st_mode & 0o777) == 0o640
    assert os.listdir(tmp_path) == ["a.json"]


@pytest.mark.parametrize("error", [OSError("disk gone"), KeyboardInterrupt()], ids=["oserror", "interrupt"])
def test_write_atomic_that_fails_midway_keeps_the_old_file_and_leaves_no_temporary_file(tmp_path, error):
    path = tmp_path / "a.npz"
    path.write_bytes(b"old bytes")

    def write(tmp):
        tmp.write_bytes(b"half of the new")
        raise error

    with pytest.raises(type(error)):
        write_atomic(path, write)
    assert path.read_bytes() == b"old bytes" and os.listdir(tmp_path) == ["a.npz"]


def test_write_atomic_writes_through_a_link(tmp_path):
    target = tmp_path / "real.json"
    target.write_text("old")
    link = tmp_path / "link.json"
    link.symlink_to(target)
    write_atomic(link, lambda tmp: tmp.write_text("new"))
    assert link.is_symlink() and target.read_text() == "new"


def test_save_npz_keeps_the_name_and_the_arrays(tmp_path):
    path = tmp_path / "arrays.npz"
    save_npz(path, {"depth": np.arange(6, dtype=np.float32).reshape(2, 3), "mask": np.array([True, False])})
    with np.load(path) as data:
        assert data["depth"].dtype == np.float32 and data["depth"][1, 2] == 5 and data["mask"].tolist() == [True, False]
    assert os.listdir(tmp_path) == ["arrays.npz"]


class _Unconvertible:
    """An array-like whose conversion fails: np.savez_compressed raises after writing the arrays before it."""

    def __array__(self, *args, **kwargs):
        raise OSError("disk gone")


def test_a_dataset_json_write_that_fails_midway_keeps_the_old_file_and_leaves_no_temporary_file(tmp_path):
    from biggrasp.data.layout import write_json_atomic

    path = tmp_path / "dataset.json"
    write_json_atomic(path, {"scenes": 3})
    with pytest.raises(TypeError):
        write_json_atomic(path, {"a": 1, "b": object()})  # json.dump has written '{"a": 1' when it fails
    assert json.loads(path.read_text()) == {"scenes": 3} and os.listdir(tmp_path) == ["dataset.json"]


def test_a_cache_entry_write_that_fails_midway_keeps_the_old_entry_and_leaves_no_temporary_file(tmp_path):
    from biggrasp.disk_cache import load_arrays, save_arrays

    path = tmp_path / "poses" / "entry.npz"
    save_arrays(path, a=np.arange(3))
    with pytest.raises(OSError, match="disk gone"):
        save_arrays(path, a=np.arange(5), b=_Unconvertible())
    assert load_arrays(path, ("a",))["a"].tolist() == [0, 1, 2] and os.listdir(path.parent) == ["entry.npz"]


def test_a_cache_folder_that_cannot_be_created_is_named_as_a_setting_to_change(tmp_path, monkeypatch):
    """mkdir under a parent that holds no folders (/proc on Linux) fails with ENOENT: a configuration error
    naming the folder and the settings, not a crash."""
    from pathlib import Path

    from biggrasp.disk_cache import save_arrays
    from biggrasp.errors import ConfigError

    def refuse(self, *args, **kwargs):
        raise FileNotFoundError(2, "No such file or directory", str(self))

    monkeypatch.setattr(Path, "mkdir", refuse)
    with pytest.raises(ConfigError, match=r"the cache folder .*poses cannot be created .*BIGGRASP_CACHE_DIR"):
        save_arrays(tmp_path / "poses" / "entry.npz", a=np.arange(3))


def test_cache_entries_are_readable_by_every_user_whatever_the_umask(tmp_path):
    from biggrasp.disk_cache import save_arrays

    old = os.umask(0o077)
    try:
        save_arrays(tmp_path / "new.npz", a=np.arange(3))
        replaced = tmp_path / "old.npz"
        replaced.write_bytes(b"")
        os.chmod(replaced, 0o600)
        save_arrays(replaced, a=np.arange(3))
    finally:
        os.umask(old)
    assert {p.name: p.stat().st_mode & 0o777 for p in tmp_path.iterdir()} == {"new.npz": 0o644, "old.npz": 0o644}


def test_a_folder_that_cannot_be_synced_stops_a_required_sync_only(tmp_path):
    """`write_atomic`'s rename is done where a folder cannot be synced; a dataset's manifest commit
    (`required`) is not durable then and says so."""
    from biggrasp.files import fsync_folder

    fsync_folder(tmp_path)  # a folder that exists: synced either way
    fsync_folder(tmp_path, required=True)
    gone = tmp_path / "gone"
    fsync_folder(gone)  # nothing to sync: ignored
    with pytest.raises(FileNotFoundError):
        fsync_folder(gone, required=True)
