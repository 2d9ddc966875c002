"""The biggrasp command line: outputs of scene / render / demo, and one-line errors."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from biggrasp.errors import ConfigError
from biggrasp.record import RunRecord, image_to_array
from biggrasp.scene import SceneDocument


def biggrasp(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "biggrasp.cli", *args], capture_output=True, text=True, cwd=cwd, timeout=600)


@pytest.fixture(scope="module")
def scene_and_view(tmp_path_factory):
    d = tmp_path_factory.mktemp("cli")
    made = biggrasp("scene", "--out", str(d / "scene.json"), "--seed", "5")
    assert made.returncode == 0, made.stderr
    rendered = biggrasp("render", str(d / "scene.json"), "--out", str(d / "view.npz"), "--png", str(d / "view.png"))
    assert rendered.returncode == 0, rendered.stderr
    return d


def test_scene_writes_a_document_and_its_record(scene_and_view):
    doc = SceneDocument.load(scene_and_view / "scene.json")
    assert doc.seed == 5 and 1 <= len(doc.objects) <= 20
    record = RunRecord(scene_and_view / "scene.mcap")
    assert not record.truncated
    info = record.info()
    assert info["command"] == "scene" and info["seed"] == 5
    assert info["config"]["clutter"]["table_size_m"] == 0.35
    topics = {t.topic: t.schema_name for t in record.topics()}
    assert topics["/scene/meshes"] == "foxglove.SceneUpdate"
    assert [m.data["message"] for m in record.messages(["/events"])] == ["scene generated"]


def test_a_record_of_another_command_is_not_replaced_by_a_default_record_name(scene_and_view, tmp_path):
    """scene --out s.json writes s.mcap; render s.json --out s.npz would write its record there too. It is
    refused with the way out named, the scene's record is kept, and --record or a second run of scene goes on."""
    scene = tmp_path / "s.json"
    assert biggrasp("scene", "--out", str(scene), "--seed", "5", "--settle", "none").returncode == 0
    before = (tmp_path / "s.mcap").read_bytes()
    refused = biggrasp("render", str(scene), "--out", str(tmp_path / "s.npz"))
    assert refused.returncode == 2
    assert "holds the run record of 'scene'" in refused.stderr and "--record" in refused.stderr, refused.stderr
    assert (tmp_path / "s.mcap").read_bytes() == before and not (tmp_path / "s.npz").exists()
    chosen = biggrasp("render", str(scene), "--out", str(tmp_path / "s.npz"), "--record", str(tmp_path / "render.mcap"))
    assert chosen.returncode == 0, chosen.stderr
    assert RunRecord(tmp_path / "render.mcap").info()["command"] == "render"
    again = biggrasp("scene", "--out", str(scene), "--seed", "6", "--settle", "none")  # its own record is replaced
    assert again.returncode == 0, again.stderr
    assert RunRecord(tmp_path / "s.mcap").info()["seed"] == 6


def test_render_writes_maps_a_picture_and_a_record(scene_and_view):
    with np.load(scene_and_view / "view.npz") as data:
        assert data["depth"].shape == (240, 240) and data["depth"].dtype == np.float32
        assert data["normals"].shape == (240, 240, 3)
        assert np.array_equal(data["mask"], data["object_ids"] > 0)
        assert data["K"].shape == (3, 3) and data["T_world_camera"].shape == (4, 4)
        noise = (data["depth_noisy"] - data["depth"])[data["depth"] > 0]
        assert 0.0015 < noise.std() < 0.0025
        depth = data["depth"]
    assert (scene_and_view / "view.png").stat().st_size > 10_000
    record = RunRecord(scene_and_view / "view.mcap")
    topics = {t.topic: t.schema_name for t in record.topics()}
    assert topics["/camera/depth"] == "foxglove.RawImage"
    assert topics["/camera/calibration"] == "foxglove.CameraCalibration"
    assert topics["/tf"] == "foxglove.FrameTransforms"
    logged = next(record.messages(["/camera/depth"]))
    assert np.array_equal(image_to_array(logged.data), depth)
    (event,) = (m.data for m in record.messages(["/events"]))
    assert event["message"] == "rendered" and (event["width_px"], event["height_px"]) == (240, 240)


