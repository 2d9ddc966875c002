"""`biggrasp.layers.top_layer_mask` of a view with instance ids, in torch with static shapes: on a GPU it runs
without a host round trip and can be captured in a CUDA graph.

The rule is `biggrasp.layers.covered_segments`' (a segment is covered where a neighbouring segment stands more
than `jump_m` higher along their shared border, 4-neighbours), on the view's own segments (its object ids
inside its foreground) and its heights above the table (`biggrasp.render.view.RenderedView.heights_world`,
float64, the missing ones 0 as the host's ``nan_to_num``), so the result is the host's bit for bit. Instead of
the host's sets of covered ids, a flags buffer of `slots` ids is filled from the border pixels
(``scatter_reduce_``, "amax"): the ids inside the foreground must be below `slots`, which the caller checks
on the host (`ids_fit`), since nothing here may wait for the device to tell.
"""

from __future__ import annotations

import numpy as np
import torch

from biggrasp.layers import JUMP_M
from biggrasp.render.camera import DEVICE_CAMERA_VALUES

def ids_fit(object_ids: np.ndarray, slots: int) -> bool:
    """Whether `top_layer_mask_of_ids` with `slots` flags is exact for these ids ((H, W) integers): all below
    `slots` and none below int32's least (the device buffer holds them as int32)."""
    ids = np.asarray(object_ids)
    if not np.issubdtype(ids.dtype, np.integer):
        return False
    if ids.size == 0:
        return True
    if int(ids.max()) >= slots:
        return False
    return ids.dtype == np.int32 or int(ids.min()) >= np.iinfo(np.int32).min


def heights(depth: torch.Tensor, camera: torch.Tensor) -> torch.Tensor:
    """(H, W) float64 metres above the table of every pixel of `depth` ((H, W) float32 metres along the optical
    axis; 0 or less: no hit), 0 where there is no hit or the height is NaN, as
    ``np.nan_to_num(view.heights_world(), nan=0.0)`` computes it (the same float64 operations in the same
    order). `camera`: (17,) float64 `biggrasp.render.camera.device_camera_values`, on `depth`'s device (it reads
    the intrinsics and the world-z row of the camera's pose)."""
    if depth.ndim != 2 or camera.shape != (DEVICE_CAMERA_VALUES,) or camera.dtype != torch.float64:
        raise ValueError(f"heights takes an (H, W) depth and ({DEVICE_CAMERA_VALUES},) float64 camera values, got {tuple(depth.shape)} and "
                         f"{tuple(camera.shape)} {camera.dtype}")
    h, w = depth.shape
    u = torch.arange(w, dtype=torch.float64, device=depth.device)[None, :]
    v = torch.arange(h, dtype=torch.float64, device=depth.device)[:, None]
    cx, fx, cy, fy = camera[0], camera[1], camera[2], camera[3]
    t0, t1, t2, t3 = camera[11], camera[12], camera[13], camera[16]  # R[2, :] and t[2]: T_world_camera[2, :]
    factor = (u - cx) / fx * t0 + (v - cy) / fy * t1 + t2
    height = factor * depth.to(torch.float64) + t3
    return torch.nan_to_num(torch.where(depth <= 0, torch.zeros_like(height), height), nan=0.0)


def covered_flags(segments: torch.Tensor, height: torch.Tensor, slots: int, *, jump_m: float = JUMP_M) -> torch.Tensor:
    """(slots,) bool: which segment ids `biggrasp.layers.covered_segments` finds covered. `segments`: (H, W)
    int64 labels (0 or less: no segment), all below `slots` (larger ones are clamped to the last flag, which
    is then wrong: the caller rules them out); `height`: (H, W) float64 metres above the table."""
    flags = torch.zeros(slots, dtype=torch.int32, device=segments.device)
    for axis in (0, 1):
        n = segments.shape[axis] - 1
        sa, sb = segments.narrow(axis, 0, n), segments.narrow(axis, 1, n)
        ha, hb = height.narrow(axis, 0, n), height.narrow(axis, 1, n)
        border = (sa != sb) & (sa > 0) & (sb > 0)
        for ids, higher in ((sa, hb - ha > jump_m), (sb, ha - hb > jump_m)):
            index = ids.clamp(0, slots - 1).reshape(-1)
            flags.scatter_reduce_(0, index, (border & higher).reshape(-1).to(torch.int32), "amax")
    return flags > 0


def top_layer_mask_of_ids(mask: torch.Tensor, object_ids: torch.Tensor, depth: torch.Tensor, camera: torch.Tensor, slots: int, *,
                          jump_m: float = JUMP_M) -> torch.Tensor:
    """(H, W) bool: ``biggrasp.layers.top_layer_mask(view)`` (no scene) of a view whose foreground holds
    instance ids: its foreground pixels of segments no other borders from above.

    Parameters
    ----------
    mask : (H, W) bool, the view's foreground.
    object_ids : (H, W) int32 or int64, the view's instance ids (0: none); inside `mask` all below `slots`
        (`ids_fit`), else the result is wrong for the larger ones.
    depth : (H, W) float32, the view's depth in metres along the optical axis (0: no hit).
    camera : (17,) float64, `device_camera_values` of the view's camera.
    slots : the size of the covered flags' buffer.
    """
    if mask.shape != object_ids.shape or mask.shape != depth.shape or mask.dtype != torch.bool:
        raise ValueError(f"top_layer_mask_of_ids takes a bool mask, ids and depth of one (H, W) shape, got {tuple(mask.shape)} {mask.dtype}, "
                         f"{tuple(object_ids.shape)}, {tuple(depth.shape)}")
    segments = torch.where(mask, object_ids.to(torch.int64), torch.zeros((), dtype=torch.int64, device=mask.device))
    flags = covered_flags(segments, heights(depth, camera), slots, jump_m=jump_m)
    return mask & (segments > 0) & ~flags[segments.clamp(0, slots - 1)]
