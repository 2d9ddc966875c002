"""``biggrasp`` commands. Each data-producing command writes one MCAP run record.

Errors in the user's input (`BigGraspError`, bad options) print one ``error:`` line and exit with status 2;
a bug prints one ``internal error:`` line naming the file with its traceback and exits with status 3
(`biggrasp.cli.failures`). No traceback reaches the terminal.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Annotated, Optional

import typer
from rich.console import Console

from biggrasp.cli.checks import (bound_numbers, check_device, check_distinct_files, check_npz_file, check_output_dir, check_output_file,
                                 check_picture_file, parse_grippers)
from biggrasp.cli.failures import report_failure
from biggrasp.errors import ConfigError
from biggrasp.seeds import MAX_SEED, check_seed

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    help="Grasping with bio-inspired soft grippers.",
)
out = Console()
err = Console(stderr=True)

ObjectsOpt = Annotated[Optional[str], typer.Option("--objects", help="default builtin; 'builtin' (procedural, no download), 'household' or 'adversarial' (the YCB and Dex-Net/EGAD meshes under $BIGGRASP_MESH_ROOT, default shared/meshes beside the biggrasp checkout), or a folder of OBJ/STL/PLY meshes in metres")]
ScenarioOpt = Annotated[Optional[str], typer.Option("--scenario", help="default s1; s1: 0.35 m, <=20 objects, 240 px; s2: 0.70 m, 40 objects, 480 px; s3: 0.70 m, 80 objects, 480 px")]
ConfigOpt = Annotated[Optional[Path], typer.Option("--config", help="YAML/JSON PipelineConfig; an explicit --scenario or --objects overrides its part")]
SettleOpt = Annotated[Optional[str], typer.Option("--settle", help="default physx: settle the dropped pile with PhysX until it is at rest; none: keep the drop poses")]
RecordOpt = Annotated[Optional[Path], typer.Option("--record", help="MCAP run record (default: beside the output)")]
SeedOpt = Annotated[int, typer.Option("--seed", help="scene seed", min=0, max=MAX_SEED)]


def _pipeline_config(scenario: str | None, objects: str | None, config: Path | None, device: str = "cpu", settle: str | None = None):
    """The run's PipelineConfig: the --config file (default: scenario s1 with built-in objects), then an
    explicit --scenario (its table, object counts and image size), --objects and --settle on top."""
    from biggrasp.pipeline import PipelineConfig, objects_config
    from biggrasp.scene.scenarios import scenario as find_scenario

    base = PipelineConfig.from_file(config) if config is not None else PipelineConfig.for_scenario("s1")
    data = base.model_dump(mode="json")
    if scenario is not None:
        chosen = find_scenario(scenario)
        data["clutter"].update(chosen.clutter.model_dump(mode="json", exclude_unset=True))
        data["camera"].update(chosen.camera.model_dump(mode="json", exclude_unset=True))
    if objects is not None:
        kept = data["objects"]
        data["objects"] = objects_config(objects, density_kg_m3=kept["density_kg_m3"], scales=kept["scales"], cache_dir=kept.get("cache_dir")).model_dump(mode="json")
    if settle is not None:
        data["settle"]["engine"] = settle
    data["device"] = device
    return PipelineConfig.parse(data)


@app.command()
def plugins(as_json: Annotated[bool, typer.Option("--json", help="print JSON")] = False) -> None:
    """List the discovered plugins with version, source and what each registers."""
    from biggrasp.plugin_manager import load_registry

    registry = load_registry()
    rows = [
        {"name": p.name, "distribution": p.distribution, "version": p.version, "module": p.module, "provides": {k: list(v) for k, v in p.provides.items()}}
        for p in registry.plugins
    ]
    if as_json:
        out.print_json(json.dumps(rows))
        return
    from rich.table import Table

    table = Table(title="biggrasp plugins (entry-point group 'biggrasp.plugins')")
    for col in ("plugin", "distribution", "version", "module", "provides"):
        table.add_column(col)
    for r in rows:
        provides = "; ".join(f"{k}: {', '.join(v)}" for k, v in r["provides"].items()) or "-"
        table.add_row(r["name"], r["distribution"], r["version"], r["module"], provides)
    out.print(table)


@app.command()
def scene(
    out_path: Annotated[Path, typer.Option("--out", help="scene document to write (.json)")],
    seed: SeedOpt = 0,
    objects: ObjectsOpt = None,
    scenario: ScenarioOpt = None,
    config: ConfigOpt = None,
    settle: SettleOpt = None,
    record: RecordOpt = None,
) -> None:
    """Generate one stacked-clutter scene and save it as a JSON document."""
    from biggrasp.plugin_manager import load_registry
    from biggrasp.pipeline import ScenePipeline
    from biggrasp.record import Recorder
    from biggrasp.record.topics import log_scene

    check_output_file(out_path, "--out")
    record, record_option = _run_record(record, out_path, "scene")
    check_distinct_files({"--out": out_path, record_option: record})
    cfg = _pipeline_config(scenario, objects, config, settle=settle)
    with Recorder(record, command="scene", config=cfg.model_dump(mode="json"), seed=seed, argv=sys.argv) as rec:
        pipeline = ScenePipeline(cfg, load_registry())
        with err.status("generating scene"):
            t0 = time.perf_counter()
            sc = pipeline.scene(seed)
            elapsed = time.perf_counter() - t0
        sc.document.save(out_path)
        log_scene(rec, sc, time_ns=time.time_ns())
        rec.log_event("scene generated", seed=seed, objects=len(sc.document.objects), seconds=elapsed)
    layers = max((o.layer for o in sc.document.objects), default=0)
    out.print(f"{out_path}: {len(sc.document.objects)} objects in {layers} layers (seed {seed}, {elapsed:.2f} s); record {record}")


@app.command()
def render(
    scene_path: Annotated[Path, typer.Argument(help="scene document (.json) from 'biggrasp scene'")],
    out_path: Annotated[Path, typer.Option("--out", help="arrays to write (.npz)")],
    png: Annotated[Optional[Path], typer.Option("--png", help="picture of depth, segmentation and normals")] = None,
    size_px: Annotated[Optional[int], typer.Option("--size", help="image side in pixels (default: the camera the scene was made with)", min=16, max=4096)] = None,
    noise_seed: Annotated[int, typer.Option(help="seed of the 2 mm depth noise in 'depth_noisy'", min=0, max=MAX_SEED)] = 0,
    device: Annotated[str, typer.Option(help="Warp device: cpu or cuda")] = "cpu",
    record: RecordOpt = None,
) -> None:
    """Render a saved scene: depth, mask, object ids and normals (.npz), and optionally a PNG."""
    from biggrasp.files import save_npz
    from biggrasp.pictures import save_view_png
    from biggrasp.pipeline import PipelineConfig, ScenePipeline
    from biggrasp.plugin_manager import load_registry
    from biggrasp.record import Recorder
    from biggrasp.record.topics import log_scene, log_view
    from biggrasp.scene.document import SceneDocument

    check_npz_file(out_path, "--out")
    check_picture_file(png, "--png")
    record, record_option = _run_record(record, out_path, "render")
    check_distinct_files({"--out": out_path, "--png": png, record_option: record}, {"the scene document": scene_path})
    check_device(device)
    document = SceneDocument.load(scene_path)
    camera = document.camera_config()  # the image size (and focal length, noise) the scene was made with
    if size_px is not None:
        camera = camera.with_updates(width_px=size_px, height_px=size_px)
    cfg = PipelineConfig.parse(
        {
            "objects": document.object_set,
            "clutter": {**document.generator_config},
            "camera": camera.model_dump(),
            "device": device,
        }
    )
    with Recorder(record, command="render", config={**cfg.model_dump(mode="json"), "scene": str(scene_path), "noise_seed": noise_seed}, seed=document.seed, argv=sys.argv) as rec:
        registry = load_registry()
        pipeline = ScenePipeline(cfg, registry)
        sc = pipeline.resolve(document)
        view = pipeline.render(sc)
        noisy = pipeline.noisy_depth(view, noise_seed)
        out_path.parent.mkdir(parents=True, exist_ok=True)
        save_npz(out_path, {"depth": view.depth, "depth_noisy": noisy, "mask": view.mask, "object_ids": view.object_ids,
                            "normals": view.normals, "K": view.camera.K, "T_world_camera": view.camera.T_world_camera})
        now = time.time_ns()
        log_scene(rec, sc, time_ns=now)
        log_view(rec, view, time_ns=now, noisy_depth=noisy)
        rec.log_event("rendered", width_px=view.shape[1], height_px=view.shape[0], object_px=int(view.mask.sum()))
        if png is not None:
            save_view_png(view, png, title=f"{scene_path.name}: {len(document.objects)} objects")
    out.print(f"{out_path}: {view.shape[1]} x {view.shape[0]} px, {int(view.mask.sum())} object pixels; record {record}" + (f"; picture {png}" if png else ""))


def _run_record(record: Path | None, out_path: Path, command: str) -> tuple[Path, str]:
    """The run record's path (`--record`, else `--out` with the suffix .mcap), checked as an output, and what
    messages call it. The default path is refused where it holds the record of another command (``scene
    --out s.json`` then ``render s.json --out s.npz`` would both write s.mcap): a record is not lost to a name
    the user never gave; the same command's record of an earlier run is replaced, as its output is."""
    if record is not None:
        return check_output_file(record, "--record"), "--record"
    path = check_output_file(out_path.with_suffix(".mcap"), "--record")
    if path.is_file():
        from biggrasp.errors import RecordError
        from biggrasp.record import RunRecord

        try:
            other = str(RunRecord(path).info().get("command", ""))
        except RecordError:
            other = ""  # not a readable record: no run's record is lost
        if other and other != command:
            raise ConfigError(f"{path} holds the run record of '{other}', which this {command}'s record (--out with the suffix "
                              f".mcap) would replace: give --record PATH or another --out")
    return path, "the run record (--out with the suffix .mcap)"