def test_demo_leaves_a_record_and_pictures_of_stacked_scenes(tmp_path):
    result = biggrasp("demo", "--out", str(tmp_path), "--scenes", "2", "--seed", "11", "--pick-piles", "0")  # the pick comparison: tests/test_pick_cli.py
    assert result.returncode == 0, result.stderr
    assert (tmp_path / "overview.png").is_file()
    for seed in (11, 12):
        assert (tmp_path / f"scene_{seed:05d}.png").is_file()
        assert (tmp_path / f"scene_{seed:05d}_chameleon_dhef.png").is_file()
        assert SceneDocument.load(tmp_path / f"scene_{seed:05d}.json").seed == seed
    record = RunRecord(tmp_path / "demo.mcap")
    counts = {t.topic: t.message_count for t in record.topics()}
    assert counts["/camera/depth"] == 2 and counts["/scene/document"] == 2
    assert counts["/labels/chameleon_dhef/quality"] == 2
    summaries = [m.data for m in record.messages(["/demo/scene_summary"])]
    assert [s["seed"] for s in summaries] == [11, 12]
    assert [(m.data["message"], m.data["seed"]) for m in record.messages(["/events"])] == [("scene done", 11), ("scene done", 12)]
    assert max(s["layers"] for s in summaries) >= 2
    end = record.end()
    assert end is not None and end["status"] == "ok"


@pytest.mark.parametrize(
    "args, message",
    [
        (["render", "{tmp}/missing.json", "--out", "{tmp}/x.npz"], "missing.json: cannot read scene file"),
        (["render", "{tmp}/garbage.json", "--out", "{tmp}/x.npz"], "garbage.json: not a scene document"),
        (["scene", "--out", "{tmp}/s.json", "--objects", "{tmp}/no_such_folder"], "expected 'builtin', 'household', 'adversarial' or an existing folder"),
        (["scene", "--out", "{tmp}/s.json", "--scenario", "s9"], "unknown scenario 's9'"),
        (["scene", "--out", "{tmp}/s.json", "--config", "{tmp}/bad_config.yaml"], "clutter.max_objects"),
        (["scene", "--out", "{tmp}/s.json", "--objects", "{tmp}/bad_meshes"], "broken.obj"),
    ],
)
def test_bad_input_is_one_line_with_a_nonzero_exit(tmp_path, args, message):
    (tmp_path / "garbage.json").write_text("[1, 2, 3]")
    (tmp_path / "bad_config.yaml").write_text("clutter:\n  max_objects: -3\n")
    (tmp_path / "bad_meshes").mkdir()
    (tmp_path / "bad_meshes" / "broken.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    result = biggrasp(*[a.format(tmp=tmp_path) for a in args])
    assert result.returncode == 2
    assert "Traceback" not in result.stderr
    lines = [line for line in result.stderr.splitlines() if line.startswith("error:")]
    assert len(lines) == 1 and message in lines[0], result.stderr


def test_plugins_lists_the_bundled_plugin():
    result = biggrasp("plugins", "--json")
    assert result.returncode == 0, result.stderr
    rows = json.loads(result.stdout)
    builtin = next(r for r in rows if r["name"] == "builtin")
    assert builtin["distribution"] == "biggrasp"


def test_config_file_keeps_its_objects_and_clutter_unless_the_command_names_them(tmp_path) -> None:
    """--config is the base; only an explicit --scenario or --objects replaces its part of it."""
    from biggrasp.cli.main import _pipeline_config
    from biggrasp.pipeline import PipelineConfig

    meshes = tmp_path / "meshes"
    meshes.mkdir()
    path = tmp_path / "pipeline.yaml"
    path.write_text(yaml.safe_dump({
        "objects": {"kind": "folder", "path": str(meshes), "scales": [1.0]},
        "clutter": {"table_size_m": 0.5, "min_objects": 3, "max_objects": 5, "max_attempts_per_object": 7},
        "camera": {"width_px": 320, "height_px": 320},
    }))
    kept = _pipeline_config(None, None, path)
    assert kept.objects.kind == "folder" and Path(kept.objects.path) == meshes and kept.objects.scales == (1.0,)
    assert (kept.clutter.table_size_m, kept.clutter.max_objects, kept.camera.width_px) == (0.5, 5, 320)
    both = _pipeline_config("s2", "builtin", path)
    assert (both.clutter.table_size_m, both.clutter.min_objects, both.clutter.max_objects) == (0.70, 40, 40)
    assert (both.camera.width_px, both.camera.height_px) == (480, 480)
    assert both.clutter.max_attempts_per_object == 7  # what the scenario does not set stays the file's
    assert both.objects.kind == "builtin" and both.objects.scales == (1.0,)
    # Without a file: the scenario's config with the built-in objects, as before.
    for name in ("s1", "s3"):
        assert _pipeline_config(None if name == "s1" else name, None, None) == PipelineConfig.for_scenario(name)
    with pytest.raises(ConfigError, match="unknown scenario 's9'"):
        _pipeline_config("s9", None, None)
