"""A stride-2 transposed convolution computed as one ordinary convolution and a pixel shuffle.

BIG-Net's decoders end in ``ConvTranspose2d(64, 128, 9, stride=2, padding=4, output_padding=1)``, one per
branch: 96 % of the network's 59.8 GFLOP per 240 x 240 image. Output pixel ``2m + a`` (a = 0 or 1, per axis)
of such a layer sums input pixels ``m + j`` times kernel tap ``a + p - 2j`` (p the padding), so each of the
four output parities is an ordinary correlation of the input with every second tap of the kernel, reversed.
Stacking the four parities' kernels as 4 x C_out output channels (a parity short of a tap gets a zero there)
gives one ``Conv2d`` whose output `pixel_shuffle` interleaves into the transposed conv's: the same sums in
another order, so the results agree to float rounding (tested), on a GEMM shape that tensor cores run well
(M = H·W input pixels, N = 4·C_out, K = C_in·k'²), where cuDNN's transposed-convolution path is slower at
batch 1. For the 9 x 9 layer the kernel is 5 x 5 per parity: 25 taps against the 20.25 the transposed conv
uses per output pixel on average, about 23 % more multiply-adds for one dense GEMM.

`SubPixelConvTranspose2d` keeps the transposed conv's own ``weight`` and ``bias`` parameters (so
checkpoints and optimisers see the same tensors) and rearranges them on every call, which autograd follows
(training); `FixedSubPixel` rearranges them once (inference: no per-call gather). `subpixel_decoders` swaps
one of them in for every stride-2 transposed conv of a model.
"""

from __future__ import annotations

import copy

import torch
import torch.nn.functional as F
from torch import nn