GripperOpt = Annotated[str, typer.Option("--gripper", help="registered gripper (see 'biggrasp plugins')")]
SetOpt = Annotated[Optional[list[str]], typer.Option("--set", help="override a gripper spec field: KEY=VALUE (SI units), repeatable")]
MetricOpt = Annotated[Optional[str], typer.Option("--metric", help="quality metric that fills 'quality' (see 'biggrasp plugins'; default: the gripper's own)")]


def _gripper_spec(registry, name: str, overrides: list[str] | None):
    """The gripper definition and its validated spec with --set applied."""
    from biggrasp.cli.options import parse_sets

    definition = registry.gripper(name)
    return definition, definition.spec_model.parse(dict(parse_sets(overrides)))


def single_grasp_row(registry, definition, results, view, scene) -> dict:
    """One grasp's JSON-ready values: the gripper's results (`GraspResults.row`), every quality metric that
    applies to it at the grasp's image position (``quality_<metric>``), its target's weight, whether it holds
    and the pixel it projects to."""
    import numpy as np

    from biggrasp.labelling import metric_values
    from biggrasp.quality import QualityContext, grasp_holds, target_weights_n

    row = results.row(0)
    uv = view.camera.project(results.poses.position[:1])[0]
    context = QualityContext.of(view, scene, uv[None])
    for name, metric in registry.metrics_for(definition.name).items():
        row[f"quality_{name}"] = float(metric_values(definition.name, results, metric, context)[0])
    row["default_metric"] = definition.default_metric
    row["weight_n"] = float(target_weights_n(results.target, context.masses_kg)[0])
    row["holds"] = bool(grasp_holds(results, context)[0])
    row["pixel"] = [int(v) for v in np.rint(uv)]
    return row


