"""``biggrasp train`` and ``biggrasp evaluate``: BIG-Net on a dataset's labels.

Registered by ``biggrasp.cli.main`` (``app.command()(train)``, ``app.command()(evaluate)``).
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path
from typing import Annotated, Optional

import typer
from rich.console import Console

from biggrasp.cli.checks import check_distinct_files, check_output_dir, check_output_file, check_picture_file
from biggrasp.errors import ConfigError
from biggrasp.files import check_apart
from biggrasp.seeds import MAX_SEED

out = Console()
err = Console(stderr=True)


def _network_config(path: Path | None):
    from biggrasp.network.bignet import BigNetConfig

    return BigNetConfig.from_file(path) if path is not None else BigNetConfig()


def train(
    data: Annotated[Path, typer.Option("--data", help="dataset folder made by 'biggrasp generate'")],
    gripper: Annotated[str, typer.Option("--gripper", help="the gripper whose labels the network learns (its plugin declares the head)")],
    out_dir: Annotated[Path, typer.Option("--out", help="run folder: checkpoints, final model, records; running the same command again resumes it")],
    epochs: Annotated[int, typer.Option("--epochs", help="passes over the training scenes", min=1, max=1_000_000)] = 10,
    batch: Annotated[int, typer.Option("--batch", help="scenes per step (paper: 80)", min=1, max=65536)] = 80,
    lr: Annotated[float, typer.Option("--lr", help="Adam learning rate (paper: 0.0005)", min=1e-9, max=1.0)] = 5e-4,
    seed: Annotated[int, typer.Option("--seed", help="initial weights, batch order and depth noise", min=0, max=MAX_SEED)] = 0,
    device: Annotated[str, typer.Option("--device", help="cpu, cuda, cuda:N or auto (CUDA: bf16 autocast, channels-last)")] = "cpu",
    max_steps: Annotated[Optional[int], typer.Option("--max-steps", help="stop after this many steps (default: all epochs)", min=1)] = None,
    val_every: Annotated[Optional[int], typer.Option("--val-every", help="validate every N steps (default: after each epoch)", min=1)] = None,
    val_scenes: Annotated[int, typer.Option("--val-scenes", help="held-out scenes per validation", min=1)] = 256,
    checkpoint_every: Annotated[int, typer.Option("--checkpoint-every", help="steps between checkpoints (also after each epoch)", min=1)] = 500,
    test_fraction: Annotated[float, typer.Option("--test-fraction", help="share of scenes held out for validation", min=1e-6, max=0.999999)] = 0.1,
    workers: Annotated[int, typer.Option("--workers", help="data-loader processes (0: read in this process); with --preload, reader threads", min=0, max=256)] = 2,
    cache: Annotated[bool, typer.Option("--cache", help="keep the scenes in memory after their first read (datasets that fit in RAM; same result)")] = False,
    preload: Annotated[str, typer.Option("--preload", help="none: read per sample; device: read every scene once, in bulk, onto the training device and index batches there (keeps a GPU fed); host: the same in RAM. Same result; refused up front when it does not fit")] = "none",
    time_limit: Annotated[Optional[float], typer.Option("--time-limit", help="stop after the step at which SECONDS have passed, with a checkpoint; the same command resumes", min=1.0)] = None,
    noise_draw: Annotated[str, typer.Option("--noise-draw", help="per-step: each step's depth noise drawn on the device from (seed, epoch, step); per-scene: per (seed, epoch, scene) as samples are read (no --preload)")] = "per-step",
    network: Annotated[Optional[Path], typer.Option("--network", help="YAML/JSON BigNetConfig: the backbone's channels and kernels (default: the paper's)")] = None,
    compile_: Annotated[bool, typer.Option("--compile/--no-compile", help="torch.compile the training step (on an H100 with torch 2.11 the compiled step diverged, so it is off by default)")] = False,
    as_json: Annotated[bool, typer.Option("--json", help="print the summary as JSON")] = False,
) -> None:
    """Train BIG-Net with GRIPPER's head on a dataset (masked MSE per output, Adam); resumable after a crash."""
    from biggrasp.network.train import TrainConfig
    from biggrasp.network.train import train as run_training

    check_output_dir(out_dir, "--out")
    if not data.is_dir():
        raise ConfigError(f"--data {data}: no such folder")
    config = TrainConfig.parse({
        "data": str(data.resolve()), "gripper": gripper, "epochs": epochs, "max_steps": max_steps, "batch": batch, "lr": lr, "seed": seed,
        "test_fraction": test_fraction, "val_every": val_every, "val_scenes": val_scenes, "checkpoint_every": checkpoint_every,
        "network": _network_config(network).model_dump(mode="json"), "noise_draw": _noise_draw(noise_draw),
    })
    summary = run_training(config, out_dir, device=device, workers=workers, compile=compile_, progress=not as_json, cache=cache, preload=preload,
                           time_limit_s=time_limit, argv=sys.argv, console=err)
    if os.environ.get("RANK", "0") != "0":
        return  # under torchrun only rank 0 reports
    if as_json:
        print(json.dumps(summary))
        return
    if summary.get("already_finished"):
        out.print(f"{out_dir}: this run has already finished its {summary['steps']} steps; model {out_dir / 'model.safetensors'}")
        return
    val = summary["validation"] or {}
    errors = ", ".join(f"{k} {v:.4g}" for k, v in (val.get("errors") or {}).items())
    baseline = ", ".join(f"{k} {v:.4g}" for k, v in summary["baseline_errors"].items())
    resumed = f" (resumed at step {summary['resumed_from_step']})" if summary.get("resumed_from_step") else ""
    if summary.get("stopped_early"):
        out.print(f"{out_dir}: stopped early at step {summary['step']} of {summary['steps']}{resumed}: the --time-limit of {time_limit:g} s has passed; "
                  f"checkpoint {summary['checkpoint']}; run the same command again to go on", soft_wrap=True)
    else:
        out.print(f"{out_dir}: {summary['steps']} steps{resumed}")
    out.print(f"  {summary['images_per_s']:.1f} images/s, data loading {100 * summary['data_wait_share']:.1f} % of the time")
    if summary.get("preload"):
        p = summary["preload"]
        out.print(f"  preloaded {p['scenes']} scenes ({p['bytes'] / 1e9:.2f} GB on {p['storage']}) in {p['seconds']:.1f} s, {p['scenes_per_s']:.1f} scenes/s")
    out.print(f"  validation at step {val.get('step')}: loss {val.get('loss', float('nan')):.4g}; {errors}")
    flags = {k: v for k, v in (val.get("flags") or {}).items() if v is not None and not k.endswith("_label_share")}
    if flags:
        out.print("  flags at 0.5: " + ", ".join(f"{k} {v:.4g}" for k, v in flags.items()))
    out.print(f"  predicting the training means instead: {baseline}")
    if not summary.get("stopped_early"):
        out.print(f"  model {out_dir / 'model.safetensors'}; record {summary['record']}")
    else:
        out.print(f"  record {summary['record']}")


