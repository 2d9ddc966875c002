"""PNG pictures of views for people (matplotlib, imported only when a picture is drawn)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from biggrasp.render.view import RenderedView


def _pyplot():
    """matplotlib.pyplot on the file-only Agg backend (no display needed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(plt, fig, axes, path: Path, title: str) -> Path:
    """Strip the ticks of `axes`, add the title, write the PNG and free the figure."""
    for ax in np.ravel(axes):
        ax.set_xticks([])
        ax.set_yticks([])
    if title:
        fig.suptitle(title)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def segmentation_rgb(object_ids: np.ndarray) -> np.ndarray:
    """(H, W) int ids -> (H, W, 3) uint8 colours; the table (0) is dark grey, objects get distinct hues."""
    import colorsys

    ids = np.asarray(object_ids)
    top = int(ids.max()) if ids.size else 0
    palette = np.zeros((top + 1, 3), dtype=np.uint8)
    palette[0] = (40, 40, 40)
    for k in range(1, top + 1):
        palette[k] = np.round(np.array(colorsys.hsv_to_rgb((k * 0.618034) % 1.0, 0.6, 0.95)) * 255)
    return palette[ids]


def save_view_png(view: RenderedView, path: str | Path, title: str = "") -> Path:
    """Depth, segmentation and normals of one view side by side."""
    plt = _pyplot()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(1, 3, figsize=(12, 4.4), constrained_layout=True)
    depth = np.where(view.depth > 0, view.depth, np.nan)
    im = axes[0].imshow(depth * 1000.0, cmap="viridis_r")
    fig.colorbar(im, ax=axes[0], shrink=0.8, label="depth (mm)")
    axes[0].set_title("depth")
    axes[1].imshow(segmentation_rgb(view.object_ids))
    axes[1].set_title(f"objects ({len(np.unique(view.object_ids[view.mask]))} visible)")
    axes[2].imshow(np.clip(view.normals * 0.5 + 0.5, 0.0, 1.0))
    axes[2].set_title("normals (world, rgb = xyz)")
    return _save(plt, fig, axes, path, title)


def save_grid_png(views: list[RenderedView], path: str | Path, titles: list[str]) -> Path:
    """Depth over segmentation for several views, one column each."""
    plt = _pyplot()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    n = len(views)
    fig, axes = plt.subplots(2, n, figsize=(3.2 * n, 6.4), squeeze=False, constrained_layout=True)
    for j, (view, title) in enumerate(zip(views, titles)):
        axes[0, j].imshow(np.where(view.depth > 0, view.depth, np.nan), cmap="viridis_r")
        axes[0, j].set_title(title, fontsize=9)
        axes[1, j].imshow(segmentation_rgb(view.object_ids))
        for ax in axes[:, j]:
            ax.set_xticks([])
            ax.set_yticks([])
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


HOLD_RGB = (0.15, 0.65, 0.25)
MISS_RGB = (0.80, 0.25, 0.20)
BACKGROUND = 0.92


def label_panels(labels) -> list[tuple[str, np.ndarray, dict]]:
    """The pictures of a gripper's maps as (title, image, imshow keywords), from their `MapSpec`s alone.

    Each declared map is drawn as its spec says: 'scalar' in its colour map over its display range,
    'rgb' as colour (display range mapped to 0..1), 'binary' green where 1 and red where 0 (with the share
    of 1s in the title), 'channels' one scalar panel per channel, 'none' not at all. Labels without specs
    (read from a dataset) draw every one-channel map over its own range. Outside the mask is blank.
    """
    mask = labels.mask
    panels: list[tuple[str, np.ndarray, dict]] = []
    specs = labels.specs
    if not specs:
        for name, data in labels.maps.items():
            if np.ndim(data) == 2:
                panels.append((name, np.where(mask, np.asarray(data, dtype=np.float32), np.nan), {"cmap": "inferno"}))
        return panels
    for name, spec in specs.items():
        data = np.asarray(labels.maps[name])
        unit = "" if spec.unit == "1" else f" ({spec.unit})"
        lo, hi = spec.display_range
        if spec.draw == "scalar":
            panels.append((f"{name}{unit}", np.where(mask, data.astype(np.float32), np.nan), {"cmap": spec.cmap, "vmin": lo, "vmax": hi}))
        elif spec.draw == "channels":
            for channel, label in zip(data, spec.channel_labels()):
                panels.append((f"{name}_{label}{unit}", np.where(mask, channel.astype(np.float32), np.nan), {"cmap": spec.cmap, "vmin": lo, "vmax": hi}))
        elif spec.draw == "rgb":
            rgb = np.clip((np.moveaxis(data.astype(np.float32), 0, -1) - lo) / (hi - lo), 0.0, 1.0)
            names = "".join(spec.channel_labels()) if spec.channel_names else "012"
            panels.append((f"{name} (rgb = {names})", np.where(mask[..., None], rgb, 1.0), {}))
        elif spec.draw == "binary":
            ones = data > 0.5
            rgb = np.full(mask.shape + (3,), BACKGROUND)
            rgb[mask & ones] = HOLD_RGB
            rgb[mask & ~ones] = MISS_RGB
            share = float(ones[mask].mean()) if mask.any() else 0.0
            panels.append((f"{name}: {100 * share:.0f} %", rgb, {}))
    return panels


def save_labels_png(view: RenderedView, labels, path: str | Path, title: str = "") -> Path:
    """The depth, then every map the gripper declares a picture for (`label_panels`), side by side."""
    plt = _pyplot()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    panels = [("depth (mm)", np.where(view.depth > 0, view.depth * 1000.0, np.nan), {"cmap": "viridis_r"}), *label_panels(labels)]
    fig, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels), 4.4), constrained_layout=True, squeeze=False)
    axes = axes[0]
    for ax, (name, data, style) in zip(axes, panels):
        im = ax.imshow(data, **style)
        if data.ndim == 2:
            fig.colorbar(im, ax=ax, shrink=0.8)
        ax.set_title(name)
    return _save(plt, fig, axes, path, title)


def save_side_by_side_png(view: RenderedView, labels_by_gripper: dict, path: str | Path, maps: tuple[str, ...] = ("quality", "holds"), title: str = "") -> Path:
    """One scene, several grippers: the depth, then per gripper (one row each) the named maps that it has,
    drawn as its specs say."""
    plt = _pyplot()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    rows = []
    for gripper, labels in labels_by_gripper.items():
        rows.append((gripper, label_panels(labels.select([m for m in maps if m in labels.maps]))))
    cols = 1 + max((len(p) for _, p in rows), default=0)
    fig, axes = plt.subplots(max(len(rows), 1), cols, figsize=(3.6 * cols, 3.6 * max(len(rows), 1)), constrained_layout=True, squeeze=False)
    depth = np.where(view.depth > 0, view.depth * 1000.0, np.nan)
    for r, (gripper, panels) in enumerate(rows):
        axes[r, 0].imshow(depth, cmap="viridis_r")
        axes[r, 0].set_title(f"{gripper}: depth (mm)", fontsize=9)
        for c, (name, data, style) in enumerate(panels, start=1):
            axes[r, c].imshow(data, **style)
            axes[r, c].set_title(f"{gripper}: {name}", fontsize=9)
        for c in range(1 + len(panels), cols):
            axes[r, c].axis("off")
    return _save(plt, fig, axes, path, title)
