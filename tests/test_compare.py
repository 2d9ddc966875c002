"""Grippers on the same clutter: ``biggrasp compare`` and ``biggrasp generate`` with the three bundled grippers."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

GRIPPERS = ("chameleon_dhef", "suction", "jaw")
SMALL = "clutter: {min_objects: 3, max_objects: 5}\ncamera: {width_px: 96, height_px: 96, focal_px: 210.0}\nsettle: {engine: none}\n"


def _biggrasp(*args, env=None):
    return subprocess.run([sys.executable, "-m", "biggrasp.cli", *args], capture_output=True, text=True, timeout=900, env=env)


@pytest.fixture(scope="module")
def compared(tmp_path_factory):
    folder = tmp_path_factory.mktemp("compare")
    (folder / "small.yaml").write_text(SMALL)
    result = _biggrasp("compare", "--scenes", "2", "--seed", "5", "--grippers", ",".join(GRIPPERS), "--metric", "lift", "--pictures", "2",
                       "--config", str(folder / "small.yaml"), "--out", str(folder / "out"))
    assert result.returncode == 0, result.stderr
    return folder / "out", json.loads((folder / "out" / "report.json").read_text()), result.stdout


def test_compare_reports_every_gripper_on_the_same_objects(compared):
    out, report, stdout = compared
    assert report["grippers"] == list(GRIPPERS) and report["failed"] == {} and report["metric"] == "lift"
    assert report["holds_by"] == {"chameleon_dhef": "holding force", "suction": "wrench margin", "jaw": "wrench margin"}
    seeds = {r["seed"] for r in report["objects"]}
    assert seeds == {5, 6}
    for row in report["objects"]:
        assert set(row["holding_share"]) == set(GRIPPERS), "every gripper labels every visible object"
        assert all(0.0 <= v <= 1.0 for v in row["holding_share"].values()) and all(0.0 <= v <= 1.0 for v in row["best_quality"].values())
    for g in GRIPPERS:
        s = report["per_gripper"][g]
        assert s["scenes"] == 2 and s["objects"] == len(report["objects"])
        assert sum(s["ranked_histogram"]) == sum(s["quality_histogram"]) == s["object_pixels"]
        held = [r for r in report["objects"] if r["holding_share"][g] > 0]
        assert s["objects_held"] == len(held)
        assert s["holding_share"] == pytest.approx(sum(r["holding_share"][g] * r["pixels"] for r in report["objects"]) / s["object_pixels"])
        assert s["mean_best_ranked_quality"] == pytest.approx(np.mean([r["best_quality"][g] for r in report["objects"]]))
        assert g in stdout
    # an object listed as held by one gripper only is held by that one and no other
    for g, items in report["held_by_one_gripper_only"].items():
        for item in items:
            row = next(r for r in report["objects"] if (r["seed"], r["object"]) == (item["seed"], item["object"]))
            assert row["holding_share"][g] > 0 and all(row["holding_share"][o] == 0 for o in GRIPPERS if o != g)
    ranks = [report["per_gripper"][g]["mean_best_ranked_quality"] for g in report["ranking"]]
    assert ranks == sorted(ranks, reverse=True)


def test_compare_writes_markdown_side_by_side_pictures_and_a_record(compared):
    from biggrasp.record import RunRecord

    out, report, _ = compared
    text = (out / "report.md").read_text()
    for g in GRIPPERS:
        assert f"| {g} |" in text
    assert "## Objects only one gripper holds" in text and "![scene_00005.png](scene_00005.png)" in text
    for name in ("scene_00005.png", "scene_00006.png", "quality.png"):
        assert (out / name).stat().st_size > 10_000
    record = RunRecord(out / "compare.mcap")
    assert record.info()["command"] == "compare"
    assert {"/compare/report", "/events"} <= {t.topic for t in record.topics()}


def test_compare_numbers_are_the_labels_of_each_gripper(compared, registry, tmp_path):
    """The report's per-object holding shares are what labelling the scene with each gripper gives."""
    from biggrasp.label_stats import holds_image
    from biggrasp.labelling import label_view, make_contact_model
    from biggrasp.pipeline import PipelineConfig, ScenePipeline

    _, report, _ = compared
    (tmp_path / "small.yaml").write_text(SMALL)
    pipeline = ScenePipeline(PipelineConfig.from_file(tmp_path / "small.yaml"), registry)
    scene = pipeline.scene(6)
    view = pipeline.render(scene)
    rows = {r["object"]: r for r in report["objects"] if r["seed"] == 6}
    for g in ("suction", "jaw"):
        definition = registry.gripper(g)
        labels = label_view(definition, make_contact_model(definition, definition.spec_model(), "cpu"), view, scene)
        held = holds_image(labels, view, scene)
        for oid, row in rows.items():
            where = labels.mask & (view.object_ids == oid)
            assert row["holding_share"][g] == pytest.approx(float(held[where].mean()))


def test_generate_writes_a_label_store_per_gripper_from_the_same_scenes(tmp_path):
    from biggrasp.data import read_layout, read_scene, verify

    (tmp_path / "small.yaml").write_text(SMALL)
    result = _biggrasp("generate", "--out", str(tmp_path / "ds"), "--scenes", "2", "--shard-size", "1", "--workers", "1",
                       "--grippers", ",".join(GRIPPERS), "--config", str(tmp_path / "small.yaml"))
    assert result.returncode == 0, result.stderr
    layout = read_layout(tmp_path / "ds")
    assert sorted(layout.grippers) == sorted(GRIPPERS)
    assert set(layout.grippers["suction"].maps) == {"approach", "quality", "sealed", "holds"}
    assert set(layout.grippers["jaw"].maps) == {"quality", "cos2phi", "sin2phi", "width", "holds"}
    assert layout.grippers["jaw"].maps["width"].dtype == "float16" and layout.grippers["suction"].maps["sealed"].dtype == "uint8"
    assert verify(tmp_path / "ds") == []
    scene = read_scene(tmp_path / "ds", 1)
    for g in GRIPPERS:
        assert np.array_equal(scene.labels[g].mask, scene.mask)
    info = _biggrasp("dataset", "info", str(tmp_path / "ds"), "--json")
    assert info.returncode == 0, info.stderr
    grippers = json.loads(info.stdout)["grippers"]
    assert set(grippers) == set(GRIPPERS)
    assert set(grippers["jaw"]["histograms"]) == {"quality", "cos2phi", "sin2phi", "width"}
    assert grippers["jaw"]["histograms"]["width"]["range"] == [0.0, 0.085] and grippers["jaw"]["histograms"]["width"]["range_from"] == "declared"
    assert set(grippers["suction"]["shares"]) == {"sealed", "holds"}