def _finite(option: str, values) -> None:
    import math

    if not all(math.isfinite(v) for v in values):
        raise ConfigError(f"{option} {' '.join(str(v) for v in values)}: every value must be a finite number")


@app.command()
def grasp(
    at: Annotated[tuple[float, float], typer.Option("--at", help="grasp point: the surface above world X Y in metres")],
    gripper: GripperOpt,
    approach: Annotated[Optional[tuple[float, float, float]], typer.Option("--approach", help="approach axis AX AY AZ (world, pointing away from the surface; the gripper moves along its negative); default: the gripper's own rule")] = None,
    mesh: Annotated[Optional[Path], typer.Option("--mesh", help="one mesh (metres) placed on the table: lowest point at z = 0, centred at the origin")] = None,
    scale: Annotated[float, typer.Option("--scale", help="scale factor of --mesh", min=0.01, max=100.0)] = 1.0,
    scene_path: Annotated[Optional[Path], typer.Option("--scene", help="a saved scene document instead of --mesh")] = None,
    sets: SetOpt = None,
    as_json: Annotated[bool, typer.Option("--json", help="print JSON only")] = False,
    device: Annotated[str, typer.Option(help="Warp device: cpu or cuda")] = "cpu",
    record: RecordOpt = None,
) -> None:
    """Evaluate one grasp of a gripper on a mesh or a saved scene, at the surface point above X Y."""
    import numpy as np

    from biggrasp.labelling import grasp_at as checked_grasp_at
    from biggrasp.labelling import make_contact_model
    from biggrasp.plugin_manager import load_registry
    from biggrasp.render.camera import overhead_camera
    from biggrasp.render.raycast import MeshBank
    from biggrasp.render.view import render_view
    from biggrasp.scene.document import SceneDocument
    from biggrasp.scene.scene import resolve_scene

    if (mesh is None) == (scene_path is None):
        raise ConfigError("give exactly one of --mesh and --scene")
    _finite("--at", at)
    axis = None
    if approach is not None:
        _finite("--approach", approach)
        axis = np.asarray(approach, dtype=np.float64)
        if not np.linalg.norm(axis) > 1e-9 or axis[2] <= 0:
            raise ConfigError(f"--approach {' '.join(str(v) for v in approach)}: the axis must point up (AZ > 0), away from the table")
        axis = axis / np.linalg.norm(axis)
    check_output_file(record, "--record")
    check_distinct_files({"--record": record}, {"--mesh": mesh, "--scene": scene_path})
    registry = load_registry()
    definition, spec = _gripper_spec(registry, gripper, sets)
    if mesh is not None:
        from biggrasp.scene.single import single_object_scene

        sc = single_object_scene(mesh, scale, 0.35)
    else:
        sc = resolve_scene(SceneDocument.load(scene_path), registry)
    half = sc.table_size_m / 2.0
    if abs(at[0]) > half or abs(at[1]) > half:
        raise ConfigError(f"--at {at[0]} {at[1]}: the grasp point is off the {sc.table_size_m} m table (|x|, |y| <= {half})")
    check_device(device)
    model = make_contact_model(definition, spec, device)
    view = render_view(sc.geometry(MeshBank(device)), overhead_camera(sc.document.camera_config(), sc.table_size_m))
    results = checked_grasp_at(definition, model, view, sc, np.asarray(at, dtype=np.float64), axis)
    result = {"gripper": gripper, "at_m": list(at), **single_grasp_row(registry, definition, results, view, sc), "spec": spec.model_dump(mode="json")}
    if result["target"] < 1:
        result["note"] = "no object under the grasp point: it is on the " + ("table" if result["target"] == 0 else "outside the scene")
    if record is not None:
        from biggrasp.record import Recorder

        with Recorder(record, command="grasp", config={"gripper": gripper, "spec": spec.model_dump(mode="json"), "at_m": list(at)}, seed=None, argv=sys.argv) as rec:
            rec.log_json("/grasp/result", result, schema_name="biggrasp.GraspResult")
    if as_json:
        print(json.dumps(result))
        return
    for key, value in result.items():
        if key != "spec":
            out.print(f"{key:22s} {value}")


