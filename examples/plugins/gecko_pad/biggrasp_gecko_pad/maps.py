"""What the pad's labels hold, and its network head: declared, so biggrasp stores, draws and records them."""

from biggrasp.heads import GraspDecoding, HeadBranch, HeadOutput, NetworkHeadSpec
from biggrasp.maps import MapSpec


def pad_maps(spec) -> list[MapSpec]:
    return [
        MapSpec(name="quality", unit="1", bounds=(0.0, 1.0), precision=1e-3, description="wrench resistance"),
        MapSpec(name="contact", unit="1", bounds=(0.0, 1.0), precision=1e-3, cmap="viridis", description="share of the pad touching the target"),
        MapSpec(name="approach", channels=3, unit="1", bounds=(-1.0, 1.0), precision=1e-3, draw="rgb", channel_names=("x", "y", "z")),
        MapSpec(name="holds", unit="1", bounds=(0.0, 1.0), storage="uint8", draw="binary", description="1 where it lifts its target"),
    ]


def pad_head(spec) -> NetworkHeadSpec:
    return NetworkHeadSpec(
        branches=[HeadBranch(name="quality", outputs=[HeadOutput(map="quality", channels=1, activation="sigmoid"),
                                                      HeadOutput(map="contact", channels=1, activation="sigmoid")]),
                  HeadBranch(name="approach", outputs=[HeadOutput(map="approach", channels=3, activation="l2_normalize")])],
        decoding=GraspDecoding(quality_map="quality", approach="map", approach_map="approach"),
    )
