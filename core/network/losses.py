"""The training loss a head declares, per output, over the label mask (paper eqs. 21-24).

Every loss is an average over foreground pixels (the label mask M), never over the whole image, so scenes
with few objects weigh as much per pixel as dense ones. An output with a ``loss_where`` map is averaged over
the pixels of M where that map's label is above 0 instead (`loss_masks`). Tensors: ``mask`` (N, H, W) bool;
a prediction and its target (N, C, H, W) float. A one-channel target of shape (N, H, W) is taken as (N, 1, H, W).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence

import torch
import torch.nn.functional as F

from biggrasp.errors import NetworkError
from biggrasp.heads import HeadOutput, NetworkHeadSpec


def as_nchw(target: torch.Tensor, channels: int) -> torch.Tensor:
    """(N, H, W) -> (N, 1, H, W) for one channel; (N, C, H, W) kept. NetworkError on another shape."""
    if target.ndim == 3 and channels == 1:
        return target.unsqueeze(1)
    if target.ndim == 4 and target.shape[1] == channels:
        return target
    raise NetworkError(f"a label of shape {tuple(target.shape)} does not fit an output of {channels} channel(s)")


def output_loss(output: HeadOutput, pred: torch.Tensor, raw: torch.Tensor, target: torch.Tensor, mask: torch.Tensor,
                count: torch.Tensor | None = None) -> torch.Tensor:
    """One output's loss, a scalar float32 tensor (float64 for a float64 prediction).

    `mask` is the pixels the loss is taken over (`loss_masks`); `count` replaces their number as the divisor
    (the whole global batch's, when a step is split over several processes:
    `biggrasp.network.distributed.global_counts`). An empty mask gives 0 (the divisor is at least 1).

    * ``masked_mse`` (eqs. 22-24): the sum over channels of the squared error of ``pred / scale`` against
      ``target / scale``, averaged over mask pixels. For the chameleon this is the authors' loss: the
      direction's three channels summed (|D̂ - D|² per pixel), Q's and S's squared errors, S in units of its
      deepest step (the sigmoid's range) so that its loss is not 1e-4 times smaller than Q's.
    * ``masked_bce``: binary cross-entropy of the raw logits against a target in [0, 1] (a flag).
    * ``masked_cosine``: 1 - cos(pred, target) per pixel, for unit vectors.
    """
    dtype = torch.float64 if pred.dtype == torch.float64 else torch.float32  # half precision (autocast) in float32
    m = mask.unsqueeze(1).to(dtype)  # (N, 1, H, W)
    count = (m.sum() if count is None else count.to(dtype)).clamp_min(1.0)
    target = as_nchw(target, output.channels).to(dtype)
    if output.loss == "masked_mse":
        err = (pred.to(dtype) - target) / output.scale
        return (err.square() * m).sum() / count
    if output.loss == "masked_bce":
        per_pixel = F.binary_cross_entropy_with_logits(raw.to(dtype), target / output.scale, reduction="none")
        return (per_pixel * m).sum() / (count * output.channels)
    if output.loss == "masked_cosine":
        cos = F.cosine_similarity(pred.to(dtype), target, dim=1, eps=1e-6).unsqueeze(1)
        return ((1.0 - cos) * m).sum() / count
    raise NetworkError(f"unknown loss {output.loss!r} of output {output.map!r}")  # pragma: no cover - Literal


def loss_masks(head: NetworkHeadSpec, batch: Mapping[str, torch.Tensor]) -> dict[str | None, torch.Tensor]:
    """{loss_where: (N, H, W) bool}, one entry per distinct ``loss_where`` of the head's outputs, in the order
    the outputs first name it: None the label mask ``batch["mask"]``, a map name the mask pixels where that
    map's label is above 0."""
    mask = batch["mask"].to(torch.bool)
    masks: dict[str | None, torch.Tensor] = {}
    for o in head.outputs:
        where = o.loss_where
        if where in masks:
            continue
        if where is None:
            masks[None] = mask
        else:
            if where not in batch:
                raise NetworkError(f"the batch has no label {where!r} that output {o.map!r} takes its loss where")
            masks[where] = mask & (batch[where].reshape(mask.shape) > 0).to(mask.device)
    return masks


def local_counts(masks: Sequence[torch.Tensor]) -> torch.Tensor:
    """(K,) float32: the True pixels of each mask (one process's; `biggrasp.network.distributed.global_counts`
    sums them over every process)."""
    return torch.stack([m.sum() for m in masks]).to(torch.float32)


def head_loss(head: NetworkHeadSpec, outputs: Mapping[str, torch.Tensor], raw: Mapping[str, torch.Tensor],
              batch: Mapping[str, torch.Tensor], counts: Callable[[Sequence[torch.Tensor]], torch.Tensor] | None = None,
              ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """(total, {map: loss}): eq. 21, the sum of each output's loss times its ``loss_weight``, each over its
    `loss_masks` mask.

    counts : the divisors of the distinct masks from the list of them, (K,) (default `local_counts`; under
        torchrun `biggrasp.network.distributed.global_counts`, one all-reduce for every mask of the step).
    """
    missing = [o.map for o in head.outputs if o.map not in batch]
    if missing:
        raise NetworkError(f"the batch has no label {', '.join(map(repr, missing))} that the head predicts")
    masks = loss_masks(head, batch)
    divisors = dict(zip(masks, (counts or local_counts)(list(masks.values()))))
    parts = {o.map: output_loss(o, outputs[o.map], raw[o.map], batch[o.map], masks[o.loss_where], divisors[o.loss_where]) for o in head.outputs}
    total = sum(o.loss_weight * parts[o.map] for o in head.outputs)
    return total, parts
