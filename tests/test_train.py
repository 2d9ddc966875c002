"""Training and evaluation on tiny generated datasets: losses against hand computation, eq. 25 errors of
known vectors, checkpoints that load in a fresh process with identical outputs, resume after kill -9 equal
to an uninterrupted run, refusals, and a few hundred CPU steps that learn."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from biggrasp.cli.main import run as cli_run
from biggrasp.errors import ConfigError, NetworkError
from biggrasp.heads import HeadOutput, NetworkHeadSpec
from biggrasp.network import BigNetConfig, bignet
from biggrasp.network.checkpoint import load_model, load_tensors, read_description, save_checkpoint
from biggrasp.network.losses import head_loss, output_loss
from biggrasp.network.metrics import ErrorMeter, error_key
from biggrasp.network.train import TrainConfig, train

GRIPPER = "chameleon_dhef"
SLIM = {"encoder_channels": [16, 8, 8], "encoder_kernels": [9, 3, 3]}  # the paper's layout, narrower: fast on 2 cores


def _generate(directory: Path, tmp: Path, scenes: int, *, table_m: float, objects: tuple[int, int]) -> Path:
    """A dataset of 64 x 64 px chameleon-labelled scenes of built-in objects (not settled), via the CLI."""
    config = tmp / f"pipeline-{directory.name}.json"
    config.write_text(json.dumps({
        "objects": {"kind": "builtin", "cache_dir": str(tmp / "cache")},
        "clutter": {"table_size_m": table_m, "min_objects": objects[0], "max_objects": objects[1]},
        "camera": {"width_px": 64, "height_px": 64, "focal_px": 140.0},
        "settle": {"engine": "none"},
    }))
    code = cli_run(["generate", "--out", str(directory), "--scenes", str(scenes), "--grippers", GRIPPER, "--config", str(config),
                    "--workers", "1", "--shard-size", "16"])
    assert code == 0
    return directory


pytestmark = pytest.mark.usefixtures("one_torch_thread")  # see conftest


ONE_THREAD_ENV = {**os.environ, "OMP_NUM_THREADS": "1"}


@pytest.fixture(scope="module")
def small_dataset(tmp_path_factory) -> Path:
    tmp = tmp_path_factory.mktemp("small")
    return _generate(tmp / "data", tmp, 24, table_m=0.35, objects=(3, 5))


def _config(data: Path, **changes) -> TrainConfig:
    values = {"data": str(data), "gripper": GRIPPER, "epochs": 2, "batch": 4, "lr": 2e-3, "test_fraction": 0.25,
              "checkpoint_every": 2, "network": SLIM, **changes}
    return TrainConfig.parse(values)


def _same_weights(a: Path, b: Path) -> bool:
    ta, tb = load_tensors(a), load_tensors(b)
    return ta.keys() == tb.keys() and all(torch.equal(ta[k], tb[k]) for k in ta)


# ---------------------------------------------------------------------------------------------- losses and errors


def _kill_after_checkpoint(command: list[str], checkpoint_json: Path) -> None:
    """Start the training `command` and kill -9 it as soon as `checkpoint_json` exists (a crash mid-run)."""
    proc = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=ONE_THREAD_ENV)
    deadline = time.monotonic() + 120
    while not checkpoint_json.exists():
        assert proc.poll() is None, "the run ended before it could be killed"
        assert time.monotonic() < deadline
        time.sleep(0.01)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()


def test_masked_mse_averages_squared_errors_over_mask_pixels_only():
    output = HeadOutput(map="quality", channels=1, activation="sigmoid")
    target = torch.zeros(1, 2, 2)
    pred = torch.tensor([[[[0.5, 0.1], [0.9, 0.3]]]])
    mask = torch.tensor([[[True, False], [True, False]]])
    loss = output_loss(output, pred, pred, target, mask)
    assert float(loss) == pytest.approx((0.5**2 + 0.9**2) / 2)


def test_masked_mse_of_a_vector_sums_its_channels_and_divides_by_the_scale():
    direction = HeadOutput(map="direction", channels=3, activation="l2_normalize")
    target = torch.tensor([0.0, 0.0, 1.0]).view(1, 3, 1, 1)
    pred = torch.tensor([1.0, 0.0, 0.0]).view(1, 3, 1, 1)
    assert float(output_loss(direction, pred, pred, target, torch.ones(1, 1, 1, dtype=torch.bool))) == pytest.approx(2.0)  # |(1,0,-1)|^2
    step = HeadOutput(map="step", channels=1, activation="sigmoid", scale=0.03)
    loss = output_loss(step, torch.full((1, 1, 1, 1), 0.015), None, torch.zeros(1, 1, 1), torch.ones(1, 1, 1, dtype=torch.bool))
    assert float(loss) == pytest.approx(0.25)  # (0.015 / 0.03)^2: in units of the deepest step


def test_masked_bce_uses_the_logits_and_the_total_weights_each_output():
    head = NetworkHeadSpec.model_validate({
        "branches": [{"name": "b", "outputs": [
            {"map": "quality", "channels": 1, "activation": "sigmoid", "loss_weight": 2.0},
            {"map": "sealed", "channels": 1, "activation": "sigmoid", "loss": "masked_bce"}]}],
        "decoding": {},
    })
    logits = torch.tensor([[[[0.0]]]])
    batch = {"mask": torch.ones(1, 1, 1, dtype=torch.bool), "quality": torch.zeros(1, 1, 1), "sealed": torch.ones(1, 1, 1)}
    outputs = {"quality": torch.sigmoid(logits), "sealed": torch.sigmoid(logits)}
    total, parts = head_loss(head, outputs, {"quality": logits, "sealed": logits}, batch)
    assert float(parts["sealed"]) == pytest.approx(math.log(2.0))
    assert float(parts["quality"]) == pytest.approx(0.25)
    assert float(total) == pytest.approx(2 * 0.25 + math.log(2.0))


def test_eq25_errors_angle_is_sign_free_and_steps_are_in_mm():
    head = NetworkHeadSpec.model_validate({
        "branches": [{"name": "b", "outputs": [
            {"map": "direction", "channels": 3, "activation": "l2_normalize"},
            {"map": "step", "channels": 1, "activation": "sigmoid", "scale": 0.03}]}],
        "decoding": {},
    })
    meter = ErrorMeter(head, {"direction": "1", "step": "m"})
    target_d = torch.tensor([[0.0, 0.0], [0.0, 0.0], [1.0, 1.0]]).view(1, 3, 1, 2)
    pred_d = torch.tensor([[1.0, 0.0], [0.0, 0.0], [0.0, -1.0]]).view(1, 3, 1, 2)  # 90 degrees off; antiparallel counts as 0 (|d.d|)
    batch = {"mask": torch.ones(1, 1, 2, dtype=torch.bool), "direction": target_d, "step": torch.tensor([[[0.010, 0.020]]])}
    meter.add({"direction": pred_d, "step": torch.tensor([[[[0.011, 0.017]]]])}, batch)
    means = meter.means()
    assert means["eps_d_deg"] == pytest.approx(45.0)
    assert means["eps_s_mm"] == pytest.approx(2.0)
    assert error_key(HeadOutput(map="width", channels=1, activation="sigmoid"), "m") == "eps_width_mm"


def test_errors_where_the_quality_label_is_positive_count_only_those_pixels():
    head = NetworkHeadSpec.model_validate({
        "branches": [{"name": "b", "outputs": [
            {"map": "quality", "channels": 1, "activation": "sigmoid"},
            {"map": "sin2phi", "channels": 1, "activation": "tanh"}]}],
        "decoding": {},
    })
    units = {"quality": "1", "sin2phi": "1"}
    everywhere, graspable = ErrorMeter(head, units), ErrorMeter(head, units, positive_map="quality")
    batch = {"mask": torch.tensor([[[True, True, True, False]]]), "quality": torch.tensor([[[0.0, 0.5, 0.8, 0.9]]]),
             "sin2phi": torch.tensor([[[0.0, 1.0, -1.0, 1.0]]])}
    outputs = {"quality": torch.tensor([[[[0.1, 0.5, 0.6, 0.0]]]]), "sin2phi": torch.tensor([[[[0.0, 0.5, -0.5, 0.0]]]])}
    for meter in (everywhere, graspable):
        meter.add(outputs, batch)
    assert (everywhere.count, graspable.count) == (3, 2)  # the masked-out pixel never counts; the q = 0 one only in the first
    assert everywhere.means()["eps_sin2phi"] == pytest.approx(1.0 / 3.0)
    assert graspable.means()["eps_sin2phi"] == pytest.approx(0.5)
    assert graspable.means()["eps_q"] == pytest.approx(0.1)


# ---------------------------------------------------------------------------------------------- checkpoints


def test_a_checkpoint_loads_in_a_fresh_process_with_identical_outputs(tmp_path, registry):
    model = bignet(GRIPPER, registry=registry, config=BigNetConfig(**SLIM), seed=4)
    model.train()
    with torch.no_grad():  # move the BatchNorm statistics away from their initial values
        model(0.5 + torch.rand(2, 1, 32, 32))
    model.eval()
    path = save_checkpoint(tmp_path / "ckpt", model, training={"step": 0})
    depth = 0.5 + torch.rand(1, 1, 32, 32, generator=torch.Generator().manual_seed(0))
    np.save(tmp_path / "depth.npy", depth.numpy())
    with torch.no_grad():
        here = {k: v.numpy() for k, v in model(depth).items()}
    script = (
        "import sys, numpy as np, torch\n"
        "from biggrasp.network import bignet\n"
        f"m = bignet(weights=sys.argv[1])\n"
        "with torch.no_grad(): out = m(torch.from_numpy(np.load(sys.argv[2])))\n"
        "np.savez(sys.argv[3], **{k: v.numpy() for k, v in out.items()})\n"
    )
    subprocess.run([sys.executable, "-c", script, str(path), str(tmp_path / "depth.npy"), str(tmp_path / "out.npz")], check=True, env=ONE_THREAD_ENV)
    there = np.load(tmp_path / "out.npz")
    assert set(there.files) == set(here)
    for k in here:
        assert np.array_equal(there[k], here[k]), k
    doc = json.loads(path.with_suffix(".json").read_text())
    assert doc["format"] == "biggrasp.checkpoint/1" and doc["gripper"] == GRIPPER and doc["network"]["encoder_channels"] == [16, 8, 8]


def test_damaged_or_foreign_checkpoints_are_refused(tmp_path, registry):
    model = bignet("jaw", registry=registry, config=BigNetConfig(**SLIM))
    path = save_checkpoint(tmp_path / "jaw", model)
    with pytest.raises(NetworkError, match="not 'chameleon_dhef'"):
        bignet(GRIPPER, weights=str(path))
    doc = json.loads(path.with_suffix(".json").read_text())
    path.with_suffix(".json").write_text(json.dumps({**doc, "format": "biggrasp.checkpoint/0"}))
    with pytest.raises(NetworkError, match="checkpoint format 'biggrasp.checkpoint/0'"):
        load_model(path)
    path.with_suffix(".json").write_text(json.dumps(doc))
    data = bytearray(path.read_bytes())
    data[-1] ^= 0xFF
    path.write_bytes(bytes(data))
    with pytest.raises(NetworkError, match="do not match"):
        load_model(path)
    with pytest.raises(NetworkError, match="no such checkpoint"):
        load_model(tmp_path / "missing.safetensors")


# ---------------------------------------------------------------------------------------------- training runs


def test_resume_after_kill_9_ends_with_the_weights_of_an_uninterrupted_run(small_dataset, tmp_path):
    common = ["--data", str(small_dataset), "--gripper", GRIPPER, "--epochs", "3", "--batch", "3", "--lr", "0.002",
              "--test-fraction", "0.25", "--checkpoint-every", "2", "--workers", "0", "--network", str(tmp_path / "slim.json"), "--json"]
    (tmp_path / "slim.json").write_text(json.dumps(SLIM))
    whole = tmp_path / "whole"
    assert cli_run(["train", "--out", str(whole), *common]) == 0

    killed = tmp_path / "killed"
    command = [sys.executable, "-m", "biggrasp.cli", "train", "--out", str(killed), *common]
    _kill_after_checkpoint(command, killed / "checkpoints" / "step-000000004.json")
    assert not (killed / "model.safetensors").exists()
    result = subprocess.run(command, capture_output=True, text=True, check=True, env=ONE_THREAD_ENV)
    summary = json.loads(result.stdout)
    planned = json.loads((whole / "train.json").read_text())["total_steps"]
    assert summary["resumed_from_step"] >= 4 and summary["steps"] == planned > summary["resumed_from_step"]
    assert _same_weights(whole / "model.safetensors", killed / "model.safetensors")
    records = sorted(p.name for p in killed.glob("train-*.mcap"))
    assert records == ["train-0.mcap", "train-1.mcap"]  # the killed run's record stays, truncated but readable


def test_a_run_folder_refuses_another_configuration(small_dataset, tmp_path):
    out = tmp_path / "run"
    train(_config(small_dataset, max_steps=1), out, progress=False, workers=0)
    with pytest.raises(NetworkError, match=r"lr: run has 0.002, this command 0.001"):
        train(_config(small_dataset, max_steps=1, lr=1e-3), out, progress=False, workers=0)
    again = train(_config(small_dataset, max_steps=1), out, progress=False, workers=0)
    assert again["already_finished"]


def test_the_record_holds_losses_validations_and_sample_maps(small_dataset, tmp_path):
    from biggrasp.record.reader import RunRecord

    summary = train(_config(small_dataset, max_steps=4, val_every=2), tmp_path / "run", progress=False, workers=0)
    record = RunRecord(summary["record"])
    topics = {t.topic for t in record.topics()}
    assert {"/train/info", "/train/step", "/train/validation", "/train/summary"} <= topics
    assert "/train/samples/0/direction_0_pred" in topics and "/train/samples/0/quality_label" in topics
    steps = [m.data for m in record.messages(["/train/step"])]
    assert [s["step"] for s in steps] == [1, 2, 3, 4] and all(math.isfinite(s["loss"]) for s in steps)
    validations = [m.data for m in record.messages(["/train/validation"])]
    assert [v["step"] for v in validations] == [2, 4]
    assert set(validations[-1]["errors"]) == {"eps_q", "eps_holds", "eps_d_deg", "eps_s_mm"}
    assert 0.0 <= validations[-1]["flags"]["holds_accuracy"] <= 1.0 and set(validations[-1]["losses"]) == {"quality", "holds", "direction", "step"}
    assert "/train/samples/0/holds_pred" in topics and "/train/samples/0/holds_label" in topics


def test_cached_scenes_are_the_samples_of_the_dataset(small_dataset):
    from biggrasp.data.torch_dataset import GraspDataset
    from biggrasp.network.data import CachedScenes

    plain = GraspDataset(small_dataset, GRIPPER, noise_seed=3, epoch=1)
    cached = CachedScenes(GraspDataset(small_dataset, GRIPPER, noise_seed=3, noise_sigma_m=0.0), sigma_m=plain.sigma_m, noise_seed=3, epoch=1)
    for k in (0, 5):
        a, b = plain[k], cached[k]
        assert a.keys() == b.keys() and all(torch.equal(a[key], b[key]) for key in a)
    plain.set_epoch(2)
    cached.set_epoch(2)
    assert torch.equal(plain[0]["depth"], cached[0]["depth"])


# ---------------------------------------------------------------------------------------------- preloading and time limits


def test_preloaded_scenes_are_the_datasets_samples(small_dataset):
    """Bulk-read tensors hold, row for row, what GraspDataset returns per sample: clean training depth, the
    validation depth with its own per-scene noise, masks, maps (float16 on disk, exact) and scene indices."""
    from biggrasp.data.torch_dataset import GraspDataset
    from biggrasp.network.preload import preload_splits

    maps = ["quality", "holds", "direction", "step"]
    clean = GraspDataset(small_dataset, GRIPPER, split="train", noise_sigma_m=0.0, maps=maps)
    noisy = GraspDataset(small_dataset, GRIPPER, split="test", noise_seed=5, maps=maps)
    loaded = preload_splits(small_dataset, GRIPPER, maps, {"train": clean.scene_indices, "test": noisy.scene_indices},
                            torch.device("cpu"), noisy={"test": (noisy.sigma_m, 5)}, threads=2)
    assert loaded["train"].maps["quality"].dtype == torch.float16 and loaded["train"].depth.dtype == torch.float32
    assert loaded["train"].maps["holds"].dtype == torch.uint8  # a flag, stored as uint8 and kept so
    for split, dataset in (("train", clean), ("test", noisy)):
        rows = list(range(len(dataset)))[::-1][:5]
        batch = loaded[split].batch(rows, torch.device("cpu"))
        for j, k in enumerate(rows):
            sample = dataset[k]
            for key in sample:
                assert batch[key].dtype == sample[key].dtype, (split, key)
                assert torch.equal(batch[key][j], sample[key]), (split, key, k)
    assert loaded["train"].nbytes == len(clean) * 64 * 64 * (4 + 1 + 2 * 5 + 1) + 8 * len(clean)


def test_step_noise_is_fixed_by_seed_epoch_and_step_and_leaves_holes_at_zero():
    from biggrasp.network.preload import add_noise, step_noise

    cpu = torch.device("cpu")
    a = step_noise((4, 1, 64, 64), 0.002, seed=1, epoch=2, step=3, device=cpu)
    assert torch.equal(a, step_noise((4, 1, 64, 64), 0.002, seed=1, epoch=2, step=3, device=cpu))
    assert not torch.equal(a, step_noise((4, 1, 64, 64), 0.002, seed=1, epoch=2, step=4, device=cpu))
    assert not torch.equal(a, step_noise((4, 1, 64, 64), 0.002, seed=1, epoch=3, step=3, device=cpu))
    assert float(a.std()) == pytest.approx(0.002, rel=0.05) and abs(float(a.mean())) < 1e-4
    depth = torch.full((4, 1, 64, 64), 0.7)
    depth[:, :, :8] = 0.0
    noisy = add_noise(depth, a)
    assert torch.all(noisy[:, :, :8] == 0) and torch.equal(noisy[:, :, 8:], depth[:, :, 8:] + a[:, :, 8:])


def test_preloading_the_device_gives_the_weights_of_reading_per_sample_and_resumes_after_kill_9(small_dataset, tmp_path):
    (tmp_path / "slim.json").write_text(json.dumps(SLIM))
    common = ["--data", str(small_dataset), "--gripper", GRIPPER, "--epochs", "3", "--batch", "3", "--lr", "0.002",
              "--test-fraction", "0.25", "--checkpoint-every", "2", "--network", str(tmp_path / "slim.json"), "--json"]
    read = tmp_path / "read"
    assert cli_run(["train", "--out", str(read), "--workers", "0", *common]) == 0
    whole = tmp_path / "whole"
    assert cli_run(["train", "--out", str(whole), "--preload", "device", *common]) == 0
    assert _same_weights(read / "model.safetensors", whole / "model.safetensors")  # the data path does not change the result

    killed = tmp_path / "killed"
    command = [sys.executable, "-m", "biggrasp.cli", "train", "--out", str(killed), "--preload", "device", *common]
    _kill_after_checkpoint(command, killed / "checkpoints" / "step-000000004.json")
    result = subprocess.run([*command[:-1], "--preload", "host", "--json"], capture_output=True, text=True, check=True, env=ONE_THREAD_ENV)
    summary = json.loads(result.stdout)
    assert summary["resumed_from_step"] >= 4 and summary["preload"]["mode"] == "host"
    assert _same_weights(whole / "model.safetensors", killed / "model.safetensors")
    val_read = json.loads((read / "model.json").read_text())["training"]["validations"][-1]
    val_pre = json.loads((whole / "model.json").read_text())["training"]["validations"][-1]
    assert val_read["errors"] == val_pre["errors"]  # the same held-out scenes with the same noise


def test_a_preload_that_does_not_fit_is_refused_naming_the_bytes(small_dataset, tmp_path, monkeypatch, capsys):
    import biggrasp.network.preload as preload

    monkeypatch.setattr(preload, "available_bytes", lambda device: 1_000_000)
    code = cli_run(["train", "--data", str(small_dataset), "--gripper", GRIPPER, "--out", str(tmp_path / "r"), "--preload", "device", "--batch", "2"])
    message = capsys.readouterr().err
    assert code == 2 and "--preload device: the 24 scenes need" in message and "1,000,000 bytes" in message and "free" in message
    with pytest.raises(ConfigError, match="--cache and --preload"):
        train(_config(small_dataset), tmp_path / "r2", preload="host", cache=True, progress=False)
    with pytest.raises(ConfigError, match="draws the depth noise per step"):
        train(_config(small_dataset, noise_draw="per_scene"), tmp_path / "r3", preload="device", progress=False)


def test_a_time_limit_stops_with_a_checkpoint_and_the_same_command_finishes_the_run(small_dataset, tmp_path):
    whole = train(_config(small_dataset, epochs=2), tmp_path / "whole", progress=False, workers=0, preload="device")
    out = tmp_path / "limited"
    first = train(_config(small_dataset, epochs=2), out, progress=False, workers=0, preload="device", time_limit_s=1e-6)
    assert first["stopped_early"] and first["step"] == 1 and Path(first["checkpoint"]).is_file()
    assert not (out / "model.safetensors").exists() and first["validation"]["step"] == 1
    second = train(_config(small_dataset, epochs=2), out, progress=False, workers=0, preload="device")
    assert second["resumed_from_step"] == 1 and not second["stopped_early"] and second["steps"] == whole["steps"]
    assert _same_weights(tmp_path / "whole" / "model.safetensors", out / "model.safetensors")


def test_cli_errors_are_one_line(small_dataset, tmp_path, capsys):
    assert cli_run(["train", "--data", str(small_dataset), "--gripper", "jaw", "--out", str(tmp_path / "r")]) == 2
    assert "no gripper 'jaw' in this dataset" in capsys.readouterr().err
    assert cli_run(["train", "--data", str(small_dataset), "--gripper", GRIPPER, "--out", str(tmp_path / "r"), "--device", "cuda:7"]) == 2
    assert "--device cuda:7" in capsys.readouterr().err
    assert cli_run(["evaluate", "--data", str(small_dataset), "--checkpoint", str(tmp_path / "none.safetensors")]) == 2
    assert "no such checkpoint" in capsys.readouterr().err


def test_evaluate_without_a_checkpoint_takes_the_shipped_model_of_the_datasets_gripper(small_dataset, tmp_path, capsys):
    """No --checkpoint: the shipped model of the one gripper the dataset labels, on every scene (it was never
    trained on them); --gripper for another gripper is refused naming the labelled ones."""
    from biggrasp.models import default_checkpoint

    code = cli_run(["evaluate", "--data", str(small_dataset), "--scenes", "2", "--workers", "0", "--json", "--record", str(tmp_path / "e.mcap")])
    assert code == 0
    result = json.loads(capsys.readouterr().out)
    assert Path(result["checkpoint"]).resolve() == default_checkpoint(GRIPPER).resolve()
    (entry,) = result["datasets"]
    assert entry["split"] == "all" and entry["scenes"] == 2 and math.isfinite(entry["eps_q"])
    assert cli_run(["evaluate", "--data", str(small_dataset), "--gripper", "jaw"]) == 2
    assert f"--gripper 'jaw': the datasets label {GRIPPER}" in capsys.readouterr().err
    assert cli_run(["evaluate", "--data", str(small_dataset), "--gripper", GRIPPER, "--checkpoint", str(tmp_path / "x.safetensors")]) == 2
    assert "--gripper chooses a shipped model" in capsys.readouterr().err


@pytest.mark.slow
def test_a_few_hundred_cpu_steps_learn_well_below_predicting_the_training_mean(tmp_path_factory, capsys):
    """160 scenes of 2-4 objects on a 0.15 m table (2.3 mm pixels), 300 steps of 8: validation errors of every
    map fall well below those of predicting the training means."""
    tmp = tmp_path_factory.mktemp("learn")
    data = _generate(tmp / "data", tmp, 160, table_m=0.15, objects=(2, 4))
    config = _config(data, epochs=100, max_steps=300, batch=8, lr=2e-3, test_fraction=0.2, checkpoint_every=100)
    summary = train(config, tmp / "run", progress=False, cache=True)
    errors, baseline = summary["validation"]["errors"], summary["baseline_errors"]
    assert errors["eps_d_deg"] < 0.75 * baseline["eps_d_deg"], (errors, baseline)
    assert errors["eps_q"] < 0.92 * baseline["eps_q"], (errors, baseline)
    assert errors["eps_s_mm"] < 0.95 * baseline["eps_s_mm"], (errors, baseline)

    capsys.readouterr()
    code = cli_run(["evaluate", "--data", str(data), "--checkpoint", str(tmp / "run"), "--json", "--png", str(tmp / "fig8.png")])
    assert code == 0 and (tmp / "fig8.png").stat().st_size > 10_000
    result = json.loads(capsys.readouterr().out)
    (entry,) = result["datasets"]
    assert entry["split"] == "test" and entry["scenario"] is None  # a 64 px table of 0.15 m is none of s1-s3
    assert entry["eps_d_deg"] == pytest.approx(errors["eps_d_deg"], rel=1e-6)  # the same held-out scenes and noise
    assert {"eps_d_deg", "eps_q", "eps_s_mm"} <= set(entry)


@pytest.mark.slow
def test_torchrun_trains_with_two_processes_and_one_writer(small_dataset, tmp_path):
    """DistributedDataParallel on the CPU (gloo): both processes take every step, rank 0 alone writes."""
    (tmp_path / "slim.json").write_text(json.dumps(SLIM))
    torchrun = Path(sys.executable).with_name("torchrun")
    out = tmp_path / "run"
    result = subprocess.run([str(torchrun), "--nproc_per_node", "2", "-m", "biggrasp.cli", "train", "--data", str(small_dataset), "--gripper", GRIPPER,
                             "--out", str(out), "--epochs", "2", "--batch", "4", "--network", str(tmp_path / "slim.json"), "--workers", "0", "--json"],
                            capture_output=True, text=True, env=ONE_THREAD_ENV, timeout=600)
    assert result.returncode == 0, result.stderr[-2000:]
    (line,) = [x for x in result.stdout.splitlines() if x.startswith("{")]  # rank 0 only
    summary = json.loads(line)
    assert summary["steps"] == json.loads((out / "train.json").read_text())["total_steps"]
    assert summary["images"] == 2 * summary["train_scenes"]  # two epochs of every training scene, split between the ranks
    assert sorted(p.name for p in out.glob("train-*.mcap")) == ["train-0.mcap"] and (out / "model.safetensors").is_file()


@pytest.mark.slow
def test_two_gloo_processes_compute_the_gradient_of_one_process_on_the_global_batch(small_dataset, tmp_path):
    """One training step split over 2 processes (DistributedBatchNorm2d, the loss over the global batch's
    foreground pixels, DDP's average) gives the gradients and BatchNorm statistics of 1 process on all 8 scenes.

    In float64: in float32 the direction head's L2 normalisation of the untrained network's small raw vectors
    magnifies rounding (the summation orders of the two runs differ) to about 1 % in some gradients; in float64
    the two agree to about 1e-12, which shows the computation is the same."""
    from ddp_step import assert_same_gradients, one_process_model, two_process_step

    from biggrasp.data.torch_dataset import GraspDataset
    from biggrasp.network.preload import add_noise, step_noise

    data = GraspDataset(small_dataset, GRIPPER, noise_sigma_m=0.0, maps=["quality", "holds", "direction", "step"])
    samples = [data[k] for k in range(8)]
    batch = {k: torch.stack([s[k] for s in samples]) for k in samples[0]}
    batch["depth"] = add_noise(batch["depth"], step_noise(batch["depth"].shape, 0.002, seed=0, epoch=0, step=0, device=torch.device("cpu")))
    two = two_process_step(batch, GRIPPER, tmp_path)
    assert two["calls"] == [1]  # the chameleon's outputs share the foreground: one count a step
    model = one_process_model(batch, GRIPPER)
    assert_same_gradients(two, model)
    for name, buffer in model.named_buffers():  # running statistics from the global batch
        assert torch.allclose(two["buffers"][name].to(buffer.dtype), buffer, rtol=1e-9, atol=1e-12), name


@pytest.mark.slow
def test_two_torchrun_processes_take_the_steps_of_one_process_on_the_same_global_batch(small_dataset, tmp_path):
    """`biggrasp train` through torchrun, gloo on the CPU: 2 processes of 4 scenes per step end where 1 process of 8
    ends (float32: within rounding, magnified as the float64 gradient test explains)."""
    from biggrasp.record.reader import RunRecord

    (tmp_path / "slim.json").write_text(json.dumps(SLIM))
    torchrun = Path(sys.executable).with_name("torchrun")
    args = ["train", "--data", str(small_dataset), "--gripper", GRIPPER, "--epochs", "1", "--batch", "8", "--lr", "0.002", "--test-fraction", "0.25",
            "--network", str(tmp_path / "slim.json"), "--preload", "device", "--workers", "1", "--val-scenes", "4", "--json"]
    one, two = tmp_path / "one", tmp_path / "two"
    single = subprocess.run([sys.executable, "-m", "biggrasp.cli", *args, "--out", str(one)], capture_output=True, text=True, env=ONE_THREAD_ENV, timeout=600)
    assert single.returncode == 0, single.stderr[-2000:]
    double = subprocess.run([str(torchrun), "--nproc-per-node", "2", "-m", "biggrasp.cli", *args, "--out", str(two)],
                            capture_output=True, text=True, env=ONE_THREAD_ENV, timeout=600)
    assert double.returncode == 0, double.stderr[-2000:]
    a, b = load_tensors(one / "model.safetensors"), load_tensors(two / "model.safetensors")
    assert a.keys() == b.keys()
    steps = json.loads((one / "train.json").read_text())["total_steps"]
    assert steps == 3  # 18 training scenes: batches of 8, 8 and 2
    # float32: the two runs sum in other orders, and on this untrained network Adam and the direction head's L2
    # normalisation magnify that rounding into weights that differ by up to a third of a step's update in a few
    # direction-branch tensors after 3 steps (the float64 gradient test above shows the computation is the same).
    # What must agree here: the step counters, every step's loss, and the validation at the end.
    for key in a:
        if not a[key].is_floating_point():
            assert torch.equal(a[key], b[key]), key
    val = [json.loads((run / "model.json").read_text())["training"]["validations"][-1]["errors"] for run in (one, two)]
    assert val[1] == pytest.approx(val[0], rel=5e-2)  # eps_d measured 1.6 % apart here
    losses = [[m.data["loss"] for m in RunRecord(run / "train-0.mcap").messages(["/train/step"])] for run in (one, two)]
    assert len(losses[0]) == len(losses[1]) == 3 and losses[1] == pytest.approx(losses[0], rel=1e-5)
