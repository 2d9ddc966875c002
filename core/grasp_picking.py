"""Ranked grasps from per-pixel maps: GG-CNN's grasp-picking procedure, for any gripper's head, in torch on
the device the maps are on.

The quality map (zero outside the candidate pixels) is smoothed with a Gaussian (SciPy's
``gaussian_filter``: the kernel reaches 4 σ, the image mirrored at its borders, each pass in float64 and
rounded to float32), its local maxima inside the mask above the threshold are the candidates (a pixel equal
to the maximum of its (2 min_distance + 1)² neighbourhood, a max-pool, as ``skimage.feature.peak_local_max``
finds them), best first, ties in row-major order; each is posed at its pixel's surface point with the
approach and yaw the `GraspDecoding` names. Maps that are tensors are decoded on their device (a network's
outputs on its GPU), NumPy arrays on the CPU, by `ranked_rows`, whose shapes depend on the maps' shapes
alone and which never waits for the device (so that it can be captured in a CUDA graph:
`biggrasp.network.graphed_plan`); only the best `max_grasps` candidates and the maps' values there come
back to the host, in one copy. `biggrasp.grasp_picking_reference` is the same
ranking in NumPy and SciPy, for tests and benchmarks.

Two refinements a decoding may declare: a ``holds_map`` (pixels the maps flag as not holding, below 0.5,
are never proposed; used where the maps carry it: the labels' 0/1 flag, or a network's predicted
probability) and ``prefer_top_layer`` (the caller passes the
top-layer objects' pixels, `biggrasp.layers.top_layer_mask`, as `preferred`: their peaks are ranked before
any other, each group found on its own pixels so that a covered neighbour's higher peak cannot hide a
top-layer one).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from biggrasp.grasps import GraspPoses
from biggrasp.heads import GraspDecoding
from biggrasp.render.view import RenderedView

if TYPE_CHECKING:
    import torch

HOLDS_THRESHOLD = 0.5  # a holds map's value at or above which a grasp holds (a flag's 1, a probability's "likely")
GAUSSIAN_TRUNCATE = 4.0  # scipy.ndimage.gaussian_filter's default: the kernel reaches 4 sigma either side
_PACKED = 3  # leading columns of the device's result: flat pixel index, is a peak, smoothed quality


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
    values : map name -> its values at the pixels, float64: (G,) of a one-channel map, (G, C) of a C-channel
        one; the maps the decoding reads (`pixel_map_names`) and the caller's `extra_maps`, where present.
    """

    poses: GraspPoses
    pixels: np.ndarray
    scores: np.ndarray
    quality: np.ndarray
    width_m: np.ndarray | None
    values: Mapping[str, np.ndarray] = field(default_factory=dict)

    @classmethod
    def of(cls, poses: GraspPoses, vs: np.ndarray, us: np.ndarray, scores: np.ndarray, values: Mapping[str, np.ndarray],
           decoding: GraspDecoding) -> "RankedGrasps":
        width = None if decoding.width_map is None else values[decoding.width_map].astype(np.float32)
        return cls(poses=poses, pixels=np.stack([us, vs], axis=-1).astype(np.int64), scores=np.asarray(scores, np.float32),
                   quality=values[decoding.quality_map].astype(np.float32), width_m=width, values=dict(values))


def pixel_map_names(decoding: GraspDecoding, maps: Mapping[str, Any], extra_maps: Sequence[str] = ()) -> list[str]:
    """The maps whose values at the picked pixels a decoding reads (quality, approach, angle and width maps,
    the holds map where `maps` carry it) and those of `extra_maps` that `maps` carry, each once."""
    names = [decoding.quality_map, decoding.approach_map, *(decoding.angle_maps or ()), decoding.width_map]
    names += [n for n in (decoding.holds_map, *extra_maps) if n in maps]
    return list(dict.fromkeys(n for n in names if n is not None))


