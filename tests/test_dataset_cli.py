"""biggrasp dataset info / verify on a small dataset written through the stores."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from biggrasp.data.stores import shard_file
from cli_checks import written_dataset


def _biggrasp(*args):
    return subprocess.run([sys.executable, "-m", "biggrasp.cli", *args], capture_output=True, text=True, timeout=300)


@pytest.fixture()
def dataset(tmp_path, labelled):
    layout, scenes = labelled
    return written_dataset(tmp_path / "ds", layout, scenes), layout, scenes


def test_info_counts_scenes_and_grasps_and_draws_samples(dataset, tmp_path):
    directory, layout, scenes = dataset
    result = _biggrasp("dataset", "info", str(directory), "--json", "--png", str(tmp_path / "grid.png"))
    assert result.returncode == 0, result.stderr
    info = json.loads(result.stdout)
    assert info["scenes"] == info["finished_scenes"] == len(scenes)
    grasps = sum(int(s[3]["chameleon_dhef"].mask.sum()) for s in scenes)
    assert info["grippers"]["chameleon_dhef"]["grasps"] == grasps
    assert sum(info["grippers"]["chameleon_dhef"]["histograms"]["quality"]["counts"]) == grasps
    assert info["bytes"]["scenes.zarr"] > 0 and info["bytes_per_scene"]["labels/chameleon_dhef.zarr"] > 0
    assert (tmp_path / "grid.png").stat().st_size > 5_000
    # lift statistics from the stored holds / force_z / quality maps, against the labels the fixture made
    from biggrasp.label_stats import stored_label_stats, summarize

    rows = []
    for _, document, view, labels in scenes:
        lab = labels["chameleon_dhef"]
        rows += stored_label_stats(lab.maps, lab.mask, view.object_ids, {o.id: o.mass_kg for o in document.objects})
    expected = summarize(rows)
    lift = info["grippers"]["chameleon_dhef"]["lift"]
    assert lift["objects"] == expected["objects"] and lift["object_pixels"] == expected["object_pixels"] == grasps
    assert lift["holding_share"] == pytest.approx(expected["holding_share"], abs=1e-9)
    assert lift["sealed_share"] == pytest.approx(expected["sealed_share"], abs=1e-9)
    assert lift["best_quality_holds_share"] == pytest.approx(expected["best_quality_holds_share"], abs=0.2)  # float16 quality may reorder ties


def test_verify_passes_then_names_a_corrupt_shard(dataset):
    directory, layout, _ = dataset
    ok = _biggrasp("dataset", "verify", str(directory))
    assert ok.returncode == 0, ok.stderr
    path = directory / shard_file("scenes.zarr", "depth", 3, 1)
    data = bytearray(path.read_bytes())
    data[len(data) // 3] ^= 0xFF
    path.write_bytes(bytes(data))
    bad = _biggrasp("dataset", "verify", str(directory))
    assert bad.returncode == 1
    assert "scenes.zarr/depth" in bad.stderr and "shard 1" in bad.stderr


def test_not_a_dataset_is_one_line(tmp_path):
    result = _biggrasp("dataset", "info", str(tmp_path))
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert "no dataset.json" in result.stderr
