"""Training and evaluating the chameleon head's ``holds`` output: flag scores and decoded-grasp holding shares
against hand counts, datasets read for it (and refused without it), checkpoints from before the output
(evaluated as before, a run begun with them refused on resume), and a few hundred CPU steps that learn it."""

from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from biggrasp.cli.main import run as cli_run
from biggrasp.errors import DatasetError, NetworkError
from biggrasp.heads import GraspDecoding, NetworkHeadSpec
from biggrasp.network import BigNetConfig, bignet
from biggrasp.network.checkpoint import save_checkpoint
from biggrasp.network.data import dataset_head
from biggrasp.network.metrics import FlagMeter, TopGraspMeter
from biggrasp.network.train import TrainConfig, train

GRIPPER = "chameleon_dhef"
SLIM = {"encoder_channels": [16, 8, 8], "encoder_kernels": [9, 3, 3]}


pytestmark = pytest.mark.usefixtures("one_torch_thread")  # see conftest


def generate(directory: Path, tmp: Path, scenes: int, *, table_m: float, objects: tuple[int, int], **object_set) -> Path:
    """64 x 64 px chameleon-labelled scenes of built-in objects (not settled), through the CLI; `object_set`:
    `ObjectSetConfig` fields (names, scales, density_kg_m3)."""
    object_set = {"kind": "builtin", "cache_dir": str(tmp / "cache"), **object_set}
    config = tmp / f"pipeline-{directory.name}.json"
    config.write_text(json.dumps({
        "objects": object_set,
        "clutter": {"table_size_m": table_m, "min_objects": objects[0], "max_objects": objects[1]},
        "camera": {"width_px": 64, "height_px": 64, "focal_px": 140.0},
        "settle": {"engine": "none"},
    }))
    assert cli_run(["generate", "--out", str(directory), "--scenes", str(scenes), "--grippers", GRIPPER, "--config", str(config),
                    "--workers", "1", "--shard-size", "16"]) == 0
    return directory


@pytest.fixture(scope="module")
def small_dataset(tmp_path_factory) -> Path:
    tmp = tmp_path_factory.mktemp("holds-data")
    return generate(tmp / "data", tmp, 16, table_m=0.35, objects=(3, 5))


def without_holds(head: NetworkHeadSpec) -> NetworkHeadSpec:
    """The chameleon head as it was before it predicted ``holds`` (what older checkpoints store)."""
    data = head.model_dump(mode="json")
    for branch in data["branches"]:
        branch["outputs"] = [o for o in branch["outputs"] if o["map"] != "holds"]
    return NetworkHeadSpec.model_validate(data)


def registry_without_holds(registry):
    """The registry with the chameleon's head as it was before the holds output."""
    definition = registry.gripper(GRIPPER)
    original = definition.network_head
    old = dataclasses.replace(definition, network_head=lambda spec: without_holds(original(spec)))
    return dataclasses.replace(registry, grippers={**registry.grippers, GRIPPER: old})


def config(data: Path, **changes) -> TrainConfig:
    values = {"data": str(data), "gripper": GRIPPER, "epochs": 1, "batch": 4, "lr": 2e-3, "test_fraction": 0.25,
              "checkpoint_every": 2, "network": SLIM, **changes}
    return TrainConfig.parse(values)


# ---------------------------------------------------------------------------------------------- metrics


def test_flag_scores_count_pixels_of_the_mask_at_one_half():
    head = NetworkHeadSpec.model_validate({
        "branches": [{"name": "q", "outputs": [
            {"map": "quality", "channels": 1, "activation": "sigmoid"},
            {"map": "holds", "channels": 1, "activation": "sigmoid", "loss": "masked_bce"}]}],
        "decoding": {"holds_map": "holds"},
    })
    meter = FlagMeter(head)
    assert [o.map for o in meter.outputs] == ["holds"]  # quality is not a flag
    pred = torch.tensor([0.9, 0.6, 0.5, 0.2, 0.1, 0.99]).view(1, 1, 1, 6)
    label = torch.tensor([1.0, 0.0, 1.0, 1.0, 0.0, 0.0]).view(1, 1, 6)
    mask = torch.tensor([True, True, True, True, True, False]).view(1, 1, 6)  # the last pixel is background
    meter.add({"holds": pred}, {"mask": mask, "holds": label})
    m = meter.means()
    # over the 5 mask pixels: tp 2 (0.9, 0.5), fp 1 (0.6), fn 1 (0.2), tn 1 (0.1)
    assert m["holds_accuracy"] == pytest.approx(3 / 5)
    assert m["holds_precision"] == pytest.approx(2 / 3)
    assert m["holds_recall"] == pytest.approx(2 / 3)
    assert m["holds_label_share"] == pytest.approx(3 / 5) and m["holds_majority_accuracy"] == pytest.approx(3 / 5)
    empty = FlagMeter(head)
    empty.add({"holds": torch.zeros(1, 1, 1, 6)}, {"mask": mask, "holds": torch.zeros(1, 1, 6)})
    e = empty.means()
    assert e["holds_precision"] is None and e["holds_recall"] is None and e["holds_accuracy"] == 1.0


