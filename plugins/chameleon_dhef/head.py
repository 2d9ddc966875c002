"""The chameleon's network head on the shared BIG-Net backbone (paper §IV-B, the authors' layout)."""

from __future__ import annotations

from biggrasp.heads import GraspDecoding, HeadBranch, HeadOutput, NetworkHeadSpec
from biggrasp.plugins.chameleon_dhef.spec import ChameleonSpec


def chameleon_head(spec: ChameleonSpec) -> NetworkHeadSpec:
    """Three branches, as in the paper: Q (sigmoid), D (unit vectors) and S (a sigmoid scaled to the deepest
    step, metres); masked MSE with weight 1 each (eqs. 21-24). CBAM attention sits in the Q and S branches'
    residual blocks, as in the authors' released code (the paper's text names the D branch; the code's layout
    is what has their 2,409,161 parameters). Grasps are the peaks of the smoothed Q, approached along D (eq. 2),
    on top-layer objects first (nothing rests on them: a pad pulling a covered object drags its load along), and
    never where the maps flag the grasp as not holding (the labels' ``holds``; the head predicts no such map)."""
    return NetworkHeadSpec(
        branches=[
            HeadBranch(name="quality", attention=True, outputs=[HeadOutput(map="quality", channels=1, activation="sigmoid")]),
            HeadBranch(name="direction", outputs=[HeadOutput(map="direction", channels=3, activation="l2_normalize")]),
            HeadBranch(name="step", attention=True, outputs=[HeadOutput(map="step", channels=1, activation="sigmoid", scale=spec.max_depth_m)]),
        ],
        decoding=GraspDecoding(quality_map="quality", approach="map", approach_map="direction", holds_map="holds", prefer_top_layer=True),
    )