def poses_at(view: RenderedView, decoding: GraspDecoding, vs: np.ndarray, us: np.ndarray, values: Mapping[str, np.ndarray]) -> GraspPoses:
    """World grasp poses at the pixels (vs, us) ((G,) int rows, columns), from the maps' `values` there
    (`RankedGrasps.values`). The position is the pixel's surface point (`RenderedView.points_world_at`); the
    approach is world +z or the unit vector of the approach map at the pixel, turned over where it points down
    (a_z < 0: labels never do, an untrained network's prediction may; the contact models evaluate approaches
    from above only); the yaw about it is atan2(sin 2φ, cos 2φ) / 2 from the angle maps (0 without them)."""
    points = view.points_world_at(vs, us)
    if decoding.approach == "map":
        axes = np.asarray(values[decoding.approach_map], dtype=np.float64).reshape(len(vs), 3)
        axes = axes / np.maximum(np.linalg.norm(axes, axis=1), 1e-12)[:, None]
        axes = np.where(axes[:, 2:3] < 0.0, -axes, axes)  # a predicted axis pointing down is turned up: grippers come from above
    else:
        axes = np.tile([0.0, 0.0, 1.0], (len(vs), 1))
    yaw = None
    if decoding.angle_maps is not None:
        cos2, sin2 = (values[name] for name in decoding.angle_maps)
        yaw = 0.5 * np.arctan2(sin2, cos2)
    return GraspPoses.from_approach(points, axes, yaw)


def _correlate(padded: "torch.Tensor", kernel: "torch.Tensor", axis: int, *, as_conv: bool) -> "torch.Tensor":
    """(G, H', W') float64, padded by r along `axis` (1 rows, 2 columns), correlated with the symmetric
    (2 r + 1,) `kernel` along it: (G, H, W). Two ways to one result: a depthwise conv (a launch or two, for a
    GPU) or the kernel's taps as shifted adds, paired by symmetry (the CPU's float64 conv is a slow generic
    loop); both are exact to float64 rounding and agree after the float32 rounding (tested)."""
    import torch.nn.functional as F

    g = padded.shape[0]
    r = (kernel.shape[0] - 1) // 2
    if as_conv:
        weight = kernel.reshape((1, 1, -1, 1) if axis == 1 else (1, 1, 1, -1))
        return F.conv2d(padded[None], weight.expand(g, 1, *weight.shape[2:]), groups=g)[0]
    n = padded.shape[axis] - 2 * r
    weights = kernel.tolist()  # on the CPU: no device to wait for
    out = padded.narrow(axis, r, n) * weights[r]
    for j in range(1, r + 1):
        out.add_(padded.narrow(axis, r - j, n) + padded.narrow(axis, r + j, n), alpha=weights[r + j])
    return out


def _gaussian_smooth(q: "torch.Tensor", sigma_px: float, *, as_conv: bool | None = None) -> "torch.Tensor":
    """(G, H, W) float32 -> the same smoothed as SciPy's ``gaussian_filter(q, sigma_px)`` of each plane: a
    separable kernel of radius int(4 σ + 0.5), the image mirrored about its edges (SciPy's 'reflect': d c b a
    | a b c d | d c b a), rows then columns, each pass computed in float64 and rounded to float32 as SciPy
    writes it into a float32 output. `as_conv`: how to correlate (`_correlate`; default: a conv except on the
    CPU)."""
    import torch

    as_conv = q.device.type != "cpu" if as_conv is None else as_conv
    radius = int(GAUSSIAN_TRUNCATE * sigma_px + 0.5)
    x = torch.arange(-radius, radius + 1, device=q.device, dtype=torch.float64)
    kernel = torch.exp(-0.5 / (sigma_px * sigma_px) * x * x)
    kernel = kernel / kernel.sum()
    out = q
    for axis in (1, 2):
        n = out.shape[axis]
        i = torch.arange(-radius, n + radius, device=q.device) % (2 * n)
        i = torch.where(i >= n, 2 * n - 1 - i, i)
        out = _correlate(out.index_select(axis, i).to(torch.float64), kernel, axis, as_conv=as_conv).to(torch.float32)
    return out


