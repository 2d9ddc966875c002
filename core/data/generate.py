"""Generate a dataset: plan its layout once, then make, render, label and write every missing shard.

`plan_dataset` fixes the layout (``DIR/dataset.json``) before any worker starts; `generate_shard` makes one
shard and runs in any process, given only the directory; `run_generation` runs the missing shards in this
process, in a local process pool, or as Ray tasks. Every shard is written whole by `write_shard`, so a run
killed at any moment is finished by running it again.

Both `plan_dataset` and `run_generation` write only while holding the dataset's `DatasetLock` (one writer per
dataset): the caller's, when it passes one (``biggrasp generate`` holds one for its whole run), else their own
for their duration. Workers write the shards they are given and never take it.
"""

from __future__ import annotations

import functools
import os
import time
from contextlib import contextmanager

import numpy as np
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from biggrasp.data.cluster import connect_ray
from biggrasp.data.disk_space import check_free_space
from biggrasp.data.layout import DatasetLayout, gripper_entry, read_layout
from biggrasp.data.layout import LAYOUT_FILE
from biggrasp.data.lock import DatasetLock
from biggrasp.data.manifest import missing_parts, missing_shards
from biggrasp.data.stores import append_grippers, create_dataset, write_labels, write_shard
from biggrasp.errors import DatasetError
from biggrasp.labelling import label_view, make_contact_model
from biggrasp.limits import RAY_TIMEOUT_S

RAY_MISSING = "--ray-address needs the 'cluster' extra: pip install biggrasp[cluster]"


@contextmanager
def writer_lock(out_dir: str | Path, lock: DatasetLock | None, command: str):
    """`lock` after checking it is held on `out_dir`, or a lock of its own held while the block runs."""
    if lock is None:
        with DatasetLock(out_dir, command=command) as own:
            yield own
        return
    if lock.directory.resolve() != Path(out_dir).resolve():
        raise DatasetError(f"{out_dir}: the lock passed is for {lock.directory}")
    lock.check()
    yield lock


def plan_dataset(
    out_dir: str | Path,
    *,
    num_scenes: int,
    grippers: Sequence[str],
    pipeline,
    base_seed: int,
    scenes_per_shard: int = 64,
    registry,
    spec_overrides: dict[str, dict[str, Any]] | None = None,
    append: bool = False,
    lock: DatasetLock | None = None,
    check_disk: bool = True,
) -> DatasetLayout:
    """Build the layout of a dataset and create it in `out_dir` (or check it against the one there).

    Parameters
    ----------
    num_scenes : N, scenes 0..N-1 with seeds ``base_seed + i``.
    grippers : names of registered grippers; each labels every scene.
    pipeline : the `PipelineConfig` that makes the scenes.
    spec_overrides : gripper -> spec field values (validated by the gripper's spec model); others keep defaults.
    append : add the grippers that `out_dir`'s dataset lacks to its existing scenes (``--append-gripper``):
        everything else must equal the existing layout; grippers of the dataset left out of `grippers` are
        kept with their stored specs. Their label stores are created and ``dataset.json``
        is rewritten with them listed in ``appended``; `run_generation` then labels every scene for them.
        Re-running an unfinished append (nothing new, same layout) resumes it.

    lock : the caller's `DatasetLock` on `out_dir`; without it one is held while planning.
    check_disk : refuse (DatasetError) when the estimated size of what is still to write exceeds the free
        space (`biggrasp.data.disk_space`).

    The storage of each gripper's maps is what its `MapSpec`s declare for its spec (`gripper_entry`), and
    the image size is the pipeline's camera, so planning makes no scene and the same arguments always give
    the same layout. The scene pipeline and every gripper's contact model are built once, so a bad object
    set or a broken gripper plugin is reported before anything is written.
    Raises DatasetError when `out_dir` holds a dataset of another layout, naming the differing fields.
    """
    with writer_lock(out_dir, lock, "biggrasp plan_dataset"):
        return _plan(out_dir, num_scenes=num_scenes, grippers=grippers, pipeline=pipeline, base_seed=base_seed,
                     scenes_per_shard=scenes_per_shard, registry=registry, spec_overrides=spec_overrides, append=append,
                     check_disk=check_disk)


