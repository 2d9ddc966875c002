"""Dataset generation: workers, resuming a finished or killed run, determinism, refusals."""

from __future__ import annotations

import importlib.util
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from biggrasp.data import DatasetReader, finished_shards, read_layout, verify
from biggrasp.errors import DatasetError
from biggrasp.record import RunRecord

GRIPPER = "chameleon_dhef"
N_SCENES, PER_SHARD, BASE_SEED = 8, 2, 5  # 4 shards of 2 scenes; scene i has seed 5 + i

@pytest.fixture(scope="module")
def env(tmp_path_factory):
    """A fresh stable-pose cache for this process and the commands it starts, and a small-clutter config."""
    root = tmp_path_factory.mktemp("generate")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("BIGGRASP_CACHE_DIR", str(root / "cache"))
        config = root / "small.yaml"
        config.write_text("clutter: {min_objects: 3, max_objects: 4}\n")
        yield root, config


def command(out: Path, config: Path, *extra: str, workers: int = 2) -> list[str]:
    return [sys.executable, "-m", "biggrasp.cli", "generate", "--out", str(out), "--grippers", GRIPPER, "--scenes", str(N_SCENES), "--shard-size", str(PER_SHARD),
            "--seed", str(BASE_SEED), "--workers", str(workers), "--config", str(config), *extra]


def run(args: list[str]) -> subprocess.CompletedProcess:
    return subprocess.run(args, capture_output=True, text=True, timeout=300)