def _noise_draw(value: str) -> str:
    choices = {"per-step": "per_step", "per-scene": "per_scene", "per_step": "per_step", "per_scene": "per_scene"}
    if value not in choices:
        raise ConfigError(f"--noise-draw {value!r}: expected per-step or per-scene")
    return choices[value]


def shipped_checkpoint(data: list[Path], gripper: str | None) -> Path:
    """The shipped model `evaluate` uses without ``--checkpoint``: that of `gripper`, or of the one gripper every
    dataset of `data` labels; ConfigError naming the choices otherwise."""
    from biggrasp.data.layout import read_layout
    from biggrasp.models import require_default_checkpoint

    labelled = [set(read_layout(root).grippers) for root in data]
    common = sorted(set.intersection(*labelled)) if labelled else []
    label = f"the datasets label {', '.join(common) if common else 'no gripper in common'}"
    if gripper is None:
        if len(common) != 1:
            raise ConfigError(f"evaluate needs --checkpoint, or --gripper to take that gripper's shipped model; {label}")
        gripper = common[0]
    elif gripper not in common:
        raise ConfigError(f"--gripper {gripper!r}: {label}")
    return require_default_checkpoint(gripper, "evaluate needs --checkpoint")


def evaluate(
    data: Annotated[list[Path], typer.Option("--data", help="dataset folder(s); repeat for several scenarios (s1, s2, s3)")],
    checkpoint: Annotated[Optional[Path], typer.Option("--checkpoint", help="NAME.safetensors (with NAME.json beside it) or a training run's folder "
                                                        "(default: the shipped model of the datasets' gripper, every scene evaluated)")] = None,
    gripper: Annotated[Optional[str], typer.Option("--gripper", help="without --checkpoint: whose shipped model, where the datasets label several grippers")] = None,
    split: Annotated[Optional[str], typer.Option("--split", help="test: the held-out scenes of the checkpoint's split (default with --checkpoint); "
                                                 "all: every scene (a dataset never trained on; the default for a shipped model)")] = None,
    scenes: Annotated[Optional[int], typer.Option("--scenes", help="evaluate at most this many scenes per dataset", min=1)] = None,
    batch: Annotated[int, typer.Option("--batch", help="scenes per forward pass", min=1, max=4096)] = 8,
    device: Annotated[str, typer.Option("--device", help="cpu, cuda, cuda:N or auto")] = "cpu",
    workers: Annotated[int, typer.Option("--workers", help="data-loader processes", min=0, max=256)] = 2,
    png: Annotated[Optional[Path], typer.Option("--png", help="picture like the paper's Fig. 8: depth, labels, predictions and errors of a few scenes")] = None,
    record: Annotated[Optional[Path], typer.Option("--record", help="MCAP run record (default: beside the checkpoint; for a shipped model, the current directory)")] = None,
    as_json: Annotated[bool, typer.Option("--json", help="print JSON: per dataset its scenario and eps_d_deg, eps_q, eps_s_mm ...")] = False,
) -> None:
    """Prediction errors over foreground pixels (eq. 25) per dataset, beside the paper's Table II."""
    from biggrasp.network.evaluate import evaluate_datasets, table_rows

    check_picture_file(png, "--png")
    check_output_file(record, "--record")
    check_distinct_files({"--png": png, "--record": record}, {"--checkpoint": checkpoint})
    if checkpoint is None:
        checkpoint = shipped_checkpoint(data, gripper)
        split = "all" if split is None else split
    elif gripper is not None:
        raise ConfigError("--gripper chooses a shipped model; with --checkpoint the checkpoint says its gripper")
    split = "test" if split is None else split
    if split not in ("test", "all"):
        raise ConfigError(f"--split {split!r}: expected test or all")
    result = evaluate_datasets(data, checkpoint, split=split, max_scenes=scenes, batch=batch, device=device, workers=workers,
                               png=png, record=record, argv=sys.argv)
    if as_json:
        print(json.dumps(result))
        return
    from rich.table import Table

    for entry in result["datasets"]:
        out.print(f"{entry['data']}: scenario {entry['scenario'] or 'custom'}, {entry['scenes']} scenes ({entry['split']}), "
                  f"{entry['pixels']:,} foreground pixels, {entry['image'][0]} x {entry['image'][1]} px")
    table = Table(title=f"prediction errors over foreground pixels (eq. 25): {result['checkpoint']}")
    header, rows = table_rows(result)
    for col in header:
        table.add_column(col)
    for row in rows:
        table.add_row(*row)
    out.print(table)
    if png is not None:
        out.print(f"picture {png}")
    out.print(f"record {result['record']}")


