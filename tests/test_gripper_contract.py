"""One suite for every registered gripper (and every Warp device here): the contract of `biggrasp.contact`.

Labels have the declared shapes, dtypes and bounds; ``quality`` is the gripper's default metric of its results;
evaluating the labels' own poses reproduces their results exactly; the labels survive a dataset store within
each map's declared precision; records and pictures are made from the declarations alone; the head's grasp
decoding picks ranked grasps inside the mask. The grippers are every installed one plus the outside example
of ``examples/plugins/gecko_pad`` (registered as an embedded plugin, as if installed).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import warp as wp

from biggrasp.plugin_manager import load_registry
from small_scenes import SIZE_PX, small_scene_pipeline

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "plugins" / "gecko_pad"
REGISTRY = load_registry()
if "gecko_pad" not in REGISTRY.grippers:  # not pip-installed here: register the example as an embedded plugin
    sys.path.insert(0, str(EXAMPLE))
    import biggrasp_gecko_pad.plugin as gecko_plugin  # noqa: E402

    REGISTRY = load_registry(extra_plugins=[("gecko_pad", gecko_plugin)])
GRIPPERS = sorted(REGISTRY.grippers)
wp.init()
DEVICES = ["cpu"] + (["cuda"] if wp.is_cuda_available() else [])


@pytest.fixture(scope="module")
def registry():
    """The installed grippers and the example one (this module's own, overriding the session's)."""
    return REGISTRY


@pytest.fixture(scope="module")
def small_scene(registry, tmp_path_factory):
    """A 4-6-object built-in scene (seed 4, as dropped), its 120 x 120 view and its pipeline config."""
    pipeline, config = small_scene_pipeline(registry, tmp_path_factory.mktemp("poses"))
    scene = pipeline.scene(4)
    return scene, pipeline.render(scene), config


_labels: dict = {}


def labelled(registry, small_scene, gripper: str, device: str):
    """The checked labels of the small scene (made once per gripper and device) with the model that made them."""
    from biggrasp.labelling import label_view, make_contact_model

    if (gripper, device) not in _labels:
        scene, view, _ = small_scene
        definition = registry.gripper(gripper)
        model = make_contact_model(definition, definition.spec_model(), device)
        _labels[gripper, device] = (model, label_view(definition, model, view, scene))
    return _labels[gripper, device]


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("gripper", GRIPPERS)
def test_labels_have_the_declared_maps_shapes_dtypes_and_bounds(registry, small_scene, gripper, device):
    from biggrasp.maps import check_map

    _, view, _ = small_scene
    model, labels = labelled(registry, small_scene, gripper, device)
    declared = registry.gripper(gripper).maps(model.spec)
    assert set(labels.maps) == set(declared) and set(labels.specs) == set(declared)
    assert np.array_equal(labels.mask, view.mask) and labels.mask.sum() > 500
    for name, spec in declared.items():
        array = labels.maps[name]
        assert array.shape == spec.shape(SIZE_PX, SIZE_PX) and array.dtype == np.dtype(spec.dtype), name
        assert check_map(spec, array, labels.mask) is None, name
        assert labels.units[name] == spec.unit
    assert len(labels.results) == labels.mask.sum()
    assert np.all((labels.results.target >= -1) & (labels.results.target <= len(small_scene[0].document.objects)))
    quality = labels.maps["quality"][labels.mask]
    assert 0.0 < quality.max() <= 1.0, "some pixel of a scene of graspable objects has a positive quality"


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("gripper", GRIPPERS)
def test_quality_is_the_default_metric_of_the_results(registry, small_scene, gripper, device):
    from biggrasp.labelling import apply_metric

    scene, view, _ = small_scene
    _, labels = labelled(registry, small_scene, gripper, device)
    definition = registry.gripper(gripper)
    assert labels.metric == definition.default_metric
    again = apply_metric(gripper, labels.replace({}, metric="unknown"), registry.quality_metric(definition.default_metric), view, scene)
    if device == "cpu":
        np.testing.assert_array_equal(again.maps["quality"], labels.maps["quality"])
    else:  # the metric runs on the CPU, whose exp may round eq. 17 an ulp apart from the CUDA kernel's (2 ulp seen after the weighting)
        np.testing.assert_array_max_ulp(again.maps["quality"], labels.maps["quality"], maxulp=4)
    for metric in registry.metrics_for(gripper).values():  # every applicable metric gives a quality in [0, 1] from the same results
        other = apply_metric(gripper, labels, metric, view, scene).maps["quality"]
        assert other.dtype == np.float32 and other.min() >= 0.0 and other.max() <= 1.0 and not np.any(other[~labels.mask])


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("gripper", GRIPPERS)
def test_evaluating_the_label_poses_reproduces_the_labels(registry, small_scene, gripper, device):
    from biggrasp.labelling import evaluate_poses

    scene, _, _ = small_scene
    model, labels = labelled(registry, small_scene, gripper, device)
    again = evaluate_poses(registry.gripper(gripper), model, scene, labels.results.poses)
    assert labels.results.equal(again) == []


@pytest.mark.parametrize("gripper", GRIPPERS)
def test_grasp_at_gives_one_grasp_on_the_object_under_the_point(registry, small_scene, gripper):
    from biggrasp.labelling import grasp_at

    scene, view, _ = small_scene
    model, _ = labelled(registry, small_scene, gripper, "cpu")
    top = max(scene.document.objects, key=lambda o: o.centre_of_mass_m[2])
    results = grasp_at(registry.gripper(gripper), model, view, scene, np.asarray(top.centre_of_mass_m[:2]))
    assert len(results) == 1 and results.target[0] >= 1
    row = results.row(0)
    assert row["approach"][2] > 0 and abs(np.linalg.norm(row["approach"]) - 1.0) < 1e-5


@pytest.mark.parametrize("gripper", GRIPPERS)
def test_labels_survive_a_dataset_store_within_the_declared_precision(registry, small_scene, gripper, tmp_path):
    from biggrasp.data import DatasetLayout, create_dataset, gripper_entry, read_scene, verify, write_shard

    scene, view, config = small_scene
    model, labels = labelled(registry, small_scene, gripper, "cpu")
    definition = registry.gripper(gripper)
    entry = gripper_entry(registry, gripper, model.spec)
    stored_maps = definition.stored_maps(model.spec)
    assert list(entry.maps) == list(stored_maps)
    layout = DatasetLayout(height=SIZE_PX, width=SIZE_PX, num_scenes=1, scenes_per_shard=1, base_seed=scene.document.seed,
                           pipeline=config.model_dump(mode="json"), grippers={gripper: entry})
    create_dataset(tmp_path / "ds", layout)
    write_shard(tmp_path / "ds", 0, [(scene.document.seed, scene.document, view, {gripper: labels.select(list(entry.maps))})])
    assert verify(tmp_path / "ds") == []
    back = read_scene(tmp_path / "ds", 0).labels[gripper]
    np.testing.assert_array_equal(back.mask, labels.mask)
    for name, spec in stored_maps.items():
        assert back.maps[name].dtype == np.dtype(spec.storage), name
        error = np.abs(back.maps[name].astype(np.float64) - labels.maps[name].astype(np.float64)).max()
        assert error <= spec.precision, f"{name}: stored with error {error}, declared precision {spec.precision}"


@pytest.mark.parametrize("gripper", GRIPPERS)
def test_records_and_pictures_come_from_the_declarations(registry, small_scene, gripper, tmp_path):
    from biggrasp.pictures import label_panels, save_labels_png
    from biggrasp.record import Recorder, RunRecord
    from biggrasp.record.reader import image_to_array
    from biggrasp.record.topics import label_topics, log_labels

    _, view, _ = small_scene
    _, labels = labelled(registry, small_scene, gripper, "cpu")
    with Recorder(tmp_path / "l.mcap", command="test", config={}, seed=0, argv=[]) as rec:
        log_labels(rec, gripper, labels, time_ns=1)
    record = RunRecord(tmp_path / "l.mcap")
    topics = {t.topic for t in record.topics() if t.topic.startswith(f"/labels/{gripper}/")}
    expected = {f"/labels/{gripper}/{t}" for name, spec in labels.specs.items() for t in label_topics(name, labels.maps[name], spec)}
    assert topics == expected | {f"/labels/{gripper}/mask"}
    assert len(expected) == sum(spec.channels for spec in labels.specs.values())
    for name, spec in labels.specs.items():
        last = label_topics(name, labels.maps[name], spec)[-1]
        logged = image_to_array(next(record.messages([f"/labels/{gripper}/{last}"])).data)
        np.testing.assert_array_equal(logged, np.asarray(labels.maps[name], dtype=np.float32).reshape(-1, SIZE_PX, SIZE_PX)[-1])
    drawn = [s for s in labels.specs.values() if s.draw != "none"]
    assert len(label_panels(labels)) == sum(s.channels if s.draw == "channels" else 1 for s in drawn) > 0
    assert save_labels_png(view, labels, tmp_path / "l.png").stat().st_size > 5_000


@pytest.mark.parametrize("gripper", GRIPPERS)
def test_the_heads_decoding_picks_ranked_grasps_inside_the_mask(registry, small_scene, gripper):
    from biggrasp.grasp_picking import pick_grasps

    _, view, _ = small_scene
    model, labels = labelled(registry, small_scene, gripper, "cpu")
    definition = registry.gripper(gripper)
    assert definition.network_head is not None
    head = definition.network_head(model.spec)
    assert head.problems(labels.specs) == []
    ranked = pick_grasps(labels.maps, labels.mask, view, head.decoding)
    assert 0 < len(ranked.poses) <= head.decoding.max_grasps
    assert np.all(np.diff(ranked.scores) <= 0)
    assert labels.mask[ranked.pixels[:, 1], ranked.pixels[:, 0]].all()
    assert np.all(ranked.poses.approach[:, 2] > 0)
    np.testing.assert_allclose(ranked.quality, labels.maps["quality"][ranked.pixels[:, 1], ranked.pixels[:, 0]])
