"""What makes a training step split over several processes (torchrun, DistributedDataParallel) compute what one
process computes on the whole global batch.

Two things differ otherwise: BatchNorm would normalise each process's share by that share's own statistics,
and averaging the processes' masked-mean losses weighs every share alike although the shares hold different
numbers of foreground pixels. `DistributedBatchNorm2d` computes the batch statistics over every process (one
two all-reduces of per-channel sums per layer, differentiable), and
`global_counts` gives each loss the pixels of its mask (the foreground, or the part of it an output's loss is
restricted to) in the whole global batch, so that with each process's
loss multiplied by the world size (DDP averages the gradients) the step is the one-process step up to the
order of floating-point sums. torch's own ``SyncBatchNorm`` runs on GPUs only; this one runs on the CPU
(gloo) as on CUDA (NCCL), so the same code is tested on the CPU.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from biggrasp.network.losses import local_counts


def _world() -> int:
    import torch.distributed as dist

    return dist.get_world_size() if dist.is_available() and dist.is_initialized() else 1


class DistributedBatchNorm2d(nn.BatchNorm2d):
    """`nn.BatchNorm2d` whose training statistics are those of the batch over every process (same state dict).

    In eval mode, or with one process, it is `nn.BatchNorm2d`. In training with several processes the mean and
    the biased variance come from per-channel sums over N x H x W all-reduced over every process (two: the sum
    and count, then the squared deviations from the mean; in float32 for half-precision inputs under autocast), the running statistics are updated with them (the variance unbiased by the global
    count, as `nn.BatchNorm2d` does), and the gradients flow through the all-reduce to every process's input.
    """

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if not self.training or _world() == 1:
            return super().forward(x)
        from torch.distributed.nn.functional import all_reduce

        c = x.shape[1]
        xf = x if x.dtype in (torch.float32, torch.float64) else x.float()  # half precision (autocast) sums in float32
        # two passes (the mean, then the squared deviations from it), as a one-pass E[x^2] - mean^2 loses
        # digits in float32 where a channel's mean is large against its spread
        first = all_reduce(torch.cat([xf.sum(dim=(0, 2, 3)), torch.full((1,), float(x.shape[0] * x.shape[2] * x.shape[3]), dtype=xf.dtype, device=x.device)]))
        n = first[c]
        mean = first[:c] / n
        centred = xf - mean.view(1, c, 1, 1)
        var = all_reduce(centred.square().sum(dim=(0, 2, 3))) / n
        if self.track_running_stats:
            with torch.no_grad():
                self.num_batches_tracked += 1
                momentum = self.momentum if self.momentum is not None else 1.0 / float(self.num_batches_tracked)
                self.running_mean.mul_(1 - momentum).add_(momentum * mean.detach())
                self.running_var.mul_(1 - momentum).add_(momentum * var.detach() * n / (n - 1).clamp_min(1.0))
        y = centred * torch.rsqrt(var + self.eps).view(1, c, 1, 1)
        if self.affine:
            y = y * self.weight.view(1, c, 1, 1) + self.bias.view(1, c, 1, 1)
        return y.to(x.dtype)


def distribute_batchnorm(module: nn.Module) -> nn.Module:
    """`module` with every `nn.BatchNorm2d` made a `DistributedBatchNorm2d`, in place: the modules keep their
    parameter and buffer objects (an optimizer built on them goes on updating them) and the state dict its keys
    and values; returns `module`."""
    for child in module.modules():
        if type(child) is nn.BatchNorm2d:
            child.__class__ = DistributedBatchNorm2d  # a subclass without state of its own
    return module


def global_counts(masks: Sequence[torch.Tensor]) -> torch.Tensor:
    """(K,) float32: the True pixels of each of `masks` summed over every process, in one all-reduce (the
    divisors of a head's losses, `biggrasp.network.losses.head_loss`'s ``counts``)."""
    import torch.distributed as dist

    counts = local_counts(masks)
    if _world() > 1:
        dist.all_reduce(counts)
    return counts


def global_mean(value: torch.Tensor) -> torch.Tensor:
    """The sum of `value` over every process divided by the world size (for reporting a loss)."""
    import torch.distributed as dist

    value = value.detach().clone()
    if _world() > 1:
        dist.all_reduce(value)
        value = value / _world()
    return value


__all__ = ["DistributedBatchNorm2d", "distribute_batchnorm", "global_counts", "global_mean"]
