"""Plugin discovery through entry points, hook validation and registry lookups."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import types
from pathlib import Path

import pytest

from biggrasp.errors import PluginError
from biggrasp.hookspecs import hookimpl
from biggrasp.plugin_manager import load_registry
from biggrasp.maps import MapSpec
from biggrasp.registry import GripperDefinition

HERE = Path(__file__).resolve().parent


def _module(name: str, **attrs) -> types.ModuleType:
    module = types.ModuleType(name)
    for key, value in attrs.items():
        setattr(module, key, value)
    return module


def test_bundled_plugin_is_found_through_its_entry_point(registry):
    builtin = next(p for p in registry.plugins if p.name == "builtin")
    assert builtin.distribution == "biggrasp"
    assert builtin.module == "biggrasp.builtin_plugin"
    assert set(builtin.provides["object_sets"]) == {"builtin", "folder"}
    assert builtin.provides["scene_generators"] == ("stacked",)


def test_unknown_names_are_refused_with_the_registered_ones(registry):
    with pytest.raises(PluginError, match=r"unknown gripper 'nope'"):
        registry.gripper("nope")
    with pytest.raises(PluginError, match=r"registered: builtin, folder"):
        registry.object_set("zip")


def test_misspelled_hook_is_an_error():
    def biggrasp_gripers():  # one 'p' short
        return []

    with pytest.raises(PluginError, match="biggrasp_gripers"):
        load_registry(extra_plugins=[("typo", _module("typo", biggrasp_gripers=biggrasp_gripers))])


def test_misspelled_marked_hook_is_an_error():
    @hookimpl
    def biggrasp_object_set():
        return []

    with pytest.raises(PluginError, match="biggrasp_object_set"):
        load_registry(extra_plugins=[("typo", _module("typo", biggrasp_object_set=biggrasp_object_set))])


def test_hook_with_arguments_the_spec_does_not_offer_is_an_error():
    def biggrasp_grippers(device):
        return []

    with pytest.raises(PluginError, match="device"):
        load_registry(extra_plugins=[("args", _module("args", biggrasp_grippers=biggrasp_grippers))])


def test_hook_must_return_a_list():
    with pytest.raises(PluginError, match="must return a list"):
        load_registry(extra_plugins=[("scalar", _module("scalar", biggrasp_grippers=lambda: "probe"))])


def _definition(name: str, **changes) -> GripperDefinition:
    """A gripper definition that satisfies the contract (the installed probe's parts), with `changes`."""
    import dataclasses

    sys.path.insert(0, str(HERE / "plugin_dist"))
    try:
        from biggrasp_probe.plugin import ProbeContactModel, ProbeSpec, probe_maps
    finally:
        sys.path.remove(str(HERE / "plugin_dist"))
    base = GripperDefinition(name=name, spec_model=ProbeSpec, contact_model=ProbeContactModel, map_specs=probe_maps, default_metric="force_ratio")
    return dataclasses.replace(base, **changes)


def test_a_name_registered_twice_names_both_plugins():
    definition = _definition("twin")
    first = _module("first", biggrasp_grippers=lambda: [definition])
    second = _module("second", biggrasp_grippers=lambda: [definition])
    with pytest.raises(PluginError, match=r"'twin' is registered by both 'first' and 'second'"):
        load_registry(extra_plugins=[("first", first), ("second", second)])


def test_embedded_plugin_registers_a_gripper():
    definition = _definition("embedded")
    registry = load_registry(extra_plugins=[("emb", _module("emb", biggrasp_grippers=lambda: [definition]))])
    assert registry.gripper("embedded") is definition
    assert next(p for p in registry.plugins if p.name == "emb").provides == {"grippers": ("embedded",)}


@pytest.fixture(scope="module")
def installed_plugins(tmp_path_factory) -> Path:
    """The test plugin distributions pip-installed into a private target folder."""
    target = tmp_path_factory.mktemp("site")
    for dist in ("plugin_dist", "plugin_dist_broken"):
        subprocess.run(
            [sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--no-build-isolation", "--target", str(target / dist), str(HERE / dist)],
            check=True,
            capture_output=True,
        )
    return target


def _run(code: str, *paths: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(str(p) for p in paths)}
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300)


def test_installed_third_party_gripper_is_discovered_and_labels_a_scene(installed_plugins):
    code = """
import json
from biggrasp.plugin_manager import load_registry
from biggrasp.pipeline import PipelineConfig, ScenePipeline
registry = load_registry()
probe = registry.gripper("probe")
info = next(p for p in registry.plugins if p.name == "probe")
pipeline = ScenePipeline(PipelineConfig.parse({"clutter": {"min_objects": 3, "max_objects": 3}}), registry)
scene = pipeline.scene(0)
view = pipeline.render(scene)
labels = probe.contact_model(probe.spec_model(), "cpu").label(view, scene)
q = labels.maps["quality"]
print(json.dumps({"dist": info.distribution, "version": info.version, "provides": dict(info.provides),
                  "shape": list(q.shape), "mask_equal": bool((labels.mask == view.mask).all()),
                  "q_max": float(q.max()), "q_outside": float(abs(q[~view.mask]).max())}))
"""
    result = _run(code, installed_plugins / "plugin_dist")
    assert result.returncode == 0, result.stderr
    got = json.loads(result.stdout.strip().splitlines()[-1])
    assert got["dist"] == "biggrasp-probe" and got["version"] == "0.3.1"
    assert got["provides"] == {"grippers": ["probe"]}
    assert got["shape"] == [240, 240] and got["mask_equal"]
    assert 0.9 < got["q_max"] <= 1.0 and got["q_outside"] == 0.0


def test_plugins_command_lists_the_installed_plugin(installed_plugins):
    env = {**os.environ, "PYTHONPATH": str(installed_plugins / "plugin_dist")}
    result = subprocess.run([sys.executable, "-m", "biggrasp.cli", "plugins", "--json"], capture_output=True, text=True, env=env, timeout=120)
    assert result.returncode == 0, result.stderr
    rows = {row["name"]: row for row in json.loads(result.stdout)}
    assert rows["probe"]["distribution"] == "biggrasp-probe"
    assert rows["probe"]["version"] == "0.3.1"
    assert rows["builtin"]["provides"]["scene_generators"] == ["stacked"]


def test_plugin_that_fails_to_import_is_named(installed_plugins):
    result = _run("from biggrasp.plugin_manager import load_registry; load_registry()", installed_plugins / "plugin_dist_broken")
    assert result.returncode != 0
    assert "plugin 'broken' (biggrasp-broken 0.0.1" in result.stderr
    assert "a_module_that_does_not_exist" in result.stderr


def test_cli_reports_a_broken_plugin_in_one_line(installed_plugins):
    env = {**os.environ, "PYTHONPATH": str(installed_plugins / "plugin_dist_broken")}
    result = subprocess.run([sys.executable, "-m", "biggrasp.cli", "plugins"], capture_output=True, text=True, env=env, timeout=120)
    assert result.returncode == 2
    assert "Traceback" not in result.stderr
    assert "error: plugin 'broken'" in result.stderr


# ---------------------------------------------------------------------------------------------- the gripper contract


def _bad_maps(spec):
    from biggrasp.maps import MapSpec

    return [MapSpec(name="direction", channels=3, unit="1", bounds=(-1.0, 1.0), precision=1e-3, draw="rgb")]


def _quality_over_one(spec):
    from biggrasp.maps import MapSpec

    return [MapSpec(name="quality", unit="1", bounds=(0.0, 2.0), precision=1e-3)]


class _Executor:
    """An executor class the registry can check without making one: the protocol's methods, nothing simulated."""

    def grasp(self, results, index): ...

    def prepare(self, world): ...

    def grip(self, world, pose, depth_m): ...

    def holding(self, world, grip): ...

    def release(self, world, grip): ...


class _TwoArgumentGripExecutor(_Executor):
    """An executor written before the grasp's depth was part of ``grip``."""

    def grip(self, world, pose=None): ...


@pytest.mark.parametrize(
    "changes, message",
    [
        ({"spec_model": object}, "spec_model must be a biggrasp.config.Config subclass"),
        ({"executor": _TwoArgumentGripExecutor}, "executor class _TwoArgumentGripExecutor: grip(self, world, pose=None) has no parameter for depth_m"),
        ({"executor": type("NoRelease", (), {"grasp": _Executor.grasp, "prepare": _Executor.prepare, "grip": _Executor.grip, "holding": _Executor.holding})},
         "executor class NoRelease: no method release()"),
        ({"contact_model": int}, "has no label(), evaluate(), grasp_at()"),
        ({"map_specs": _bad_maps}, "declares no 'quality' map"),
        ({"map_specs": _quality_over_one}, "bounds within [0, 1]"),
        ({"map_specs": lambda spec: ["quality"]}, "map_specs(spec) fails: TypeError: expected MapSpec"),
        ({"map_specs": lambda spec: [MapSpec(name="quality", unit="1", bounds=(0.0, 1.0), precision=1e-5)]}, "MapSpec"),
        ({"default_metric": "nope"}, "default_metric 'nope' is not a registered quality metric"),
        ({"default_metric": "wrench_resistance"}, "needs wrench limits, and the gripper does not report them"),
        ({"dataset_maps": ("quality", "steps")}, "steps undeclared"),
        ({"network_head": lambda spec: "a head"}, "must return a biggrasp.heads.NetworkHeadSpec"),
    ],
)
def test_a_gripper_that_breaks_the_contract_is_refused_by_name(changes, message):
    bad = _module("bad", biggrasp_grippers=lambda: [_definition("broken_gripper", **changes)])
    with pytest.raises(PluginError) as err:
        load_registry(extra_plugins=[("bad", bad)])
    assert "plugin 'bad': gripper 'broken_gripper' does not satisfy the contract" in str(err.value)
    assert message in str(err.value)


def test_an_executor_class_with_the_protocols_grip_is_accepted():
    module = _module("good", biggrasp_grippers=lambda: [_definition("executing", executor=_Executor)])
    assert load_registry(extra_plugins=[("good", module)]).gripper("executing").executor is _Executor


def test_a_network_head_that_predicts_undeclared_maps_is_refused():
    from biggrasp.heads import GraspDecoding, HeadBranch, HeadOutput, NetworkHeadSpec

    def head(spec):
        return NetworkHeadSpec(branches=[HeadBranch(name="q", outputs=[HeadOutput(map="quality", channels=1, activation="sigmoid"),
                                                                      HeadOutput(map="step", channels=1, activation="sigmoid")])],
                               decoding=GraspDecoding(angle_maps=("cos2phi", "sin2phi")))

    bad = _module("bad", biggrasp_grippers=lambda: [_definition("headless", network_head=head)])
    with pytest.raises(PluginError, match=r"output 'step' is not a declared map.*decoding.angle_maps 'cos2phi' is not a declared map"):
        load_registry(extra_plugins=[("bad", bad)])


def test_a_quality_metric_hook_must_return_definitions():
    bad = _module("bad", biggrasp_quality_metrics=lambda: [("my_metric", print)])
    with pytest.raises(PluginError, match="plugin 'bad': biggrasp_quality_metrics\\(\\) returned .* without a name"):
        load_registry(extra_plugins=[("bad", bad)])


def test_an_embedded_quality_metric_can_be_a_grippers_default(registry):
    import numpy as np

    from biggrasp.registry import QualityMetricDefinition

    metric = QualityMetricDefinition("contact_only", lambda results, context: results.contact.astype(np.float32))
    module = _module("metrics", biggrasp_quality_metrics=lambda: [metric], biggrasp_grippers=lambda: [_definition("probe2", default_metric="contact_only")])
    loaded = load_registry(extra_plugins=[("metrics", module)])
    assert loaded.quality_metric("contact_only") is metric
    assert set(loaded.metrics_for("probe2")) == {"contact_only", "force_ratio", "mass_centre", "lift"}
    assert set(loaded.metrics_for("suction")) == set(loaded.quality_metrics)
