"""Pictures of a run record: one PNG per recorded image or map channel, a contact sheet, an animation per
recorded pick attempt and an index.

Every image is written at its recorded resolution (one PNG pixel per image pixel) with a stated colour scale:
depth in ``viridis_r`` over its own range of hits, masks in black and white, object ids in the segmentation
colours, label map channels over the display range and in the colour map their gripper's `MapSpec` declares
when that gripper is installed here (the spec recorded with the run, else the gripper's defaults), otherwise
over the channel's own min..max. A pick record (``pick``, ``compare --pick``) also gets one GIF per attempt
(`biggrasp.record.animate`). ``index.json`` lists every file with its step, topic and colour scale, and every
animation with its round, attempt, frames and outcome. matplotlib is imported only here.
"""

from __future__ import annotations

import json
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from biggrasp.record.replay import ImageStep, LabelStep, Replay, SceneStep, channel_names

__all__ = ["ExportResult", "Picture", "export_pictures", "PICK_TOPIC_PREFIX"]

PICK_TOPIC_PREFIX = "/pick/"
"""Topics of simulated pick attempts start with this."""
SHEET_ROWS = 24  # steps on the contact sheet
SHEET_COLUMNS = 8  # pictures per step on the contact sheet
BACKGROUND = (0.92, 0.92, 0.92, 1.0)  # outside a label mask, and depth without a hit
HOLD_RGB = (0.15, 0.65, 0.25)
MISS_RGB = (0.80, 0.25, 0.20)
SHEET_FIRST = ("quality", "holds", "sealed", "graspable")  # label channels a sheet row shows first


@dataclass(frozen=True)
class Picture:
    """One exported picture: an RGBA image and how it was coloured."""

    name: str
    step: int
    topic: str
    rgba: np.ndarray  # (H, W, 4) float in [0, 1]
    scale: dict[str, Any]


@dataclass
class ExportResult:
    """What `export_pictures` wrote.

    Attributes
    ----------
    files : list of Path
        One PNG per picture, in step order.
    sheet : Path or None
        The contact sheet (None when the record holds no image).
    index : Path
        ``index.json``.
    animations : list of Path
        One GIF per recorded pick attempt, in record order.
    notes : list of str
        What was not drawn and why (no pick attempts, maps without a picture, a gripper not installed).
    """

    files: list[Path] = field(default_factory=list)
    animations: list[Path] = field(default_factory=list)
    sheet: Path | None = None
    index: Path | None = None
    notes: list[str] = field(default_factory=list)


def _colormap(name: str):
    import matplotlib

    return matplotlib.colormaps[name].with_extremes(bad=BACKGROUND)


def _scalar(values: np.ndarray, valid: np.ndarray, cmap: str, lo: float | None = None, hi: float | None = None) -> tuple[np.ndarray, dict[str, Any]]:
    """`values` coloured over [lo, hi] (default: the min..max of the valid pixels); invalid pixels blank."""
    data = np.where(valid, values.astype(np.float64), np.nan)
    finite = data[np.isfinite(data)]
    source = "declared"
    if lo is None or hi is None:
        lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
        source = "min..max"
    if not hi > lo:
        lo, hi = lo - 0.5, hi + 0.5
    normed = (data - lo) / (hi - lo)
    rgba = _colormap(cmap)(np.ma.masked_invalid(np.clip(normed, 0.0, 1.0)))
    return rgba, {"colormap": cmap, "range": [lo, hi], "range_from": source}


def _binary(values: np.ndarray, valid: np.ndarray) -> tuple[np.ndarray, dict[str, Any]]:
    rgba = np.empty(values.shape + (4,))
    rgba[:] = BACKGROUND
    ones = values > 0.5
    rgba[valid & ones, :3] = HOLD_RGB
    rgba[valid & ~ones, :3] = MISS_RGB
    return rgba, {"colormap": "binary (green 1, red 0, grey outside the mask)"}


def _mask(mask: np.ndarray) -> tuple[np.ndarray, dict[str, Any]]:
    grey = np.where(mask, 1.0, 0.0)
    return np.dstack([grey, grey, grey, np.ones_like(grey)]), {"colormap": "mask (white 1, black 0)"}


def _ids(ids: np.ndarray) -> tuple[np.ndarray, dict[str, Any]]:
    from biggrasp.pictures import segmentation_rgb

    rgb = segmentation_rgb(ids.astype(np.int64)) / 255.0
    return np.dstack([rgb, np.ones(ids.shape)]), {"colormap": "segmentation (grey the table, a hue per object id)"}


def _scene_pictures(step: SceneStep, index: int) -> list[Picture]:
    pictures = []
    for name, image in step.images.items():
        topic = f"/camera/{name}"
        if image.dtype == bool:
            rgba, scale = _mask(image)
        elif name == "object_ids":
            rgba, scale = _ids(image)
        elif image.ndim == 2 and image.dtype.kind == "f":  # depth and noisy depth, metres
            rgba, scale = _scalar(image, np.isfinite(image) & (image > 0), "viridis_r")
            scale["unit"] = "m"
        elif image.ndim == 3:
            rgba, scale = np.dstack([image / 255.0, np.ones(image.shape[:2])]), {"colormap": "rgb"}
        else:
            rgba, scale = _scalar(image, np.ones(image.shape, bool), "gray")
        pictures.append(Picture(f"camera_{name}", index, topic, rgba, scale))
    return pictures


