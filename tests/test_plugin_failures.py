"""A gripper plugin that raises, returns the wrong shape, NaN or values outside its declared bounds is reported by
name with what was wrong, and does not take down a run of other grippers."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from biggrasp.labelling import GripperError
from biggrasp.plugin_manager import load_registry

HERE = Path(__file__).resolve().parent
EXPECTED = {
    "faulty_raises": "label() raised RuntimeError: the pad model diverged",
    "faulty_shape": "map 'quality' has shape (119, 120), expected (..., 120, 120)",
    "faulty_nan": "map 'quality' has",
    "faulty_bounds": "map 'quality' has",
}
DETAIL = {"faulty_nan": "NaN or infinite values", "faulty_bounds": "outside its bounds [0, 1] (min 1.5, max 1.5)"}
SMALL = "clutter: {min_objects: 2, max_objects: 3}\ncamera: {width_px: 120, height_px: 120, focal_px: 262.5}\nsettle: {engine: none}\n"


@pytest.fixture(scope="module")
def faulty_site(tmp_path_factory) -> Path:
    target = tmp_path_factory.mktemp("site") / "faulty"
    subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--no-build-isolation", "--target", str(target),
                    str(HERE / "plugin_dist_faulty")], check=True, capture_output=True)
    return target


@pytest.fixture(scope="module")
def faulty_registry():
    """The installed plugins plus the faulty grippers, their module loaded from its file (a folder on sys.path
    could expose build metadata that registers them a second time)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("biggrasp_faulty_embedded", HERE / "plugin_dist_faulty" / "biggrasp_faulty" / "plugin.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return load_registry(extra_plugins=[("faulty_embedded", module)])


@pytest.fixture(scope="module")
def scene_and_view(tmp_path_factory):
    from biggrasp.pipeline import PipelineConfig, ScenePipeline

    path = tmp_path_factory.mktemp("cfg") / "small.yaml"
    path.write_text(SMALL)
    pipeline = ScenePipeline(PipelineConfig.from_file(path), load_registry())
    scene = pipeline.scene(0)
    return scene, pipeline.render(scene)


@pytest.mark.parametrize("gripper", sorted(EXPECTED))
def test_a_faulty_gripper_is_named_with_what_was_wrong(faulty_registry, scene_and_view, gripper):
    from biggrasp.labelling import label_view, make_contact_model

    scene, view = scene_and_view
    definition = faulty_registry.gripper(gripper)
    with pytest.raises(GripperError) as err:
        label_view(definition, make_contact_model(definition, definition.spec_model(), "cpu"), view, scene)
    message = str(err.value)
    assert message.startswith(f"gripper {gripper!r}: ") and EXPECTED[gripper] in message and DETAIL.get(gripper, "") in message


def test_compare_reports_a_faulty_gripper_and_finishes_the_others(faulty_site, tmp_path):
    (tmp_path / "small.yaml").write_text(SMALL)
    env = {**os.environ, "PYTHONPATH": str(faulty_site)}
    result = subprocess.run([sys.executable, "-m", "biggrasp.cli", "compare", "--scenes", "2", "--grippers", "faulty_nan,suction,faulty_raises",
                             "--config", str(tmp_path / "small.yaml"), "--out", str(tmp_path / "out")], capture_output=True, text=True, env=env, timeout=600)
    assert result.returncode == 2 and "Traceback" not in result.stderr
    errors = [line for line in result.stderr.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and "2 gripper(s) failed" in errors[0]
    assert "faulty_nan" in errors[0] and "NaN or infinite" in errors[0] and "faulty_raises" in errors[0] and "RuntimeError" in errors[0]
    import json

    report = json.loads((tmp_path / "out" / "report.json").read_text())
    assert report["grippers"] == ["suction"] and set(report["failed"]) == {"faulty_nan", "faulty_raises"}
    assert report["per_gripper"]["suction"]["scenes"] == 2
    assert "faulty_nan" in (tmp_path / "out" / "report.md").read_text()


def test_label_with_a_faulty_gripper_is_one_error_line(faulty_site, tmp_path):
    env = {**os.environ, "PYTHONPATH": str(faulty_site)}
    (tmp_path / "small.yaml").write_text(SMALL)
    made = subprocess.run([sys.executable, "-m", "biggrasp.cli", "scene", "--out", str(tmp_path / "s.json"), "--config", str(tmp_path / "small.yaml")],
                          capture_output=True, text=True, env=env, timeout=300)
    assert made.returncode == 0, made.stderr
    result = subprocess.run([sys.executable, "-m", "biggrasp.cli", "label", str(tmp_path / "s.json"), "--gripper", "faulty_bounds", "--out",
                             str(tmp_path / "l.npz")], capture_output=True, text=True, env=env, timeout=300)
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert "error: gripper 'faulty_bounds': map 'quality' has" in result.stderr and "outside its bounds" in result.stderr
