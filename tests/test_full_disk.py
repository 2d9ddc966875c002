"""Commands on a real full or read-only file system (a small tmpfs; needs root to mount, skipped otherwise)."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest

from biggrasp.cli.main import run


@pytest.fixture()
def small_disk(tmp_path):
    """A 4 MB tmpfs mounted at tmp_path/disk for the test."""
    mount = tmp_path / "disk"
    mount.mkdir()
    if os.geteuid() != 0 or subprocess.run(["mount", "-t", "tmpfs", "-o", "size=4m", "tmpfs", str(mount)], capture_output=True).returncode != 0:
        pytest.skip("cannot mount a tmpfs here (needs root)")
    try:
        yield mount
    finally:
        subprocess.run(["umount", "-l", str(mount)], check=False)


def fill(folder: Path) -> None:
    with open(folder / "filler", "wb") as f:
        try:
            while True:
                f.write(b"\0" * 65536)
                f.flush()
        except OSError:
            pass


def one_error(err: str) -> str:
    lines = [line for line in err.splitlines() if line.startswith("error:")]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def test_generate_on_a_full_disk_fails_in_one_line_and_leaves_no_empty_record(small_disk, tmp_path, capsys):
    config = tmp_path / "small.yaml"
    config.write_text("clutter: {min_objects: 1, max_objects: 2}\n")
    args = ["generate", "--out", str(small_disk / "ds"), "--grippers", "chameleon_dhef", "--scenes", "2", "--shard-size", "1", "--workers", "1", "--config", str(config)]
    assert run(args) == 0
    capsys.readouterr()
    fill(small_disk)
    for _ in range(2):  # re-running on the full disk, twice
        assert run(args) == 2
        assert "No space left on device" in one_error(capsys.readouterr().err)
    assert len(list((small_disk / "ds").glob("generate-*.mcap"))) == 1  # only the first run's record
    assert not [p for p in (small_disk / "ds").rglob("*") if p.is_file() and p.stat().st_size == 0]
    assert not (small_disk / "ds" / ".biggrasp.lock").exists()
    assert run([*args[:2], str(small_disk / "new"), *args[3:]]) == 2  # not even a lock file fits
    assert "cannot write the lock file .biggrasp.lock (No space left on device)" in one_error(capsys.readouterr().err)
    assert not (small_disk / "new").exists()
    # with 300 KB free, a new dataset of two scenes (about 700 KB) is refused from the estimate, before it is made
    (small_disk / "filler").unlink()
    free = os.statvfs(small_disk).f_bavail * os.statvfs(small_disk).f_frsize
    (small_disk / "filler").write_bytes(b"\0" * (free - 300_000))
    assert run([*args[:2], str(small_disk / "new"), *args[3:]]) == 2
    assert "2 scenes need about" in one_error(capsys.readouterr().err)
    assert not (small_disk / "new").exists()


def test_outputs_on_a_read_only_file_system_are_one_error(small_disk, tmp_path, capsys):
    assert run(["scene", "--out", str(tmp_path / "s.json"), "--seed", "1"]) == 0
    subprocess.run(["mount", "-o", "remount,ro", str(small_disk)], check=True)
    for args in (["scene", "--out", str(small_disk / "s.json")],
                 ["render", str(tmp_path / "s.json"), "--out", str(tmp_path / "v.npz"), "--png", str(small_disk / "v.png")],
                 ["demo", "--out", str(small_disk / "demo")],
                 ["generate", "--out", str(small_disk / "ds"), "--grippers", "chameleon_dhef", "--scenes", "2"]):
        capsys.readouterr()
        assert run(args) == 2
        assert "Read-only file system" in one_error(capsys.readouterr().err)
