"""The parallel jaw's network head: GG-CNN / GR-ConvNet's four maps and their grasp picking."""

from __future__ import annotations

from biggrasp.heads import GraspDecoding, HeadBranch, HeadOutput, NetworkHeadSpec
from biggrasp.plugins.jaw.spec import JawSpec


def jaw_head(spec: JawSpec) -> NetworkHeadSpec:
    """Q (sigmoid), cos 2φ and sin 2φ (tanh) and the width (a sigmoid scaled to the opening), masked MSE each;
    grasps are GG-CNN's: the Gaussian-filtered Q's local maxima, yaw atan2(sin 2φ, cos 2φ) / 2, top-down."""
    return NetworkHeadSpec(
        branches=[
            HeadBranch(name="quality", outputs=[HeadOutput(map="quality", channels=1, activation="sigmoid")]),
            HeadBranch(name="angle", outputs=[HeadOutput(map="cos2phi", channels=1, activation="tanh"),
                                              HeadOutput(map="sin2phi", channels=1, activation="tanh")]),
            HeadBranch(name="width", outputs=[HeadOutput(map="width", channels=1, activation="sigmoid", scale=spec.max_opening_m)]),
        ],
        decoding=GraspDecoding(quality_map="quality", smoothing_sigma_px=2.0, angle_maps=("cos2phi", "sin2phi"), width_map="width"),
    )
