"""``biggrasp generate``: a whole dataset of scenes, views and every gripper's labels, resumable.

Registered by ``biggrasp.cli.main`` (``app.command()(generate)``); kept apart so ``main`` stays short.
"""

from __future__ import annotations

import os
import sys
import time
from datetime import datetime, timezone
from pathlib import Path
from typing import Annotated, Any, Optional

import typer
from rich.console import Console

from biggrasp.cli.checks import check_device, check_output_dir, parse_grippers
from biggrasp.cli.options import parse_sets
from biggrasp.errors import ConfigError
from biggrasp.files import check_apart
from biggrasp.limits import MAX_SCENES, MAX_SCENES_PER_SHARD, RAY_TIMEOUT_S
from biggrasp.seeds import MAX_SEED, check_seed

WORKERS_PER_CORE = 4  # more local processes than this per core only add memory and switching

out = Console()
err = Console(stderr=True)


def generate(
    out_dir: Annotated[Path, typer.Option("--out", help="dataset folder (created; an existing one of the same layout is resumed)")],
    scenes: Annotated[int, typer.Option("--scenes", help="number of scenes N; scene i has seed --seed + i (checked against the free disk space)", min=1, max=MAX_SCENES)],
    grippers: Annotated[str, typer.Option("--grippers", help="comma-separated grippers that label every scene (see 'biggrasp plugins')")],
    objects: Annotated[Optional[str], typer.Option("--objects", help="default builtin; 'builtin' (procedural, no download), 'household' or 'adversarial' (the YCB and Dex-Net/EGAD meshes under $BIGGRASP_MESH_ROOT, default shared/meshes beside the biggrasp checkout), or a folder of OBJ/STL/PLY meshes in metres")] = None,
    scenario: Annotated[Optional[str], typer.Option("--scenario", help="default s1; s1: 0.35 m, <=20 objects, 240 px; s2: 0.70 m, 40 objects, 480 px; s3: 0.70 m, 80 objects, 480 px")] = None,
    seed: Annotated[int, typer.Option("--seed", help="seed of scene 0; every seed --seed + i must be <= 2**63 - 1", min=0, max=MAX_SEED)] = 0,
    workers: Annotated[Optional[int], typer.Option("--workers", help=f"local processes, one per core (default: every core; at most {WORKERS_PER_CORE} per core)", min=1)] = None,
    ray_address: Annotated[Optional[str], typer.Option("--ray-address", help="run shards as Ray tasks: 'auto' (the running cluster), host:port, or 'local' (a new local instance); needs the 'cluster' extra")] = None,
    ray_timeout: Annotated[float, typer.Option("--ray-timeout", help="seconds to wait for the Ray cluster to answer", min=1.0, max=3600.0)] = RAY_TIMEOUT_S,
    shard_size: Annotated[int, typer.Option("--shard-size", help="scenes per shard file (fixed at creation)", min=1, max=MAX_SCENES_PER_SHARD)] = 64,
    sets: Annotated[Optional[list[str]], typer.Option("--set", help="override a gripper spec field: KEY=VALUE (SI units), repeatable; one gripper only")] = None,
    device: Annotated[str, typer.Option("--device", help="Warp device: cpu or cuda")] = "cpu",
    config: Annotated[Optional[Path], typer.Option("--config", help="YAML/JSON PipelineConfig; an explicit --scenario or --objects overrides its part")] = None,
    settle: Annotated[Optional[str], typer.Option("--settle", help="default physx: settle every dropped pile with PhysX until it is at rest; none: keep the drop poses")] = None,
    append_gripper: Annotated[bool, typer.Option("--append-gripper", help="add the --grippers that the existing dataset lacks to its scenes (all else must match); resumable")] = False,
    time_limit: Annotated[Optional[float], typer.Option("--time-limit", help="start no shard after SECONDS from the command's start, nor one a worker would not finish by then at its last shard's pace; ends with whole shards, exit 0; the same command goes on", min=1.0)] = None,
) -> None:
    """Generate a dataset of labelled scenes (zarr, sharded); running it again finishes an interrupted one.

    One writer per dataset: the command holds the folder's lock (``DIR/.biggrasp.lock``) from planning to the
    last shard, and a second writer is refused naming it. Ray workers write the shards it hands out.
    """
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from biggrasp.cli.main import _pipeline_config
    from biggrasp.data import bytes_on_disk, missing_shards
    from biggrasp.data.generate import plan_dataset, run_generation
    from biggrasp.data.lock import DatasetLock
    from biggrasp.plugin_manager import load_registry
    from biggrasp.record import Recorder

    deadline = time.time() + time_limit if time_limit is not None else None
    names = parse_grippers(grippers)
    if sets and len(names) != 1:
        raise ConfigError(f"--set applies to one gripper's spec; --grippers names {len(names)} ({', '.join(names)})")
    overrides = {names[0]: parse_sets(sets)} if sets else {}
    check_seed(seed, "--seed", count=scenes)
    cores = os.cpu_count() or 1
    if workers is not None and workers > WORKERS_PER_CORE * cores:
        raise ConfigError(f"--workers {workers}: at most {WORKERS_PER_CORE} per core, {WORKERS_PER_CORE * cores} on this machine ({cores} cores)")
    workers = workers or cores
    if ray_address is not None:
        from biggrasp.data.cluster import split_address

        split_address(ray_address)  # a malformed address is refused before any work
    if config is not None:  # before the folder checks: --out naming the config file would be reported as "not a folder"
        check_apart(out_dir, "--out", config, "the --config file",
                    "generate would write its dataset over or around the file it reads; name a dataset folder apart from it")
    check_output_dir(out_dir, "--out")
    check_device(device)
    cfg = _pipeline_config(scenario, objects, config, device, settle)
    _check_apart_from_objects(out_dir, cfg, objects_given=objects is not None)
    registry = load_registry()
    if cfg.settle.engine != "none" and cfg.objects.kind != "builtin":
        from biggrasp.objects.collision import missing_decompositions

        missing = missing_decompositions(registry.object_set(cfg.objects.kind).factory(cfg.objects), cfg.settle.decomposition)
        if missing:
            err.print(f"note: {len(missing)} meshes have no cached convex decomposition yet ({', '.join(missing[:3])}{', ...' if len(missing) > 3 else ''}); "
                      "workers decompose them when first needed (about a minute each); 'biggrasp objects prepare' does it beforehand", highlight=False, soft_wrap=True)
    if ray_address is not None:  # reach the cluster (or fail) before any work
        _connect_ray(ray_address, ray_timeout)
    with DatasetLock(out_dir, command="biggrasp generate") as lock:
        if lock.replaced is not None:
            stale, why = lock.replaced
            err.print(f"replaced a stale lock of {stale.describe() if stale else 'an unknown writer'} ({why})", highlight=False, soft_wrap=True)
        with err.status("planning the dataset"):
            layout = plan_dataset(
                out_dir, num_scenes=scenes, grippers=names, pipeline=cfg, base_seed=seed, scenes_per_shard=shard_size, registry=registry,
                spec_overrides=overrides, append=append_gripper, lock=lock,
            )
        todo = sum(len(layout.shard_range(k)) for k in missing_shards(out_dir, layout))
        stamp = datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%S.%fZ")
        record = out_dir / f"generate-{stamp}.mcap"
        run_config = {
            "out": str(out_dir.resolve()),
            "workers": workers,
            "ray_address": ray_address,
            "layout": layout.model_dump(mode="json"),
        }
        with Recorder(record, command="generate", config=run_config, seed=seed, argv=sys.argv) as rec:
            if lock.replaced is not None:
                rec.log_event("replaced a stale lock", holder=lock.replaced[0].describe() if lock.replaced[0] else None, reason=lock.replaced[1])
            rec.log_event("planned", scenes=scenes, to_generate=todo, shards=layout.num_shards)
            rec.flush()
            with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(), console=err) as bar:
                task = bar.add_task("scenes", total=todo)

                def shard_done(info: dict[str, Any]) -> None:
                    rec.log_json("/generate/shard", info, schema_name="biggrasp.ShardTiming")
                    rec.flush()  # one chunk per finished shard: a killed run's record keeps every shard it finished
                    bar.advance(task, info["scenes"][1] - info["scenes"][0])

                t0 = time.perf_counter()
                results = run_generation(out_dir, layout, workers=workers, ray_address=ray_address, progress=shard_done, registry=registry,
                                         lock=lock, ray_timeout_s=ray_timeout, deadline=deadline)
                elapsed = time.perf_counter() - t0
            _log_first_scene(rec, out_dir)
            made = sum(r["scenes"][1] - r["scenes"][0] for r in results)
            grasps = {g: sum(r["grasps"][g] for r in results) for g in layout.grippers}
            sizes = bytes_on_disk(out_dir)
            per_scene = sum(sizes.values()) / layout.num_scenes
            left = sum(len(layout.shard_range(k)) for k in missing_shards(out_dir, layout))
            summary = {"scenes": made, "grasps": grasps, "seconds": elapsed, "scenes_per_s": made / elapsed if made else 0.0, "bytes_per_scene": per_scene, "bytes": sizes,
                       "scenes_left": left, "stopped_at_time_limit": bool(left and deadline is not None)}
            rec.log_json("/generate/summary", summary, schema_name="biggrasp.GenerateSummary")
            rec.log_event("finished", scenes=made, seconds=elapsed)
    if not made and left:
        out.print(f"{out_dir}: the --time-limit of {time_limit:g} s passed before a shard could start; {layout.num_scenes - left} of "
                  f"{layout.num_scenes} scenes written, {left} left; record {record}", soft_wrap=True)
        return
    if not made:
        out.print(f"{out_dir}: all {layout.num_scenes} scenes already generated, nothing to do; {per_scene / 1e3:.1f} KB per scene; record {record}", soft_wrap=True)
        return
    labelled = ", ".join(f"{g} {n}" for g, n in grasps.items())
    out.print(
        f"{out_dir}: {made} scenes ({layout.num_scenes} in the dataset), grasps labelled: {labelled}; {elapsed:.1f} s, "
        f"{made / elapsed:.2f} scenes/s; {per_scene / 1e3:.1f} KB per scene; record {record}",
        soft_wrap=True,
    )
    if summary["stopped_at_time_limit"]:
        out.print(f"{out_dir}: stopped at the --time-limit of {time_limit:g} s with whole shards: {layout.num_scenes - left} of {layout.num_scenes} scenes "
                  f"written, {left} left; 'biggrasp train' uses the written ones as they are, and the same command goes on", soft_wrap=True)