def _plan(out_dir, *, num_scenes, grippers, pipeline, base_seed, scenes_per_shard, registry, spec_overrides, append, check_disk) -> DatasetLayout:
    from biggrasp.pipeline import PipelineConfig, ScenePipeline

    if not grippers:
        raise DatasetError("a dataset needs at least one gripper")
    if len(set(grippers)) != len(grippers):
        raise DatasetError(f"grippers listed twice: {', '.join(sorted({g for g in grippers if list(grippers).count(g) > 1}))}")
    overrides = dict(spec_overrides or {})
    unknown = set(overrides) - set(grippers)
    if append and not unknown and (Path(out_dir) / LAYOUT_FILE).exists():
        # the dataset's grippers that `grippers` leaves out keep their stored specs (checked against it below)
        kept = {g: e.spec for g, e in read_layout(out_dir).grippers.items() if g not in grippers}
        grippers, overrides = [*kept, *grippers], {**kept, **overrides}
    if unknown:
        raise DatasetError(f"spec overrides for grippers not in this dataset: {', '.join(sorted(unknown))}")
    specs = {}
    for name in grippers:
        definition = registry.gripper(name)
        specs[name] = definition.spec_model.parse(dict(overrides.get(name, {})))
    ScenePipeline(PipelineConfig.parse(pipeline.model_dump(mode="json")), registry)  # the object set and generator build
    entries = {}
    for name, spec in specs.items():
        definition = registry.gripper(name)
        make_contact_model(definition, spec, pipeline.device)
        entries[name] = gripper_entry(registry, name, spec)
    height, width = pipeline.camera.height_px, pipeline.camera.width_px
    existing = read_layout(out_dir) if (Path(out_dir) / LAYOUT_FILE).exists() else None
    layout = DatasetLayout(
        height=height,
        width=width,
        num_scenes=num_scenes,
        scenes_per_shard=scenes_per_shard,
        base_seed=base_seed,
        pipeline=pipeline.model_dump(mode="json"),
        grippers=entries,
        # which grippers were appended is the dataset's history, not part of the request
        appended=[g for g in existing.appended if g in entries] if existing is not None else [],
    )
    def remaining(planned: DatasetLayout) -> int:
        return sum(len(planned.shard_range(k)) for k in missing_shards(out_dir, planned))

    if not append:
        if existing is None:
            if check_disk:
                check_free_space(out_dir, layout, layout.num_scenes)
            return create_dataset(out_dir, layout)
        created = create_dataset(out_dir, layout)  # refuses another layout
        if check_disk:
            check_free_space(out_dir, created, remaining(created))
        return created
    if existing is None:
        raise DatasetError(f"{out_dir}: --append-gripper adds grippers to an existing dataset, and there is none here (no {LAYOUT_FILE})")
    if set(entries) <= set(existing.grippers):
        # nothing new: resume an unfinished append of the same layout, refuse anything else
        unfinished = [g for g in existing.appended if missing_shards(out_dir, existing, g)]
        if create_dataset(out_dir, layout) == existing and unfinished:
            if check_disk:
                check_free_space(out_dir, existing, remaining(existing))
            return existing
        raise DatasetError(f"{out_dir}: no gripper to append: {', '.join(entries)} already in the dataset"
                           + ("" if unfinished else " (and finished); run without --append-gripper"))
    if check_disk:
        new = [g for g in entries if g not in existing.grippers]
        check_free_space(out_dir, layout, layout.num_scenes, grippers=new, with_scenes=False)
    return append_grippers(out_dir, layout)


