"""The chameleon's label maps, declared: what `ChameleonContactModel.label` returns, for any spec.

Storage follows the dataset format's float16 bounds (docs/datasets.md): quality and direction within 1e-3,
steps within 5e-5 m, forces within 0.05 N while the spec's largest force stays below 128 N (float32
beyond), flags as uint8.
"""

from __future__ import annotations

import math

from biggrasp.maps import MapSpec, float_storage
from biggrasp.plugins.chameleon_dhef.spec import ChameleonSpec

QUALITY_PRECISION = 1e-3
STEP_PRECISION_M = 5e-5
FORCE_PRECISION_N = 5e-2
MAX_WEIGHT_N = 1.0e4 * 9.80665  # scene documents allow objects of up to 1e4 kg
WORLD_BOUND_M = 10.0  # grasp points lie over a table of at most 5 m (scene documents)
STEP_SLACK_M = 1e-6  # the deepest vertex is interpolated in float32: it may pass s_max by a few ulps


def force_bound_n(spec: ChameleonSpec) -> float:
    """A bound on |F| of every force term and their sum: the vacuum over the rim's disc, plus the chamber
    pressure (inflation) and its friction (wrap) over the whole undeformed pad, π r_G² + π l (r_G + R_G)."""
    pad_area = math.pi * spec.head_radius_m**2 + math.pi * spec.slant_m * (spec.head_radius_m + spec.bottom_radius_m)
    return spec.p_air_pa * math.pi * spec.bottom_radius_m**2 + (1.0 + spec.friction) * spec.p_in_pa * pad_area


def chameleon_map_specs(spec: ChameleonSpec) -> list[MapSpec]:
    """Every map of the chameleon's labels (docs/grippers/chameleon_dhef.md)."""
    force = force_bound_n(spec)
    unit_box = {"unit": "1", "bounds": (-1.0, 1.0), "storage": "float16", "precision": QUALITY_PRECISION}
    quality = {"unit": "1", "bounds": (0.0, 1.0), "storage": "float16", "precision": QUALITY_PRECISION, "display": (0.0, 1.0)}
    forces = {"unit": "N", "bounds": (-force, force), **float_storage(force, FORCE_PRECISION_N), "draw": "none"}
    flag = {"unit": "1", "bounds": (0.0, 1.0), "storage": "uint8", "draw": "none"}
    return [
        MapSpec(name="direction", channels=3, draw="rgb", channel_names=("x", "y", "z"), description="D: unit grasp direction, world (eq. 18)", **unit_box),
        MapSpec(name="quality", description="eq. 20: eq. 17 weighted by the distance from the target's mass centre", **quality),
        MapSpec(name="quality_basic", description="eq. 17: exp(-(1 - F_z / max F_z))", **{**quality, "draw": "none"}),
        MapSpec(name="quality_lift", description="eq. 20 where the grasp holds its target", **{**quality, "draw": "none"}),
        MapSpec(name="step", unit="m", bounds=(0.0, spec.max_depth_m + STEP_SLACK_M), **float_storage(spec.max_depth_m, STEP_PRECISION_M), cmap="cividis",
                description="S: how far the pad wraps below its face (eq. 19)"),
        MapSpec(name="force_z", description="F_z: holding force along the approach (eq. 16)", **{**forces, "draw": "none"}),
        MapSpec(name="force_vac", description="vacuum term (eq. 13)", **forces),
        MapSpec(name="force_wrap", description="wrap friction term (eq. 14)", **forces),
        MapSpec(name="force_infl", description="inflation term (eq. 15)", **forces),
        MapSpec(name="sealed", description="1 where the vacuum seals", **flag),
        MapSpec(name="holds", description="1 where F_z >= safety · m g of the target", **{**flag, "draw": "binary"}),
        MapSpec(name="weight", unit="N", bounds=(0.0, MAX_WEIGHT_N), storage="float32", draw="none", description="m g of the target"),
        MapSpec(name="target", dtype="int32", storage="int32", unit="1", bounds=(-1.0, 65535.0), draw="none",
                description="object the pad rests on: k >= 1, 0 table, -1 nothing"),
        MapSpec(name="reached", description="1 where the pad face reaches the grasp point", **flag),
        MapSpec(name="grasp_point", channels=3, unit="m", bounds=(-WORLD_BOUND_M, WORLD_BOUND_M), storage="float32", draw="none",
                channel_names=("x", "y", "z"), description="where the approach line meets the surface, world"),
        MapSpec(name="approach", channels=3, unit="1", bounds=(-1.0, 1.0), storage="float32", draw="none", channel_names=("x", "y", "z"),
                description="unit approach axis a, world"),
    ]
