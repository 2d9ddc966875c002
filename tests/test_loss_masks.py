"""Per-output loss masks (`HeadOutput.loss_where`): an output's loss taken only where another output's label is
above 0 (the jaw's angle and width where a grasp has quality), against hand computation; pixels outside it
change neither the loss nor its gradient; an empty mask gives 0; divisors over several processes; the head's
validation; old heads (without the field) and the shipped jaw model."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
import torch

from biggrasp.errors import ConfigError, NetworkError
from biggrasp.heads import NetworkHeadSpec
from biggrasp.network.losses import head_loss, local_counts, loss_masks

pytestmark = pytest.mark.usefixtures("one_torch_thread")  # see conftest


def _head(**where) -> NetworkHeadSpec:
    """Q over the foreground; sin 2φ and the width (scale 0.1) where `where` says (default: where Q > 0)."""
    where = where or {"loss_where": "quality"}
    return NetworkHeadSpec.parse({
        "branches": [{"name": "b", "outputs": [
            {"map": "quality", "channels": 1, "activation": "sigmoid"},
            {"map": "sin2phi", "channels": 1, "activation": "tanh", **where},
            {"map": "width", "channels": 1, "activation": "sigmoid", "scale": 0.1, **where}]}],
        "decoding": {},
    })


def _batch() -> dict[str, torch.Tensor]:
    """One 1 x 4 scene: pixels 0-2 foreground, Q labels 0, 0.5, 0.8 there (0.9 off the mask)."""
    return {"mask": torch.tensor([[[True, True, True, False]]]),
            "quality": torch.tensor([[[0.0, 0.5, 0.8, 0.9]]]),
            "sin2phi": torch.tensor([[[0.0, 1.0, -1.0, 1.0]]]),
            "width": torch.tensor([[[0.0, 0.04, 0.06, 0.05]]])}


def _prediction(requires_grad: bool = False) -> dict[str, torch.Tensor]:
    pred = {"quality": torch.tensor([[[[0.1, 0.5, 0.6, 0.0]]]]), "sin2phi": torch.tensor([[[[0.7, 0.5, -0.5, 0.0]]]]),
            "width": torch.tensor([[[[0.09, 0.05, 0.03, 0.0]]]])}
    return {k: v.clone().requires_grad_(requires_grad) for k, v in pred.items()}


def test_the_masked_loss_is_the_mean_over_the_mask_pixels_where_the_named_label_is_positive():
    pred = _prediction()
    total, parts = head_loss(_head(), pred, pred, _batch())
    assert float(parts["quality"]) == pytest.approx((0.1**2 + 0.0**2 + 0.2**2) / 3)  # the whole foreground
    assert float(parts["sin2phi"]) == pytest.approx((0.5**2 + 0.5**2) / 2)  # pixels 1 and 2 only
    assert float(parts["width"]) == pytest.approx(((0.01 / 0.1) ** 2 + (0.03 / 0.1) ** 2) / 2)
    assert float(total) == pytest.approx(sum(float(v) for v in parts.values()))
    old_total, old = head_loss(_head(loss_where=None), pred, pred, _batch())  # today's loss: every foreground pixel
    assert float(old["sin2phi"]) == pytest.approx((0.7**2 + 0.5**2 + 0.5**2) / 3)
    assert float(old["quality"]) == float(parts["quality"])


def test_pixels_whose_quality_label_is_0_change_neither_the_angle_loss_nor_its_gradient():
    torch.manual_seed(0)
    n, h, w = 2, 6, 7
    mask = torch.rand(n, h, w) < 0.8
    quality = torch.where(torch.rand(n, h, w) < 0.5, torch.rand(n, h, w), torch.zeros(n, h, w))
    batch = {"mask": mask, "quality": quality, "sin2phi": torch.rand(n, h, w) * 2 - 1, "width": torch.rand(n, h, w) * 0.1}
    zero = mask & (quality == 0)
    assert zero.any() and (mask & (quality > 0)).any()
    pred = {k: torch.rand(n, 1, h, w) for k in ("quality", "sin2phi", "width")}
    # the same batch with other labels and other predictions of sin 2φ and width at the q = 0 pixels
    other_batch = {**batch, "sin2phi": torch.where(zero, -batch["sin2phi"] + 0.3, batch["sin2phi"]),
                   "width": torch.where(zero, torch.full_like(batch["width"], 0.085), batch["width"])}
    zero4 = zero.unsqueeze(1)
    other_pred = {**pred, "sin2phi": torch.where(zero4, torch.rand(n, 1, h, w), pred["sin2phi"]),
                  "width": torch.where(zero4, torch.rand(n, 1, h, w), pred["width"])}

    def loss_and_grads(p: dict[str, torch.Tensor], b: dict[str, torch.Tensor]):
        p = {k: v.clone().requires_grad_(True) for k, v in p.items()}
        _, parts = head_loss(_head(), p, p, b)
        (parts["sin2phi"] + parts["width"]).backward()
        return parts, {k: p[k].grad for k in ("sin2phi", "width")}

    parts, grads = loss_and_grads(pred, batch)
    other_parts, other_grads = loss_and_grads(other_pred, other_batch)
    for k in ("sin2phi", "width"):
        assert float(parts[k].detach()) == float(other_parts[k].detach()) > 0.0
        assert torch.equal(grads[k], other_grads[k])
        assert not grads[k][zero4].any() and grads[k][mask.unsqueeze(1) & ~zero4].abs().min() > 0
    # with the old loss the q = 0 pixels count: the two differ
    _, old = head_loss(_head(loss_where=None), pred, pred, batch)
    _, old_other = head_loss(_head(loss_where=None), other_pred, other_pred, other_batch)
    assert float(old["sin2phi"]) != float(old_other["sin2phi"])


def test_a_batch_without_a_positive_pixel_gives_a_loss_of_0_and_no_nan():
    batch = {**_batch(), "quality": torch.zeros(1, 1, 4)}
    pred = _prediction(requires_grad=True)
    total, parts = head_loss(_head(), pred, pred, batch)
    assert float(parts["sin2phi"].detach()) == 0.0 and float(parts["width"].detach()) == 0.0
    assert torch.isfinite(total) and float(total.detach()) == float(parts["quality"].detach())
    total.backward()
    assert not pred["sin2phi"].grad.any() and not pred["width"].grad.any()
    empty = {k: torch.zeros_like(v) for k, v in batch.items()}  # no foreground at all
    total, parts = head_loss(_head(), pred, pred, empty)
    assert all(float(v.detach()) == 0.0 for v in parts.values()) and float(total.detach()) == 0.0


def test_one_divisor_per_distinct_mask_and_split_shares_add_up_to_the_global_batch():
    """Two simulated processes, each with half of a batch: with the divisors of the whole batch (what
    `global_counts` all-reduces) the two shares' losses add up to the one-process loss of the whole batch; the
    divisors come in one call with one count per distinct mask (the foreground, and where Q > 0), not per output."""
    torch.manual_seed(1)
    n, h, w = 4, 5, 5
    mask = torch.rand(n, h, w) < 0.7
    batch = {"mask": mask, "quality": torch.where(torch.rand(n, h, w) < 0.4, torch.rand(n, h, w), torch.zeros(n, h, w)),
             "sin2phi": torch.rand(n, h, w) * 2 - 1, "width": torch.rand(n, h, w) * 0.1}
    pred = {k: torch.rand(n, 1, h, w) for k in ("quality", "sin2phi", "width")}
    head = _head()
    whole, whole_parts = head_loss(head, pred, pred, batch)
    shares = [[0, 2], [1, 3]]  # process r takes positions r, r + 2
    local = [local_counts(list(loss_masks(head, {k: v[rows] for k, v in batch.items()}).values())) for rows in shares]
    summed = local[0] + local[1]  # what the all-reduce gives every process
    calls = []

    def reduced(masks):
        calls.append(len(masks))
        return summed

    total = torch.zeros(())
    parts = {k: torch.zeros(()) for k in whole_parts}
    for rows in shares:
        share_loss, share_parts = head_loss(head, {k: v[rows] for k, v in pred.items()}, {k: v[rows] for k, v in pred.items()},
                                            {k: v[rows] for k, v in batch.items()}, counts=reduced)
        total = total + share_loss
        parts = {k: parts[k] + share_parts[k] for k in parts}
    assert calls == [2, 2]
    assert float(total) == pytest.approx(float(whole), rel=1e-6)
    for k in whole_parts:
        assert float(parts[k]) == pytest.approx(float(whole_parts[k]), rel=1e-6), k
    assert summed.tolist() == [float(mask.sum()), float((mask & (batch["quality"] > 0)).sum())]


def test_global_counts_sum_each_mask_in_one_process():
    from biggrasp.network.distributed import global_counts

    masks = list(loss_masks(_head(), _batch()).values())
    assert global_counts(masks).tolist() == [3.0, 2.0]


def test_loss_where_must_name_a_one_channel_output_of_the_head():
    with pytest.raises(ConfigError, match=r"output 'sin2phi': loss_where 'graspable' is not an output of this head \(its outputs: quality, sin2phi, width\)"):
        _head(loss_where="graspable")
    with pytest.raises(ConfigError, match="output 'quality': loss_where 'approach' has 3 channels"):
        NetworkHeadSpec.parse({"branches": [{"name": "b", "outputs": [
            {"map": "quality", "channels": 1, "activation": "sigmoid", "loss_where": "approach"},
            {"map": "approach", "channels": 3, "activation": "l2_normalize"}]}], "decoding": {}})
    with pytest.raises(NetworkError, match="no label 'quality' that output 'sin2phi' takes its loss where"):
        loss_masks(_head(), {k: v for k, v in _batch().items() if k != "quality"})


def test_a_head_stored_without_the_field_reads_as_the_foreground_loss():
    data = _head(loss_where=None).model_dump(mode="json")
    for o in data["branches"][0]["outputs"]:
        del o["loss_where"]  # a head JSON written before the field existed
    assert all(o.loss_where is None for o in NetworkHeadSpec.parse(data).outputs)


def test_the_evaluation_figure_shows_each_error_where_its_loss_is_taken(tmp_path):
    """Fig. 8's error panels: the foreground for Q, the foreground pixels whose Q label is above 0 for sin 2φ
    and the width (elsewhere they were never trained); the figure is drawn with them."""
    from types import SimpleNamespace

    import numpy as np

    from biggrasp.network.evaluate import error_region, save_figure

    head, batch = _head(), _batch()
    entry = {"scene": 0, "depth": np.full((1, 4), 0.5, np.float32), "mask": batch["mask"][0].numpy()}
    for o in head.outputs:
        entry[f"{o.map}/label"] = batch[o.map][0].numpy()
        entry[f"{o.map}/pred"] = _prediction()[o.map][0, 0].numpy()
        entry[f"{o.map}/error"] = np.abs(entry[f"{o.map}/pred"] - entry[f"{o.map}/label"])
    regions = {o.map: error_region(o, entry).tolist() for o in head.outputs}
    assert regions == {"quality": [[True, True, True, False]], "sin2phi": [[False, True, True, False]], "width": [[False, True, True, False]]}
    result = {"scenario": "s1", "data": str(tmp_path), "error_keys": {o.map: f"eps_{o.map}" for o in head.outputs}}
    path = save_figure(tmp_path / "fig8.png", [(result, [entry])], SimpleNamespace(head=head))
    assert path.stat().st_size > 1000


def test_the_jaw_trains_angle_and_width_where_a_grasp_has_quality_and_the_suction_cup_everywhere(registry):
    def head(gripper):
        definition = registry.gripper(gripper)
        return {o.map: o.loss_where for o in definition.network_head(definition.spec_model.parse({})).outputs}

    assert head("jaw") == {"quality": None, "cos2phi": "quality", "sin2phi": "quality", "width": "quality"}
    assert set(head("suction").values()) == {None}  # its approach axis and seal flag mean something at every foreground pixel


def test_the_shipped_jaw_model_trains_its_head_as_declared_and_a_copy_without_loss_where_still_loads(registry, monkeypatch, tmp_path):
    import shutil

    from biggrasp.models import shipped_models
    from biggrasp.network.checkpoint import load_model, pair

    monkeypatch.delenv("BIGGRASP_MODELS_DIR", raising=False)
    weights = shipped_models()["jaw"]
    model = load_model(weights)
    definition = registry.gripper("jaw")
    plugin = definition.network_head(definition.spec_model.parse(model.spec))
    assert model.head.decoding == plugin.decoding and model.head.outputs == plugin.outputs
    assert {o.loss_where for o in model.head.outputs} == {None, "quality"}

    old = tmp_path / weights.name  # the same model as checkpoints from before loss_where store it
    shutil.copy(weights, old)
    document = json.loads(pair(weights)[1].read_text())
    for branch in document["head"]["branches"]:
        for o in branch["outputs"]:
            del o["loss_where"]
    pair(old)[1].write_text(json.dumps(document))
    stored = load_model(old)
    assert all(o.loss_where is None for o in stored.head.outputs)
    assert [o.model_copy(update={"loss_where": None}) for o in plugin.outputs] == stored.head.outputs  # only loss_where differs
    assert stored.head.decoding == plugin.decoding


def test_a_run_begun_with_another_loss_mask_does_not_resume_and_an_old_stored_head_does(tmp_path, registry):
    from biggrasp.network import BigNetConfig, bignet
    from biggrasp.network.checkpoint import pair, save_checkpoint
    from biggrasp.network.train import _check_resumed_head

    slim = BigNetConfig(encoder_channels=(16, 8, 8))
    model = bignet("jaw", registry=registry, config=slim)
    path = save_checkpoint(tmp_path / "step-000000002", model)
    json_path = pair(path)[1]
    document = json.loads(json_path.read_text())
    _check_resumed_head(path, model)  # the same head

    for branch in document["head"]["branches"]:  # the jaw's head as older checkpoints store it: no loss_where
        for o in branch["outputs"]:
            del o["loss_where"]
    json_path.write_text(json.dumps(document))
    with pytest.raises(NetworkError, match=r"other settings for the same outputs \(angle\.cos2phi\.loss_where: run has None, this command 'quality'; "
                                           r"angle\.sin2phi\.loss_where: .*width\.width\.loss_where: .*start a new run"):
        _check_resumed_head(path, model)

    old_head = NetworkHeadSpec.parse(document["head"])  # a head that has not changed since: resumes
    old_model = bignet("jaw", registry=registry, head=old_head, config=slim)
    _check_resumed_head(path, old_model)


@pytest.fixture(scope="module")
def jaw_dataset(tmp_path_factory) -> Path:
    """32 jaw-labelled 64 x 64 px scenes of 2-4 built-in objects on a 0.15 m table (2.3 mm pixels), not settled."""
    from biggrasp.cli.main import run as cli_run

    tmp = tmp_path_factory.mktemp("jaw-data")
    config = tmp / "pipeline.json"
    config.write_text(json.dumps({
        "objects": {"kind": "builtin", "cache_dir": str(tmp / "cache")},
        "clutter": {"table_size_m": 0.15, "min_objects": 2, "max_objects": 4},
        "camera": {"width_px": 64, "height_px": 64, "focal_px": 140.0},
        "settle": {"engine": "none"},
    }))
    assert cli_run(["generate", "--out", str(tmp / "data"), "--scenes", "32", "--grippers", "jaw", "--config", str(config),
                    "--workers", "1", "--shard-size", "16"]) == 0
    return tmp / "data"


def test_a_short_cpu_run_of_the_jaw_head_learns_its_angle_and_width_where_grasps_have_quality(jaw_dataset, tmp_path, capsys):
    """300 steps of 4 with the plugin's head (angle and width where Q > 0): on the held-out scenes, at the
    pixels whose quality label is above 0, the angle and width errors fall below those of predicting the
    training means, and so does the quality's over the foreground. (Measured here with the labels of the
    squeezed antipodal test: cos 2φ 0.84, sin 2φ 0.93, width 0.43 of the training means' errors there; the
    quality 0.89 of theirs over the foreground. With these labels 150 steps left cos 2φ at 0.90 and sin 2φ at
    1.00; with the contact_line test's labels 150 steps gave 0.79 and 0.94.)"""
    from biggrasp.cli.main import run as cli_run
    from biggrasp.network.train import TrainConfig, train

    config = TrainConfig.parse({"data": str(jaw_dataset), "gripper": "jaw", "epochs": 1000, "max_steps": 300, "batch": 4, "lr": 2e-3,
                                "test_fraction": 0.25, "checkpoint_every": 150, "sample_images": 0,
                                "network": {"encoder_channels": [16, 8, 8], "encoder_kernels": [9, 3, 3]}})
    summary = train(config, tmp_path / "run", progress=False, cache=True)
    assert all(o.loss_where == "quality" for o in load_head(tmp_path / "run").outputs if o.map != "quality")
    capsys.readouterr()
    assert cli_run(["evaluate", "--data", str(jaw_dataset), "--checkpoint", str(tmp_path / "run"), "--json", "--workers", "0"]) == 0
    (entry,) = json.loads(capsys.readouterr().out)["datasets"]
    errors, baseline = entry["errors_graspable"], entry["baseline_errors_graspable"]
    assert entry["graspable_pixels"] > 0
    assert errors["eps_cos2phi"] < 0.9 * baseline["eps_cos2phi"], (errors, baseline)
    assert errors["eps_sin2phi"] < baseline["eps_sin2phi"], (errors, baseline)
    assert errors["eps_width_mm"] < 0.7 * baseline["eps_width_mm"], (errors, baseline)
    assert entry["errors"]["eps_q"] < entry["baseline_errors"]["eps_q"], entry
    assert math.isfinite(summary["validation"]["loss"]) and summary["validation"]["losses"]["cos2phi"] > 0.0