def export_model(
    checkpoint: Annotated[Path, typer.Argument(help="a 'biggrasp train' run folder, or NAME.safetensors with NAME.json beside it")],
    out_dir: Annotated[Optional[Path], typer.Option("--out", help="folder for <gripper>.safetensors, .json and .card.json (default: the package's shipped models, used by plan and pick when no checkpoint is given)")] = None,
    dtype: Annotated[str, typer.Option("--dtype", help="float16 (half the file; the card compares it with float32) or float32")] = "float16",
    data: Annotated[Optional[list[Path]], typer.Option("--data", help="dataset(s) to measure for the card (eq. 25 per scenario; the run's own: its held-out scenes); repeatable")] = None,
    scenes: Annotated[int, typer.Option("--scenes", help="at most this many scenes per --data", min=1)] = 64,
    batch: Annotated[int, typer.Option("--batch", help="scenes per forward pass", min=1, max=4096)] = 8,
    device: Annotated[str, typer.Option("--device", help="cpu, cuda, cuda:N or auto")] = "cpu",
    card_md: Annotated[Optional[Path], typer.Option("--card-md", help="also write the model card as Markdown here (for docs/)")] = None,
    notes: Annotated[Optional[str], typer.Option("--notes", help="free text for the card")] = None,
    as_json: Annotated[bool, typer.Option("--json", help="print the card as JSON")] = False,
) -> None:
    """Write a trained network as a shipped model (safetensors, float16 by default) with its model card."""
    from biggrasp.models import models_dir
    from biggrasp.network.export import card_markdown
    from biggrasp.network.export import export_model as run_export

    check_output_file(card_md, "--card-md")
    for root in data or []:
        if card_md is not None:
            check_apart(card_md, "--card-md", root, "the dataset folder --data", "export-model writes nothing into a dataset; name a file outside it")
    target = out_dir if out_dir is not None else models_dir()
    card = run_export(checkpoint, target, dtype=dtype, data=data or [], scenes=scenes, batch=batch, device=device, notes=notes, argv=sys.argv)
    if card_md is not None:
        card_md.parent.mkdir(parents=True, exist_ok=True)
        card_md.write_text(card_markdown(card))
    if as_json:
        print(json.dumps(card))
        return
    files = card["files"]
    out.print(f"{target / files['weights']}: {card['gripper']}, {files['dtype']}, {files['weights_bytes']:,} bytes; card {target / (card['gripper'] + '.card.json')}", soft_wrap=True)
    for e in card["metrics"]["evaluations"]:
        errors = ", ".join(f"{k} {v:.4g}" for k, v in e["errors"].items())
        full = ", ".join(f"{k} {v:.4g}" for k, v in (e.get("errors_float32") or {}).items())
        out.print(f"  {e['data']} ({e['scenario'] or 'custom'}, {e['split']}, {e['scenes']} scenes): {errors}" + (f"; float32 weights: {full}" if full else ""), soft_wrap=True)
    if card.get("float16_vs_float32"):
        f = card["float16_vs_float32"]
        out.print("  float16 against float32, largest |difference| over foreground pixels: "
                  + ", ".join(f"{k} {v:.3g}" for k, v in f["max_abs_foreground"].items()), soft_wrap=True)