def test_decoded_grasps_are_judged_by_the_labels_holds():
    decoding = GraspDecoding(holds_map="holds", smoothing_sigma_px=0.0, min_distance_px=2, threshold=0.05)
    meter = TopGraspMeter(decoding, top=2)
    h = w = 12
    quality = torch.zeros(2, 1, h, w)
    quality[0, 0, 2, 2], quality[0, 0, 8, 8], quality[0, 0, 2, 9] = 0.9, 0.6, 0.3  # scene 0: three peaks
    quality[1, 0, 5, 5] = 0.8  # scene 1: one peak
    pred_holds = torch.ones(2, 1, h, w)
    pred_holds[0, 0, 2, 2] = 0.1  # the network says the best peak of scene 0 does not hold
    label = torch.ones(2, h, w)
    label[0, 2, 2] = 0.0  # ... and it does not; the second (8, 8) holds, the third (2, 9) does not
    label[0, 2, 9] = 0.0
    label[1, 5, 5] = 0.0  # scene 1's only peak does not hold, and the network did not see it
    mask = torch.ones(2, h, w, dtype=torch.bool)
    meter.add({"quality": quality, "holds": pred_holds}, {"mask": mask, "holds": label})
    m = meter.means()
    # gated: scene 0 proposes (8, 8) then (2, 9); scene 1 proposes (5, 5)
    assert m["top1_holds"] == pytest.approx(1 / 2)
    assert m["top2_holds"] == pytest.approx(1 / 3)
    # the quality alone: (2, 2) in scene 0 and (5, 5) in scene 1, neither holds
    assert m["top1_holds_quality_only"] == 0.0
    assert m["scenes"] == 2 and m["scenes_with_grasp"] == 2
    none = TopGraspMeter(decoding)
    none.add({"quality": quality, "holds": torch.zeros(2, 1, h, w)}, {"mask": mask, "holds": label})
    assert none.means()["top1_holds"] is None and none.means()["scenes_with_grasp"] == 0


# ---------------------------------------------------------------------------------------------- datasets


def test_training_reads_the_datasets_holds_and_refuses_a_dataset_without_it(small_dataset, registry, tmp_path):
    head, _, units = dataset_head(small_dataset, GRIPPER, registry)
    assert "holds" in [o.map for o in head.outputs] and units["holds"] == "1"
    from biggrasp.data.torch_dataset import GraspDataset

    sample = GraspDataset(small_dataset, GRIPPER, maps=[o.map for o in head.outputs])[0]
    assert sample["holds"].dtype == torch.float32 and set(np.unique(sample["holds"].numpy())) <= {0.0, 1.0}
    # a dataset labelled without the holds map (as datasets made before it existed are)
    old = tmp_path / "old"
    shutil.copytree(small_dataset, old)
    layout_path = old / "dataset.json"
    layout = json.loads(layout_path.read_text())
    del layout["grippers"][GRIPPER]["maps"]["holds"]
    layout_path.write_text(json.dumps(layout))
    with pytest.raises(DatasetError, match="lack map 'holds' that its network head predicts.*generate it again"):
        dataset_head(old, GRIPPER, registry)


# ---------------------------------------------------------------------------------------------- checkpoints from before holds


def test_a_run_begun_before_the_holds_output_is_refused_on_resume(small_dataset, registry, tmp_path):
    run = tmp_path / "run"
    cfg = config(small_dataset, max_steps=4)
    first = train(cfg, run, progress=False, cache=True, registry=registry_without_holds(registry), time_limit_s=1e-6)
    assert first["stopped_early"] and first["step"] == 1  # a resumable checkpoint of the old head
    with pytest.raises(NetworkError, match=r"the run's head predicts \(quality: quality; .*\), the gripper's head now \(quality: quality, holds; "):
        train(cfg, run, progress=False, cache=True, registry=registry)