def _neighbourhood_max(x: "torch.Tensor", distance_px: int) -> "torch.Tensor":
    """(G, H, W) -> the maximum over each pixel's (2 d + 1)² neighbourhood, -inf beyond the image (SciPy's
    ``maximum_filter(x, 2 d + 1, mode="constant", cval=-inf)``): one max-pool along the rows, one along the
    columns (a square's maximum is separable, and 1-D pools are far cheaper than a 2-D one on the CPU)."""
    import torch.nn.functional as F

    g, h, w = x.shape
    size = 2 * distance_px + 1
    along_rows = F.max_pool1d(x.transpose(1, 2).reshape(g * w, 1, h), size, 1, distance_px).reshape(g, w, h).transpose(1, 2)
    return F.max_pool1d(along_rows.reshape(g * h, 1, w), size, 1, distance_px).reshape(g, h, w)


def rank_on_device(quality: "torch.Tensor", groups: "torch.Tensor", decoding: GraspDecoding,
                   values: Sequence["torch.Tensor"] = ()) -> "torch.Tensor":
    """The best `decoding.max_grasps` peaks of each group, on the tensors' device, with no host sync.

    quality : (H, W) float32, the map that ranks grasps.
    groups : (G, H, W) bool, the candidate pixels of each group (the holds gate already applied).
    values : (C_i, H, W) float32 maps to read at the picked pixels.

    Returns (G, K, 3 + sum C_i) float64, K = min(max_grasps, H W), per group best first: the flat pixel index
    v W + u, 1 where the pixel is a peak (0 for the filler after a group's last peak), the smoothed quality
    there, then every map's channels there."""
    import torch

    n_groups, h, w = groups.shape
    q = torch.where(groups, quality[None], 0.0)
    smooth = _gaussian_smooth(q, decoding.smoothing_sigma_px) if decoding.smoothing_sigma_px > 0 else q
    smooth = smooth + 0.0  # IEEE: -0 + 0 = +0, so that equal values get equal keys below
    peaks = (smooth == _neighbourhood_max(smooth, decoding.min_distance_px)) & groups & (smooth >= decoding.threshold)
    peaks = peaks.reshape(n_groups, -1)
    flat = smooth.reshape(n_groups, -1)
    # one int64 key per peak, unique, ordered as (smoothed value descending, row-major position ascending):
    # the float's bits (a peak is >= the threshold >= +0, and the bits of non-negative floats order as their
    # values) above the position reversed in the low 32 bits; topk of the keys is then exactly the
    # reference's stable ranking, without sorting the whole image
    bits = flat.view(torch.int32).to(torch.int64)
    position = torch.arange(h * w, device=quality.device, dtype=torch.int64)
    key = torch.where(peaks, bits * (1 << 32) + (h * w - 1 - position), torch.iinfo(torch.int64).min)
    k = min(decoding.max_grasps, h * w)
    index = torch.topk(key, k, dim=1).indices
    columns = [index.to(torch.float64)[..., None], peaks.gather(1, index).to(torch.float64)[..., None],
               flat.gather(1, index).to(torch.float64)[..., None]]
    columns += [m.reshape(m.shape[0], -1)[:, index].permute(1, 2, 0).to(torch.float64) for m in values]
    return torch.cat(columns, dim=-1)


def device_tensor(a: Any, device: "torch.device", dtype: "torch.dtype | None" = None) -> "torch.Tensor":
    """`a` (a tensor or an array) on `device`; a host array goes through pinned memory to a GPU so that the
    copy does not wait for the work queued before it."""
    import torch

    t = a if isinstance(a, torch.Tensor) else torch.from_numpy(np.ascontiguousarray(a))
    if t.device.type == "cpu" and device.type == "cuda":
        t = t.pin_memory()
    return t.to(device=device, dtype=dtype, non_blocking=True)


