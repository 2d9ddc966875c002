"""``biggrasp evaluate``: a checkpoint's prediction errors over foreground pixels (eq. 25) on datasets, beside
the paper's Table II, and a picture like its Fig. 8 (labels, predictions and per-pixel errors)."""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import ConcatDataset

from biggrasp.data.layout import read_layout
from biggrasp.errors import DatasetError
from biggrasp.files import check_apart
from biggrasp.network.checkpoint import load_model, read_description, resolve_checkpoint
from biggrasp.network.data import constant_prediction, make_loader, to_device
from biggrasp.network.metrics import PAPER_TABLE_II, ErrorMeter, FlagMeter, TopGraspMeter
from biggrasp.network.train import _autocast, _resolve_device

FIGURE_SCENES = 3
TOP_GRASPS = 5  # the decoded grasps per scene whose holding `TopGraspMeter` checks (``top5_holds``)


def dataset_scenario(layout) -> str | None:
    """The paper scenario (s1, s2, s3) whose table, object count and image size the dataset's pipeline has."""
    from biggrasp.scene.scenarios import SCENARIOS

    clutter = layout.pipeline.get("clutter", {})
    for name, sc in SCENARIOS.items():
        if (layout.width, layout.height) == (sc.camera.width_px, sc.camera.height_px) \
                and math.isclose(clutter.get("table_size_m", -1.0), sc.clutter.table_size_m) \
                and clutter.get("max_objects") == sc.clutter.max_objects:
            return name
    return None


def _check_maps(layout, root: Path, model) -> dict[str, str]:
    if model.gripper not in layout.grippers:
        raise DatasetError(f"{root}: the checkpoint is for gripper {model.gripper!r}; this dataset has {', '.join(sorted(layout.grippers))}")
    entry = layout.grippers[model.gripper]
    missing = [o.map for o in model.head.outputs if o.map not in entry.maps]
    if missing:
        raise DatasetError(f"{root}: the {model.gripper!r} labels lack map {', '.join(map(repr, missing))} that the checkpoint predicts")
    s = model.config.stride
    if layout.height % s or layout.width % s:
        raise DatasetError(f"{root}: images of {layout.height} x {layout.width} px; the network needs multiples of {s}")
    return {name: schema.unit for name, schema in entry.maps.items()}


def evaluate_dataset(model, root: Path, *, training: dict[str, Any], split: str, max_scenes: int | None, batch: int,
                     device: torch.device, workers: int) -> tuple[dict[str, Any], list[dict[str, np.ndarray]]]:
    """Eq. 25 errors of `model` on one dataset's scenes (and those of predicting the training means), its
    flag outputs' scores (`FlagMeter`, e.g. the chameleon's ``holds``), whether the grasps its decoding picks
    hold by the labels (`TopGraspMeter`, where the decoding names a ``holds_map`` the dataset stores), and
    the first scenes' arrays for the figure."""
    from biggrasp.data.torch_dataset import GraspDataset

    layout = read_layout(root)
    units = _check_maps(layout, root, model)
    config = training.get("config", {})
    maps = [o.map for o in model.head.outputs]
    holds_map = model.head.decoding.holds_map
    judge_grasps = holds_map is not None and holds_map in layout.grippers[model.gripper].maps
    if judge_grasps and holds_map not in maps:
        maps.append(holds_map)  # the labels that judge the decoded grasps, also for a head that does not predict it
    options = {"test_fraction": config.get("test_fraction", 0.1), "split_seed": config.get("split_seed", 0), "noise_seed": config.get("seed", 0), "maps": maps}
    if split == "test":
        dataset = GraspDataset(root, model.gripper, split="test", **options)
    else:
        parts = []
        for name in ("train", "test"):
            try:
                parts.append(GraspDataset(root, model.gripper, split=name, **options))
            except DatasetError:
                continue  # one split can be empty in a tiny dataset
        if not parts:
            raise DatasetError(f"{root}: no finished scene to evaluate")
        dataset = ConcatDataset(parts)
    n = len(dataset) if max_scenes is None else min(max_scenes, len(dataset))
    batches = [list(range(i, min(i + batch, n))) for i in range(0, n, batch)]
    meter = ErrorMeter(model.head, units)
    flags = FlagMeter(model.head)
    grasps = TopGraspMeter(model.head.decoding, top=TOP_GRASPS) if judge_grasps else None
    # the same errors where the quality label is above 0 (a grasp there has some quality): what a planner reads
    quality_map = model.head.decoding.quality_map
    graspable = ErrorMeter(model.head, units, positive_map=quality_map) if quality_map in maps else None
    baseline = ErrorMeter(model.head, units) if training.get("train_means") else None
    baseline_graspable = ErrorMeter(model.head, units, positive_map=quality_map) if baseline is not None and graspable is not None else None
    baseline_flags = FlagMeter(model.head) if baseline is not None else None
    kept: list[dict[str, np.ndarray]] = []
    cuda = device.type == "cuda"
    t0 = time.perf_counter()
    with torch.no_grad():
        for b in make_loader(dataset, batches, workers=workers, pin_memory=cuda):
            b = to_device(b, device, channels_last=cuda)
            with _autocast(device, cuda):
                outputs = model(b["depth"])
            outputs = {k: v.float() for k, v in outputs.items()}
            per_pixel = meter.add(outputs, b)
            if graspable is not None:
                graspable.add(outputs, b)
            flags.add(outputs, b)
            if grasps is not None:
                grasps.add(outputs, b)
            if baseline is not None:
                constant = constant_prediction(model.head, training["train_means"], b["depth"].cpu())
                on_cpu = {k: v.cpu() for k, v in b.items()}
                baseline.add(constant, on_cpu)
                baseline_flags.add(constant, on_cpu)
                if baseline_graspable is not None:
                    baseline_graspable.add(constant, on_cpu)
            for i in range(min(FIGURE_SCENES - len(kept), len(b["depth"]))):
                entry = {"scene": int(b["scene"][i]), "depth": b["depth"][i, 0].cpu().numpy(), "mask": b["mask"][i].cpu().numpy()}
                for o in model.head.outputs:
                    entry[f"{o.map}/label"] = b[o.map][i].float().cpu().numpy()
                    entry[f"{o.map}/pred"] = outputs[o.map][i].cpu().numpy().squeeze(0) if o.channels == 1 else outputs[o.map][i].cpu().numpy()
                    entry[f"{o.map}/error"] = per_pixel[o.map][i].cpu().numpy()
                kept.append(entry)
    errors = meter.means()
    flag_scores = flags.means()
    result = {
        "data": str(root), "scenario": dataset_scenario(layout), "split": split, "scenes": n, "pixels": meter.count,
        "image": [layout.height, layout.width], "seconds": time.perf_counter() - t0, "errors": errors, "error_keys": meter.keys,
        "baseline_errors": baseline.means() if baseline is not None else None,
        "graspable_pixels": graspable.count if graspable is not None else None,
        "errors_graspable": graspable.means() if graspable is not None else None,
        "baseline_errors_graspable": baseline_graspable.means() if baseline_graspable is not None else None,
        "flags": flag_scores, "baseline_flags": baseline_flags.means() if baseline_flags is not None else None,
        "grasps": grasps.means() if grasps is not None else None, **errors, **flag_scores,
    }
    return result, kept


