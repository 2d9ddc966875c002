"""The GPU machine's pipeline on the CPU: commands that end inside a time budget and leave what the next
command uses (generate --time-limit, then train on the whole shards it wrote)."""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import pytest
import torch

from biggrasp.cli.main import run as cli_run

GRIPPER = "chameleon_dhef"
SLIM = {"encoder_channels": [16, 8, 8], "encoder_kernels": [9, 3, 3]}


@pytest.fixture(autouse=True)
def one_thread():
    """One torch thread (see tests/test_train.py: two threads on a shared 2-core machine wait for each other)."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def _pipeline_config(tmp: Path) -> Path:
    path = tmp / "pipeline.json"
    path.write_text(json.dumps({
        "objects": {"kind": "builtin", "cache_dir": str(tmp / "cache")},
        "clutter": {"table_size_m": 0.35, "min_objects": 3, "max_objects": 5},
        "camera": {"width_px": 64, "height_px": 64, "focal_px": 140.0},
        "settle": {"engine": "none"},
    }))
    return path


def test_generate_with_a_time_limit_ends_with_whole_shards_that_train_uses_and_goes_on(tmp_path, capsys):
    from biggrasp.data import finished_shards

    data = tmp_path / "data"
    command = ["generate", "--out", str(data), "--scenes", "400", "--grippers", GRIPPER, "--config", str(_pipeline_config(tmp_path)),
               "--workers", "1", "--shard-size", "4"]
    t0 = time.perf_counter()
    assert cli_run([*command, "--time-limit", "10"]) == 0
    elapsed = time.perf_counter() - t0
    said = capsys.readouterr().out
    done = finished_shards(data)
    assert 1 <= len(done) < 100 and done == list(range(len(done)))  # whole shards, in order, not all 100
    assert "stopped at the --time-limit of 10 s with whole shards" in said and f"{4 * len(done)} of 400 scenes" in " ".join(said.split())
    assert elapsed < 10 + 15, elapsed  # the shard started last ends the command soon after the limit
    assert not list(data.rglob("*.tmp*"))

    (tmp_path / "slim.json").write_text(json.dumps(SLIM))
    run = tmp_path / "run"
    assert cli_run(["train", "--data", str(data), "--gripper", GRIPPER, "--out", str(run), "--max-steps", "2", "--batch", "4",
                    "--network", str(tmp_path / "slim.json"), "--preload", "device", "--test-fraction", "0.25", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["train_scenes"] + summary["test_scenes"] == 4 * len(done) and (run / "model.safetensors").is_file()

    assert cli_run([*command, "--time-limit", "10"]) == 0  # the same command goes on from the shards written
    assert len(finished_shards(data)) > len(done)