@app.command()
def label(
    scene_path: Annotated[Path, typer.Argument(help="scene document (.json)")],
    out_path: Annotated[Path, typer.Option("--out", help="label maps to write (.npz)")],
    gripper: GripperOpt,
    png: Annotated[Optional[Path], typer.Option("--png", help="picture of the depth and the maps the gripper draws")] = None,
    sets: SetOpt = None,
    metric: MetricOpt = None,
    size_px: Annotated[Optional[int], typer.Option("--size", help="image side in pixels (default: the camera the scene was made with)", min=16, max=4096)] = None,
    approach: Annotated[Optional[str], typer.Option("--approach", help="how grasps are posed, for grippers with an 'approach' spec field (--set approach=...): e.g. 'normal' (along the smoothed surface normal) or 'vertical' (top-down)")] = None,
    as_json: Annotated[bool, typer.Option("--json", help="print label statistics (per object: engaged, sealed and holding shares, best holding force against m g) as JSON")] = False,
    device: Annotated[str, typer.Option(help="Warp device: cpu or cuda")] = "cpu",
    record: RecordOpt = None,
) -> None:
    """Label every foreground pixel of a scene's view with a gripper's contact model."""
    from biggrasp.files import save_npz
    from biggrasp.label_stats import holds_image, object_label_stats, summarize
    from biggrasp.labelling import label_view, make_contact_model
    from biggrasp.pictures import save_labels_png
    from biggrasp.plugin_manager import load_registry
    from biggrasp.record import Recorder
    from biggrasp.record.topics import log_labels, log_scene, log_view
    from biggrasp.render.camera import overhead_camera
    from biggrasp.render.raycast import MeshBank
    from biggrasp.render.view import render_view
    from biggrasp.scene.document import SceneDocument
    from biggrasp.scene.scene import resolve_scene

    check_npz_file(out_path, "--out")
    check_picture_file(png, "--png")
    record, record_option = _run_record(record, out_path, "label")
    check_distinct_files({"--out": out_path, "--png": png, record_option: record}, {"the scene document": scene_path})
    check_device(device)
    document = SceneDocument.load(scene_path)
    registry = load_registry()
    extra = list(sets or [])
    if approach is not None:
        if "approach" not in registry.gripper(gripper).spec_model.model_fields:
            raise ConfigError(f"gripper {gripper!r} has no approach rule to choose (--approach)")
        extra.append(f"approach={approach}")
    definition, spec = _gripper_spec(registry, gripper, extra)
    chosen = registry.metric_for(gripper, metric) if metric is not None else None
    camera = document.camera_config()  # the image size (and focal length) the scene was made with
    if size_px is not None:
        camera = camera.with_updates(width_px=size_px, height_px=size_px)
    config = {"gripper": gripper, "spec": spec.model_dump(mode="json"), "scene": str(scene_path), "camera": camera.model_dump(mode="json"),
              "metric": metric or definition.default_metric, "device": device}
    with Recorder(record, command="label", config=config, seed=document.seed, argv=sys.argv) as rec:
        sc = resolve_scene(document, registry)
        model = make_contact_model(definition, spec, device)
        view = render_view(sc.geometry(MeshBank(device)), overhead_camera(camera, sc.table_size_m))
        t0 = time.perf_counter()
        labels = label_view(definition, model, view, sc, chosen)
        elapsed = time.perf_counter() - t0
        out_path.parent.mkdir(parents=True, exist_ok=True)
        save_npz(out_path, {"mask": labels.mask, "depth": view.depth, **labels.maps})
        now = time.time_ns()
        log_scene(rec, sc, time_ns=now)
        log_view(rec, view, time_ns=now)
        log_labels(rec, gripper, labels, time_ns=now)
        rec.log_event("labelled", gripper=gripper, metric=labels.metric, grasps=int(labels.mask.sum()), seconds=elapsed)
        rows = object_label_stats(labels, view.object_ids, {o.id: o.mass_kg for o in document.objects}, holds_image(labels, view, sc))
        stats = {"summary": summarize(rows), "objects": rows}
        rec.log_json("/labels/stats", {"gripper": gripper, **stats}, time_ns=now, schema_name="biggrasp.LabelStats")
        if png is not None:
            save_labels_png(view, labels, png, title=f"{gripper}: {scene_path.name} (quality: {labels.metric})")
    if as_json:
        print(json.dumps({"labels": str(out_path), "grasps": int(labels.mask.sum()), "seconds": elapsed, "gripper": gripper, "metric": labels.metric, "stats": stats}))
        return
    out.print(f"{out_path}: {int(labels.mask.sum())} grasps labelled by {gripper} in {elapsed:.2f} s (quality: {labels.metric}); record {record}"
              + (f"; picture {png}" if png else ""))