def _channels(t: "torch.Tensor", name: str, shape: tuple[int, int]) -> "torch.Tensor":
    if t.ndim == 2:
        t = t[None]
    if t.ndim != 3 or tuple(t.shape[1:]) != shape:
        raise ValueError(f"map {name!r} has shape {tuple(t.shape)}; expected {shape} or (C, {shape[0]}, {shape[1]})")
    return t


def ranked_rows(quality: "torch.Tensor", mask: "torch.Tensor", decoding: GraspDecoding, *, preferred: "torch.Tensor | None" = None,
                holds: "torch.Tensor | None" = None, values: Sequence["torch.Tensor"] = ()) -> "torch.Tensor":
    """The decoding's ranking with static shapes, on the tensors' device, with no host sync (so that it can be
    captured in a CUDA graph): every shape depends on the inputs' shapes alone, never on their values.

    quality : (H, W) float32, the map that ranks grasps.
    mask : (H, W) bool, the candidate pixels.
    preferred : (H, W) bool or None, e.g. the top-layer objects' pixels: their peaks are ranked first.
    holds : (H, W) float32 or None, the decoding's holds map: pixels below `HOLDS_THRESHOLD` are never proposed.
    values : (C_i, H, W) float32 maps to read at the picked pixels.

    Returns (K, 3 + sum C_i) float64, K = min(max_grasps, G min(max_grasps, H W)) for G groups (2 with
    `preferred`, else 1), rows as `rank_on_device`'s: the peaks of the preferred group best first, then
    those of the others, then filler rows (second column 0; all of them when there is no peak)."""
    import torch

    allowed = mask if holds is None else mask & (holds.reshape(mask.shape) >= HOLDS_THRESHOLD)
    groups = allowed[None] if preferred is None else torch.stack([allowed & preferred, allowed & ~preferred])
    packed = rank_on_device(quality, groups, decoding, values)
    rows = packed.reshape(-1, packed.shape[-1])
    # the peaks first, in group order and each group's order, the filler after them: a stable sort on "is filler"
    order = torch.sort((rows[:, 1] == 0).to(torch.int32), stable=True).indices
    return rows[order[: min(decoding.max_grasps, rows.shape[0])]]


