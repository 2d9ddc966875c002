"""A short animation of each recorded pick attempt, drawn from the recorded robot and object poses.

One GIF per attempt, one frame per recorded pose sample (`biggrasp.record.pick_replay.PickAttempt.frames`),
two views side by side in the world frame (metres): from above (x, y) and from the side (x, z, looking along
+y). The table is a grey rectangle (top view) and a bar (side view); every object is the outline of its mesh's
convex hull projected on the view plane at its recorded pose, filled in its segmentation colour (the planned
object outlined in black); the arm is a line through its link origins (base, joints, flange, tool, TCP); the
grasp point O is a cross with its approach axis a short line out of it. The title says the round, the attempt
and its outcome; the caption of each frame its simulated time and stage.

A frame lasts as long as the simulated time between its sample and the next (the last one a second), so the
animation plays in real time. Records without pose samples (older ones) show the stage ends, objects only.
matplotlib (Agg) draws the frames and Pillow writes the GIF; both are imported here only.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from biggrasp.record.pick_replay import PickAttempt, PickRound

__all__ = ["ARM_CHAIN", "AnimationResult", "animate_attempt"]

ARM_CHAIN = tuple(f"iiwa_link_{k}" for k in range(8)) + ("iiwa_link_flange", "tool_tcp")
"""Robot links whose origins the arm's line joins, base to TCP."""
FIGURE_IN = (8.0, 4.0)  # inches; at DPI 80: 640 x 320 px
DPI = 80
PALETTE_COLOURS = 64  # flat colours and their anti-aliased edges
LAST_FRAME_MS = 1000  # the outcome stays on screen
MIN_FRAME_MS = 20  # GIF viewers play shorter frames slower
TOP_LIMITS = ((-0.72, 0.32), (-0.36, 0.36))  # x, y: the robot base at x = -0.6 and the s1 table
SIDE_LIMITS = ((-0.72, 0.32), (-0.04, 0.9))  # x, z: the arm stays below 0.9 m in its usual postures
APPROACH_DRAWN_M = 0.1  # length of the approach axis drawn from O


@dataclass(frozen=True)
class AnimationResult:
    """One written animation: its file, frame count and whether the arm could be drawn."""

    path: Path
    frames: int
    arm: bool