def _channel_specs(gripper: str, specs: Mapping[str, Any] | None) -> dict[str, tuple[str, Any]]:
    """recorded channel name -> (map name, MapSpec)."""
    table: dict[str, tuple[str, Any]] = {}
    for name, spec in (specs or {}).items():
        for channel in channel_names(name, spec):
            table[channel] = (name, spec)
    return table


def _label_pictures(step: LabelStep, index: int, specs: Mapping[str, Any] | None, notes: set[str]) -> list[Picture]:
    mask = step.mask if step.mask is not None else np.ones(next(iter(step.channels.values())).shape, bool) if step.channels else None
    pictures = []
    base = f"labels_{step.gripper}"
    if step.mask is not None:
        rgba, scale = _mask(step.mask)
        pictures.append(Picture(f"{base}_mask", index, f"/labels/{step.gripper}/mask", rgba, scale))
    declared = _channel_specs(step.gripper, specs)
    for channel, values in step.channels.items():
        topic = f"/labels/{step.gripper}/{channel}"
        found = declared.get(channel)
        if found is None:
            if specs is not None:
                notes.add(f"{step.gripper}: channel {channel!r} is not declared by the installed gripper; drawn over its min..max")
            rgba, scale = _scalar(values, mask, "inferno")
        else:
            map_name, spec = found
            if spec.draw == "none":
                notes.add(f"{step.gripper}: map {map_name!r} declares no picture (draw 'none'); not drawn")
                continue
            lo, hi = spec.display_range
            if spec.draw == "binary":
                rgba, scale = _binary(values, mask)
            else:
                rgba, scale = _scalar(values, mask, spec.cmap, lo, hi)
            scale["unit"] = spec.unit
            scale["map"] = map_name
        pictures.append(Picture(f"{base}_{channel}", index, topic, rgba, scale))
    return pictures


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name).strip("_") or "image"


