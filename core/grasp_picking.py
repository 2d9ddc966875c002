"""Ranked grasps from per-pixel maps: GG-CNN's grasp-picking procedure, for any gripper's head.

The quality map is smoothed with a Gaussian (``scipy.ndimage.gaussian_filter``), its local maxima inside
the mask above the threshold are the candidates (a pixel equal to the maximum of its
(2 min_distance + 1)² neighbourhood, as ``skimage.feature.peak_local_max`` finds them), best first; each
is posed at its pixel's surface point with the approach and yaw the `GraspDecoding` names.

Two refinements a decoding may declare: a ``holds_map`` (pixels the maps flag as not holding, below 0.5,
are never proposed; used where the maps carry it: the labels' 0/1 flag, or a network's predicted
probability) and ``prefer_top_layer`` (the caller passes the
top-layer objects' pixels, `biggrasp.layers.top_layer_mask`, as `preferred`: their peaks are ranked before
any other, each group found on its own pixels so that a covered neighbour's higher peak cannot hide a
top-layer one).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from biggrasp.grasps import GraspPoses
from biggrasp.heads import GraspDecoding
from biggrasp.render.view import RenderedView


@dataclass(frozen=True)
class RankedGrasps:
    """Grasps picked from maps, best first.

    Attributes
    ----------
    poses : (G) world grasp poses.
    pixels : (G, 2) int (u, v) image positions.
    scores : (G,) float32, the smoothed quality at each peak.
    quality : (G,) float32, the unsmoothed quality map there.
    width_m : (G,) float32 opening widths, or None when the decoding names no width map.
    """

    poses: GraspPoses
    pixels: np.ndarray
    scores: np.ndarray
    quality: np.ndarray
    width_m: np.ndarray | None


def quality_peaks(quality: np.ndarray, mask: np.ndarray, decoding: GraspDecoding) -> tuple[np.ndarray, np.ndarray]:
    """(v, u) pixel indices of the peaks, best first, and the smoothed map: ((G, 2) int, (H, W) float32)."""
    from scipy.ndimage import gaussian_filter, maximum_filter

    q = np.where(mask, np.asarray(quality, dtype=np.float32), np.float32(0))
    smooth = gaussian_filter(q, decoding.smoothing_sigma_px) if decoding.smoothing_sigma_px > 0 else q
    smooth = smooth.astype(np.float32)
    size = 2 * decoding.min_distance_px + 1
    peaks = (smooth == maximum_filter(smooth, size=size, mode="constant", cval=-np.inf)) & mask & (smooth >= decoding.threshold)
    vs, us = np.nonzero(peaks)
    order = np.lexsort((us, vs, -smooth[vs, us]))  # best first; ties in row-major order
    picked = np.stack([vs[order], us[order]], axis=-1)[: decoding.max_grasps]
    return picked, smooth


def holding_mask(maps: Mapping[str, np.ndarray], mask: np.ndarray, decoding: GraspDecoding) -> np.ndarray:
    """(H, W) bool: `mask` less the pixels the decoding's ``holds_map`` flags as not holding (< 0.5); `mask`
    itself when the decoding names no such map or the maps do not carry it."""
    name = decoding.holds_map
    if name is None or name not in maps:
        return np.asarray(mask, dtype=bool)
    return np.asarray(mask, dtype=bool) & (np.asarray(maps[name]) >= 0.5)


def ranked_pixels(maps: Mapping[str, np.ndarray], mask: np.ndarray, decoding: GraspDecoding,
                  preferred: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The pixels `pick_grasps` poses, best first, and their smoothed quality: ((G, 2) int (v, u), (G,) float32).

    Candidates are the pixels of `mask` that hold (`holding_mask`); with `preferred` ((H, W) bool) the peaks
    among the preferred candidates come first, then those among the others, each group best first."""
    allowed = holding_mask(maps, mask, decoding)
    groups = [allowed] if preferred is None else [allowed & preferred, allowed & ~np.asarray(preferred, dtype=bool)]
    picks, scores = [], []
    for group in groups:
        picked, smooth = quality_peaks(maps[decoding.quality_map], group, decoding)
        picks.append(picked)
        scores.append(smooth[picked[:, 0], picked[:, 1]])
    picked = np.concatenate(picks)[: decoding.max_grasps]
    return picked, np.concatenate(scores)[: decoding.max_grasps].astype(np.float32)


def pick_grasps(maps: Mapping[str, np.ndarray], mask: np.ndarray, view: RenderedView, decoding: GraspDecoding,
                preferred: np.ndarray | None = None) -> RankedGrasps:
    """Ranked grasp poses from `maps` (label or predicted) over `view`.

    The pixels are `ranked_pixels`' (`preferred`: e.g. the top-layer objects' pixels). The position is the
    pixel's surface point (`RenderedView.points_world`); the approach is world +z or the unit vector of the
    approach map at the pixel, turned over where it points down (a_z < 0: labels never do, an untrained
    network's prediction may; the contact models evaluate approaches from above only); the yaw about it is atan2(sin 2φ, cos 2φ) / 2 from the angle maps (0 without
    them).
    """
    picked, score = ranked_pixels(maps, mask, decoding, preferred)
    vs, us = picked[:, 0], picked[:, 1]
    points = view.points_world()[vs, us]
    if decoding.approach == "map":
        axes = np.asarray(maps[decoding.approach_map], dtype=np.float64)[:, vs, us].T
        axes = axes / np.maximum(np.linalg.norm(axes, axis=1), 1e-12)[:, None]
        axes = np.where(axes[:, 2:3] < 0.0, -axes, axes)  # a predicted axis pointing down is turned up: grippers come from above
    else:
        axes = np.tile([0.0, 0.0, 1.0], (len(vs), 1))
    yaw = None
    if decoding.angle_maps is not None:
        cos2, sin2 = (np.asarray(maps[name], dtype=np.float64)[vs, us] for name in decoding.angle_maps)
        yaw = 0.5 * np.arctan2(sin2, cos2)
    width = None if decoding.width_map is None else np.asarray(maps[decoding.width_map], dtype=np.float32)[vs, us]
    return RankedGrasps(
        poses=GraspPoses.from_approach(points, axes, yaw),
        pixels=np.stack([us, vs], axis=-1).astype(np.int64),
        scores=score,
        quality=np.asarray(maps[decoding.quality_map], dtype=np.float32)[vs, us],
        width_m=width,
    )