def _hull_vertices(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(K, 3) the vertices of the mesh's convex hull (all of them when the hull cannot be built)."""
    from scipy.spatial import ConvexHull, QhullError

    try:
        return vertices[ConvexHull(vertices).vertices]
    except (QhullError, ValueError):
        return vertices


def _outline(points: np.ndarray) -> np.ndarray:
    """(M, 2) the convex outline of (K, 2) points, counter-clockwise (the points when degenerate)."""
    from scipy.spatial import ConvexHull, QhullError

    try:
        return points[ConvexHull(points).vertices]
    except (QhullError, ValueError):
        return points


def _colour(object_id: int) -> tuple[float, float, float]:
    from biggrasp.pictures import segmentation_rgb

    return tuple(float(c) / 255.0 for c in segmentation_rgb(np.array([object_id]))[0])


def _durations_ms(times: list[float | None]) -> list[int]:
    if any(t is None for t in times) or len(times) < 2:
        return [500] * (len(times) - 1) + [LAST_FRAME_MS] if times else []
    gaps = np.diff(np.asarray(times, dtype=np.float64)) * 1000.0
    return [max(MIN_FRAME_MS, int(round(g))) for g in gaps] + [LAST_FRAME_MS]


def animate_attempt(pile: PickRound, attempt: PickAttempt, path: str | Path, table_size_m: float | None = None) -> AnimationResult:
    """Write the GIF of one attempt to `path`.

    Parameters
    ----------
    pile : the attempt's round (its object meshes).
    attempt : the attempt (its frames, grasp and outcome).
    path : the ``.gif`` to write (replaced).
    table_size_m : the table's side, metres (default: the round's document's, else 0.35).

    Raises
    ------
    ValueError
        The attempt has no frame to draw.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Polygon, Rectangle
    from PIL import Image

    frames = attempt.frames
    if not frames:
        raise ValueError(f"round {attempt.round} attempt {attempt.attempt}: no recorded poses to animate")
    path = Path(path)
    if table_size_m is None:
        table_size_m = float((pile.document or {}).get("table_size_m") or 0.35)
    half = table_size_m / 2.0
    hulls = {oid: _hull_vertices(o.vertices, o.faces) for oid, o in pile.objects.items()}
    outcome = attempt.outcome or {}
    target = int(outcome.get("object_id") or (outcome.get("grasp") or {}).get("object_id") or 0)
    arm = any(frame.links for frame in frames)

    fig, axes = plt.subplots(1, 2, figsize=FIGURE_IN, dpi=DPI)
    views = ((axes[0], (0, 1), TOP_LIMITS, "from above (x, y)"), (axes[1], (0, 2), SIDE_LIMITS, "from the side (x, z)"))
    polygons: dict[tuple[int, int], Polygon] = {}
    arm_lines = []
    grasp_artists = []
    for index, (ax, (i, j), limits, name) in enumerate(views):
        ax.set_xlim(*limits[0])
        ax.set_ylim(*limits[1])
        ax.set_aspect("equal")
        ax.set_title(name, fontsize=8)
        ax.tick_params(labelsize=6)
        if index == 0:
            ax.add_patch(Rectangle((-half, -half), 2 * half, 2 * half, color=(0.85, 0.85, 0.85), zorder=0))
        else:
            ax.add_patch(Rectangle((-half, -0.02), 2 * half, 0.02, color=(0.6, 0.6, 0.6), zorder=0))
        for oid in hulls:
            patch = Polygon(np.zeros((3, 2)), closed=True, facecolor=_colour(oid), edgecolor="black" if oid == target else "none",
                            linewidth=1.2, zorder=2, visible=False, animated=True)
            ax.add_patch(patch)
            polygons[(index, oid)] = patch
        (line,) = ax.plot([], [], "-o", color=(0.25, 0.3, 0.45), markersize=2.5, linewidth=2.0, zorder=3, animated=True)
        arm_lines.append(line)
        if attempt.grasp_T is not None:
            o, a = attempt.grasp_T[:3, 3], attempt.grasp_T[:3, 2]
            tip = o + APPROACH_DRAWN_M * a
            grasp_artists.append(ax.plot([o[i], tip[i]], [o[j], tip[j]], color=(0.85, 0.1, 0.1), linewidth=1.0, zorder=4, animated=True)[0])
            grasp_artists.append(ax.plot([o[i]], [o[j]], "x", color=(0.85, 0.1, 0.1), markersize=6, zorder=4, animated=True)[0])
    reason = outcome.get("reason", "outcome not recorded")
    detail = outcome.get("detail", "")
    fig.suptitle(f"round {attempt.round} attempt {attempt.attempt} ({attempt.gripper} / {attempt.planner}): {reason}"
                 + (f" - {detail}" if detail else ""), fontsize=8)
    caption = fig.text(0.5, 0.02, "", ha="center", fontsize=8, animated=True)
    if not arm:
        fig.text(0.99, 0.02, "arm not recorded", ha="right", fontsize=6, color="grey")
    fig.tight_layout(rect=(0, 0.05, 1, 0.93))
    # The axes, ticks, table and titles are drawn once; each frame draws only what moves on a copy of them.
    canvas = fig.canvas
    canvas.draw()
    background = canvas.copy_from_bbox(fig.bbox)

    images = []
    palette = None
    for k, frame in enumerate(frames):
        for (index, oid), patch in polygons.items():
            T = frame.objects.get(oid)
            if T is None:
                patch.set_visible(False)
                continue
            i, j = views[index][1]
            world = hulls[oid] @ T[:3, :3].T + T[:3, 3]
            patch.set_xy(_outline(world[:, [i, j]]))
            patch.set_visible(True)
        chain = np.array([frame.links[name][:3, 3] for name in ARM_CHAIN if name in frame.links]).reshape(-1, 3)
        for index, line in enumerate(arm_lines):
            i, j = views[index][1]
            line.set_data(chain[:, i], chain[:, j])
        when = "-" if frame.time_s is None else f"{frame.time_s:.2f} s"
        caption.set_text(f"t = {when}   stage: {frame.stage}   frame {k + 1} of {len(frames)}")
        canvas.restore_region(background)
        for index, ax in enumerate(axes):
            for (view, _), patch in polygons.items():
                if view == index:
                    ax.draw_artist(patch)
            ax.draw_artist(arm_lines[index])
        for artist in grasp_artists:
            artist.axes.draw_artist(artist)
        fig.draw_artist(caption)
        image = Image.fromarray(np.ascontiguousarray(np.asarray(canvas.buffer_rgba())[..., :3]))
        # one palette for every frame (the first frame's colours), so the GIF needs no per-frame palette search
        if palette is None:
            palette = image.quantize(colors=PALETTE_COLOURS, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE)
            images.append(palette)
        else:
            images.append(image.quantize(palette=palette, dither=Image.Dither.NONE))
    plt.close(fig)
    path.parent.mkdir(parents=True, exist_ok=True)
    images[0].save(path, save_all=True, append_images=images[1:], duration=_durations_ms([f.time_s for f in frames]), loop=0, disposal=1)
    return AnimationResult(path=path, frames=len(images), arm=arm)