def test_evaluate_scores_holds_and_judges_grasps_also_for_a_checkpoint_without_holds(small_dataset, registry, tmp_path, capsys):
    spec = registry.gripper(GRIPPER).spec_model.parse({}).model_dump(mode="json")
    new = bignet(GRIPPER, registry=registry, config=BigNetConfig(**SLIM), seed=1).eval()
    old = bignet(head=without_holds(new.head), config=BigNetConfig(**SLIM), gripper=GRIPPER, spec=spec).eval()
    old.load_state_dict({k: v for k, v in new.state_dict().items() if ".heads.holds." not in k}, strict=True)  # the same Q, D, S
    results = {}
    for name, model in (("new", new), ("old", old)):
        path = save_checkpoint(tmp_path / name, model, training={"step": 0})
        capsys.readouterr()
        assert cli_run(["evaluate", "--data", str(small_dataset), "--checkpoint", str(path), "--split", "all", "--workers", "0", "--json"]) == 0
        (results[name],) = json.loads(capsys.readouterr().out)["datasets"]
    new_r, old_r = results["new"], results["old"]
    assert new_r["scenes"] == old_r["scenes"] == 16
    assert set(new_r["flags"]) == {"holds_accuracy", "holds_precision", "holds_recall", "holds_label_share", "holds_majority_accuracy"}
    assert 0.0 <= new_r["holds_accuracy"] <= 1.0 and 0.5 <= new_r["holds_majority_accuracy"] <= 1.0
    assert old_r["flags"] == {} and "eps_holds" not in old_r["errors"]  # nothing predicted, nothing scored
    for r in (new_r, old_r):  # the labels judge the decoded grasps of either
        g = r["grasps"]
        assert g["scenes"] == 16 and 0 < g["scenes_with_grasp"] <= 16 and 0.0 <= g["top1_holds"] <= 1.0
    # without a holds prediction the gate is open: the decoded grasps are the quality's own
    assert old_r["grasps"]["top1_holds"] == old_r["grasps"]["top1_holds_quality_only"]
    # the same weights but for the holds head: Q, D and S predictions, and so their errors, are the same
    for key in ("eps_q", "eps_d_deg", "eps_s_mm"):
        assert new_r[key] == pytest.approx(old_r[key], rel=1e-6), key
    from biggrasp.network.evaluate import table_rows

    header, rows = table_rows({"datasets": [new_r]})
    assert header[:3] == ["metric", "this model (data)", "training means (data)"]
    graspable = [f"{k}, quality label > 0" for k in ("eps_q", "eps_holds", "eps_d_deg", "eps_s_mm")]
    assert [r[0] for r in rows] == ["eps_q", "eps_holds", "eps_d_deg", "eps_s_mm", *graspable, "holds_accuracy", "holds_precision", "holds_recall",
                                    "holds_majority_accuracy", "top1_holds", "top5_holds", "top1_holds_quality_only"]
    # over the pixels whose quality label is above 0: fewer pixels, no paper column
    assert 0 < new_r["graspable_pixels"] < new_r["pixels"] and set(new_r["errors_graspable"]) == set(new_r["errors"])
    assert all(r[3:] == ["-", "-"] for r in rows if r[0] in graspable)
    assert rows[8][1] == f"{new_r['holds_accuracy']:.4g}"


# ---------------------------------------------------------------------------------------------- learning


@pytest.mark.slow
def test_a_few_hundred_cpu_steps_learn_which_grasps_hold(tmp_path_factory, capsys):
    """160 scenes of 2-4 cubes as dense as steel (8000 kg/m³) in two sizes on a 0.15 m table: a 57 mm cube
    weighs 1.47 kg, more than the pad lifts with the safety factor of 1.5 nearly anywhere on it; a 28.5 mm one
    weighs 0.18 kg and holds wherever the pad seals or wraps (on average 4 % of a big cube's pixels hold, 75 % of
    a small one's). Eq. 20's quality does not know the weight, so the holds
    output has to learn it. After 300 steps of 8 on the narrow backbone, on the held-out scenes: the holds
    accuracy is well above always answering the majority class, and the top-ranked grasp holds far more often
    with the prediction's gate than by the quality alone."""
    tmp = tmp_path_factory.mktemp("learn-holds")
    data = generate(tmp / "data", tmp, 160, table_m=0.15, objects=(2, 4), names=["cube"], scales=[0.5, 1.0], density_kg_m3=8000.0)
    cfg = config(data, epochs=100, max_steps=300, batch=8, lr=2e-3, test_fraction=0.2, checkpoint_every=100)
    summary = train(cfg, tmp / "run", progress=False, cache=True)
    flags, errors, baseline = summary["validation"]["flags"], summary["validation"]["errors"], summary["baseline_errors"]
    majority = flags["holds_majority_accuracy"]
    assert 0.6 < majority < 0.95, flags  # both classes are present in the held-out pixels
    assert 1.0 - flags["holds_accuracy"] < 0.75 * (1.0 - majority), flags  # a quarter of the majority rule's mistakes gone
    assert errors["eps_q"] < 0.8 * baseline["eps_q"] and errors["eps_d_deg"] < 0.75 * baseline["eps_d_deg"], (errors, baseline)

    capsys.readouterr()
    assert cli_run(["evaluate", "--data", str(data), "--checkpoint", str(tmp / "run"), "--workers", "0", "--json"]) == 0
    (entry,) = json.loads(capsys.readouterr().out)["datasets"]
    assert entry["holds_accuracy"] == pytest.approx(flags["holds_accuracy"], rel=1e-9)  # the same held-out scenes and noise
    grasps = entry["grasps"]
    assert grasps["scenes_with_grasp"] >= 0.6 * grasps["scenes"], grasps
    assert grasps["top1_holds"] >= grasps["top1_holds_quality_only"] + 0.4, grasps
