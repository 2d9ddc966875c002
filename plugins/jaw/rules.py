"""Numbers and names the jaw kernel and its NumPy reference share (docs/grippers/jaw.md)."""

from __future__ import annotations

import numpy as np

# Why a grasp fails: bits of the `failure` output (0 = an antipodal grasp).
NO_TARGET = 1  # the grasp point is on the table or outside the scene
FINGERS_BLOCKED = 2  # the open fingers cannot get min_depth below the grasp point
PALM = 4  # something between the fingers reaches the palm
NO_CONTACT = 8  # a finger closes to the centre without touching
OTHER_OBJECT = 16  # a finger touches another object than the target
NOT_ANTIPODAL = 32  # a contact normal leaves its friction cone (`JawSpec.antipodal_test`)
FAILURES = {NO_TARGET: "no target", FINGERS_BLOCKED: "fingers blocked", PALM: "palm collision", NO_CONTACT: "no contact",
            OTHER_OBJECT: "other object", NOT_ANTIPODAL: "not antipodal"}
ALL_FAILURES = 63

NOT_FOUND_M = -1.0e6  # height of a line that finds no surface (off the height field)
STEEP = 1.0e6  # tilt ratio of a contact whose surface ends before the higher closing level


def yaw_angles(angles: int) -> np.ndarray:
    """(angles,) float64 yaws φ_k = k π / angles, radians."""
    return np.arange(angles, dtype=np.float64) * np.pi / angles


def width_offsets(spec) -> np.ndarray:
    """(J,) float32 offsets of the closing lines across the finger width, -b/2 .. b/2."""
    j = np.arange(spec.width_samples, dtype=np.float32)
    return (np.float32(-0.5 * spec.finger_width_m) + j * np.float32(spec.finger_width_m / (spec.width_samples - 1))).astype(np.float32)