def default_record(checkpoint: Path) -> Path:
    """Where `evaluate` writes its MCAP record when none is named: beside `checkpoint`, except for a shipped
    model (one in the package's models folder or in ``$BIGGRASP_MODELS_DIR``), whose record goes into the
    current directory, so that evaluating a shipped model never writes into the installed package."""
    from biggrasp.models import MODELS_DIR, models_dir

    name = f"evaluate-{checkpoint.stem}.mcap"
    if checkpoint.resolve().parent in {MODELS_DIR.resolve(), models_dir().resolve()}:
        return Path.cwd() / name
    return checkpoint.with_name(name)


def evaluate_datasets(data: Sequence[Path], checkpoint: Path, *, split: str = "test", max_scenes: int | None = None, batch: int = 8,
                      device: str = "cpu", workers: int = 2, png: Path | None = None, record: Path | None = None,
                      argv: list[str] | None = None) -> dict[str, Any]:
    """Evaluate a checkpoint on each dataset; returns {"checkpoint", "gripper", "datasets": [...], "scenarios":
    {s1: errors, ...}, "paper_table_ii", "record"} and writes the record (and `png`). A record or `png` inside
    one of the dataset folders is refused (ConfigError) before any work."""
    from biggrasp.record import Recorder

    path = resolve_checkpoint(checkpoint)
    record_what = "--record" if record is not None else "the run record (its default place)"
    record = record or default_record(path)
    for root in data:  # a dataset folder holds the dataset's own files only
        check_apart(record, record_what, root, "the dataset folder --data", "evaluate writes nothing into a dataset; name --record outside it")
        if png is not None:
            check_apart(png, "--png", root, "the dataset folder --data", "evaluate writes nothing into a dataset; name --png outside it")
    document = read_description(path)
    torch_device = _resolve_device(device)
    model = load_model(path).to(torch_device)
    if torch_device.type == "cuda":
        model = model.to(memory_format=torch.channels_last)
    training = document.get("training", {})
    config = {"checkpoint": str(path), "data": [str(d) for d in data], "split": split, "max_scenes": max_scenes, "batch": batch, "device": str(torch_device)}
    results, figures = [], []
    with Recorder(record, command="evaluate", config=config, seed=training.get("config", {}).get("seed"), argv=argv if argv is not None else sys.argv) as rec:
        for root in data:
            root = Path(root)
            result, kept = evaluate_dataset(model, root, training=training, split=split, max_scenes=max_scenes, batch=batch,
                                            device=torch_device, workers=workers)
            results.append(result)
            figures.append((result, kept))
            rec.log_json("/evaluate/result", result, schema_name="biggrasp.EvaluateResult")
        summary = {
            "checkpoint": str(path), "gripper": model.gripper, "datasets": results,
            "scenarios": {r["scenario"]: r["errors"] for r in results if r["scenario"]},
            "paper_table_ii": PAPER_TABLE_II, "record": str(record),
        }
        if png is not None:
            save_figure(png, figures, model)
            summary["png"] = str(png)
    return summary