def _check_apart_from_objects(out_dir: Path, cfg: Any, objects_given: bool) -> None:
    """ConfigError when the dataset folder `out_dir` is, lies inside or holds the folders the objects are read
    from and cached in: the mesh folder (``--objects PATH`` or the config's) and the objects' cache folder."""
    from biggrasp.objects.stable_poses import default_cache_dir

    if cfg.objects.path is not None:
        check_apart(out_dir, "--out", cfg.objects.path, "the mesh folder of " + ("--objects" if objects_given else "--config"),
                    "the dataset's stores and records would mix with the meshes; name a dataset folder apart from the meshes")
    if cfg.objects.cache_dir is not None:
        cache, whose = cfg.objects.cache_dir, "objects.cache_dir of --config"
    else:
        cache = default_cache_dir()
        whose = "$BIGGRASP_CACHE_DIR" if "BIGGRASP_CACHE_DIR" in os.environ else "the default ~/.cache/biggrasp"
    check_apart(out_dir, "--out", cache, f"the objects' cache folder ({whose})",
                "the dataset's stores and records would mix with cached poses and decompositions; name a dataset folder apart from the cache")


def _connect_ray(address: str, timeout_s: float) -> None:
    from biggrasp.data.cluster import connect_ray
    from biggrasp.data.generate import RAY_MISSING
    from biggrasp.errors import DatasetError

    try:
        import ray
    except ImportError:
        raise DatasetError(RAY_MISSING) from None
    with err.status(f"connecting to Ray at {address}"):
        connect_ray(ray, address, timeout_s)


def _log_first_scene(rec, out_dir: Path) -> None:
    """Scene 0 as stored: its depth, mask and ids, and each gripper's quality (all maps if it has none)."""
    import numpy as np

    from biggrasp.contact import LabelMaps
    from biggrasp.data import read_scene
    from biggrasp.record.topics import log_labels, log_view
    from biggrasp.render.camera import Camera
    from biggrasp.render.view import RenderedView

    record = read_scene(out_dir, 0)
    h, w = record.depth.shape
    camera = Camera(K=record.K, T_world_camera=record.T_world_camera, width=w, height=h)
    view = RenderedView(depth=record.depth, mask=record.mask, object_ids=record.object_ids, normals=np.zeros((h, w, 3), np.float32), camera=camera)
    now = time.time_ns()
    log_view(rec, view, time_ns=now)  # normals are not stored; log_view does not record them
    for gripper, labels in record.labels.items():
        maps = {"quality": labels.maps["quality"]} if "quality" in labels.maps else labels.maps
        log_labels(rec, gripper, LabelMaps(mask=labels.mask, maps=maps, units={k: labels.units[k] for k in maps}), time_ns=now)