class ShardGenerator:
    """What one process needs to make shards of one dataset, built once: layout, scene pipeline, contact models."""

    def __init__(self, out_dir: str | Path, registry=None) -> None:
        from biggrasp.pipeline import PipelineConfig, ScenePipeline
        from biggrasp.plugin_manager import load_registry

        t0 = time.perf_counter()
        self.out_dir = Path(out_dir)
        self.layout = read_layout(self.out_dir)
        self.registry = registry if registry is not None else load_registry()
        config = PipelineConfig.parse(self.layout.pipeline)
        self.pipeline = ScenePipeline(config, self.registry)
        self.models = {}
        self.definitions = {}
        for name, entry in self.layout.grippers.items():
            definition = self.registry.gripper(name)
            self.definitions[name] = definition
            self.models[name] = make_contact_model(definition, definition.spec_model.parse(entry.spec), config.device)
        self._stored = None  # a DatasetReader, opened for the first shard that adds labels to stored scenes
        self.setup_s: float | None = time.perf_counter() - t0  # reported with the first shard only
        self.last_shard_s = 0.0  # how long this process's previous shard took: the estimate of its next one

    def generate(self, shard: int) -> dict[str, Any]:
        """Make, render, label and write what `shard` still lacks; its timing (seconds per stage) and grasp counts.

        A shard without its base entry is made from its seeds and written whole (scenes and the base
        grippers' labels), then each appended gripper's labels. A shard whose scenes are written but that
        lacks appended grippers' records is re-created from its stored scene documents and re-rendered
        (the depth must equal the stored depth exactly), and only those grippers' labels are written.
        """
        t_start, c_start = time.perf_counter(), time.process_time()
        scene_s = render_s = write_s = 0.0
        label_s = {name: 0.0 for name in self.models}
        cpu = {"scene_s": 0.0, "render_s": 0.0, "label_s": {name: 0.0 for name in self.models}, "write_s": 0.0}
        grasps = {name: 0 for name in self.models}
        base_missing, appended_missing = missing_parts(self.out_dir, self.layout, shard)
        labelled = [*(self.layout.base_grippers if base_missing else []), *appended_missing]
        rows = []
        scenes = self.layout.shard_range(shard)
        settle_before, settle_cpu_before = self.pipeline.stage_seconds["settle"], self.pipeline.stage_cpu_seconds["settle"]
        for i in scenes:
            seed = self.layout.seed_of(i)
            t0, c0 = time.perf_counter(), time.process_time()
            if base_missing:
                scene = self.pipeline.scene(seed)
            else:
                stored = self._reader().read_scene(i, grippers=[])
                scene = self.pipeline.resolve(stored.document)
            t1, c1 = time.perf_counter(), time.process_time()
            view = self.pipeline.render(scene)
            render_s += time.perf_counter() - t1
            cpu["render_s"] += time.process_time() - c1
            scene_s += t1 - t0
            cpu["scene_s"] += c1 - c0
            if not base_missing and not np.array_equal(np.asarray(view.depth, dtype=np.float32), stored.depth):
                raise DatasetError(f"{self.out_dir}: scene {i} (shard {shard}): re-rendering its stored scene document does not reproduce "
                                   "the stored depth exactly; refusing to add labels that may not match the stored view")
            labels = {}
            for name in labelled:
                t2, c2 = time.perf_counter(), time.process_time()
                labels[name] = label_view(self.definitions[name], self.models[name], view, scene).select(self.layout.grippers[name].maps)
                label_s[name] += time.perf_counter() - t2
                cpu["label_s"][name] += time.process_time() - c2
                grasps[name] += int(labels[name].mask.sum())
            rows.append((seed, scene.document, view, labels))
        t3, c3 = time.perf_counter(), time.process_time()
        if base_missing:
            write_shard(self.out_dir, shard, [(seed, doc, view, {g: labels[g] for g in self.layout.base_grippers}) for seed, doc, view, labels in rows],
                        layout=self.layout)
        for name in appended_missing:
            write_labels(self.out_dir, shard, name, [labels[name] for _, _, _, labels in rows], layout=self.layout)
        write_s = time.perf_counter() - t3
        cpu["write_s"] = time.process_time() - c3
        cpu["settle_s"] = self.pipeline.stage_cpu_seconds["settle"] - settle_cpu_before
        cpu["seconds"] = time.process_time() - c_start
        setup_s, self.setup_s = self.setup_s or 0.0, None
        self.last_shard_s = time.perf_counter() - t_start
        return {
            "shard": shard,
            "scenes": [scenes.start, scenes.stop],
            "seconds": self.last_shard_s,
            "setup_s": setup_s,
            "scene_s": scene_s,
            "settle_s": self.pipeline.stage_seconds["settle"] - settle_before,  # part of scene_s
            "render_s": render_s,
            "label_s": label_s,
            "write_s": write_s,
            "cpu": cpu,
            "grasps": grasps,
            "labelled": labelled,
        }

    def _reader(self):
        from biggrasp.data.stores import DatasetReader

        if self._stored is None:
            self._stored = DatasetReader(self.out_dir)
        return self._stored


@functools.lru_cache(maxsize=1)
def _process_generator(out_dir: str) -> ShardGenerator:
    """This process's `ShardGenerator` for `out_dir` (pool and Ray workers make many shards of one dataset)."""
    return ShardGenerator(out_dir)


