"""The NumPy/SciPy reference of the grasp decoding's ranking (`biggrasp.grasp_picking`), for tests and
benchmarks only: what the decoding computed before it ran in torch on the maps' device.

The quality map, zero outside the candidate pixels, smoothed by ``scipy.ndimage.gaussian_filter``; its
peaks are the candidates equal to the maximum of their (2 min_distance + 1)² neighbourhood
(``maximum_filter``, as ``skimage.feature.peak_local_max`` finds them) and at least the threshold, best
first, ties in row-major order. The posing of the picked pixels is the decoding's own
(`biggrasp.grasp_picking.poses_at`), so a comparison of the two tells the ranking apart and nothing else.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from biggrasp.grasp_picking import HOLDS_THRESHOLD, RankedGrasps, pixel_map_names, poses_at
from biggrasp.heads import GraspDecoding
from biggrasp.render.view import RenderedView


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
    """(H, W) bool: `mask` less the pixels the decoding's ``holds_map`` flags as not holding."""
    name = decoding.holds_map
    if name is None or name not in maps:
        return np.asarray(mask, dtype=bool)
    return np.asarray(mask, dtype=bool) & (np.asarray(maps[name]) >= HOLDS_THRESHOLD)


def ranked_pixels(maps: Mapping[str, np.ndarray], mask: np.ndarray, decoding: GraspDecoding,
                  preferred: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """((G, 2) int (v, u), (G,) float32): the preferred candidates' peaks first, then the others'."""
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
                preferred: np.ndarray | None = None, extra_maps: Sequence[str] = ()) -> RankedGrasps:
    """`biggrasp.grasp_picking.pick_grasps` with the reference ranking, on (H, W) / (C, H, W) arrays."""
    picked, score = ranked_pixels(maps, mask, decoding, preferred)
    vs, us = picked[:, 0], picked[:, 1]
    values = {}
    for name in pixel_map_names(decoding, maps, extra_maps):
        a = np.asarray(maps[name], dtype=np.float64)
        values[name] = a[vs, us] if a.ndim == 2 else a[:, vs, us].T
    return RankedGrasps.of(poses_at(view, decoding, vs, us, values), vs, us, score, values, decoding)
