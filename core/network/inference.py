"""A BIG-Net prepared for inference: BatchNorm folded into the convolution before it, channels-last memory.

In eval mode a BatchNorm is an affine map per channel, so it folds exactly (up to float rounding) into the
weights and bias of the conv or transposed conv that feeds it (`torch.nn.utils.fusion.fuse_conv_bn_eval`).
That removes a full pass over every feature map: at 240 x 240 the three 128-channel decoder outputs are
most of the memory traffic on a CPU. The outputs agree with the unfused network to float32 rounding
(tested). Training uses the unfused network.
"""

from __future__ import annotations

import copy

import torch
from torch import nn
from torch.nn.utils.fusion import fuse_conv_bn_eval

from biggrasp.network.bignet import BigNet
from biggrasp.network.blocks import ResidualBlock, SpatialGate


def _fold_sequential(seq: nn.Sequential) -> None:
    """Conv/ConvTranspose followed by BatchNorm2d inside a Sequential -> one conv (the BN becomes Identity)."""
    for i in range(len(seq) - 1):
        conv, bn = seq[i], seq[i + 1]
        if isinstance(conv, (nn.Conv2d, nn.ConvTranspose2d)) and isinstance(bn, nn.BatchNorm2d):
            seq[i] = fuse_conv_bn_eval(conv, bn, transpose=isinstance(conv, nn.ConvTranspose2d))
            seq[i + 1] = nn.Identity()


def fold_batchnorm(model: BigNet) -> BigNet:
    """A copy of `model` in eval mode with every BatchNorm folded into its conv."""
    folded = copy.deepcopy(model).eval()
    for module in folded.modules():
        if isinstance(module, nn.Sequential):
            _fold_sequential(module)
        elif isinstance(module, ResidualBlock):
            module.conv1 = fuse_conv_bn_eval(module.conv1, module.bn1)
            module.bn1 = nn.Identity()
            module.conv2 = fuse_conv_bn_eval(module.conv2, module.bn2)
            module.bn2 = nn.Identity()
        elif isinstance(module, SpatialGate):
            module.conv = fuse_conv_bn_eval(module.conv, module.bn)
            module.bn = nn.Identity()
    return folded


def for_inference(model: BigNet, *, device: str | torch.device = "cpu", channels_last: bool = True) -> BigNet:
    """`fold_batchnorm`, moved to `device`, channels-last (feed it ``depth.contiguous(memory_format=
    torch.channels_last)``; other layouts work, slower)."""
    folded = fold_batchnorm(model).to(device)
    return folded.to(memory_format=torch.channels_last) if channels_last else folded