def _taps(kernel: int, padding: int) -> tuple[int, int]:
    """Offsets ``j`` (first, last) of the input pixels ``m + j`` that reach output pixels ``2m`` and ``2m + 1``."""
    first = -(padding // 2)  # ceil((padding - kernel + 1) / 2) for a = 0, with kernel = 2 padding + 1
    last = (padding + 1) // 2  # floor((1 + padding) / 2) for a = 1
    return first, last


def subpixel_weight(weight: torch.Tensor, padding: int) -> torch.Tensor:
    """The Conv2d kernel of a stride-2 transposed conv's `weight`.

    weight : (C_in, C_out, k, k) ConvTranspose2d weight (odd k, padding (k - 1) / 2, output padding 1).
    Returns (4 C_out, C_in, t, t) with t = last - first + 1 taps per axis: output channel ``4c + 2a + b`` is
    channel c at output parity (a, b), the order `F.pixel_shuffle` reads.
    """
    c_in, c_out, k, k2 = weight.shape
    if k != k2 or k % 2 != 1 or padding != (k - 1) // 2:
        raise ValueError(f"subpixel_weight needs a square odd kernel with padding (k - 1) / 2, got {tuple(weight.shape)}, padding {padding}")
    first, last = _taps(k, padding)
    taps = last - first + 1
    # tap index t = a + padding - 2 j for offset j = first + jj; out-of-range taps are zero
    index = torch.tensor([[a + padding - 2 * (first + jj) for jj in range(taps)] for a in (0, 1)], device=weight.device)  # (2, taps)
    valid = (index >= 0) & (index < k)
    index = index.clamp(0, k - 1)
    w = weight.permute(1, 0, 2, 3)  # (C_out, C_in, k, k)
    rows = w[:, :, index, :]  # (C_out, C_in, 2, taps, k)
    grid = rows[:, :, :, :, index]  # (C_out, C_in, 2, taps, 2, taps)
    mask = (valid[:, :, None, None] & valid[None, None, :, :]).to(weight.dtype)  # (2, taps, 2, taps)
    grid = grid * mask
    # (C_out, a, b, C_in, taps_y, taps_x) -> (4 C_out, C_in, taps, taps)
    return grid.permute(0, 2, 4, 1, 3, 5).reshape(c_out * 4, c_in, taps, taps)


def subpixel_conv_transpose(x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor | None, padding: int) -> torch.Tensor:
    """``conv_transpose2d(x, weight, bias, stride=2, padding=padding, output_padding=1)`` as a conv and a
    pixel shuffle. x: (N, C_in, H, W) -> (N, C_out, 2H, 2W)."""
    first, last = _taps(weight.shape[2], padding)
    kernel = subpixel_weight(weight, padding)
    out_bias = None if bias is None else bias.repeat_interleave(4)
    padded = F.pad(x, (-first, last, -first, last))
    return F.pixel_shuffle(F.conv2d(padded, kernel, out_bias), 2)


class SubPixelConvTranspose2d(nn.Module):
    """Drop-in for a stride-2 ``ConvTranspose2d`` (odd square kernel, padding (k - 1) / 2, output padding 1)
    that computes it as `subpixel_conv_transpose`, holding the same ``weight`` and ``bias`` parameters."""

    def __init__(self, conv: nn.ConvTranspose2d) -> None:
        super().__init__()
        if not is_subpixel_candidate(conv):
            raise ValueError(f"not a stride-2 transposed conv with an odd square kernel, padding (k - 1) / 2 and output padding 1: {conv}")
        self.weight = conv.weight
        self.bias = conv.bias
        self.padding = conv.padding[0]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return subpixel_conv_transpose(x, self.weight, self.bias, self.padding)


class FixedSubPixel(nn.Module):
    """The same as `SubPixelConvTranspose2d` with the kernel rearranged once, for inference: a Conv2d of
    (4 C_out, C_in, t, t) and a pixel shuffle. Its weights are no longer the transposed conv's."""

    def __init__(self, conv: nn.ConvTranspose2d) -> None:
        super().__init__()
        if not is_subpixel_candidate(conv):
            raise ValueError(f"not a stride-2 transposed conv with an odd square kernel, padding (k - 1) / 2 and output padding 1: {conv}")
        padding = conv.padding[0]
        first, last = _taps(conv.kernel_size[0], padding)
        self.pad = (-first, last, -first, last)
        with torch.no_grad():
            kernel = subpixel_weight(conv.weight, padding)
        self.conv = nn.Conv2d(conv.in_channels, kernel.shape[0], kernel.shape[2], bias=conv.bias is not None,
                              device=kernel.device, dtype=kernel.dtype)
        with torch.no_grad():
            self.conv.weight.copy_(kernel)
            if conv.bias is not None:
                self.conv.bias.copy_(conv.bias.repeat_interleave(4))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.pixel_shuffle(self.conv(F.pad(x, self.pad)), 2)


def is_subpixel_candidate(conv: nn.Module) -> bool:
    """A ConvTranspose2d this module reproduces: stride 2, square odd kernel, padding (k - 1) / 2, output
    padding 1, no groups or dilation."""
    if not isinstance(conv, nn.ConvTranspose2d):
        return False
    k = conv.kernel_size
    return (conv.stride == (2, 2) and k[0] == k[1] and k[0] % 2 == 1 and conv.padding == ((k[0] - 1) // 2,) * 2
            and conv.output_padding == (1, 1) and conv.groups == 1 and conv.dilation == (1, 1))


def subpixel_decoders(model: nn.Module, *, copy_model: bool = True, fixed: bool = False) -> nn.Module:
    """`model` (a copy unless ``copy_model=False``) with every stride-2 transposed conv computed as a conv and
    a pixel shuffle: `SubPixelConvTranspose2d` (parameter names and values unchanged, so the state dict
    loads either way; for training), or with ``fixed`` `FixedSubPixel` (kernels rearranged once; for a
    network prepared for inference, e.g. after `biggrasp.network.inference.fold_batchnorm`)."""
    out = copy.deepcopy(model) if copy_model else model
    swap = FixedSubPixel if fixed else SubPixelConvTranspose2d
    for parent in list(out.modules()):
        for name, child in list(parent.named_children()):
            if is_subpixel_candidate(child):
                setattr(parent, name, swap(child))
    return out
