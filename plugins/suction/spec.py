"""Parameters of the vacuum suction cup and of its contact model (docs/grippers/suction.md)."""

from __future__ import annotations

import math
from typing import Literal

from pydantic import Field, model_validator

from biggrasp.config import Config

MAX_PERIMETER_VERTICES = 64  # the kernel keeps the ring's vertices in registers


class SuctionSpec(Config):
    """A compliant cup modelled as a cone of springs (Dex-Net 3.0, Mahler et al. 2018); defaults are the
    paper's cup geometry with a common industrial vacuum level."""

    # The cup (Dex-Net 3.0: radius 15 mm, cone height, 16 perimeter vertices, 10 % strain limit).
    cup_radius_m: float = Field(0.015, gt=0.0, le=0.1, description="r: radius of the cup's lip, metres")
    cone_height_m: float = Field(0.030, gt=0.0, le=0.2, description="h: height of the cone's apex above the lip's plane, metres")
    perimeter_vertices: int = Field(16, ge=6, le=MAX_PERIMETER_VERTICES, description="n: vertices of the lip ring")
    strain_limit: float = Field(0.10, gt=0.0, le=1.0, description="ε: largest relative stretch or compression of any spring for a seal")
    # Vacuum and friction.
    vacuum_pa: float = Field(6.0e4, gt=0.0, le=1.1e5, description="ΔP: pressure difference the vacuum holds, Pa (60 kPa, a common generator level)")
    friction: float = Field(0.5, ge=0.0, le=5.0, description="μ: Coulomb friction of the lip on the object")
    # How a grasp is posed.
    approach: Literal["normal", "vertical"] = Field("normal", description="approach axis of label grasps: 'normal' (smoothed surface normal) or 'vertical'")
    approach_radius_m: float = Field(0.015, ge=0.0, le=0.1, description="the approach axis is the mean seen normal within this distance of the point on its object (the cup radius), metres")
    max_tilt_rad: float = Field(math.pi / 3.0, ge=0.0, le=1.4, description="approach axes are tilted at most this far from vertical, radians")
    # Model resolution and tolerances (ours, docs/grippers/suction.md).
    cone_samples: int = Field(3, ge=1, le=16, description="points tested for collision on each line from the apex to the lip (and to each lip chord's middle)")
    interior_samples: int = Field(3, ge=1, le=16, description="points tested for holes on each line from the centre to a lip vertex")
    hole_depth_m: float = Field(0.003, gt=0.0, le=0.05, description="the surface inside the lip may lie at most this far below the straight line from the centre to the lip (vertically)")
    collision_clearance_m: float = Field(0.0005, ge=0.0, le=0.01, description="a cone point may lie this far inside the surface before it collides (the lip is soft)")
    line_step_m: float = Field(0.002, gt=1.0e-5, le=0.01, description="step of the search along the approach axis for the surface under a lip vertex, metres")
    line_steps: int = Field(20, ge=1, le=1000, description="steps up or down before the search gives up (20 x 2 mm: 40 mm)")
    line_bisections: int = Field(7, ge=0, le=30, description="halvings of the step that holds the surface (2 mm / 2^7 = 16 µm)")
    heightfield_cell_m: float = Field(0.0005, ge=1.0e-5, le=0.005, description="scene height-field grid, metres")
    # Lifting: a label "holds" when the grasp resists safety times the weight wrench.
    safety: float = Field(1.5, ge=1.0, le=100.0, description="holds: wrench margin against the weight >= safety")

    @model_validator(mode="after")
    def _consistent(self) -> "SuctionSpec":
        if self.line_steps * self.line_step_m < self.cone_height_m:
            raise ValueError(f"line_steps x line_step_m ({self.line_steps * self.line_step_m:.4g} m) must reach at least the cone height ({self.cone_height_m} m)")
        return self

    @property
    def vacuum_force_n(self) -> float:
        """V = ΔP π r²: the force the vacuum presses the cup on with, and the most it can pull."""
        return self.vacuum_pa * math.pi * self.cup_radius_m**2

    @property
    def perimeter_rest_m(self) -> float:
        """Rest length of a perimeter spring, 2 r sin(π / n)."""
        return 2.0 * self.cup_radius_m * math.sin(math.pi / self.perimeter_vertices)

    @property
    def flexion_rest_m(self) -> float:
        """Rest length of a flexion spring (vertices two apart), 2 r sin(2π / n)."""
        return 2.0 * self.cup_radius_m * math.sin(2.0 * math.pi / self.perimeter_vertices)

    @property
    def cone_rest_m(self) -> float:
        """Rest length of a cone spring (apex to a lip vertex), sqrt(r² + h²)."""
        return math.hypot(self.cup_radius_m, self.cone_height_m)

    @property
    def field_margin_m(self) -> float:
        """How far past the grasp points the height field must reach: the lip plus the horizontal travel of a
        search line tilted `max_tilt_rad`, plus two cells."""
        return self.cup_radius_m + self.line_steps * self.line_step_m * math.sin(self.max_tilt_rad) + 2.0 * self.heightfield_cell_m
