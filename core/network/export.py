"""``biggrasp export-model``: a trained run's network as a shipped model with its model card.

Writes, into a folder (by default the package's `biggrasp.models`, where ``plan`` and ``pick --planner
bignet`` look for their default network)::

    <gripper>.safetensors   the weights and BatchNorm statistics (float16 or float32), no optimizer state
    <gripper>.json          the checkpoint description (`biggrasp.network.checkpoint`), with the run's training
                            summary and an ``exported`` entry
    <gripper>.card.json     the model card: data (scenes, seeds, scenario), training (config, steps, epochs),
                            metrics (validations, eq. 25 errors per evaluated dataset and scenario, beside the
                            training-mean prediction), float16 against float32 on the same scenes, and the
                            commands that made the data, trained and exported

float16 storage halves the file (2.41 M parameters: 4.8 MB instead of 9.6 MB). Loading converts the weights
back to float32, so the network computes in float32 with weights rounded to float16; the card records what that
changes on real scenes: the largest and mean per-pixel difference of every output and the eq. 25 errors of both.
"""

from __future__ import annotations

import copy
import json
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from biggrasp import __version__
from biggrasp.errors import ConfigError, DatasetError, NetworkError
from biggrasp.files import check_apart, file_sha256, write_atomic
from biggrasp.network.checkpoint import load_model, pair, read_description, resolve_checkpoint, save_checkpoint

CARD_FORMAT = "biggrasp.model-card/1"
DTYPES = ("float16", "float32")


def _argv_of_records(folder: Path, pattern: str) -> list[list[str]]:
    """The command lines recorded in `folder`'s MCAP records matching `pattern`, oldest first (unreadable
    records are skipped: a card lists what it can prove)."""
    from biggrasp.record.reader import RunRecord

    commands = []
    for path in sorted(folder.glob(pattern)):
        try:
            argv = RunRecord(path).info().get("argv")
        except Exception:  # noqa: BLE001 - a damaged or foreign record proves nothing
            continue
        if argv:
            commands.append([str(a) for a in argv])
    return commands


def _dataset_facts(root: Path) -> dict[str, Any]:
    from biggrasp.data.layout import read_layout
    from biggrasp.data.manifest import finished_shards
    from biggrasp.network.evaluate import dataset_scenario

    layout = read_layout(root)
    finished = sum(len(layout.shard_range(k)) for k in finished_shards(root))
    pipeline = layout.pipeline
    return {
        "path": str(root), "scenario": dataset_scenario(layout), "num_scenes": layout.num_scenes, "finished_scenes": finished,
        "base_seed": layout.base_seed, "scenes_per_shard": layout.scenes_per_shard, "image": [layout.height, layout.width],
        "objects": pipeline.get("objects", {}).get("kind"), "settle": pipeline.get("settle", {}).get("engine"),
        "clutter": {k: pipeline.get("clutter", {}).get(k) for k in ("table_size_m", "min_objects", "max_objects")},
        "grippers": sorted(layout.grippers),
    }


def compare_outputs(reference, other, root: Path, *, training: dict[str, Any], scenes: int, batch: int, device: torch.device) -> dict[str, Any]:
    """Per output, the largest and the mean |other - reference| over the foreground pixels of the first
    `scenes` held-out scenes of `root` (the training run's split and noise), and over every pixel."""
    from biggrasp.data.torch_dataset import GraspDataset
    from biggrasp.network.data import make_loader, to_device

    config = training.get("config", {})
    maps = [o.map for o in reference.head.outputs]
    dataset = GraspDataset(root, reference.gripper, split="test", test_fraction=config.get("test_fraction", 0.1),
                           split_seed=config.get("split_seed", 0), noise_seed=config.get("seed", 0), maps=maps)
    n = min(scenes, len(dataset))
    worst = {m: 0.0 for m in maps}
    worst_all = {m: 0.0 for m in maps}
    total = {m: 0.0 for m in maps}
    pixels = 0
    with torch.no_grad():
        for b in make_loader(dataset, [list(range(i, min(i + batch, n))) for i in range(0, n, batch)], workers=0):
            b = to_device(b, device)
            a, c = reference(b["depth"]), other(b["depth"])
            mask = b["mask"]
            pixels += int(mask.sum())
            for m in maps:
                diff = (c[m].float() - a[m].float()).abs().amax(dim=1)  # (N, H, W): the largest channel difference
                worst_all[m] = max(worst_all[m], float(diff.max()))
                if mask.any():
                    worst[m] = max(worst[m], float(diff[mask].max()))
                    total[m] += float(diff[mask].sum())
    return {"data": str(root), "scenes": n, "pixels": pixels,
            "max_abs_foreground": worst, "mean_abs_foreground": {m: total[m] / max(pixels, 1) for m in maps}, "max_abs_all_pixels": worst_all}


