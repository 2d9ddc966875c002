"""jaw: the antipodal test against closed forms in the fingers' plane (`JawSpec.antipodal_test`). A flat finger
meets a face turned against it with the finger's edge; the squeeze then turns the object about the approach
until its contacts face each other. A box turned about the vertical ends flush (its faces are parallel), a
wedge standing on the table keeps half its faces' relative turn at each contact. Kernel and NumPy reference
agree on each grasp (`test_jaw.jaws`)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh

from biggrasp.plugins.jaw.rules import NOT_ANTIPODAL
from pad_scenes import field_of, pose
from test_jaw import SPEC, jaws

HEIGHT_M = 0.03
FINGER_M = SPEC.finger_width_m


def prism(plan: list[tuple[float, float]]):
    """A prism standing on the table over the convex plan (x, y) points, HEIGHT_M tall."""
    mesh = trimesh.convex.convex_hull(np.array([(x, y, z) for x, y in plan for z in (0.0, HEIGHT_M)]))
    return field_of([(mesh, pose(mesh=mesh))], half_m=0.1)


def turned_box(turn_deg: float, across_m: float = 0.04, along_m: float = 0.1):
    """A box `across_m` wide along x before it is turned by `turn_deg` about the vertical."""
    mesh = trimesh.creation.box((across_m, along_m, HEIGHT_M))
    c, s = math.cos(math.radians(turn_deg)), math.sin(math.radians(turn_deg))
    return field_of([(mesh, pose(np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]), mesh=mesh))], half_m=0.1)


def both_tests(field):
    """The grasp at the field's top centre closing along x, by each antipodal test."""
    point = [0.0, 0.0, HEIGHT_M]
    return {test: jaws(field, point, 0.0, SPEC.with_updates(antipodal_test=test))[0] for test in ("squeezed", "contact_line")}


@pytest.mark.parametrize("half_angle_deg", [12.0, 35.0])
def test_a_wedge_is_antipodal_only_while_its_half_angle_is_inside_the_cone(half_angle_deg):
    """An isosceles wedge, apex along +y: both fingers touch it with their edge at -b/2, on one line along the
    closing axis, and each face is turned by the half angle α from the finger. The squeezed test's cosine is
    cos α, antipodal while tan α < μ (α < 26.6° for μ = 0.5); the contact line's test sees parallel faces."""
    t = math.tan(math.radians(half_angle_deg))
    g = both_tests(prism([(0.0, 0.04), (-0.08 * t, -0.04), (0.08 * t, -0.04)]))
    alpha = math.radians(half_angle_deg)
    squeezed, line = g["squeezed"], g["contact_line"]
    assert squeezed.antipodal[0] == pytest.approx(math.cos(alpha), abs=0.005)
    assert squeezed.graspable[0] == (math.tan(alpha) < SPEC.friction)
    if not squeezed.graspable[0]:
        assert squeezed.failure[0] == NOT_ANTIPODAL
    assert line.graspable[0] and line.antipodal[0] == pytest.approx(1.0, abs=1e-6)
    assert squeezed.offset_m[0] == pytest.approx(0.0, abs=1e-7)  # both contacts on the line at -b/2


@pytest.mark.parametrize("angle_deg", [40.0, 60.0])
def test_a_right_wedge_keeps_half_its_turn_at_each_contact(angle_deg):
    """A right-angled wedge: the -x face along y, the +x face turned by β. The squeeze turns it by β / 2, so
    each face is β / 2 from the closing axis: cosine cos(β / 2), antipodal while tan(β / 2) < μ (β < 53.1°)."""
    t = math.tan(math.radians(angle_deg))
    g = both_tests(prism([(-0.01, 0.015), (-0.01, -0.04), (-0.01 + 0.055 * t, -0.04)]))["squeezed"]
    half = math.radians(angle_deg) / 2.0
    assert g.antipodal[0] == pytest.approx(math.cos(half), abs=0.005)
    assert g.graspable[0] == (math.tan(half) < SPEC.friction)


@pytest.mark.parametrize("turn_deg", [4.0, 10.0])
def test_a_turned_box_is_squeezed_flush(turn_deg):
    """A box turned by θ: the fingers touch its parallel faces at their opposite edges (offset b). The squeeze
    turns it flush with the fingers: cosine 1 by the squeezed test. The contact line's test takes the line
    between the edge contacts, du / dist with du = L / cos θ + b tan θ."""
    across = 0.04
    g = both_tests(turned_box(turn_deg, across))
    theta = math.radians(turn_deg)
    du = across / math.cos(theta) + FINGER_M * math.tan(theta)
    for grasp in g.values():
        assert grasp.width_m[0] == pytest.approx(du, abs=3e-4)
        assert abs(grasp.offset_m[0]) == pytest.approx(FINGER_M, abs=1e-6)
    assert g["squeezed"].graspable[0] and g["squeezed"].antipodal[0] == pytest.approx(1.0, abs=1e-4)
    assert g["contact_line"].antipodal[0] == pytest.approx(du / math.hypot(du, FINGER_M), abs=0.005)


def test_a_narrow_turned_box_fails_only_the_contact_line_test():
    """At 20 mm across and turned 10°, the edge contacts' line is 45° from the closing axis: the old test
    rejects a box that the squeeze turns flush (PhysX holds such grasps: benchmarks/jaw_antipodal_physx.py)."""
    g = both_tests(turned_box(10.0, 0.02, 0.06))
    assert g["squeezed"].graspable[0]
    assert g["contact_line"].failure[0] == NOT_ANTIPODAL