def unpack_rows(rows: np.ndarray, width: int, channels: Mapping[str, int]) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    """`ranked_rows`' result copied to the host ((K, 3 + sum C) float64) -> its peaks: ((N, 2) int64 (v, u),
    (N,) float32 smoothed quality, {name: (N,) or (N, C) float64}), `channels` naming the value maps in
    their order with their channel counts; `width` is the image's, W."""
    rows = rows[rows[:, 1] > 0]
    flat = rows[:, 0].astype(np.int64)
    picked = np.stack([flat // width, flat % width], axis=-1)
    values, column = {}, _PACKED
    for name, c in channels.items():
        values[name] = rows[:, column] if c == 1 else rows[:, column : column + c]
        column += c
    return picked, rows[:, 2].astype(np.float32), values


def _ranked(maps: Mapping[str, Any], mask: Any, decoding: GraspDecoding, preferred: Any, names: Sequence[str]):
    """((N, 2) int64 (v, u), (N,) float32 smoothed quality, {name: (N,) or (N, C) float64}) of the decoding's
    ranking: `ranked_rows` on the quality map's device, the groups' peaks in turn, at most max_grasps."""
    import torch

    quality_map = maps[decoding.quality_map]
    device = quality_map.device if isinstance(quality_map, torch.Tensor) else torch.device("cpu")
    quality = device_tensor(quality_map, device, torch.float32)
    if quality.ndim == 3 and quality.shape[0] == 1:
        quality = quality[0]
    if quality.ndim != 2:
        raise ValueError(f"quality map {decoding.quality_map!r} has shape {tuple(quality.shape)}; expected (H, W)")
    shape = tuple(quality.shape)
    mask = device_tensor(mask, device, torch.bool)
    if tuple(mask.shape) != shape:
        raise ValueError(f"mask has shape {tuple(mask.shape)}; the quality map {shape}")
    if preferred is not None:
        preferred = device_tensor(preferred, device, torch.bool)
        if tuple(preferred.shape) != shape:
            raise ValueError(f"preferred has shape {tuple(preferred.shape)}; the quality map {shape}")
    holds = None
    if decoding.holds_map is not None and decoding.holds_map in maps:
        holds = device_tensor(maps[decoding.holds_map], device, torch.float32)
    tensors = [_channels(device_tensor(maps[n], device, torch.float32), n, shape) for n in names]
    rows = ranked_rows(quality, mask, decoding, preferred=preferred, holds=holds, values=tensors)
    return unpack_rows(rows.cpu().numpy(), shape[1], {n: t.shape[0] for n, t in zip(names, tensors)})  # the one copy to the host (and sync)


def holding_mask(maps: Mapping[str, Any], mask: Any, decoding: GraspDecoding) -> "torch.Tensor":
    """(H, W) bool tensor on `mask`'s device: `mask` less the pixels the decoding's ``holds_map`` flags as not
    holding (< 0.5); `mask` itself when the decoding names no such map or the maps do not carry it."""
    import torch

    mask = mask if isinstance(mask, torch.Tensor) else torch.from_numpy(np.ascontiguousarray(mask, dtype=bool))
    name = decoding.holds_map
    if name is None or name not in maps:
        return mask.to(torch.bool)
    holds = device_tensor(maps[name], mask.device, torch.float32)
    return mask.to(torch.bool) & (holds.reshape(mask.shape) >= HOLDS_THRESHOLD)


def quality_peaks(quality: Any, mask: Any, decoding: GraspDecoding) -> tuple[np.ndarray, np.ndarray]:
    """The peaks of `quality` ((H, W) array or tensor) inside `mask` ((H, W) bool), best first: ((G, 2) int
    (v, u), (G,) float32 smoothed quality there), at most max_grasps."""
    picked, scores, _ = _ranked({"quality": quality}, mask, decoding.with_updates(quality_map="quality", holds_map=None), None, [])
    return picked, scores


def ranked_pixels(maps: Mapping[str, Any], mask: Any, decoding: GraspDecoding, preferred: Any = None) -> tuple[np.ndarray, np.ndarray]:
    """The pixels `pick_grasps` poses, best first, and their smoothed quality: ((G, 2) int (v, u), (G,) float32).

    Candidates are the pixels of `mask` that hold (`holding_mask`); with `preferred` ((H, W) bool) the peaks
    among the preferred candidates come first, then those among the others, each group best first."""
    picked, scores, _ = _ranked(maps, mask, decoding, preferred, [])
    return picked, scores


def pick_grasps(maps: Mapping[str, Any], mask: Any, view: RenderedView, decoding: GraspDecoding,
                preferred: Any = None, extra_maps: Sequence[str] = ()) -> RankedGrasps:
    """Ranked grasp poses from `maps` (label or predicted; (H, W) / (C, H, W) arrays, or tensors on one
    device) over `view`, the maps `extra_maps` names also read at the picked pixels (`RankedGrasps.values`).

    The pixels are `ranked_pixels`' (`preferred`: e.g. the top-layer objects' pixels), posed by `poses_at`.
    """
    names = pixel_map_names(decoding, maps, extra_maps)
    picked, score, values = _ranked(maps, mask, decoding, preferred, names)
    vs, us = picked[:, 0], picked[:, 1]
    return RankedGrasps.of(poses_at(view, decoding, vs, us, values), vs, us, score, values, decoding)
