"""Parameters of the parallel-jaw gripper and of its contact model (docs/grippers/jaw.md)."""

from __future__ import annotations

import math
from typing import Literal

from pydantic import Field, model_validator

from biggrasp.config import Config

MAX_WIDTH_SAMPLES = 16  # lines across the finger width kept in registers


class JawSpec(Config):
    """A two-finger parallel gripper descending along the approach axis (GG-CNN's top-down grasps by default).

    Defaults: an 85 mm stroke with 20 mm wide fingers (the opening and finger width of common adaptive
    grippers such as the Robotiq 2F-85), fingers reaching 30 mm below the palm, 18 yaw angles, μ = 0.5.
    """

    max_opening_m: float = Field(0.085, gt=0.0, le=0.5, description="W: opening between the fingers' inner faces when open, metres")
    finger_width_m: float = Field(0.020, gt=0.0, le=0.2, description="b: finger width, across the closing axis, metres")
    finger_depth_m: float = Field(0.030, gt=0.0, le=0.3, description="D: how far the fingers reach below the palm, metres")
    finger_thickness_m: float = Field(0.008, gt=0.0, le=0.1, description="T: finger thickness along the closing axis, metres")
    angles: int = Field(18, ge=1, le=180, description="yaw angles per pixel, φ_k = k π / angles")
    friction: float = Field(0.5, ge=0.0, le=5.0, description="μ: Coulomb friction of the finger pads")
    grip_force_n: float = Field(40.0, gt=0.0, le=1.0e4, description="F: squeeze of each finger, newtons")
    torsion_radius_m: float = Field(0.005, ge=0.0, le=0.1, description="soft finger pads: torsion about the closing axis up to μ F times this per finger, metres")
    grasp_depth_m: float = Field(0.020, gt=0.0, le=0.3, description="the fingertips go this far below the grasp point (less where the surface under the open fingers is higher), metres")
    min_depth_m: float = Field(0.002, gt=0.0, le=0.1, description="the fingertips must get at least this far below the grasp point, metres")
    clearance_m: float = Field(0.001, ge=0.0, le=0.02, description="the fingertips stop this far above the highest surface under the open fingers, metres")
    approach: Literal["vertical", "normal"] = Field("vertical", description="approach axis of label grasps: 'vertical' (GG-CNN's top-down) or 'normal' (smoothed surface normal)")
    approach_radius_m: float = Field(0.01, ge=0.0, le=0.1, description="smoothing radius of the normal for approach 'normal', metres")
    max_tilt_rad: float = Field(math.pi / 4.0, ge=0.0, le=1.4, description="approach axes are tilted at most this far from vertical, radians")
    # Model resolution (ours, docs/grippers/jaw.md).
    width_samples: int = Field(5, ge=2, le=MAX_WIDTH_SAMPLES, description="lines across the finger width on which the fingers close")
    footprint_samples: int = Field(3, ge=2, le=16, description="samples across the finger thickness of the open fingers' footprints")
    palm_samples: int = Field(9, ge=2, le=64, description="samples along the closing axis of the region between the fingers")
    close_step_m: float = Field(0.001, gt=1.0e-5, le=0.01, description="step of a closing finger before its contact is bisected, metres")
    close_bisections: int = Field(5, ge=0, le=30, description="halvings of the step that holds a contact (1 mm / 32)")
    antipodal_test: Literal["squeezed", "contact_line"] = Field(
        "squeezed", description="'squeezed': the object turns about the approach until its contacts face each other, and each face's "
        "remaining turn (half the faces' relative turn, from their slope where a finger touches with its edge) and tilt must lie in the "
        "friction cone; 'contact_line': the line joining the contacts must lie in both cones, with the faces' tilt only (the model before)")
    slope_rise_m: float = Field(0.001, gt=0.0, le=0.02, description="the surface's tilt at a contact: where a finger closing this much higher touches, metres")
    line_step_m: float = Field(0.002, gt=1.0e-5, le=0.01, description="step of the search along a tilted approach axis, metres")
    line_steps: int = Field(30, ge=1, le=1000, description="steps up or down before that search gives up")
    line_bisections: int = Field(7, ge=0, le=30, description="halvings of the step that holds the surface")
    heightfield_cell_m: float = Field(0.0005, ge=1.0e-5, le=0.005, description="scene height-field grid, metres")
    safety: float = Field(1.5, ge=1.0, le=100.0, description="holds: wrench margin against the weight >= safety")

    @model_validator(mode="after")
    def _consistent(self) -> "JawSpec":
        if self.grasp_depth_m > self.finger_depth_m:
            raise ValueError(f"grasp_depth_m ({self.grasp_depth_m}) must not exceed finger_depth_m ({self.finger_depth_m})")
        if self.min_depth_m > self.grasp_depth_m:
            raise ValueError(f"min_depth_m ({self.min_depth_m}) must not exceed grasp_depth_m ({self.grasp_depth_m})")
        if self.close_steps > 4096:
            raise ValueError(f"close_step_m ({self.close_step_m}) gives {self.close_steps} steps across half the opening; at most 4096")
        return self

    @property
    def contact_tolerance_m(self) -> float:
        """Contacts on lines within this of the outermost one touch too: the contact's resolution, step / 2^bisections."""
        return self.close_step_m / 2.0**self.close_bisections

    @property
    def close_steps(self) -> int:
        """Steps of a closing finger from the open position to the centre: ceil(W / 2 / step)."""
        return int(math.ceil(self.max_opening_m / 2.0 / self.close_step_m - 1e-9))

    @property
    def pull_force_n(self) -> float:
        """The most the fingers' friction holds along the approach: 2 μ F."""
        return 2.0 * self.friction * self.grip_force_n

    @property
    def field_margin_m(self) -> float:
        """How far past the grasp points the height field must reach: half the opening plus a finger, plus the
        horizontal travel of a search line tilted `max_tilt_rad`, plus two cells."""
        reach = math.hypot(self.max_opening_m / 2.0 + self.finger_thickness_m, self.finger_width_m / 2.0)
        return reach + self.line_steps * self.line_step_m * math.sin(self.max_tilt_rad) + 2.0 * self.heightfield_cell_m