@app.command()
def demo(
    out_dir: Annotated[Path, typer.Option("--out", help="output folder")] = Path("out/demo"),
    scenes: Annotated[int, typer.Option(help="number of scenes", min=1, max=10000)] = 3,
    seed: Annotated[int, typer.Option(help="seed of the first scene; scene i uses seed + i", min=0, max=MAX_SEED)] = 0,
    objects: ObjectsOpt = None,
    scenario: ScenarioOpt = None,
    config: ConfigOpt = None,
    device: Annotated[str, typer.Option(help="Warp device: cpu or cuda")] = "cpu",
    grippers: Annotated[Optional[str], typer.Option("--grippers", help="comma-separated grippers to label with (default: every registered one)")] = None,
    settle: SettleOpt = None,
    pick_piles: Annotated[int, typer.Option("--pick-piles", help="piles the closing pick comparison clears (0: none)", min=0, max=20)] = 1,
    pick_planners: Annotated[str, typer.Option("--pick-planners", help="comma-separated planners of the pick comparison; a plain 'bignet' runs for the grippers with a shipped model and is skipped for the others")] = "centroid,oracle,bignet",
) -> None:
    """The main job on the embedded default: stacked scenes from the built-in objects, rendered, labelled and
    recorded; then every gripper clears the same small piles in the picking simulation (a table)."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from biggrasp.labelling import GripperError, label_view, make_contact_model
    from biggrasp.pictures import save_grid_png, save_labels_png, save_view_png
    from biggrasp.pipeline import ScenePipeline
    from biggrasp.plugin_manager import load_registry
    from biggrasp.record import Recorder
    from biggrasp.record.topics import log_labels, log_scene, log_view

    check_output_dir(out_dir, "--out")
    check_seed(seed, "--seed", count=scenes)
    check_device(device)
    names = parse_grippers(grippers) if grippers is not None else None
    cfg = _pipeline_config(scenario, objects, config, device, settle)
    registry = load_registry()
    names = names if names is not None else list(registry.grippers)
    planners = [p.strip() for p in pick_planners.split(",")]
    if pick_piles and (not planners or any(not p for p in planners)):
        raise ConfigError(f"--pick-planners {pick_planners!r}: name at least one planner, separated by commas")
    if pick_piles:
        from biggrasp.sim.planners import make_planner

        for p in planners:
            if p != "bignet":
                make_planner(p)  # an unknown planner, or a checkpoint that does not load, is refused before any work
    models, specs, failed = {}, {}, {}
    for name in names:
        definition = registry.gripper(name)
        specs[name] = definition.spec_model()
        try:
            models[name] = make_contact_model(definition, specs[name], device)
        except GripperError as error:  # a broken gripper plugin does not take down the others
            failed[name] = str(error)
            err.print(f"warning: {error}; going on without it", highlight=False, soft_wrap=True)
    out_dir.mkdir(parents=True, exist_ok=True)
    record = out_dir / "demo.mcap"
    views, titles, summary = [], [], []
    run_config = {**cfg.model_dump(mode="json"), "grippers": {n: spec.model_dump(mode="json") for n, spec in specs.items()}}
    with Recorder(record, command="demo", config=run_config, seed=seed, argv=sys.argv) as rec:
        pipeline = ScenePipeline(cfg, registry)
        with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(), console=err) as bar:
            task = bar.add_task("scenes", total=scenes)
            for i in range(scenes):
                s = seed + i
                t0 = time.perf_counter()
                sc = pipeline.scene(s)
                t1 = time.perf_counter()
                view = pipeline.render(sc)
                t2 = time.perf_counter()
                noisy = pipeline.noisy_depth(view, s)
                name = f"scene_{s:05d}"
                sc.document.save(out_dir / f"{name}.json")
                save_view_png(view, out_dir / f"{name}.png", title=f"{name}: {len(sc.document.objects)} objects")
                stamp = time.time_ns()
                log_scene(rec, sc, time_ns=stamp)
                log_view(rec, view, time_ns=stamp, noisy_depth=noisy)
                label_s = {}
                for gname, gmodel in list(models.items()):
                    t3 = time.perf_counter()
                    try:
                        labels = label_view(registry.gripper(gname), gmodel, view, sc)
                    except GripperError as error:
                        failed[gname] = f"{name}: {error}"
                        del models[gname]
                        rec.log_event("gripper failed", gripper=gname, scene=name, error=str(error))
                        err.print(f"warning: {name}: {error}; going on without it", highlight=False, soft_wrap=True)
                        continue
                    label_s[gname] = time.perf_counter() - t3
                    log_labels(rec, gname, labels, time_ns=stamp)
                    save_labels_png(view, labels, out_dir / f"{name}_{gname}.png", title=f"{name}: {gname}")
                info = {
                    "scene": name,
                    "seed": s,
                    "objects": len(sc.document.objects),
                    "layers": max((o.layer for o in sc.document.objects), default=0),
                    "covered_objects": sum(1 for o in sc.document.objects if o.layer > 1),
                    "foreground_px": int(view.mask.sum()),
                    "scene_s": t1 - t0,
                    "render_s": t2 - t1,
                    "label_s": label_s,
                }
                rec.log_json("/demo/scene_summary", info, time_ns=stamp, schema_name="biggrasp.SceneSummary")
                rec.log_event("scene done", scene=name, seed=s, objects=info["objects"])
                rec.flush()  # a finished scene reaches the record's file even if the run is killed later
                summary.append(info)
                views.append(view)
                titles.append(f"{name} ({info['objects']} obj, {info['layers']} layers)")
                bar.advance(task)
        save_grid_png(views[:6], out_dir / "overview.png", titles[:6])
        picks = _demo_picks(cfg, registry, [n for n in names if n in models], planners, pick_piles, seed, device, rec) if pick_piles else []
    from rich.table import Table

    table = Table(title=f"demo: {scenes} scenes -> {out_dir}")
    labelled = [g for g in names if any(g in r["label_s"] for r in summary)]
    for col in ("scene", "objects", "layers", "object px", "scene s", "render ms", *(f"{g} s" for g in labelled)):
        table.add_column(col, justify="right")
    for r in summary:
        table.add_row(
            r["scene"], str(r["objects"]), str(r["layers"]), str(r["foreground_px"]), f"{r['scene_s']:.2f}", f"{1000 * r['render_s']:.1f}",
            *(f"{r['label_s'][g]:.2f}" if g in r["label_s"] else "failed" for g in labelled),
        )
    out.print(table)
    if picks:
        out.print(_demo_pick_table(picks, pick_piles, seed), highlight=False, soft_wrap=True)
    out.print(f"record {record}; pictures {out_dir}/scene_*.png (views), {out_dir}/scene_*_<gripper>.png (labels), {out_dir}/overview.png")
    if failed:
        raise GripperError(f"{len(failed)} gripper(s) failed, the others finished: " + "; ".join(failed.values()))


DEMO_PILE_OBJECTS = 5  # objects per pile of the demo's pick comparison: a short round (a minute on 2 cores in all)


def _demo_picks(cfg, registry, grippers: list[str], planners: list[str], piles: int, seed: int, device: str, rec) -> list[dict]:
    """The demo's closing comparison: every gripper with an executor x its `demo_planners` clears the same `piles` stacked
    piles of the demo's objects (seeds seed, seed + 1, ...); one summary row per cell, logged to `rec`."""
    from biggrasp.pipeline import ScenePipeline
    from biggrasp.sim.benchmark import pile_pipeline_config, same_clutter

    pipeline = ScenePipeline(pile_pipeline_config(cfg.objects.model_dump(mode="json"), "stacked", DEMO_PILE_OBJECTS, device), registry)
    with err.status("picking: the same piles for every gripper"):
        scenes = [pipeline.scene(seed + k) for k in range(piles)]
        rows = [row for g in grippers for row in same_clutter(pipeline, scenes, [g], demo_planners(planners, g), seed, registry, device)]
    for row in rows:
        rec.log_json("/demo/pick_summary", row, schema_name="biggrasp.PickSummary")
    return rows


