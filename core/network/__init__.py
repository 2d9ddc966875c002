"""BIG-Net (paper §IV-B): the shared encoder-decoder with per-gripper heads, its training and evaluation.

`bignet(gripper=...)` builds the network with the head the gripper's plugin declares; checkpoints are
safetensors files with the JSON configuration that built them (`biggrasp.network.checkpoint`). Importing
this package imports torch.
"""

from biggrasp.network.bignet import BigNet, BigNetConfig, bignet, count_parameters, gripper_head
from biggrasp.network.blocks import CBAM, ConvBNReLU, ResidualBlock, Up

__all__ = ["BigNet", "BigNetConfig", "CBAM", "ConvBNReLU", "ResidualBlock", "Up", "bignet", "count_parameters", "gripper_head"]