def table_rows(result: dict[str, Any]) -> tuple[list[str], list[list[str]]]:
    """Header and rows of the printed table: per error (eq. 25; again over the pixels whose quality label is
    above 0), flag score and decoded-grasp holding share,
    this model, the training-mean prediction and the paper's BIG-Net II and I (Table II, errors only) for each
    dataset's scenario."""
    header = ["metric"]
    for r in result["datasets"]:
        tag = r["scenario"] or Path(r["data"]).name
        header += [f"this model ({tag})", f"training means ({tag})", f"paper BIG-Net II ({tag})", f"paper BIG-Net I ({tag})"]
    sections = (("errors", "baseline_errors"), ("errors_graspable", "baseline_errors_graspable"), ("flags", "baseline_flags"), ("grasps", None))
    keys: list[tuple[str, str | None, str]] = []
    for r in result["datasets"]:
        for section, baseline in sections:
            for k in r.get(section) or {}:
                shown = not (k.endswith("_label_share") or k.startswith("scenes"))  # counts, not scores
                if shown and (section, baseline, k) not in keys:
                    keys.append((section, baseline, k))

    def fmt(value) -> str:
        return "-" if value is None or (isinstance(value, float) and math.isnan(value)) else f"{value:.4g}"

    rows = []
    for section, baseline, key in keys:
        paper = section == "errors"  # the paper's errors are over all foreground pixels
        row = [key if section != "errors_graspable" else f"{key}, quality label > 0"]
        for r in result["datasets"]:
            sc = r["scenario"]
            row += [fmt((r.get(section) or {}).get(key)), fmt((r.get(baseline) or {}).get(key) if baseline else None),
                    fmt(PAPER_TABLE_II["BIG-Net II"].get(sc, {}).get(key) if paper else None),
                    fmt(PAPER_TABLE_II["BIG-Net I"].get(sc, {}).get(key) if paper else None)]
        rows.append(row)
    return header, rows


def error_region(output, entry: dict[str, np.ndarray]) -> np.ndarray:
    """(H, W) bool: the pixels of a figure `entry` whose error the figure shows for `output` (a `HeadOutput`):
    where its loss is taken, the foreground or, with a ``loss_where`` map, the foreground pixels whose label of
    that map is above 0 (elsewhere such an output was never trained, and its labels are defaults)."""
    mask = np.asarray(entry["mask"], dtype=bool)
    if output.loss_where is None:
        return mask
    label = np.asarray(entry[f"{output.loss_where}/label"], dtype=np.float32).reshape(mask.shape)
    return mask & (label > 0)


def save_figure(path: Path, figures: list[tuple[dict[str, Any], list[dict[str, np.ndarray]]]], model) -> Path:
    """Like the paper's Fig. 8: per scene a row of depth, then for each output its label, prediction and
    per-pixel error (eq. 25) where its loss is taken (`error_region`)."""
    from biggrasp.pictures import _pyplot

    plt = _pyplot()
    rows = [(r, e) for r, kept in figures for e in kept]
    outputs = list(model.head.outputs)
    cols = 1 + 3 * len(outputs)
    fig, axes = plt.subplots(max(len(rows), 1), cols, figsize=(2.1 * cols, 2.2 * max(len(rows), 1)), squeeze=False)
    for row, (result, entry) in enumerate(rows):
        mask = entry["mask"]
        ax = axes[row, 0]
        depth = np.where(entry["depth"] > 0, entry["depth"], np.nan)
        ax.imshow(depth, cmap="gray_r")
        ax.set_title(f"{result['scenario'] or Path(result['data']).name} scene {entry['scene']}", fontsize=7)
        for k, o in enumerate(outputs):
            key = result["error_keys"][o.map]
            for j, kind in enumerate(("label", "pred", "error")):
                ax = axes[row, 1 + 3 * k + j]
                data = np.asarray(entry[f"{o.map}/{kind}"], dtype=np.float32)
                if kind == "error":
                    where = error_region(o, entry)
                    ax.imshow(np.where(where, data, np.nan), cmap="viridis")
                    region = "" if o.loss_where is None else f", {o.loss_where} > 0"
                    ax.set_title(f"{key} mean {float(data[where].mean()) if where.any() else float('nan'):.3g}{region}", fontsize=7)
                elif data.ndim == 3 and data.shape[0] == 3:
                    rgb = np.clip((np.moveaxis(data, 0, -1) / o.scale + 1.0) / 2.0, 0.0, 1.0)
                    ax.imshow(np.where(mask[..., None], rgb, 1.0))
                    ax.set_title(f"{o.map} {kind}", fontsize=7)
                else:
                    plane = data if data.ndim == 2 else data[0]
                    lo = -o.scale if o.activation == "tanh" else 0.0
                    ax.imshow(np.where(mask, plane, np.nan), cmap="inferno", vmin=lo, vmax=o.scale)
                    ax.set_title(f"{o.map} {kind}", fontsize=7)
    for ax in axes.ravel():
        ax.set_axis_off()
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