def demo_planners(planners: list[str], gripper: str) -> list[str]:
    """The demo's planners for `gripper`: `planners` less a plain ``bignet`` where no model of the gripper ships."""
    from biggrasp.models import default_checkpoint

    return [p for p in planners if p != "bignet" or default_checkpoint(gripper) is not None]


def _demo_pick_table(rows: list[dict], piles: int, seed: int) -> str:
    """The demo's pick comparison as plain aligned lines (it fits an 80-column terminal)."""
    head = f"picking the same {piles} stacked pile(s) of {rows[0]['objects']} objects from seed {seed}, every gripper:"
    lines = [head, f"{'gripper':16s} {'planner':9s} {'attempts':>8s} {'success':>8s} {'removed':>8s}  {'seconds':>7s}  main failure"]
    for r in rows:
        failures = {why: n for why, n in r["reasons"].items() if why != "success"}
        main = max(failures, key=failures.get) if failures else "-"
        rate = "-" if r["grasp_success_rate"] is None else f"{100 * r['grasp_success_rate']:.0f} %"
        lines.append(f"{r['gripper']:16s} {r['planner']:9s} {r['attempts']:8d} {rate:>8s} {str(r['removed']) + ' of ' + str(r['objects']):>8s}  {r['wall_s']:7.1f}  {main}")
    return "\n".join(lines)


