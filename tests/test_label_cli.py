"""``biggrasp label`` and ``biggrasp grasp`` with every bundled gripper, and ``label --metric``."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
import trimesh


def _biggrasp(*args):
    return subprocess.run([sys.executable, "-m", "biggrasp.cli", *args], capture_output=True, text=True, timeout=600)


@pytest.fixture(scope="module")
def scene_file(tmp_path_factory):
    folder = tmp_path_factory.mktemp("scene")
    made = _biggrasp("scene", "--out", str(folder / "s.json"), "--seed", "2", "--settle", "none")
    assert made.returncode == 0, made.stderr
    return folder / "s.json"


@pytest.mark.parametrize("gripper, maps", [("suction", ("approach", "quality", "sealed", "strain")), ("jaw", ("quality", "cos2phi", "sin2phi", "width"))])
def test_label_writes_the_declared_maps_a_picture_and_per_object_statistics(scene_file, tmp_path, gripper, maps):
    result = _biggrasp("label", str(scene_file), "--gripper", gripper, "--size", "96", "--out", str(tmp_path / "l.npz"), "--png", str(tmp_path / "l.png"), "--json")
    assert result.returncode == 0, result.stderr
    got = json.loads(result.stdout)
    assert got["metric"] == "wrench_resistance" and got["grasps"] > 0
    with np.load(tmp_path / "l.npz") as data:
        for name in maps:
            assert data[name].shape[-2:] == (96, 96), name
        held = data["holds"][data["mask"]].mean()
    assert got["stats"]["summary"]["holding_share"] == pytest.approx(held, rel=1e-6)
    assert (tmp_path / "l.png").stat().st_size > 10_000
    from biggrasp.record import RunRecord

    topics = {t.topic for t in RunRecord(tmp_path / "l.mcap").topics()}
    assert f"/labels/{gripper}/quality" in topics and "/labels/stats" in topics


def test_label_metric_refills_quality_from_the_same_grasps(scene_file, tmp_path):
    own = _biggrasp("label", str(scene_file), "--gripper", "suction", "--size", "96", "--out", str(tmp_path / "own.npz"))
    lift = _biggrasp("label", str(scene_file), "--gripper", "suction", "--size", "96", "--metric", "lift", "--out", str(tmp_path / "lift.npz"), "--json")
    assert own.returncode == 0 and lift.returncode == 0, own.stderr + lift.stderr
    assert json.loads(lift.stdout)["metric"] == "lift"
    with np.load(tmp_path / "own.npz") as a, np.load(tmp_path / "lift.npz") as b:
        for name in a.files:
            if name != "quality":
                assert np.array_equal(a[name], b[name]), name
        assert not np.array_equal(a["quality"], b["quality"])
        assert np.all(b["quality"][b["holds"] == 0] == 0)  # lift: 0 where the grasp does not hold


def test_grasp_of_a_suction_cup_on_a_box_top_and_of_a_jaw_across_a_bar(tmp_path):
    trimesh.creation.box((0.06, 0.06, 0.04)).export(tmp_path / "box.stl")
    trimesh.creation.box((0.04, 0.15, 0.03)).export(tmp_path / "bar.stl")
    cup = _biggrasp("grasp", "--gripper", "suction", "--mesh", str(tmp_path / "box.stl"), "--at", "0", "0", "--json")
    assert cup.returncode == 0, cup.stderr
    got = json.loads(cup.stdout)
    assert got["sealed"] and got["failure"] == 0 and got["holds"] and 0 < got["quality_wrench_resistance"] < 1
    assert got["force_n"] == pytest.approx(6e4 * np.pi * 0.015**2, rel=1e-5) and got["approach"] == pytest.approx([0, 0, 1], abs=1e-5)
    jaw = _biggrasp("grasp", "--gripper", "jaw", "--mesh", str(tmp_path / "bar.stl"), "--at", "0", "0", "--json")
    assert jaw.returncode == 0, jaw.stderr
    got = json.loads(jaw.stdout)
    assert got["graspable"] and got["width_m"] == pytest.approx(0.04, abs=3e-4) and abs(got["closing_axis"][0]) > 0.98
    edge = _biggrasp("grasp", "--gripper", "suction", "--mesh", str(tmp_path / "box.stl"), "--at", "0.029", "0", "--approach", "0", "0", "1", "--json")
    assert edge.returncode == 0 and not json.loads(edge.stdout)["sealed"]
