"""The chameleon's network head on the shared BIG-Net backbone (paper §IV-B, the authors' layout)."""

from __future__ import annotations

from biggrasp.heads import GraspDecoding, HeadBranch, HeadOutput, NetworkHeadSpec
from biggrasp.plugins.chameleon_dhef.spec import ChameleonSpec

# The holds output's weight in eq. 21 (ours). Its binary cross-entropy is about 0.5 per pixel after the first
# steps, tens of times the quality's squared error, and it shares the quality branch. On the CPU learning runs
# (docs/network.md, "What has been measured") weights 0.25, 0.5 and 1 learnt holds equally well, and 0.5 cost
# the other maps least.
HOLDS_LOSS_WEIGHT = 0.5


def chameleon_head(spec: ChameleonSpec) -> NetworkHeadSpec:
    """Three branches, as in the paper: Q (sigmoid), D (unit vectors) and S (a sigmoid scaled to the deepest
    step, metres); masked MSE with weight 1 each (eqs. 21-24). CBAM attention sits in the Q and S branches'
    residual blocks, as in the authors' released code (the paper's text names the D branch; the code's layout
    is what has their 2,409,161 parameters).

    Ours beyond the paper: the quality branch also predicts ``holds`` (a sigmoid, the probability that the
    pad's F_z lifts the object with the spec's safety factor), trained with masked binary cross-entropy of
    its logits against the labels' 0/1 flag (weight `HOLDS_LOSS_WEIGHT`). It sits beside Q because both are
    read off the same holding force (eqs. 16-20); its 3x3 conv adds 1,153 parameters (2,410,314 in all).

    Grasps are the peaks of the smoothed Q, approached along D (eq. 2), on top-layer objects first (nothing
    rests on them: a pad pulling a covered object drags its load along), and never where the maps flag the
    grasp as not holding (``holds`` < 0.5: the labels' flag for the oracle, the predicted one for a network)."""
    return NetworkHeadSpec(
        branches=[
            HeadBranch(name="quality", attention=True, outputs=[
                HeadOutput(map="quality", channels=1, activation="sigmoid"),
                HeadOutput(map="holds", channels=1, activation="sigmoid", loss="masked_bce", loss_weight=HOLDS_LOSS_WEIGHT),
            ]),
            HeadBranch(name="direction", outputs=[HeadOutput(map="direction", channels=3, activation="l2_normalize")]),
            HeadBranch(name="step", attention=True, outputs=[HeadOutput(map="step", channels=1, activation="sigmoid", scale=spec.max_depth_m)]),
        ],
        decoding=GraspDecoding(quality_map="quality", approach="map", approach_map="direction", holds_map="holds", prefer_top_layer=True),
    )
