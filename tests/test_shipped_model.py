"""The models shipped in biggrasp.models (one per built-in gripper): their files agree with their cards, they
load as the cards say, and (slow) on household scenes it never saw the chameleon model predicts better than the
training means its card records."""
from __future__ import annotations

import hashlib
import json
from pathlib import Path

import pytest

from biggrasp.models import CARD_SUFFIX, MODELS_DIR, shipped_models

GRIPPER = "chameleon_dhef"
SHIPPED = ("chameleon_dhef", "suction", "jaw")


def _card(gripper: str) -> dict:
    assert gripper in shipped_models(), f"no {gripper} model in {MODELS_DIR}"
    return json.loads((MODELS_DIR / f"{gripper}{CARD_SUFFIX}").read_text())


@pytest.fixture()
def card(monkeypatch) -> dict:
    monkeypatch.delenv("BIGGRASP_MODELS_DIR", raising=False)
    return _card(GRIPPER)


@pytest.mark.parametrize("gripper", SHIPPED)
def test_the_shipped_weights_are_those_the_card_describes(gripper, monkeypatch):
    from biggrasp.network.checkpoint import load_model, load_tensors

    monkeypatch.delenv("BIGGRASP_MODELS_DIR", raising=False)
    card = _card(gripper)
    weights = MODELS_DIR / card["files"]["weights"]
    assert weights == shipped_models()[gripper]
    data = weights.read_bytes()
    assert len(data) == card["files"]["weights_bytes"] <= 10 * 2**20  # the package stays small
    assert hashlib.sha256(data).hexdigest() == card["files"]["weights_sha256"]
    assert {t.dtype for t in load_tensors(weights).values() if t.is_floating_point()} == {__import__("torch").float16}
    model = load_model(weights)
    assert model.gripper == card["gripper"] == gripper
    assert sum(p.numel() for p in model.parameters()) == card["parameters"]
    # the card's own figures: float16 as good as float32 on the held-out scenes, and the quality the planners
    # rank by far from predicting the training mean
    assert card["metrics"]["evaluations"]
    for evaluation in card["metrics"]["evaluations"]:
        for key, value in evaluation["errors"].items():
            assert value == pytest.approx(evaluation["errors_float32"][key], rel=0.03), key
        assert evaluation["errors"]["eps_q"] < 0.9 * evaluation["baseline_errors"]["eps_q"]
        if gripper == GRIPPER:  # the chameleon model: every output (quality, holds, direction, step)
            assert all(v < 0.9 * evaluation["baseline_errors"][k] for k, v in evaluation["errors"].items()), evaluation


@pytest.mark.slow
def test_on_unseen_household_scenes_it_beats_the_training_means(card, shared_meshes, tmp_path):
    """Two s1 piles of the household meshes from seeds far from the training scenes' (dropped, not settled:
    no collision pieces needed), labelled here; the shipped model's eq. 25 errors on them below those of
    predicting the training means."""
    import os
    import subprocess
    import sys

    env = {**os.environ, "BIGGRASP_MESH_ROOT": str(shared_meshes), "OMP_NUM_THREADS": "2"}
    env.pop("BIGGRASP_MODELS_DIR", None)
    data = tmp_path / "unseen"
    run = lambda *args: subprocess.run([sys.executable, "-m", "biggrasp.cli", *args], capture_output=True, text=True, env=env, timeout=900)  # noqa: E731
    made = run("generate", "--out", str(data), "--scenes", "2", "--grippers", GRIPPER, "--scenario", "s1", "--objects", "household",
               "--settle", "none", "--seed", "700000000", "--workers", "1", "--shard-size", "2")
    assert made.returncode == 0, made.stderr[-2000:]
    checked = run("evaluate", "--data", str(data), "--checkpoint", str(shipped_models()[GRIPPER]), "--split", "all", "--json",
                  "--record", str(tmp_path / "evaluate.mcap"))
    assert checked.returncode == 0, checked.stderr[-2000:]
    (entry,) = json.loads(checked.stdout.strip().splitlines()[-1])["datasets"]
    assert entry["scenes"] == 2 and entry["pixels"] > 10_000
    for key in ("eps_q", "eps_d_deg", "eps_s_mm"):
        assert entry["errors"][key] < entry["baseline_errors"][key], (key, entry["errors"], entry["baseline_errors"])


def test_evaluating_a_shipped_model_records_into_the_current_directory_not_the_package(tmp_path, monkeypatch):
    from biggrasp.network.evaluate import default_record

    monkeypatch.delenv("BIGGRASP_MODELS_DIR", raising=False)
    monkeypatch.chdir(tmp_path)
    assert default_record(MODELS_DIR / "jaw.safetensors") == tmp_path / "evaluate-jaw.mcap"
    other = tmp_path / "models"
    other.mkdir()
    monkeypatch.setenv("BIGGRASP_MODELS_DIR", str(other))
    assert default_record(other / "suction.safetensors") == tmp_path / "evaluate-suction.mcap"
    run = tmp_path / "run" / "model.safetensors"  # a training run's checkpoint: its record beside it
    assert default_record(run) == tmp_path / "run" / "evaluate-model.mcap"