@pytest.fixture(scope="module")
def reference(env, registry):
    """The dataset generated in this process with one worker."""
    from biggrasp.cli.main import _pipeline_config
    from biggrasp.data.generate import plan_dataset, run_generation

    root, config = env
    out = root / "reference"
    layout = plan_dataset(out, num_scenes=N_SCENES, grippers=[GRIPPER], pipeline=_pipeline_config(None, None, config, "cpu"),
                          base_seed=BASE_SEED, scenes_per_shard=PER_SHARD, registry=registry)
    results = run_generation(out, layout, workers=1, ray_address=None, progress=None, registry=registry)
    assert sorted(r["shard"] for r in results) == list(range(N_SCENES // PER_SHARD))
    return out


@pytest.fixture(scope="module")
def two_workers(env):
    """The same dataset made by the command with two worker processes."""
    root, config = env
    out = root / "two_workers"
    done = run(command(out, config, workers=2))
    assert done.returncode == 0, done.stderr
    return out, done


def assert_same_scenes(a: Path, b: Path) -> None:
    ra, rb = DatasetReader(a), DatasetReader(b)
    assert ra.layout == rb.layout
    for i in range(N_SCENES):
        x, y = ra.read_scene(i), rb.read_scene(i)
        assert x.document.to_json() == y.document.to_json(), f"scene {i}"
        for name in ("depth", "mask", "object_ids", "K", "T_world_camera"):
            assert np.array_equal(getattr(x, name), getattr(y, name)), f"scene {i}: {name}"
        for gripper, labels in x.labels.items():
            assert np.array_equal(labels.mask, y.labels[gripper].mask), f"scene {i}: {gripper} mask"
            for name, values in labels.maps.items():
                assert np.array_equal(values, y.labels[gripper].maps[name]), f"scene {i}: {gripper} {name}"


def test_two_workers_make_a_sound_dataset_with_seeded_scenes_and_labels(two_workers):
    out, done = two_workers
    assert verify(out) == []
    reader = DatasetReader(out)
    for i in range(N_SCENES):
        record = reader.read_scene(i)
        assert record.document.seed == BASE_SEED + i
        labels = record.labels[GRIPPER]
        assert labels.mask.any() and np.array_equal(labels.mask, record.mask)
        assert float(labels.maps["quality"][labels.mask].max()) > 0
    assert f"{N_SCENES} scenes" in done.stdout and "scenes/s" in done.stdout and "KB per scene" in done.stdout
    (mcap,) = out.glob("generate-*.mcap")
    rec = RunRecord(mcap)
    topics = {t.topic for t in rec.topics()}
    assert {"/generate/shard", "/camera/depth", f"/labels/{GRIPPER}/quality"} <= topics
    shards = [m.data["shard"] for m in rec.messages(["/generate/shard"])]
    assert sorted(shards) == list(range(N_SCENES // PER_SHARD))
    assert [m.data["message"] for m in rec.messages(["/events"])] == ["planned", "finished"]
    assert rec.end()["status"] == "ok"
    assert not (out / ".biggrasp.lock").exists()  # the writer lock is given back


def test_one_and_two_workers_give_identical_arrays(reference, two_workers):
    assert_same_scenes(reference, two_workers[0])


def test_rerun_of_a_finished_dataset_rewrites_nothing(env, two_workers):
    root, config = env
    out = two_workers[0]
    files = [p for p in out.rglob("*") if p.is_file() and (p.parent.parent.name == "c" or p.parent.name in ("c", "manifest"))]
    assert len(files) > N_SCENES // PER_SHARD
    before = {p: p.stat().st_mtime_ns for p in files}
    again = run(command(out, config, workers=2))
    assert again.returncode == 0, again.stderr
    assert "nothing to do" in again.stdout
    assert {p: p.stat().st_mtime_ns for p in files} == before


def recorded_shards(out: Path, *, running: bool = False) -> list[int]:
    """The shards the run record of the (still `running`, or killed) command in `out` lists as finished."""
    from biggrasp.errors import RecordError

    records = sorted(out.glob("generate-*.mcap"))
    if not records:
        return []
    try:
        return [m.data["shard"] for m in RunRecord(records[0]).messages(["/generate/shard"])]
    except RecordError:
        if running:  # the file exists but its first bytes are not written yet
            return []
        raise


def test_kill_9_during_generation_then_same_command_finishes_every_scene(env, reference):
    """A run killed with SIGKILL after its first shards: its record keeps every shard it reported (one chunk per
    shard), and the same command finishes the dataset."""
    root, config = env
    out = root / "killed"
    args = command(out, config, workers=2)
    proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        while not recorded_shards(out, running=True):  # the record shows a finished shard while the run goes on
            assert proc.poll() is None, proc.stderr.read().decode()
            assert time.monotonic() < deadline, "no shard recorded in 120 s"
            time.sleep(0.01)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the command and its worker processes (its own session)
        proc.wait()
    at_kill = finished_shards(out)
    assert 1 <= len(at_kill) < N_SCENES // PER_SHARD, f"killed too late to test resuming: {at_kill}"
    (mcap,) = out.glob("generate-*.mcap")
    record = RunRecord(mcap)
    assert record.truncated and record.end() is None and record.info()["command"] == "generate"
    logged = recorded_shards(out)
    assert logged and set(logged) <= set(at_kill), (logged, at_kill)  # every reported shard is in the record, and finished
    events = [m.data["message"] for m in record.messages(["/events"])]
    assert events[:1] == ["planned"]
    resumed = run(args)
    assert resumed.returncode == 0, resumed.stderr
    assert verify(out) == []
    assert_same_scenes(reference, out)


def test_mismatched_rerun_is_refused_naming_the_field(env, reference):
    root, config = env
    refused = run([*command(reference, config), "--set", "friction=0.5"])
    assert refused.returncode == 2
    message = refused.stderr.strip().splitlines()[-1]
    assert "grippers.chameleon_dhef.spec.friction: dataset has 0.99, this run 0.5" in message
    assert read_layout(reference).grippers[GRIPPER].spec["friction"] == 0.99


def test_set_with_several_grippers_is_refused(env, tmp_path):
    _, config = env
    refused = run([*command(tmp_path / "d", config), "--grippers", f"{GRIPPER},other", "--set", "friction=0.5"])
    assert refused.returncode == 2
    assert "--set applies to one gripper" in refused.stderr
    assert not (tmp_path / "d").exists()


@pytest.mark.skipif(importlib.util.find_spec("ray") is not None, reason="ray is installed")
def test_ray_address_without_ray_names_the_extra(reference):
    from biggrasp.data.generate import run_generation

    with pytest.raises(DatasetError, match=r"needs the 'cluster' extra: pip install biggrasp\[cluster\]"):
        run_generation(reference, read_layout(reference), workers=1, ray_address="auto", progress=None)


def test_worker_failure_names_the_shard(env, reference, tmp_path):
    import shutil

    from biggrasp.data.generate import run_generation
    from biggrasp.data.manifest import entry_path

    out = tmp_path / "copy"
    shutil.copytree(reference, out)
    entry_path(out, 1).unlink()
    (out / "scenes.zarr" / "depth" / "zarr.json").write_text("{}")  # the array can no longer be opened
    with pytest.raises(DatasetError, match="shard 1 failed"):
        run_generation(out, read_layout(out), workers=1, ray_address=None, progress=None)


def test_dataset_stores_only_the_grippers_dataset_maps(tmp_path, registry):
    from biggrasp.data import read_layout
    from biggrasp.data.generate import plan_dataset
    from biggrasp.pipeline import PipelineConfig

    pipeline = PipelineConfig.parse({"clutter": {"min_objects": 2, "max_objects": 3}})
    plan_dataset(tmp_path / "ds", num_scenes=2, grippers=["chameleon_dhef"], pipeline=pipeline, base_seed=0, scenes_per_shard=2, registry=registry)
    stored = set(read_layout(tmp_path / "ds").grippers["chameleon_dhef"].maps)
    assert stored == set(registry.gripper("chameleon_dhef").dataset_maps)


@pytest.mark.slow
def test_ray_tasks_make_the_same_dataset(env, reference):
    """`--ray-address local` starts a Ray instance of its own and runs every shard as a task."""
    pytest.importorskip("ray", reason="the 'cluster' extra (ray) is not installed")
    from biggrasp.data import verify

    root, config = env
    out = root / "ray"
    done = run(command(out, config, "--ray-address", "local"))
    assert done.returncode == 0, done.stderr
    assert verify(out) == []
    assert_same_scenes(reference, out)


# ---------------------------------------------------------------------------------------------- --append-gripper

PROBE = "probe"


def probe_registry():
    """The installed plugins plus an embedded 'probe' gripper: force and quality = surface normal z on the mask."""
    import types

    from biggrasp.config import Config
    from biggrasp.contact import LabelMaps
    from biggrasp.grasps import GraspPoses, GraspResults
    from biggrasp.labelling import label_image
    from biggrasp.maps import MapSpec
    from biggrasp.plugin_manager import load_registry
    from biggrasp.registry import GripperDefinition

    class ProbeSpec(Config):
        pass

    class ProbeModel:
        def __init__(self, spec, device="cpu"):
            self.spec = spec
            self.device = device

        def evaluate(self, scene, poses):  # the force is the approach axis' z, which label() sets to the normal
            nz = np.clip(poses.approach[:, 2], 0.0, 1.0).astype(np.float32)
            return GraspResults(poses=poses, target=np.ones(len(poses), np.int32), contact=nz > 0, force_n=nz, max_force_n=1.0, safety=1.0)

        def label(self, view, scene):
            mask = np.asarray(view.mask, dtype=bool)
            n = view.normals[mask].astype(np.float64)
            up = n[:, 2] > 0.05
            axes = np.where(up[:, None], n / np.linalg.norm(n, axis=1)[:, None], [0.0, 0.0, 1.0])
            results = self.evaluate(scene, GraspPoses.from_approach(view.points_world()[mask], axes))
            quality = label_image(np.where(up, results.force_n, np.float32(0)), mask)
            return LabelMaps(mask=mask, maps={"quality": quality}, results=results, metric="force_ratio")

        def grasp_at(self, view, scene, xy, approach=None):
            return self.evaluate(scene, GraspPoses.from_approach(np.array([[xy[0], xy[1], 0.0]]), np.array([[0.0, 0.0, 1.0]])))

    module = types.ModuleType("embedded_probe")
    module.biggrasp_grippers = lambda: [GripperDefinition(name=PROBE, spec_model=ProbeSpec, contact_model=ProbeModel, default_metric="force_ratio",
                                                          map_specs=lambda spec: [MapSpec(name="quality", unit="1", bounds=(0.0, 1.0), precision=1e-3)],
                                                          description="test probe")]
    return load_registry(extra_plugins=[(PROBE, module)])


def fingerprints(out: Path) -> dict[Path, tuple[str, int]]:
    """sha256 and mtime of every file of the scenes store, the chameleon labels and the base manifest entries."""
    import hashlib

    paths = [*(out / "scenes.zarr").rglob("*"), *(out / "labels" / f"{GRIPPER}.zarr").rglob("*"), *(out / "manifest").glob("shard-*.json")]
    return {p: (hashlib.sha256(p.read_bytes()).hexdigest(), p.stat().st_mtime_ns) for p in paths if p.is_file()}


def test_append_gripper_adds_labels_to_existing_scenes_and_resumes(env, reference, tmp_path):
    import shutil

    from biggrasp.cli.main import _pipeline_config
    from biggrasp.data import missing_shards
    from biggrasp.data.generate import ShardGenerator, plan_dataset, run_generation
    from biggrasp.pipeline import ScenePipeline

    _, config = env
    out = tmp_path / "appended"
    shutil.copytree(reference, out)
    before = fingerprints(out)
    registry = probe_registry()
    pipeline = _pipeline_config(None, None, config, "cpu")

    def plan(grippers, **kw):
        return plan_dataset(out, num_scenes=N_SCENES, grippers=grippers, pipeline=pipeline, base_seed=BASE_SEED, scenes_per_shard=PER_SHARD,
                            registry=registry, **kw)

    with pytest.raises(DatasetError, match="--append-gripper"):
        plan([GRIPPER, PROBE])
    with pytest.raises(DatasetError, match=f"no gripper to append: {GRIPPER} already in the dataset"):
        plan([GRIPPER], append=True)
    with pytest.raises(DatasetError, match="grippers.chameleon_dhef.spec.friction: dataset has 0.99, this run 0.5"):
        plan([GRIPPER, PROBE], append=True, spec_overrides={GRIPPER: {"friction": 0.5}})
    assert set(read_layout(out).grippers) == {GRIPPER}

    layout = plan([PROBE], append=True)  # the dataset's own gripper is kept with its stored spec
    assert list(layout.grippers) == [GRIPPER, PROBE] and layout.appended == [PROBE] and read_layout(out) == layout
    assert layout.grippers[GRIPPER] == read_layout(reference).grippers[GRIPPER]

    # an append interrupted after one shard: the scenes and chameleon labels stay readable, probe's are not
    info = ShardGenerator(out, registry).generate(0)
    assert info["labelled"] == [PROBE] and info["grasps"][GRIPPER] == 0 and info["grasps"][PROBE] > 0
    assert finished_shards(out) == [0] and finished_shards(out, PROBE) == [0] and finished_shards(out, GRIPPER) == [0, 1, 2, 3]
    assert missing_shards(out) == [1, 2, 3] and missing_shards(out, gripper=GRIPPER) == []
    problems = verify(out)
    assert len(problems) == 3 and all(f"appended gripper '{PROBE}'" in p for p in problems), problems
    reader = DatasetReader(out)
    assert set(reader.read_scene(2, grippers=[GRIPPER]).labels) == {GRIPPER}
    with pytest.raises(DatasetError, match=f"scene 2 \\(shard 1\\): labels of appended gripper '{PROBE}' are not written yet"):
        reader.read_scene(2)
    assert fingerprints(out) == before

    # the same command resumes it; the scenes and chameleon shards are never rewritten
    resumed = plan([GRIPPER, PROBE], append=True)
    assert resumed == layout
    results = run_generation(out, resumed, workers=1, registry=registry)
    assert sorted(r["shard"] for r in results) == [1, 2, 3] and all(r["labelled"] == [PROBE] for r in results)
    assert verify(out) == [] and finished_shards(out) == [0, 1, 2, 3]
    assert fingerprints(out) == before
    assert run_generation(out, plan([GRIPPER, PROBE]), workers=1, registry=registry) == []  # finished: nothing to do
    with pytest.raises(DatasetError, match="already in the dataset \\(and finished\\); run without --append-gripper"):
        plan([GRIPPER, PROBE], append=True)

    # the appended labels equal labelling the scenes made from their seeds
    stored, ref = DatasetReader(out), DatasetReader(reference)
    direct = ScenePipeline(pipeline, registry)
    model = registry.gripper(PROBE).contact_model(None, "cpu")
    dtype = layout.grippers[PROBE].maps["quality"].dtype
    for i in range(N_SCENES):
        record = stored.read_scene(i)
        assert np.array_equal(record.labels[GRIPPER].maps["quality"], ref.read_scene(i).labels[GRIPPER].maps["quality"])
        assert np.array_equal(record.labels[PROBE].mask, record.mask)
        if i in (1, 6):  # one scene of the interrupted run, one of the resumed run
            scene = direct.scene(BASE_SEED + i)
            labels = model.label(direct.render(scene), scene)
            assert np.array_equal(record.labels[PROBE].mask, labels.mask)
            assert np.array_equal(record.labels[PROBE].maps["quality"], labels.maps["quality"].astype(dtype)), f"scene {i}"


def test_append_gripper_refuses_a_stored_scene_that_renders_differently(env, reference, tmp_path, monkeypatch):
    import dataclasses
    import shutil

    from biggrasp.cli.main import _pipeline_config
    from biggrasp.data.generate import ShardGenerator, plan_dataset

    _, config = env
    out = tmp_path / "drift"
    shutil.copytree(reference, out)
    registry = probe_registry()
    plan_dataset(out, num_scenes=N_SCENES, grippers=[GRIPPER, PROBE], pipeline=_pipeline_config(None, None, config, "cpu"), base_seed=BASE_SEED,
                 scenes_per_shard=PER_SHARD, registry=registry, append=True)
    generator = ShardGenerator(out, registry)
    render = generator.pipeline.render

    def shifted(scene):
        view = render(scene)
        return dataclasses.replace(view, depth=view.depth + np.float32(1e-6))

    monkeypatch.setattr(generator.pipeline, "render", shifted)
    with pytest.raises(DatasetError, match="scene 2 \\(shard 1\\): re-rendering its stored scene document does not reproduce the stored depth"):
        generator.generate(1)
    assert finished_shards(out, PROBE) == []


def test_append_gripper_flag_of_the_command(env, reference):
    _, config = env
    refused = run([*command(reference, config), "--append-gripper"])
    assert refused.returncode == 2
    assert f"no gripper to append: {GRIPPER} already in the dataset" in refused.stderr


def test_local_workers_get_one_numeric_thread_each_unless_the_user_set_one(monkeypatch):
    """Workers are one process per core: their BLAS/OpenMP pools get one thread, a user's setting is kept,
    and the parent's environment is left as it was."""
    from biggrasp.data.generate import WORKER_THREAD_VARIABLES, single_threaded_workers

    for name in WORKER_THREAD_VARIABLES:
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setenv("OMP_NUM_THREADS", "3")
    probe = "import os; print(os.environ.get('OPENBLAS_NUM_THREADS'), os.environ.get('OMP_NUM_THREADS'), os.environ.get('MKL_NUM_THREADS'))"
    with single_threaded_workers():
        seen = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True).stdout.split()
    assert seen == ["1", "3", "1"]
    assert "OPENBLAS_NUM_THREADS" not in os.environ and "MKL_NUM_THREADS" not in os.environ
    assert os.environ["OMP_NUM_THREADS"] == "3"
