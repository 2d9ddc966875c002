"""The suction cup's label maps, declared: what `SuctionContactModel.label` returns."""

from __future__ import annotations

from biggrasp.maps import MapSpec
from biggrasp.plugins.suction.rules import MAX_STRAIN
from biggrasp.plugins.suction.spec import SuctionSpec

ALL_FAILURES = 31  # every bit of rules' failure codes


def suction_map_specs(spec: SuctionSpec) -> list[MapSpec]:
    """D (the approach axis, the smoothed surface normal), Q (wrench resistance), the seal, and diagnostics."""
    flag = {"unit": "1", "bounds": (0.0, 1.0), "storage": "uint8", "draw": "binary"}
    return [
        MapSpec(name="approach", channels=3, unit="1", bounds=(-1.0, 1.0), storage="float16", precision=1e-3, draw="rgb", channel_names=("x", "y", "z"),
                description="D: unit approach axis, world (the seen normal smoothed over the cup's radius)"),
        MapSpec(name="quality", unit="1", bounds=(0.0, 1.0), storage="float16", precision=1e-3, display=(0.0, 1.0),
                description="wrench resistance: max(0, 1 - 1 / margin) against the weight and disturbances, where the lip seals"),
        MapSpec(name="sealed", description="1 where the lip seals on the target", **flag),
        MapSpec(name="holds", description="1 where the grasp resists safety x the weight wrench", **flag),
        MapSpec(name="strain", unit="1", bounds=(0.0, MAX_STRAIN), storage="float16", precision=5e-3, display=(0.0, 2.0 * spec.strain_limit),
                cmap="magma", description="largest spring strain |l - l0| / l0 (clipped at 10)"),
        MapSpec(name="seal_failure", dtype="int32", storage="int32", unit="1", bounds=(0.0, float(ALL_FAILURES)), draw="none",
                description="why the cup does not seal: 1 no target, 2 lip off the target, 4 strain, 8 cone collision, 16 hole"),
        MapSpec(name="target", dtype="int32", storage="int32", unit="1", bounds=(-1.0, 65535.0), draw="none",
                description="object under the cup's centre: k >= 1, 0 table, -1 nothing"),
    ]
