"""The parallel jaw's label maps, declared: what `JawContactModel.label` returns (GG-CNN's Q, cos 2φ, sin 2φ, width)."""

from __future__ import annotations

from biggrasp.maps import MapSpec, float_storage
from biggrasp.plugins.jaw.rules import ALL_FAILURES
from biggrasp.plugins.jaw.spec import JawSpec

WIDTH_PRECISION_M = 5e-5


def jaw_map_specs(spec: JawSpec) -> list[MapSpec]:
    flag = {"unit": "1", "bounds": (0.0, 1.0), "storage": "uint8", "draw": "binary"}
    angle = {"unit": "1", "bounds": (-1.0, 1.0), "storage": "float16", "precision": 1e-3, "cmap": "twilight"}
    return [
        MapSpec(name="quality", unit="1", bounds=(0.0, 1.0), storage="float16", precision=1e-3, display=(0.0, 1.0),
                description="Q: wrench resistance of the pixel's best yaw (max(0, 1 - 1 / margin) where antipodal)"),
        MapSpec(name="cos2phi", description="cos 2φ of the best yaw φ (the closing axis' angle from world x)", **angle),
        MapSpec(name="sin2phi", description="sin 2φ of the best yaw", **angle),
        MapSpec(name="width", unit="m", bounds=(0.0, spec.max_opening_m), **float_storage(spec.max_opening_m, WIDTH_PRECISION_M), cmap="cividis",
                description="distance between the two contacts of the best yaw, metres (0 where none is antipodal)"),
        MapSpec(name="graspable", description="1 where the best yaw is an antipodal grasp of the target", **flag),
        MapSpec(name="holds", description="1 where it resists safety x the weight wrench", **flag),
        MapSpec(name="grasp_failure", dtype="int32", storage="int32", unit="1", bounds=(0.0, float(ALL_FAILURES)), draw="none",
                description="why the best yaw fails: 1 no target, 2 fingers blocked, 4 palm, 8 no contact, 16 other object, 32 not antipodal"),
        MapSpec(name="target", dtype="int32", storage="int32", unit="1", bounds=(-1.0, 65535.0), draw="none",
                description="object at the grasp point: k >= 1, 0 table, -1 nothing"),
    ]
