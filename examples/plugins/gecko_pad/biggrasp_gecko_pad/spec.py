"""The pad's parameters."""

import math

from pydantic import Field

from biggrasp.config import Config


class GeckoPadSpec(Config):
    """A square pad of gecko-inspired microwedges on a compliant foam backing, pressed on along the approach."""

    side_m: float = Field(0.03, gt=0.0, le=0.2, description="a: side of the square pad, metres")
    conform_m: float = Field(0.002, ge=0.0, le=0.02, description="δ: the foam lets the pad reach surface this far below its highest contact, metres")
    samples: int = Field(9, ge=2, le=32, description="n: the pad is sampled on an n x n grid")
    normal_stress_pa: float = Field(2.0e3, gt=0.0, le=1.0e5, description="σ_n: adhesive pull per contact area, Pa")
    shear_stress_pa: float = Field(5.0e3, gt=0.0, le=1.0e5, description="σ_s: shear the adhesion holds per contact area, Pa")
    max_tilt_rad: float = Field(math.pi / 4.0, ge=0.0, le=1.4, description="approach axes tilt at most this far from vertical, radians")
    approach_radius_m: float = Field(0.015, ge=0.0, le=0.1, description="the approach axis is the seen normal smoothed over this radius, metres")
    line_step_m: float = Field(0.002, gt=1.0e-5, le=0.01, description="step of the search for the surface along the approach, metres")
    line_steps: int = Field(20, ge=1, le=1000, description="steps up or down before that search gives up")
    line_bisections: int = Field(7, ge=0, le=30, description="halvings of the step that holds the surface")
    heightfield_cell_m: float = Field(0.0005, ge=1.0e-5, le=0.005, description="scene height-field grid, metres")
    safety: float = Field(1.5, ge=1.0, le=100.0, description="holds: wrench margin against the weight >= safety")

    @property
    def area_m2(self) -> float:
        return self.side_m**2

    @property
    def max_pull_n(self) -> float:
        """σ_n a²: the pull of a pad in full contact."""
        return self.normal_stress_pa * self.area_m2
