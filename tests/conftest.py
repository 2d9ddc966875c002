"""Shared fixtures: the plugin registry, the built-in object set and a few generated scenes."""

from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED_MESHES = REPO.parent / "shared" / "meshes"


@pytest.fixture(scope="session")
def shared_meshes() -> Path:
    """``../shared/meshes`` beside the repository (YCB household and Dex-Net/EGAD adversarial)."""
    if not (SHARED_MESHES / "household").is_dir():
        pytest.skip(f"shared meshes not found at {SHARED_MESHES}")
    return SHARED_MESHES


@pytest.fixture(scope="session")
def registry():
    from biggrasp.plugin_manager import load_registry

    return load_registry()


@pytest.fixture(scope="session")
def pose_cache(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("stable_pose_cache")


@pytest.fixture(scope="session")
def builtin_pipeline(registry, pose_cache):
    from biggrasp.pipeline import PipelineConfig, ScenePipeline

    # The drop stage alone (no settling): these scenes test the stacked-clutter generator's own guarantees.
    config = PipelineConfig.parse({"objects": {"kind": "builtin", "cache_dir": str(pose_cache)}, "settle": {"engine": "none"}})
    return ScenePipeline(config, registry)


@pytest.fixture(scope="session")
def builtin_scenes(builtin_pipeline):
    """Three stacked built-in scenes (seeds 0, 1, 2) of the default s1 settings, as dropped (not settled)."""
    return [builtin_pipeline.scene(seed) for seed in range(3)]


DATASET_GRIPPER = "chameleon_dhef"


def label_scenes(registry, config, seeds, cache_dir: Path):
    """(spec, [(seed, document, view, {gripper: labels})]): scenes of `config`, labelled by the chameleon."""
    from biggrasp.pipeline import ScenePipeline

    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("BIGGRASP_CACHE_DIR", str(cache_dir))
        pipeline = ScenePipeline(config, registry)
        gripper = registry.gripper(DATASET_GRIPPER)
        spec = gripper.spec_model.parse({})
        model = gripper.contact_model(spec, "cpu")
        scenes = []
        for seed in seeds:
            scene = pipeline.scene(seed)
            view = pipeline.render(scene)
            scenes.append((seed, scene.document, view, {DATASET_GRIPPER: model.label(view, scene)}))
    return spec, scenes
DATASET_SCENES, DATASET_SHARD = 3, 2  # shard 0 = scenes 0, 1; shard 1 = scene 2 (a partial last shard)


@pytest.fixture(scope="session")
def labelled(tmp_path_factory, registry):
    """Three small scenes (4-6 objects, seeds 0..2) with chameleon labels, and a matching layout."""
    from biggrasp.data import DatasetLayout, gripper_entry
    from biggrasp.pipeline import PipelineConfig

    config = PipelineConfig.parse({"clutter": {"min_objects": 4, "max_objects": 6}})
    spec, scenes = label_scenes(registry, config, range(DATASET_SCENES), tmp_path_factory.mktemp("cache"))
    h, w = scenes[0][2].depth.shape
    layout = DatasetLayout(
        height=h,
        width=w,
        num_scenes=DATASET_SCENES,
        scenes_per_shard=DATASET_SHARD,
        base_seed=0,
        pipeline=config.model_dump(mode="json"),
        grippers={DATASET_GRIPPER: gripper_entry(registry, DATASET_GRIPPER, spec, scenes[0][3][DATASET_GRIPPER])},
    )
    return layout, scenes


@pytest.fixture(scope="module")
def server():
    """One biggrasp CLI process per test module that answers commands (tests/cli_server.py): no start-up per call."""
    from cli_server import CliServer

    s = CliServer()
    yield s
    s.stop()


@pytest.fixture
def one_torch_thread():
    """One torch thread: the tests' networks are tiny, and on a shared 2-core machine two OpenMP threads wait
    for each other (a 20x slower step measured here); subprocesses get OMP_NUM_THREADS=1 to match."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)