def generate_shard(out_dir: str | Path, shard: int, generator: ShardGenerator | None = None, deadline: float | None = None) -> dict[str, Any]:
    """Make and write shard `shard` of the dataset in `out_dir`; returns its timing.

    deadline : a `time.time()` by which the shard must be written: it is skipped, nothing written, when this
        process's previous shard would not fit before it again (``{"shard", "skipped": True}``).

    Returns ``{"shard", "scenes": [start, stop], "seconds", "setup_s", "scene_s" (drop and settle), "settle_s", "render_s",
    "label_s": {gripper: s}, "write_s", "cpu", "grasps": {gripper: labelled pixels}, "labelled": [grippers labelled]}``:
    wall seconds, and in ``cpu`` this process's CPU seconds of the same stages (``scene_s``, ``settle_s``, ``render_s``,
    ``label_s``, ``write_s``, ``seconds``; without set-up). On a shared machine the wall times also count waits for a
    core, the CPU times only the work.
    (grippers that had nothing to do in this shard have 0 s and 0 grasps). Without `generator`, the
    process's own (built on its first shard, then reused) is used.
    """
    generator = generator if generator is not None else _process_generator(str(Path(out_dir).resolve()))
    if deadline is not None and time.time() + generator.last_shard_s >= deadline:
        return {"shard": shard, "skipped": True}
    return generator.generate(shard)


def run_generation(
    out_dir: str | Path,
    layout: DatasetLayout,
    *,
    workers: int,
    ray_address: str | None = None,
    progress: Callable[[dict[str, Any]], None] | None = None,
    registry=None,
    lock: DatasetLock | None = None,
    ray_timeout_s: float = RAY_TIMEOUT_S,
    deadline: float | None = None,
) -> list[dict[str, Any]]:
    """Generate every shard of `missing_shards(out_dir)`; the timing dict of each, in completion order.

    Parameters
    ----------
    layout : the layout `plan_dataset` returned (the dataset must exist).
    workers : 1 runs in this process; more use a process pool of that many ``spawn`` processes (Warp CPU
        launches use one thread, so one process per core). Ignored with `ray_address`.
    ray_address : "auto" or a Ray cluster address: every shard becomes a Ray task (``biggrasp[cluster]``);
        `out_dir` must then be on a file system every node shares.
    progress : called in this process with each shard's timing as it finishes.
    registry : the plugin registry for the in-process run (default: loaded).
    lock : the caller's `DatasetLock` on `out_dir`; without it one is held for the run. It is checked after
        every shard: a run whose lock was taken over stops.
    ray_timeout_s : how long to wait for the Ray cluster at `ray_address` to answer.
    deadline : a `time.time()` after which no shard starts, nor one that its process would not finish by then
        at the pace of its previous shard; the shards started finish, so the dataset stays whole shards and
        the call returns about then (the rest stays missing, for the next run).

    A finished dataset generates nothing. An exception in a shard is raised as DatasetError naming it. At most
    two shards per worker are queued at a time, so the memory of the run does not grow with the dataset.
    """
    out_dir = Path(out_dir).resolve()
    with writer_lock(out_dir, lock, "biggrasp run_generation") as held:
        return _generate(out_dir, layout, workers=workers, ray_address=ray_address, progress=progress, registry=registry, lock=held,
                         ray_timeout_s=ray_timeout_s, deadline=deadline)


def _in_time(deadline: float | None) -> bool:
    return deadline is None or time.time() < deadline


def _generate(out_dir: Path, layout: DatasetLayout, *, workers, ray_address, progress, registry, lock: DatasetLock, ray_timeout_s,
              deadline: float | None = None) -> list[dict[str, Any]]:
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise DatasetError(f"workers: expected a positive number of processes, got {workers!r}")
    ray = None
    if ray_address is not None:
        try:
            import ray
        except ImportError:
            raise DatasetError(RAY_MISSING) from None
    if read_layout(out_dir) != layout:
        raise DatasetError(f"{out_dir}: its dataset.json differs from the planned layout; plan it again")
    shards = missing_shards(out_dir, layout)
    if not shards:
        return []
    user_report = progress or (lambda info: None)

    def report(info: dict[str, Any]) -> None:
        lock.check()  # the lock was taken over (deleted by hand, another machine judged it stale): stop writing
        user_report(info)

    if ray is not None:
        return _run_ray(ray, ray_address, out_dir, shards, report, ray_timeout_s, deadline)
    if workers == 1:
        generator = ShardGenerator(out_dir, registry)
        results = []
        for shard in shards:
            if not _in_time(deadline):
                break
            try:
                info = generate_shard(out_dir, shard, generator, deadline)
            except Exception as err:  # noqa: BLE001 - any failure is reported with the shard it broke
                raise _shard_error(out_dir, shard, err) from err
            if info.get("skipped"):
                break
            report(info)
            results.append(info)
        return results
    return _run_pool(out_dir, shards, min(workers, len(shards)), report, deadline)