def _register_subcommands() -> None:
    from biggrasp.cli.compare import compare
    from biggrasp.cli.dataset import dataset_app
    from biggrasp.cli.generate import generate
    from biggrasp.cli.network import evaluate, export_model, plan, train
    from biggrasp.cli.objects import objects_app
    from biggrasp.cli.pick import pick
    from biggrasp.cli.replay import replay

    app.command()(generate)
    app.command()(pick)
    app.command()(replay)
    app.command()(compare)
    app.command()(train)
    app.command()(evaluate)
    app.command()(plan)
    app.command(name="export-model")(export_model)
    app.add_typer(dataset_app, name="dataset")
    app.add_typer(objects_app, name="objects")


_register_subcommands()


def run(argv: list[str] | None = None) -> int:
    """Run one ``biggrasp`` command line (default ``sys.argv[1:]``) in this process; its exit status.

    0 done, 1 problems found by ``dataset verify``, 2 bad input (one ``error:`` line), 3 internal error (one
    line naming the crash file with the traceback), 130 interrupted; see `biggrasp.cli.failures`.
    """
    command = bound_numbers(typer.main.get_command(app))
    try:
        result = command.main(args=argv, prog_name="biggrasp", standalone_mode=False)
    except BaseException as exc:  # noqa: BLE001 - every way a command can end becomes one line and a status
        return report_failure(exc, argv)
    return result if isinstance(result, int) else 0


def main() -> None:
    """Entry point of the ``biggrasp`` script."""
    sys.exit(run())