def export_model(
    checkpoint: str | Path,
    out_dir: str | Path,
    *,
    dtype: str = "float16",
    data: Sequence[str | Path] = (),
    scenes: int = 64,
    batch: int = 8,
    device: str = "cpu",
    notes: str | None = None,
    argv: Sequence[str] | None = None,
) -> dict[str, Any]:
    """Write `checkpoint`'s network (a .safetensors, its .json, or a run folder) as ``<gripper>.*`` in
    `out_dir` with its model card; returns the card.

    data : datasets to measure the model on for the card (eq. 25 errors per dataset: the held-out split of the
        run's own dataset, every scene of any other) and, with float16, the float16 against float32 comparison
        (on the first dataset). Without it the card holds the run's own validations only.
    scenes : at most this many scenes per dataset.

    An `out_dir` that is one of the dataset folders, lies inside one or holds one is refused (ConfigError)
    before any work.
    """
    from biggrasp.network.evaluate import evaluate_dataset
    from biggrasp.network.train import _resolve_device

    if dtype not in DTYPES:
        raise ConfigError(f"--dtype {dtype!r}: expected float16 or float32")
    for root in data:
        check_apart(out_dir, "--out", root, "the dataset folder --data",
                    "the model's files would mix with the dataset's; name a folder apart from the dataset")
    source = resolve_checkpoint(checkpoint)
    document = read_description(source)
    model = load_model(source)
    torch_device = _resolve_device(device)
    training = dict(document.get("training") or {})
    config = training.get("config") or {}
    run_dir = source.parent.parent if source.parent.name == "checkpoints" else source.parent
    run_file = run_dir / "train.json"
    run = json.loads(run_file.read_text()) if run_file.is_file() else {}
    if not training.get("train_means"):
        raise NetworkError(f"{source}: holds no training summary (train_means); export the model of a 'biggrasp train' run")

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    stem = out_dir / model.gripper
    weights = copy.deepcopy(model)
    if dtype == "float16":
        weights = weights.half()  # BatchNorm's step counters stay int64
    step = int(training.get("step", 0))
    steps_per_epoch = run.get("steps_per_epoch") or training.get("steps_per_epoch")
    exported = {"source": str(source), "source_sha256": document.get("tensors_sha256"), "dtype": dtype, "biggrasp_version": __version__}
    tensors_path = save_checkpoint(stem, weights, training={**training, "exported": exported})
    shipped = load_model(tensors_path).to(torch_device)  # what users get: float32 compute on the stored weights
    reference = model.to(torch_device)

    evaluations, comparison = [], None
    for k, root in enumerate(Path(d) for d in data):
        if not (root / "dataset.json").is_file():
            raise DatasetError(f"--data {root}: not a biggrasp dataset (no dataset.json)")
        own = config.get("data") and Path(config["data"]).resolve() == root.resolve()
        split = "test" if own else "all"
        result, _ = evaluate_dataset(shipped, root, training=training, split=split, max_scenes=scenes, batch=batch, device=torch_device, workers=0)
        entry = {key: result[key] for key in ("data", "scenario", "split", "scenes", "pixels", "errors", "baseline_errors", "graspable_pixels",
                                              "errors_graspable", "baseline_errors_graspable", "flags", "grasps")}
        if dtype == "float16":
            full, _ = evaluate_dataset(reference, root, training=training, split=split, max_scenes=scenes, batch=batch, device=torch_device, workers=0)
            entry["errors_float32"] = full["errors"]
        evaluations.append(entry)
        if k == 0 and dtype == "float16":
            comparison = compare_outputs(reference, shipped, root, training=training, scenes=scenes, batch=batch, device=torch_device)

    data_root = Path(config["data"]) if config.get("data") else None
    commands = {
        "generate": _argv_of_records(data_root, "generate-*.mcap") if data_root is not None and data_root.is_dir() else [],
        "train": _argv_of_records(run_dir, "train-*.mcap"),
        "export": [list(argv if argv is not None else sys.argv)],
    }
    card = {
        "format": CARD_FORMAT,
        "gripper": model.gripper,
        "biggrasp_version": __version__,
        "files": {"weights": tensors_path.name, "description": pair(tensors_path)[1].name, "weights_sha256": file_sha256(tensors_path),
                  "weights_bytes": os.path.getsize(tensors_path), "dtype": dtype},
        "parameters": sum(p.numel() for p in model.parameters() if p.requires_grad),
        "network": document.get("network"),
        "training": {
            "config": config, "step": step, "total_steps": run.get("total_steps"), "steps_per_epoch": steps_per_epoch,
            "epochs": step / steps_per_epoch if steps_per_epoch else None, "train_scenes": run.get("train_scenes"), "test_scenes": run.get("test_scenes"),
            "train_fingerprint": run.get("train_fingerprint"), "source": str(source),
        },
        "data": _dataset_facts(data_root) if data_root is not None and (data_root / "dataset.json").is_file() else {"path": config.get("data")},
        "metrics": {"validations": training.get("validations", []), "baseline_errors": training.get("baseline_errors"), "evaluations": evaluations},
        "float16_vs_float32": comparison,
        "commands": commands,
        "notes": notes,
    }
    card_path = out_dir / f"{model.gripper}.card.json"
    text = json.dumps(card, indent=1, allow_nan=False, default=_json_default)
    write_atomic(card_path, lambda tmp: tmp.write_text(text))
    return card


