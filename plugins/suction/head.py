"""The suction cup's network head: quality, seal and approach axis per pixel."""

from __future__ import annotations

from biggrasp.heads import GraspDecoding, HeadBranch, HeadOutput, NetworkHeadSpec
from biggrasp.plugins.suction.spec import SuctionSpec


def suction_head(spec: SuctionSpec) -> NetworkHeadSpec:
    """Q (sigmoid, masked MSE), the seal (sigmoid, masked binary cross-entropy) in one branch, and D (unit
    vectors) in a second; grasps are the peaks of the smoothed Q, approached along D."""
    return NetworkHeadSpec(
        branches=[
            HeadBranch(name="quality", outputs=[HeadOutput(map="quality", channels=1, activation="sigmoid"),
                                                HeadOutput(map="sealed", channels=1, activation="sigmoid", loss="masked_bce")]),
            HeadBranch(name="approach", outputs=[HeadOutput(map="approach", channels=3, activation="l2_normalize")]),
        ],
        decoding=GraspDecoding(quality_map="quality", approach="map", approach_map="approach"),
    )