def plan(
    scene: Annotated[Optional[Path], typer.Option("--scene", help="scene document (.json): rendered with its camera, noisy depth as the input")] = None,
    depth: Annotated[Optional[Path], typer.Option("--depth", help="(H, W) float depth image (.npy), metres, 0 where no return; camera from --config")] = None,
    checkpoint: Annotated[Optional[Path], typer.Option("--checkpoint", help="the network (NAME.safetensors or a run folder); planner network (default: the shipped model of --gripper)")] = None,
    planner: Annotated[str, typer.Option("--planner", help="network, oracle (the simulator's labels), random or centroid (the paper's baselines); the last three need --scene")] = "network",
    gripper: Annotated[Optional[str], typer.Option("--gripper", help="the gripper (default: the checkpoint's)")] = None,
    top: Annotated[int, typer.Option("--top", help="at most this many grasps, best first", min=1, max=10000)] = 5,
    seed: Annotated[int, typer.Option("--seed", help="depth noise of --scene and the random planner's choice", min=0, max=MAX_SEED)] = 0,
    config: Annotated[Optional[Path], typer.Option("--config", help="YAML/JSON PipelineConfig whose camera and table take --depth (default: scenario s1)")] = None,
    approach: Annotated[Optional[str], typer.Option("--approach", help="planner network: the direction from the network's map ('network') or the input depth's surface normal at the pixel ('depth', the network's direction then given as world d_network; the default for heads that predict a direction and no yaw)")] = None,
    reach: Annotated[bool, typer.Option("--reach", help="check the arm's motions to each grasp from its home posture (IK of the pre-grasp, the straight approach; with --scene also collisions with its objects and the table)")] = False,
    as_json: Annotated[bool, typer.Option("--json", help="print JSON")] = False,
) -> None:
    """Ranked grasps from one depth image: pixel, direction, quality and step in image, camera, world and robot frames."""

    from biggrasp.network.plan import LABEL_PLANNERS, PLANNERS, depth_view, plan_labels, plan_network, read_depth_file
    from biggrasp.robots.iiwa14 import RobotPlacement

    if planner not in PLANNERS:
        raise ConfigError(f"--planner {planner!r}: choose one of {', '.join(PLANNERS)}")
    from biggrasp.render.depth_normals import APPROACHES, ApproachConfig

    if approach is not None and (approach not in APPROACHES or planner != "network"):
        raise ConfigError(f"--approach {approach!r}: choose {' or '.join(APPROACHES)}, with --planner network (the others take the labels' pose)")
    approach_config = ApproachConfig() if approach is None else ApproachConfig(source=approach)
    if (scene is None) == (depth is None):
        raise ConfigError("give one input: --scene scene.json or --depth depth.npy")
    if planner in LABEL_PLANNERS and scene is None:
        raise ConfigError(f"--planner {planner} needs --scene (the simulator labels the scene)")
    from biggrasp.plugin_manager import load_registry

    registry = load_registry()
    if gripper is not None:
        registry.gripper(gripper)  # an unknown name is refused as such, not as a gripper without a shipped model
    if planner == "network" and checkpoint is None:
        from biggrasp.models import require_default_checkpoint

        checkpoint = require_default_checkpoint(gripper, "--planner network needs --checkpoint")  # else the shipped model of --gripper
    model = None
    if checkpoint is not None:
        from biggrasp.network.checkpoint import load_model

        model = load_model(checkpoint)
        if gripper is not None and gripper != model.gripper:
            raise ConfigError(f"--checkpoint {checkpoint} is for gripper {model.gripper!r}, not --gripper {gripper}")
        gripper = model.gripper
    if gripper is None:
        raise ConfigError(f"--planner {planner} needs --gripper (or a --checkpoint)")
    T_world_robot = RobotPlacement().base_T()
    definition = registry.gripper(gripper)
    if scene is not None:
        from biggrasp.pipeline import PipelineConfig, ScenePipeline
        from biggrasp.scene.document import SceneDocument

        document = SceneDocument.load(scene)
        cfg = PipelineConfig.parse({"objects": document.object_set, "clutter": {**document.generator_config},
                                    "camera": document.camera_config().model_dump(), "settle": {"engine": "none"}})
        pipeline = ScenePipeline(cfg, registry)
        sc = pipeline.resolve(document)
        view = pipeline.render(sc)
        noisy = pipeline.noisy_depth(view, seed)
    else:
        from biggrasp.cli.main import _pipeline_config
        from biggrasp.render.camera import overhead_camera

        array = read_depth_file(depth, "--depth")
        cfg = _pipeline_config(None, None, config)
        view = depth_view(array, overhead_camera(cfg.camera, cfg.clutter.table_size_m))
        noisy = None  # a camera's depth is noisy already
    if model is not None and (view.depth.shape[0] % model.config.stride or view.depth.shape[1] % model.config.stride):
        raise ConfigError(f"images of {view.depth.shape[0]} x {view.depth.shape[1]} px; the network needs multiples of {model.config.stride}")
    spec = definition.spec_model.parse(model.spec) if model is not None and model.spec is not None else definition.spec_model.parse({})
    if planner == "network":
        grasps = plan_network(model, view, T_world_robot, top=top, depth=noisy, scene=sc if scene is not None else None,
                              approach=approach_config)
    else:
        from biggrasp.labelling import label_view, make_contact_model

        labels = label_view(definition, make_contact_model(definition, spec, "cpu"), view, sc, None)
        head = definition.network_head(spec) if definition.network_head is not None else None
        if head is None:
            raise ConfigError(f"gripper {gripper!r} declares no network head, whose decoding the planners use")
        grasps = plan_labels(planner, labels, view, sc, head.decoding, T_world_robot, top=top, seed=seed)
    motions = None
    if reach:
        from biggrasp.network.plan import arm_motions

        if scene is not None:
            from biggrasp.objects.collision import missing_decompositions

            missing = missing_decompositions(pipeline.object_set, cfg.settle.decomposition, sc.models)
            if missing:
                err.print(f"note: {len(missing)} of the scene's meshes have no cached convex decomposition yet ({', '.join(missing[:3])}"
                          f"{', ...' if len(missing) > 3 else ''}); the collision checks decompose them first (about a minute each); "
                          "'biggrasp objects prepare' does it beforehand", highlight=False, soft_wrap=True)

        motions = arm_motions(grasps, definition, spec, view, sc if scene is not None else None, pipeline.collision_parts if scene is not None else None)
    result = {"planner": planner, "gripper": gripper, **({"approach": approach_config.resolve(model.head.decoding)} if planner == "network" else {}), "image": list(view.depth.shape), "foreground_pixels": int(view.mask.sum()),
              **({} if motions is None else {"reach": "kinematics and collisions" if scene is not None else "kinematics"}),
              "grasps": [{**g.to_json(), **({} if motions is None else {"motion": m})} for g, m in zip(grasps, motions or [None] * len(grasps))],
              "T_world_camera": view.camera.T_world_camera.tolist(), "T_world_robot": T_world_robot.tolist()}
    if as_json:
        print(json.dumps(result))
        return
    if not grasps:
        out.print("no grasp: nothing in view stands above the table" if not view.mask.any() else "no grasp: no quality peak above the threshold")
        return
    for g, m in zip(grasps, motions or [None] * len(grasps)):
        w, r = g.to_json()["world"], g.to_json()["robot"]
        jaw = "" if g.closing_axis_world is None else f" closing along x {w['x']}" + ("" if g.width_m is None else f", opening {1000 * g.width_m:.1f} mm")
        arm = "" if m is None else ("; the arm can make it" if m["reachable"] else f"; the arm cannot: {m['reason']} ({m['stage']}: {m['detail']})")
        out.print(f"#{g.rank}: pixel ({g.pixel[0]}, {g.pixel[1]}) q {g.quality:.3f} s {1000 * g.step_m:.1f} mm; world p {w['p']} d {w['d']}{jaw}; robot p {r['p']}{arm}")