def _json_default(value: Any) -> Any:
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    raise TypeError(f"{type(value).__name__} is not JSON")


def card_markdown(card: dict[str, Any]) -> str:
    """The model card as Markdown (for docs/): what it was trained on, how, how well, and how to rebuild it."""
    t, d, m = card["training"], card["data"], card["metrics"]
    lines = [f"# Model card: BIG-Net for `{card['gripper']}`", "",
             f"Weights `{card['files']['weights']}` ({card['files']['dtype']}, {card['files']['weights_bytes']:,} bytes, sha256 "
             f"`{card['files']['weights_sha256'][:16]}...`), {card['parameters']:,} parameters, biggrasp {card['biggrasp_version']}.", "",
             "## Data", ""]
    if d.get("num_scenes") is not None:
        lines += [f"{d['finished_scenes']:,} finished of {d['num_scenes']:,} scenes (scenario {d['scenario'] or 'custom'}, {d['image'][0]} × {d['image'][1]} px, "
                  f"objects {d['objects']}, settle {d['settle']}, clutter {d['clutter']}), base seed {d['base_seed']}; "
                  f"{t['train_scenes']} training and {t['test_scenes']} held-out scenes (test fraction {t['config'].get('test_fraction')}, "
                  f"split seed {t['config'].get('split_seed')})."]
    else:
        lines += [f"Dataset `{d.get('path')}` (not present when exported)."]
    c = t["config"]
    epochs = f"{t['epochs']:.2f}" if t.get("epochs") is not None else "?"
    lines += ["", "## Training", "", f"{t['step']} steps of batch {c.get('batch')} ({epochs} epochs), Adam lr {c.get('lr')}, seed {c.get('seed')}, "
              f"noise draw {c.get('noise_draw', 'per_scene')}.", "", "## Metrics (eq. 25, foreground pixels)", ""]
    if m["validations"]:
        v = m["validations"][-1]
        lines += [f"Last validation (step {v['step']}, {v.get('pixels', 0):,} pixels): " + ", ".join(f"{k} {x:.4g}" for k, x in v["errors"].items())
                  + "; predicting the training means: " + ", ".join(f"{k} {x:.4g}" for k, x in (m.get("baseline_errors") or {}).items()) + "."]
    if m["evaluations"]:
        lines += ["", "| data | scenario | split | scenes | errors | float32 weights | training means |", "|---|---|---|---|---|---|---|"]
        fmt = lambda errs: ", ".join(f"{k} {x:.4g}" for k, x in (errs or {}).items()) or "-"  # noqa: E731
        for e in m["evaluations"]:
            lines.append(f"| {e['data']} | {e['scenario'] or 'custom'} | {e['split']} | {e['scenes']} | {fmt(e['errors'])} | {fmt(e.get('errors_float32'))} | {fmt(e['baseline_errors'])} |")
        graspable = [e for e in m["evaluations"] if e.get("errors_graspable")]
        if graspable:
            lines += ["", "The same over the pixels whose quality label is above 0 (where a planner reads the other maps):", "",
                      "| data | pixels | errors | training means |", "|---|---|---|---|"]
            for e in graspable:
                lines.append(f"| {e['data']} | {e['graspable_pixels']:,} | {fmt(e['errors_graspable'])} | {fmt(e.get('baseline_errors_graspable'))} |")
        scored = [e for e in m["evaluations"] if e.get("flags") or e.get("grasps")]
        if scored:
            lines += ["", "Whether grasps hold (flag outputs at 0.5 over foreground pixels; the decoded grasps judged by the labels' holds):", ""]
            for e in scored:
                shown = {**(e.get("flags") or {}), **(e.get("grasps") or {})}
                lines.append(f"* {e['data']}: " + ", ".join(f"{k} {x:.4g}" if isinstance(x, float) else f"{k} {x}" for k, x in shown.items()))
    if card.get("float16_vs_float32"):
        f = card["float16_vs_float32"]
        lines += ["", f"float16 weights against float32 on {f['scenes']} held-out scenes ({f['pixels']:,} foreground pixels): largest |Δ| "
                  + ", ".join(f"{k} {x:.3g}" for k, x in f["max_abs_foreground"].items()) + "; mean |Δ| "
                  + ", ".join(f"{k} {x:.3g}" for k, x in f["mean_abs_foreground"].items()) + "."]
    lines += ["", "## Commands", ""]
    for kind in ("generate", "train", "export"):
        for argv in card["commands"].get(kind, []):
            lines.append(f"    {' '.join(argv)}")
    if card.get("notes"):
        lines += ["", card["notes"]]
    return "\n".join(lines) + "\n"
