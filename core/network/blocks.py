"""The building blocks of BIG-Net, as in the authors' released code (paper §IV-B, Fig. 7).

Every activation is a leaky ReLU of slope 0.01 (PyTorch's default, which the authors use throughout).
Feature maps are ``(N, C, H, W)`` float tensors; no block changes the batch size.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

NEGATIVE_SLOPE = 0.01  # leaky ReLU slope of every activation (torch default; the authors' F.leaky_relu)


class ConvBNReLU(nn.Sequential):
    """Conv2d -> BatchNorm2d -> leaky ReLU; 'same' padding ``(k - 1) // 2``, so stride s divides H and W by s.

    (N, c_in, H, W) -> (N, c_out, ceil(H / stride), ceil(W / stride)).
    """

    def __init__(self, c_in: int, c_out: int, kernel: int, stride: int = 1, *, negative_slope: float = NEGATIVE_SLOPE) -> None:
        super().__init__(
            nn.Conv2d(c_in, c_out, kernel, stride=stride, padding=(kernel - 1) // 2),
            nn.BatchNorm2d(c_out),
            nn.LeakyReLU(negative_slope),
        )


class Up(nn.Sequential):
    """ConvTranspose2d of stride 2 -> BatchNorm2d -> leaky ReLU: doubles H and W exactly.

    Padding ``(k - 1) // 2`` and output padding 1 (odd kernels), as the authors' decoders:
    (N, c_in, H, W) -> (N, c_out, 2H, 2W).
    """

    def __init__(self, c_in: int, c_out: int, kernel: int, *, negative_slope: float = NEGATIVE_SLOPE) -> None:
        if kernel % 2 != 1:
            raise ValueError(f"Up needs an odd kernel to double the size exactly, got {kernel}")
        super().__init__(
            nn.ConvTranspose2d(c_in, c_out, kernel, stride=2, padding=(kernel - 1) // 2, output_padding=1),
            nn.BatchNorm2d(c_out),
            nn.LeakyReLU(negative_slope),
        )


class ChannelGate(nn.Module):
    """CBAM's channel attention: a shared two-layer MLP over the global average and max pools, summed, then
    a sigmoid that scales each channel. (N, C, H, W) -> (N, C, H, W)."""

    def __init__(self, channels: int, reduction: int = 16, *, negative_slope: float = NEGATIVE_SLOPE) -> None:
        super().__init__()
        hidden = max(channels // reduction, 1)
        self.mlp = nn.Sequential(nn.Linear(channels, hidden), nn.LeakyReLU(negative_slope), nn.Linear(hidden, channels))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        pooled = torch.stack((x.mean(dim=(2, 3)), x.amax(dim=(2, 3))))  # (2, N, C)
        scale = torch.sigmoid(self.mlp(pooled).sum(dim=0))  # (N, C)
        return x * scale[:, :, None, None]


class SpatialGate(nn.Module):
    """CBAM's spatial attention: the per-pixel max and mean over channels, a k x k conv (no bias) with
    BatchNorm, then a sigmoid that scales each pixel. The authors' revised CBAM uses k = 3 (the CBAM paper 7).
    (N, C, H, W) -> (N, C, H, W)."""

    def __init__(self, kernel: int = 3) -> None:
        super().__init__()
        self.conv = nn.Conv2d(2, 1, kernel, padding=(kernel - 1) // 2, bias=False)
        self.bn = nn.BatchNorm2d(1, momentum=0.01)  # the authors' BasicConv: momentum 0.01

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        pooled = torch.cat((x.amax(dim=1, keepdim=True), x.mean(dim=1, keepdim=True)), dim=1)  # (N, 2, H, W)
        return x * torch.sigmoid(self.bn(self.conv(pooled)))


class CBAM(nn.Module):
    """Convolutional Block Attention Module (Woo et al. 2018): channel gate, then spatial gate."""

    def __init__(self, channels: int, reduction: int = 16, spatial_kernel: int = 3, *, negative_slope: float = NEGATIVE_SLOPE) -> None:
        super().__init__()
        self.channel = ChannelGate(channels, reduction, negative_slope=negative_slope)
        self.spatial = SpatialGate(spatial_kernel)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.spatial(self.channel(x))


class ResidualBlock(nn.Module):
    """Two 3x3 convs of `channels` with BatchNorm and a skip connection (size and channels kept).

    Plain: ``x + BN(conv(lrelu(BN(conv(x)))))``. With ``attention``, the authors' ResCBAM block:
    ``x + CBAM(lrelu(BN(conv(lrelu(BN(conv(x)))))))``. (N, C, H, W) -> (N, C, H, W).
    """

    def __init__(self, channels: int, *, attention: bool = False, reduction: int = 16, spatial_kernel: int = 3,
                 negative_slope: float = NEGATIVE_SLOPE) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(channels, channels, 3, padding=1)
        self.bn1 = nn.BatchNorm2d(channels)
        self.conv2 = nn.Conv2d(channels, channels, 3, padding=1)
        self.bn2 = nn.BatchNorm2d(channels)
        self.negative_slope = negative_slope
        self.cbam = CBAM(channels, reduction, spatial_kernel, negative_slope=negative_slope) if attention else None

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = F.leaky_relu(self.bn1(self.conv1(x)), self.negative_slope)
        y = self.bn2(self.conv2(y))
        if self.cbam is not None:
            y = self.cbam(F.leaky_relu(y, self.negative_slope))
        return x + y