def _sheet(rows: list[list[Picture]], total_steps: int, path: Path, title: str) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    shown = rows[:SHEET_ROWS]
    step_title = lambda p: f"#{p.step} {p.topic.rsplit('/', 2)[-2]}/{p.topic.rsplit('/', 1)[-1]}"  # noqa: E731
    if all(len(r) == 1 for r in shown):
        # one picture a step (a pick record's camera views): the steps wrap into rows of SHEET_COLUMNS
        flat = [r[0] for r in shown]
        grid = [[(p, step_title(p)) for p in flat[i:i + SHEET_COLUMNS]] for i in range(0, len(flat), SHEET_COLUMNS)]
    else:  # a row per step, its first picture titled with the step
        grid = [[(p, step_title(p) if c == 0 else p.topic.rsplit("/", 1)[-1]) for c, p in enumerate(r[:SHEET_COLUMNS])] for r in shown]
    cols = max(len(r) for r in grid)
    fig, axes = plt.subplots(len(grid), cols, figsize=(1.9 * cols, 2.05 * len(grid) + 0.4), squeeze=False)
    for r, cells in enumerate(grid):
        for c in range(cols):
            ax = axes[r, c]
            ax.set_xticks([])
            ax.set_yticks([])
            if c >= len(cells):
                ax.axis("off")
                continue
            picture, label = cells[c]
            ax.imshow(picture.rgba, interpolation="nearest")
            ax.set_title(label, fontsize=7)
    more = f" (first {SHEET_ROWS} of {len(rows)} steps with pictures)" if len(rows) > SHEET_ROWS else ""
    fig.suptitle(title + more, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path


def _sheet_order(pictures: list[Picture]) -> list[Picture]:
    """A label step's pictures with the most telling channels first (mask, then `SHEET_FIRST`)."""
    def rank(p: Picture) -> int:
        last = p.topic.rsplit("/", 1)[-1]
        if last == "mask":
            return 0
        return 1 + SHEET_FIRST.index(last) if last in SHEET_FIRST else 1 + len(SHEET_FIRST)

    return sorted(pictures, key=rank)


def export_pictures(
    replay: Replay,
    out_dir: str | Path,
    *,
    specs_of: Callable[[str], Mapping[str, Any] | None] | None = None,
) -> ExportResult:
    """Write a PNG per recorded image and map channel, ``contact_sheet.png`` and ``index.json`` to `out_dir`.

    Parameters
    ----------
    replay : Replay
    out_dir : str or Path
        Created if missing; files ``NNNN_<topic>.png`` (NNNN the step number) are replaced.
    specs_of : callable, optional
        gripper name -> its map specs (name -> `MapSpec`), or None when it is not installed. Default: the
        installed grippers (`biggrasp.plugin_manager.load_registry`), each with the spec recorded in the run's
        config (``label``: ``spec``; ``demo``: ``grippers.<name>``), else its default spec.
    """
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.image import imsave

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    specs_of = specs_of or installed_specs(replay.summary.config)
    result = ExportResult()
    notes: set[str] = set()
    cache: dict[str, Mapping[str, Any] | None] = {}
    rows: list[list[Picture]] = []
    entries: list[dict[str, Any]] = []
    steps = 0
    for index, step in enumerate(replay.steps()):
        steps = index + 1
        if isinstance(step, SceneStep):
            pictures = _scene_pictures(step, index)
        elif isinstance(step, LabelStep):
            if step.gripper not in cache:
                cache[step.gripper] = specs_of(step.gripper)
                if cache[step.gripper] is None:
                    notes.add(f"gripper {step.gripper!r} is not installed here: its maps are drawn over their own min..max")
            pictures = _label_pictures(step, index, cache[step.gripper], notes)
        elif isinstance(step, ImageStep):
            image = step.image
            if image.ndim == 3:
                rgba, scale = np.dstack([image / 255.0, np.ones(image.shape[:2])]), {"colormap": "rgb"}
            else:
                rgba, scale = _scalar(image, np.isfinite(image) if image.dtype.kind == "f" else np.ones(image.shape, bool), "gray")
            pictures = [Picture(_safe(step.topic), index, step.topic, rgba, scale)]
        else:
            continue
        for picture in pictures:
            path = out / f"{index:04d}_{_safe(picture.name)}.png"
            imsave(path, np.clip(picture.rgba, 0.0, 1.0))
            result.files.append(path)
            entries.append({"file": path.name, "step": index, "time_ns": step.time_ns, "topic": picture.topic,
                            "shape": list(picture.rgba.shape[:2]), **picture.scale})
        if pictures:
            rows.append(_sheet_order(pictures) if isinstance(step, LabelStep) else pictures)
    if rows:
        title = f"{replay.path.name}: {replay.summary.command or 'unknown command'}"
        result.sheet = _sheet(rows, steps, out / "contact_sheet.png", title)
    animations: list[dict[str, Any]] = []
    if any(t.topic.startswith(PICK_TOPIC_PREFIX) for t in replay.summary.topics):
        animations = _animations(replay, out, result, notes)
    else:
        notes.add("no pick attempts in this record: no animation")
    if not rows:
        notes.add("the record holds no image")
    result.notes = sorted(notes)
    result.index = out / "index.json"
    result.index.write_text(json.dumps({"record": str(replay.path), "pictures": entries, "contact_sheet": result.sheet.name if result.sheet else None,
                                        "animations": animations, "notes": result.notes}, indent=1))
    return result


def _animations(replay: Replay, out: Path, result: ExportResult, notes: set[str]) -> list[dict[str, Any]]:
    """A GIF per recorded attempt (`biggrasp.record.animate.animate_attempt`); their index entries."""
    from biggrasp.record.animate import animate_attempt
    from biggrasp.record.pick_replay import pick_rounds

    entries = []
    for pile in pick_rounds(replay):
        for attempt in pile.attempts:
            if not attempt.frames:
                notes.add(f"round {pile.round} attempt {attempt.attempt} of {pile.gripper} / {pile.planner}: no recorded poses, no animation")
                continue
            name = _safe(f"pick_{pile.gripper}_{pile.planner}_round_{pile.round:04d}_attempt_{attempt.attempt:02d}") + ".gif"
            drawn = animate_attempt(pile, attempt, out / name)
            result.animations.append(drawn.path)
            if not drawn.arm:
                notes.add("the record holds no robot link poses (written before pose samples were recorded): animations show the objects only")
            entries.append({"file": name, "gripper": pile.gripper, "planner": pile.planner, "round": pile.round, "seed": pile.seed,
                            "attempt": attempt.attempt, "frames": drawn.frames, "reason": (attempt.outcome or {}).get("reason")})
    if not entries:
        notes.add("the record's pick topics hold no complete attempt: no animation")
    return entries


def installed_specs(config: Mapping[str, Any]) -> Callable[[str], Mapping[str, Any] | None]:
    """gripper name -> the map specs of the installed gripper with the spec `config` (a run's config) holds for
    it, its defaults when the config holds none or one this version does not accept; None when not installed."""
    from biggrasp.errors import BigGraspError
    from biggrasp.plugin_manager import load_registry

    registry = load_registry()

    def specs(gripper: str) -> Mapping[str, Any] | None:
        if gripper not in registry.grippers:
            return None
        definition = registry.gripper(gripper)
        recorded = None
        if config.get("gripper") == gripper and isinstance(config.get("spec"), dict):
            recorded = config["spec"]
        elif isinstance(config.get("grippers"), dict) and isinstance(config["grippers"].get(gripper), dict):
            recorded = config["grippers"][gripper]
        try:
            spec = definition.spec_model.parse(recorded) if recorded is not None else definition.spec_model()
        except BigGraspError:
            spec = definition.spec_model()
        return definition.maps(spec)

    return specs
