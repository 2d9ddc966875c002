"""The parallel jaw's network head: GG-CNN / GR-ConvNet's four maps and their grasp picking."""

from __future__ import annotations

from biggrasp.heads import GraspDecoding, HeadBranch, HeadOutput, NetworkHeadSpec
from biggrasp.plugins.jaw.spec import JawSpec


def jaw_head(spec: JawSpec) -> NetworkHeadSpec:
    """Q (sigmoid), cos 2φ and sin 2φ (tanh) and the width (a sigmoid scaled to the opening), masked MSE each;
    grasps are GG-CNN's: the Gaussian-filtered Q's local maxima, yaw atan2(sin 2φ, cos 2φ) / 2, top-down.

    Q is trained over the whole foreground; the angle and the width only where Q's label is above 0 (as
    GG-CNN trains them): where no yaw has quality the labels hold what the first yaw gives (φ = 0, and a width
    of 0 where it is not antipodal), which says nothing about a grasp, and the decoding reads the angle and
    width at Q's peaks only."""
    where_grasp = {"channels": 1, "loss_where": "quality"}
    return NetworkHeadSpec(
        branches=[
            HeadBranch(name="quality", outputs=[HeadOutput(map="quality", channels=1, activation="sigmoid")]),
            HeadBranch(name="angle", outputs=[HeadOutput(map="cos2phi", activation="tanh", **where_grasp),
                                              HeadOutput(map="sin2phi", activation="tanh", **where_grasp)]),
            HeadBranch(name="width", outputs=[HeadOutput(map="width", activation="sigmoid", scale=spec.max_opening_m, **where_grasp)]),
        ],
        decoding=GraspDecoding(quality_map="quality", smoothing_sigma_px=2.0, angle_maps=("cos2phi", "sin2phi"), width_map="width"),
    )
