"""The GPU machine's pipeline on the CPU: commands that end inside a time budget and leave what the next
command uses (generate --time-limit, then train on the whole shards it wrote)."""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import pytest
import torch

from biggrasp.cli.main import run as cli_run

GRIPPER = "chameleon_dhef"
SLIM = {"encoder_channels": [16, 8, 8], "encoder_kernels": [9, 3, 3]}


pytestmark = pytest.mark.usefixtures("one_torch_thread")  # see conftest


def _pipeline_config(tmp: Path) -> Path:
    path = tmp / "pipeline.json"
    path.write_text(json.dumps({
        "objects": {"kind": "builtin", "cache_dir": str(tmp / "cache")},
        "clutter": {"table_size_m": 0.35, "min_objects": 3, "max_objects": 5},
        "camera": {"width_px": 64, "height_px": 64, "focal_px": 140.0},
        "settle": {"engine": "none"},
    }))
    return path


def test_generate_with_a_time_limit_ends_with_whole_shards_that_train_uses_and_goes_on(tmp_path, capsys):
    from biggrasp.data import finished_shards

    data = tmp_path / "data"
    command = ["generate", "--out", str(data), "--scenes", "400", "--grippers", GRIPPER, "--config", str(_pipeline_config(tmp_path)),
               "--workers", "1", "--shard-size", "4"]
    t0 = time.perf_counter()
    assert cli_run([*command, "--time-limit", "10"]) == 0
    elapsed = time.perf_counter() - t0
    said = capsys.readouterr().out
    done = finished_shards(data)
    assert 1 <= len(done) < 100 and done == list(range(len(done)))  # whole shards, in order, not all 100
    assert "stopped at the --time-limit of 10 s with whole shards" in said and f"{4 * len(done)} of 400 scenes" in " ".join(said.split())
    assert elapsed < 10 + 15, elapsed  # the shard started last ends the command soon after the limit
    assert not list(data.rglob("*.tmp*"))

    (tmp_path / "slim.json").write_text(json.dumps(SLIM))
    run = tmp_path / "run"
    assert cli_run(["train", "--data", str(data), "--gripper", GRIPPER, "--out", str(run), "--max-steps", "2", "--batch", "4",
                    "--network", str(tmp_path / "slim.json"), "--preload", "device", "--test-fraction", "0.25", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["train_scenes"] + summary["test_scenes"] == 4 * len(done) and (run / "model.safetensors").is_file()

    assert cli_run([*command, "--time-limit", "10"]) == 0  # the same command goes on from the shards written
    assert len(finished_shards(data)) > len(done)


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory) -> dict[str, Path]:
    """16 scenes of 64 x 64 px and a slim network trained on them for 4 steps on the CPU, through the commands."""
    tmp = tmp_path_factory.mktemp("tiny")
    data = tmp / "data"
    assert cli_run(["generate", "--out", str(data), "--scenes", "16", "--grippers", GRIPPER, "--config", str(_pipeline_config(tmp)),
                    "--workers", "1", "--shard-size", "8", "--seed", "3"]) == 0
    (tmp / "slim.json").write_text(json.dumps(SLIM))
    run = tmp / "run"
    assert cli_run(["train", "--data", str(data), "--gripper", GRIPPER, "--out", str(run), "--max-steps", "4", "--batch", "4", "--lr", "0.002",
                    "--test-fraction", "0.25", "--network", str(tmp / "slim.json"), "--preload", "device", "--json"]) == 0
    assert cli_run(["scene", "--out", str(tmp / "scene.json"), "--config", str(_pipeline_config(tmp)), "--seed", "40"]) == 0
    return {"data": data, "run": run, "scene": tmp / "scene.json", "dir": tmp}


def test_export_writes_a_float16_model_with_its_card_and_loses_nothing_measurable(tiny_run, tmp_path, capsys):
    from biggrasp.network.checkpoint import load_model, load_tensors

    capsys.readouterr()
    assert cli_run(["export-model", str(tiny_run["run"]), "--out", str(tmp_path / "f16"), "--data", str(tiny_run["data"]),
                    "--card-md", str(tmp_path / "card.md"), "--json"]) == 0
    card = json.loads(capsys.readouterr().out)
    assert cli_run(["export-model", str(tiny_run["run"]), "--out", str(tmp_path / "f32"), "--dtype", "float32", "--json"]) == 0
    capsys.readouterr()
    f16, f32 = tmp_path / "f16" / f"{GRIPPER}.safetensors", tmp_path / "f32" / f"{GRIPPER}.safetensors"
    half, full = load_tensors(f16), load_tensors(f32)
    floats = [k for k in full if full[k].is_floating_point()]
    assert {half[k].dtype for k in floats} == {torch.float16} and all(not half[k].is_floating_point() for k in full if k not in floats)
    assert 2 * sum(half[k].nbytes for k in floats) == sum(full[k].nbytes for k in floats)  # the weights take half the bytes
    assert card["files"]["weights_bytes"] == f16.stat().st_size and card["files"]["dtype"] == "float16"
    # the card: data size and seeds, the run's steps and config, validations, and the commands that rebuild it
    assert card["data"]["num_scenes"] == 16 and card["data"]["base_seed"] == 3 and card["data"]["image"] == [64, 64]
    assert card["training"]["step"] == 4 and card["training"]["config"]["seed"] == 0 and card["training"]["train_scenes"] + card["training"]["test_scenes"] == 16
    assert card["metrics"]["validations"][-1]["step"] == 4
    from biggrasp.record.reader import RunRecord

    recorded = {kind: [RunRecord(p).info()["argv"] for p in sorted(folder.glob(f"{kind}-*.mcap"))]
                for kind, folder in (("generate", tiny_run["data"]), ("train", tiny_run["run"]))}
    assert card["commands"]["generate"] == recorded["generate"] and len(recorded["generate"]) == 1  # as the records hold them
    assert card["commands"]["train"] == recorded["train"] and len(recorded["train"]) == 1 and card["commands"]["export"]
    (evaluation,) = card["metrics"]["evaluations"]
    assert evaluation["split"] == "test" and evaluation["scenes"] == card["training"]["test_scenes"]
    for key, value in evaluation["errors"].items():  # float16 weights: the eq. 25 errors of float32 within 0.5 %
        assert value == pytest.approx(evaluation["errors_float32"][key], rel=5e-3), key
    compared = card["float16_vs_float32"]
    assert compared["pixels"] > 0 and max(compared["max_abs_foreground"].values()) < 0.05
    assert 0 < evaluation["graspable_pixels"] <= evaluation["pixels"] and set(evaluation["errors_graspable"]) == set(evaluation["errors"])
    card_md = (tmp_path / "card.md").read_text()
    assert "# Model card: BIG-Net for `chameleon_dhef`" in card_md and "quality label is above 0" in card_md
    # the float32 export holds exactly the run's weights
    run_tensors, exported = load_tensors(tiny_run["run"] / "model.safetensors"), load_tensors(f32)
    assert run_tensors.keys() == exported.keys() and all(torch.equal(run_tensors[k], exported[k]) for k in run_tensors)
    assert load_model(f16).gripper == GRIPPER


def test_plan_and_pick_use_the_shipped_model_by_default_and_say_when_there_is_none(tiny_run, tmp_path, monkeypatch, capsys):
    from biggrasp.errors import ConfigError
    from biggrasp.models import default_checkpoint, shipped_models
    from biggrasp.sim.planners import make_planner

    models = tmp_path / "models"
    monkeypatch.setenv("BIGGRASP_MODELS_DIR", str(models))
    assert default_checkpoint(GRIPPER) is None
    assert cli_run(["plan", "--scene", str(tiny_run["scene"]), "--gripper", GRIPPER, "--json"]) == 2
    assert f"no trained model of gripper '{GRIPPER}' in {models} (none is shipped" in capsys.readouterr().err
    with pytest.raises(ConfigError, match="needs a trained BIG-Net checkpoint.*no trained model of gripper"):
        make_planner("bignet", GRIPPER)

    assert cli_run(["export-model", str(tiny_run["run"]), "--json"]) == 0  # default --out: the models folder
    capsys.readouterr()
    assert shipped_models() == {GRIPPER: models / f"{GRIPPER}.safetensors"}
    assert cli_run(["plan", "--scene", str(tiny_run["scene"]), "--gripper", GRIPPER, "--json", "--top", "3"]) == 0
    by_default = json.loads(capsys.readouterr().out)
    assert cli_run(["plan", "--scene", str(tiny_run["scene"]), "--checkpoint", str(models / f"{GRIPPER}.safetensors"), "--json", "--top", "3"]) == 0
    assert json.loads(capsys.readouterr().out) == by_default
    assert cli_run(["plan", "--scene", str(tiny_run["scene"]), "--checkpoint", str(tiny_run["run"]), "--json", "--top", "3"]) == 0  # --checkpoint overrides
    assert json.loads(capsys.readouterr().out)["gripper"] == GRIPPER
    planner = make_planner("bignet", GRIPPER)
    assert planner.checkpoint == models / f"{GRIPPER}.safetensors"
    with pytest.raises(ConfigError, match="no trained model of gripper 'jaw'.*shipped: chameleon_dhef"):
        make_planner("bignet", "jaw")


@pytest.mark.slow
def test_the_gpu_pipeline_script_runs_every_stage_on_the_cpu_with_tiny_numbers(tmp_path):
    """scripts/gpu_pipeline.sh all, as on the GPU machine but on the CPU: 64 px scenes for a 30 s limit, a
    narrow network stopped by its time limit and resumed by the stage run again, evaluation, export."""
    import subprocess
    import sys

    repo = Path(__file__).resolve().parents[1]
    (tmp_path / "slim.json").write_text(json.dumps(SLIM))
    (tmp_path / "out").mkdir()
    env = {**os.environ, "BIGGRASP": f"{sys.executable} -m biggrasp.cli", "WORK": str(tmp_path / "work"), "OUT": str(tmp_path / "out"),
           "DEVICE": "cpu", "WORKERS": "2", "SCENES": "400", "SHARD": "8", "GEN_LIMIT": "30", "EPOCHS": "30", "BATCH": "8", "TRAIN_LIMIT": "12",
           "VAL_EVERY": "1000", "S2_SCENES": "0", "S3_SCENES": "0", "SETTLE": "none", "CONFIG": str(_pipeline_config(tmp_path)),
           "NETWORK": str(tmp_path / "slim.json"), "EXPORT_DIR": str(tmp_path / "models"), "OMP_NUM_THREADS": "1",
           "PATH": f"{Path(sys.executable).parent}:{os.environ['PATH']}"}
    script = str(repo / "scripts" / "gpu_pipeline.sh")
    for stage in ("generate", "train"):
        result = subprocess.run([script, stage], capture_output=True, text=True, env=env, timeout=300)
        assert result.returncode == 0, result.stderr[-2000:]
    first = json.loads((tmp_path / "out" / "train.json.out").read_text())
    assert first["stopped_early"], "the first train stage should stop at its 12 s limit"
    for _ in range(60):  # the train stage again until the run is done, as on the machine (a loaded CPU needs more stages)
        result = subprocess.run([script, "train"], capture_output=True, text=True, env=env, timeout=300)
        assert result.returncode == 0, result.stderr[-2000:]
        if "train: finished" in result.stdout:
            break
    else:
        pytest.fail("the run did not finish in 60 train stages")
    for stage in ("evaluate", "export"):
        result = subprocess.run([script, stage], capture_output=True, text=True, env=env, timeout=300)
        assert result.returncode == 0, result.stderr[-2000:]
    kept = {p.name for p in (tmp_path / "out").iterdir()}
    assert {"chameleon_dhef.safetensors", "chameleon_dhef.json", "chameleon_dhef.card.json", "model-card.md", "evaluate-s1.json", "fig8-s1.png"} <= kept
    card = json.loads((tmp_path / "out" / "chameleon_dhef.card.json").read_text())
    assert card["training"]["step"] == card["training"]["total_steps"] and card["data"]["finished_scenes"] >= 8


@pytest.mark.slow
def test_the_gpu_pipeline_trains_another_grippers_head_and_a_network_on_isolated_objects(tmp_path):
    """GRIPPERS label the same scenes with several grippers and GRIPPER trains one of them (its own run and
    files); LAYOUT=isolated writes scenes with every object on the free table (the paper's BIG-Net I data);
    the test sets a second gripper evaluates on get its labels appended to the same scenes."""
    import subprocess
    import sys

    from biggrasp.data import DatasetReader

    repo = Path(__file__).resolve().parents[1]
    (tmp_path / "slim.json").write_text(json.dumps(SLIM))
    (tmp_path / "out").mkdir()
    work = tmp_path / "work"
    env = {**os.environ, "BIGGRASP": f"{sys.executable} -m biggrasp.cli", "WORK": str(work), "OUT": str(tmp_path / "out"),
           "DEVICE": "cpu", "WORKERS": "1", "SCENES": "8", "SHARD": "8", "GEN_LIMIT": "120", "EPOCHS": "1", "BATCH": "4", "TRAIN_LIMIT": "120",
           "VAL_EVERY": "1000", "S1_TEST_SCENES": "2", "S2_SCENES": "0", "S3_SCENES": "0", "EVAL_SHARD": "1", "SETTLE": "none",
           "CONFIG": str(_pipeline_config(tmp_path)), "NETWORK": str(tmp_path / "slim.json"), "OMP_NUM_THREADS": "1",
           "PATH": f"{Path(sys.executable).parent}:{os.environ['PATH']}"}
    script = str(repo / "scripts" / "gpu_pipeline.sh")

    def stage(name: str, **extra: str) -> str:
        result = subprocess.run([script, name], capture_output=True, text=True, env={**env, **extra}, timeout=300)
        assert result.returncode == 0, result.stderr[-2000:]
        return result.stdout

    stage("generate", GRIPPERS="suction,chameleon_dhef")
    assert "train: finished" in stage("train", GRIPPER="suction")
    assert (work / "run-suction" / "model.safetensors").is_file() and not (work / "run").exists()
    said = stage("evaluate", GRIPPER="suction")
    assert "s1-test" in said and "eps_sealed" in said
    import shutil

    shipped = tmp_path / "models" / "chameleon_dhef.safetensors"  # another gripper's network on the same test scenes (a copy:
    shipped.parent.mkdir()  # evaluate records beside the checkpoint)
    for suffix in (".safetensors", ".json"):
        shutil.copy(repo / "core" / "models" / f"chameleon_dhef{suffix}", shipped.with_suffix(suffix))
    assert "eps_d_deg" in stage("evaluate", GRIPPER="chameleon_dhef", CHECKPOINT=str(shipped), TAG="-shipped")
    assert set(json.loads((work / "s1-test" / "dataset.json").read_text())["grippers"]) == {"suction", "chameleon_dhef"}
    kept = {p.name for p in (tmp_path / "out").iterdir()}
    assert {"train-suction.json.out", "evaluate-s1-suction.json", "evaluate-tests-suction.json", "evaluate-tests-shipped.json"} <= kept

    stage("generate", LAYOUT="isolated", S1=str(work / "iso"), SCENES="2", SHARD="2")
    config = json.loads((work / "isolated.json").read_text())
    assert config["clutter"]["first_layer_fraction"] == 1.0 and config["camera"]["width_px"] == 64  # CONFIG's, all on the table
    for i in range(2):
        objects = DatasetReader(work / "iso").read_scene(i).document.objects
        assert len(objects) >= 3 and {o.layer for o in objects} == {1}
    bad = subprocess.run([script, "generate"], capture_output=True, text=True, env={**env, "LAYOUT": "piled"}, timeout=60)
    assert bad.returncode == 2 and "LAYOUT must be stacked or isolated" in bad.stderr