# Thread pools of the numeric libraries (OpenBLAS, OpenMP, MKL): each local worker is one core's process, and a
# pool of a core's worth of threads in every worker oversubscribes the machine.
WORKER_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


@contextmanager
def single_threaded_workers():
    """While active, processes started from here get one thread per numeric library, unless the user's
    environment already sets one (then that value is kept). The environment is restored on exit."""
    added = [name for name in WORKER_THREAD_VARIABLES if name not in os.environ]
    for name in added:
        os.environ[name] = "1"
    try:
        yield
    finally:
        for name in added:
            os.environ.pop(name, None)


def _run_pool(out_dir: Path, shards: list[int], workers: int, report: Callable[[dict[str, Any]], None], deadline: float | None = None) -> list[dict[str, Any]]:
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    context = multiprocessing.get_context("spawn")  # fork would copy Warp's and zarr's threads and state
    # Each worker builds its generator in its first shard, so a failure there is reported with its own message.
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=context)
    with single_threaded_workers():  # the workers start at the first submit and inherit the environment then
        try:
            return _collect(pool, out_dir, shards, report, workers, deadline)
        finally:
            pool.shutdown(wait=True, cancel_futures=True)


QUEUED_PER_WORKER = 2  # shards handed out ahead per worker: enough to keep it busy, few enough to stay small


def _collect(pool, out_dir: Path, shards: list[int], report: Callable[[dict[str, Any]], None], workers: int,
             deadline: float | None = None) -> list[dict[str, Any]]:
    """Hand the shards to `pool`, at most `QUEUED_PER_WORKER` per worker at a time, and report each as it
    finishes; the first failure is raised naming its shard. After `deadline` no shard is handed out, and the
    workers skip those handed out that they would not finish by then."""
    from concurrent.futures import FIRST_COMPLETED, wait

    results = []
    todo = iter(shards)
    pending: dict[Any, int] = {}

    def top_up() -> None:
        while len(pending) < QUEUED_PER_WORKER * workers and _in_time(deadline):
            shard = next(todo, None)
            if shard is None:
                return
            pending[pool.submit(generate_shard, str(out_dir), shard, None, deadline)] = shard

    top_up()
    while pending:
        done, _ = wait(pending, return_when=FIRST_COMPLETED)
        for future in done:
            shard = pending.pop(future)
            try:
                info = future.result()
            except Exception as err:  # noqa: BLE001 - includes a worker that died (BrokenProcessPool)
                raise _shard_error(out_dir, shard, err) from err
            if info.get("skipped"):
                continue
            report(info)
            results.append(info)
        top_up()
    return results


def _run_ray(ray, address: str, out_dir: Path, shards: list[int], report: Callable[[dict[str, Any]], None], timeout_s: float,
             deadline: float | None = None) -> list[dict[str, Any]]:
    connect_ray(ray, address, timeout_s)
    task = ray.remote(num_cpus=1)(generate_shard)
    in_flight = QUEUED_PER_WORKER * max(1, int(ray.cluster_resources().get("CPU", 1)))
    todo = iter(shards)
    pending: dict[Any, int] = {}
    results = []

    def top_up() -> None:
        while len(pending) < in_flight and _in_time(deadline):
            shard = next(todo, None)
            if shard is None:
                return
            pending[task.remote(str(out_dir), shard, None, deadline)] = shard

    top_up()
    while pending:
        done, _ = ray.wait(list(pending), num_returns=1)
        shard = pending.pop(done[0])
        try:
            info = ray.get(done[0])
        except Exception as err:  # noqa: BLE001 - RayTaskError wraps the worker's exception
            for ref in pending:
                ray.cancel(ref)
            raise _shard_error(out_dir, shard, err) from err
        if info.get("skipped"):
            top_up()
            continue
        try:
            report(info)
        except BaseException:
            for ref in pending:
                ray.cancel(ref)
            raise
        results.append(info)
        top_up()
    return results


def _shard_error(out_dir: Path, shard: int, err: BaseException) -> DatasetError:
    return DatasetError(f"{out_dir}: shard {shard} failed: {type(err).__name__}: {err}")