def load_head(run: Path) -> NetworkHeadSpec:
    from biggrasp.network.checkpoint import read_description

    return NetworkHeadSpec.parse(read_description(run / "model.safetensors")["head"])


@pytest.mark.slow
def test_two_gloo_processes_give_the_jaw_gradient_of_one_process_on_the_global_batch(jaw_dataset, tmp_path):
    """The jaw's two masks (the foreground for Q, where Q > 0 for the angle and width), their global counts in
    one all-reduce per step: one step split over 2 processes has the one-process gradients (float64, as the
    chameleon's test in test_train.py)."""
    from ddp_step import assert_same_gradients, one_process_model, two_process_step

    from biggrasp.data.torch_dataset import GraspDataset

    data = GraspDataset(jaw_dataset, "jaw", noise_sigma_m=0.0, maps=["quality", "cos2phi", "sin2phi", "width"])
    samples = [data[k] for k in range(6)]
    batch = {k: torch.stack([s[k] for s in samples]) for k in samples[0]}
    two = two_process_step(batch, "jaw", tmp_path)
    assert two["calls"] == [2]  # one call, one count per distinct mask
    assert_same_gradients(two, one_process_model(batch, "jaw"))


def test_validation_averages_each_output_over_its_own_pixels_of_every_batch(jaw_dataset, registry):
    """Two validation batches with other shares of graspable pixels: each output's validation loss is its
    loss over both batches at once (the pixels of its own mask pooled), and the total their weighted sum."""
    from biggrasp.data.torch_dataset import GraspDataset
    from biggrasp.network import BigNetConfig, bignet
    from biggrasp.network.train import validate

    data = GraspDataset(jaw_dataset, "jaw", noise_sigma_m=0.0, maps=["quality", "cos2phi", "sin2phi", "width"])
    samples = [data[k] for k in range(5)]

    def stack(rows):
        return {k: torch.stack([samples[r][k] for r in rows]) for k in samples[0]}

    batches = [stack([0, 1, 2]), stack([3, 4])]
    model = bignet("jaw", registry=registry, config=BigNetConfig(encoder_channels=(16, 8, 8))).eval()
    units = {"quality": "1", "cos2phi": "1", "sin2phi": "1", "width": "m"}
    result, _ = validate(model, batches, device=torch.device("cpu"), amp=False, channels_last=False, units=units)
    whole = stack(range(5))
    with torch.no_grad():
        outputs, raw = model(whole["depth"], with_raw=True)
        total, parts = head_loss(model.head, outputs, raw, whole)
    shares = [float((b["mask"] & (b["quality"] > 0)).sum() / b["mask"].sum()) for b in batches]
    assert abs(shares[0] - shares[1]) > 0.02  # a pixel-weighted mean of the batches' losses would differ
    for k, v in parts.items():
        assert result["losses"][k] == pytest.approx(float(v), rel=1e-5), k
    assert result["loss"] == pytest.approx(float(total), rel=1e-5)
