"""What a dataset holds: counts, value histograms, disk size and a picture of random samples."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from biggrasp.data.layout import LABELS_DIR, read_layout
from biggrasp.data.manifest import finished_shards
from biggrasp.data.stores import DatasetReader, bytes_on_disk
from biggrasp.errors import BigGraspError, DatasetError
from biggrasp.maps import MapSpec

HISTOGRAM_BINS = 20


def declared_maps(registry, layout, gripper: str) -> dict[str, MapSpec] | None:
    """The `MapSpec`s gripper `gripper` declares for the spec the dataset stores, or None when the gripper is
    not registered here (its plugin is not installed) or its spec no longer validates."""
    try:
        definition = registry.gripper(gripper)
        return definition.maps(definition.spec_model.parse(layout.grippers[gripper].spec))
    except BigGraspError:
        return None


def histogram_plan(schemas, declared: dict[str, MapSpec] | None) -> dict[str, tuple[float, float] | None]:
    """Which stored maps get a histogram and its range: every one-channel map of floats; the declared display
    range, or None (the sampled values' own range) when the gripper's declarations are not available.
    Maps stored as flags (uint8, bool) get the share of pixels that are 1 instead."""
    plan = {}
    for name, schema in schemas.items():
        if schema.leading or schema.dtype not in ("float16", "float32"):
            continue
        spec = declared.get(name) if declared is not None else None
        plan[name] = spec.display_range if spec is not None else None
    return plan


def dataset_info(directory: str | Path, *, histogram_scenes: int = 200, seed: int = 0, registry=None) -> dict[str, Any]:
    """Counts of the whole dataset and value histograms of up to `histogram_scenes` random finished scenes.

    Returns a JSON-ready dict: layout summary, scenes (planned, finished), per gripper the grasps (labelled
    foreground pixels, counted over every finished scene), a histogram of each of its one-channel float maps
    over the declared display range (`histogram_plan`), the share of 1s of its flag maps and, for a gripper
    whose stored maps say whether a grasp lifts its object (``holds``, ``force_z``, ``quality``), the lift
    statistics of `biggrasp.label_stats` over the same sampled scenes (objects as the pixels see them); and
    the bytes of each store with bytes per finished scene. `registry` (default: the installed plugins)
    gives the grippers' map declarations.
    """
    from biggrasp.label_stats import stored_label_stats, summarize

    import zarr

    from biggrasp.plugin_manager import load_registry

    directory = Path(directory)
    layout = read_layout(directory)
    registry = registry if registry is not None else load_registry()
    shards = finished_shards(directory)
    finished = [i for s in shards for i in layout.shard_range(s)]
    grippers: dict[str, Any] = {}
    rng = np.random.default_rng(seed)
    sample = sorted(rng.choice(finished, size=min(histogram_scenes, len(finished)), replace=False).tolist()) if finished else []
    reader = DatasetReader(directory)
    for name in layout.grippers:
        store = f"{LABELS_DIR}/{name}.zarr/mask"
        grasps = 0
        try:
            mask = zarr.open_array(str(directory / store), mode="r")
            for s in shards:
                r = layout.shard_range(s)
                grasps += int(np.asarray(mask[r.start : r.stop]).sum())
        except Exception as err:  # noqa: BLE001 - zarr raises many types; all mean damaged data
            raise DatasetError(f"{directory}: {store} cannot be read ({type(err).__name__}: {err}); 'biggrasp dataset verify' names the damage") from None
        schemas = layout.grippers[name].maps
        declared = declared_maps(registry, layout, name)
        plan = histogram_plan(schemas, declared)
        flags = [m for m, schema in schemas.items() if not schema.leading and schema.dtype in ("uint8", "bool")]
        values: dict[str, list[np.ndarray]] = {m: [] for m in [*plan, *flags]}
        for i in sample:
            labels = reader.read_scene(i, grippers=[name]).labels[name]
            for map_name in values:
                values[map_name].append(np.asarray(labels.maps[map_name], dtype=np.float32)[labels.mask])
        histograms = {}
        for map_name, span in plan.items():
            data = np.concatenate(values[map_name]) if values[map_name] else np.zeros(0, np.float32)
            lo, hi = span if span is not None else (float(data.min(initial=0.0)), float(data.max(initial=1.0)))
            counts = np.histogram(data, bins=HISTOGRAM_BINS, range=(lo, hi if hi > lo else lo + 1.0))[0]
            histograms[map_name] = {"range": [lo, hi], "counts": counts.tolist(), "scenes": len(sample), "range_from": "declared" if span is not None else "data"}
        shares = {}
        for map_name in flags:
            data = np.concatenate(values[map_name]) if values[map_name] else np.zeros(0, np.float32)
            shares[map_name] = float((data > 0.5).mean()) if data.size else None
        lift = None
        if {"holds", "force_z", "quality"} <= set(layout.grippers[name].maps):
            rows = []
            for i in sample:
                record = reader.read_scene(i, grippers=[name])
                labels = record.labels[name]
                maps = {k: np.asarray(v, dtype=np.float32) for k, v in labels.maps.items()}
                rows += stored_label_stats(maps, labels.mask, record.object_ids.astype(np.int64), {o.id: o.mass_kg for o in record.document.objects})
            lift = {**summarize(rows), "scenes": len(sample)}
        grippers[name] = {"grasps": grasps, "plugin": layout.grippers[name].plugin, "plugin_version": layout.grippers[name].plugin_version,
                          "declared": declared is not None, "histograms": histograms, "shares": shares,
                          "lift": lift}
    sizes = bytes_on_disk(directory)
    return {
        "directory": str(directory),
        "format": layout.format,
        "image": [layout.height, layout.width],
        "scenes": layout.num_scenes,
        "finished_scenes": len(finished),
        "shards": layout.num_shards,
        "finished_shards": len(shards),
        "grippers": grippers,
        "bytes": sizes,
        "bytes_per_scene": {k: (v / len(finished) if finished else None) for k, v in sizes.items()},
    }


def save_samples_png(directory: str | Path, path: str | Path, *, count: int = 6, seed: int = 0, registry=None) -> Path:
    """A grid of random finished scenes: depth, then each gripper's quality (over its declared display range
    when its plugin is installed, else over each picture's own range), one row per scene."""
    from biggrasp.pictures import _pyplot
    from biggrasp.plugin_manager import load_registry

    directory, path = Path(directory), Path(path)
    layout = read_layout(directory)
    registry = registry if registry is not None else load_registry()
    spans = {}
    for name in layout.grippers:
        declared = declared_maps(registry, layout, name)
        spans[name] = declared["quality"].display_range if declared is not None and "quality" in declared else None
    finished = [i for s in finished_shards(directory) for i in layout.shard_range(s)]
    if not finished:
        raise DatasetError(f"{directory}: no finished scene to draw")
    rng = np.random.default_rng(seed)
    picks = sorted(rng.choice(finished, size=min(count, len(finished)), replace=False).tolist())
    reader = DatasetReader(directory)
    grippers = list(layout.grippers)
    plt = _pyplot()
    fig, axes = plt.subplots(len(picks), 1 + len(grippers), figsize=(3.2 * (1 + len(grippers)), 3.2 * len(picks)), squeeze=False, constrained_layout=True)
    for row, i in enumerate(picks):
        rec = reader.read_scene(i)
        axes[row, 0].imshow(np.where(rec.depth > 0, rec.depth, np.nan), cmap="viridis_r")
        axes[row, 0].set_title(f"scene {i}: depth", fontsize=9)
        for col, name in enumerate(grippers, start=1):
            labels = rec.labels[name]
            q = np.asarray(labels.maps.get("quality", labels.mask), dtype=np.float32)
            lo, hi = spans[name] if spans[name] is not None else (0.0, max(float(q.max()), 1e-6))
            axes[row, col].imshow(np.where(labels.mask, q, np.nan), cmap="inferno", vmin=lo, vmax=hi)
            axes[row, col].set_title(f"{name}: {'Q' if 'quality' in labels.maps else 'mask'}", fontsize=9)
        for ax in axes[row]:
            ax.set_xticks([])
            ax.set_yticks([])
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path
