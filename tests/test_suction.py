"""suction: the cup's Warp kernel against its NumPy reference, its seal against closed forms (flat and tilted
plates, spheres, a box edge, a thin rod, a hole under the lip) and its wrench resistance against Dex-Net's
model on a flat plate."""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from biggrasp.grasps import GraspPoses
from biggrasp.plugins.suction.kernel import evaluate_cups
from biggrasp.plugins.suction.model import SuctionContactModel, cup_results
from biggrasp.plugins.suction.reference import evaluate_cups_reference
from biggrasp.plugins.suction.rules import COLLISION, HOLE, NO_TARGET, RING_OFF_TARGET, STRAIN
from biggrasp.plugins.suction.spec import SuctionSpec
from biggrasp.quality import QualityContext, grasp_holds, wrench_resistance
from biggrasp.wrench import STANDARD_GRAVITY_M_S2, DisturbanceConfig
from pad_scenes import BOX_HALF_M, box, field_of, holed_plate, plate, pose, sphere, tilted

SPEC = SuctionSpec()
R, H = SPEC.cup_radius_m, SPEC.cone_height_m
REST_CONE = math.hypot(R, H)


def agree(k, r) -> None:
    for name in ("target", "failure", "strain", "centre"):
        assert np.array_equal(getattr(k, name), getattr(r, name)), f"{name}: kernel {getattr(k, name)[:8]}, reference {getattr(r, name)[:8]}"


def cups(field, points, approach, spec=SPEC, yaw=None):
    """The kernel's seals of grasps at `points` along `approach`, after checking the reference gives the same."""
    poses = GraspPoses.from_approach(np.atleast_2d(points), np.atleast_2d(approach), yaw)
    kernel = evaluate_cups(field, poses.position, poses.rotation, spec)
    agree(kernel, evaluate_cups_reference(field, poses.position, poses.rotation, spec))
    return kernel, poses


def cone_strain(depth_m: float) -> float:
    """Strain of the cone spring to a lip vertex `depth_m` below the lip's plane (along the approach): the apex
    stays h above the centre."""
    return math.hypot(R, H + depth_m) / REST_CONE - 1.0


@pytest.mark.parametrize("seed", [1, 2])
def test_kernel_matches_reference_on_random_clutter_and_tilts(seed):
    rng = np.random.default_rng(seed)
    slab = trimesh.creation.box((0.06, 0.06, 0.01))
    meshes = [(slab, pose(mesh=slab, xy=(-0.06, -0.06)))]  # a level face the vertical cups seal on
    for k in range(10):
        kind = k % 4
        if kind == 0:
            m = trimesh.creation.box(rng.uniform(0.01, 0.06, 3))
        elif kind == 1:
            m = trimesh.creation.cylinder(radius=rng.uniform(0.003, 0.03), height=rng.uniform(0.01, 0.06), sections=64)
        elif kind == 2:
            m = trimesh.creation.icosphere(subdivisions=3, radius=rng.uniform(0.005, 0.04))
        else:
            m = trimesh.creation.annulus(r_min=0.004, r_max=rng.uniform(0.006, 0.02), height=rng.uniform(0.01, 0.04), sections=64)
        T = np.eye(4)
        if rng.random() < 0.5:
            T[:3, :3] = Rotation.random(random_state=int(rng.integers(1 << 30))).as_matrix()
        T[:2, 3] = rng.uniform(-0.05, 0.05, 2)
        T[2, 3] = -(m.vertices @ T[:3, :3].T)[:, 2].min() + rng.uniform(0.0, 0.02)
        meshes.append((m, T))
    field = field_of(meshes, half_m=0.1)
    xy = np.r_[rng.uniform(-0.08, -0.04, (40, 2)), rng.uniform(-0.06, 0.06, (260, 2))]
    h, _ = field.sample(xy)
    points = np.c_[xy, h] + np.r_[np.zeros((200, 3)), rng.normal(0.0, 0.001, (100, 3))]
    tilt, heading = rng.uniform(0.0, 0.9, 300), rng.uniform(0.0, 2 * np.pi, 300)
    axes = np.c_[np.sin(tilt) * np.cos(heading), np.sin(tilt) * np.sin(heading), np.cos(tilt)]
    axes[:40] = axes[200:240] = (0.0, 0.0, 1.0)
    spec = SPEC.with_updates(perimeter_vertices=int(rng.integers(8, 25)), strain_limit=float(rng.uniform(0.05, 0.2)))
    kernel, _ = cups(field, points, axes, spec, yaw=rng.uniform(0, np.pi, 300))
    assert 0 < kernel.sealed.sum() < len(points), "the random clutter holds both seals and failures"
    assert len(np.unique(kernel.failure)) >= 4


def test_kernel_matches_reference_on_a_scenes_pixels(builtin_scenes, builtin_pipeline):
    scene = builtin_scenes[1]
    view = builtin_pipeline.render(scene)
    model = SuctionContactModel(SPEC)
    from biggrasp.plugins.suction.model import scene_heightfield

    field = scene_heightfield(scene, SPEC, builtin_pipeline.bank)
    pick = np.random.default_rng(0).choice(int(view.mask.sum()), size=250, replace=False)
    points = view.points_world()[view.mask][pick]
    axes = model.approach(view, points, view.object_ids[view.mask][pick])
    cups(field, points, axes)


@pytest.mark.parametrize("tilt_deg", [0.0, 10.0, 30.0])
def test_a_flat_plate_seals_along_its_normal_without_strain(tilt_deg):
    field, centre, normal = plate(tilt_deg)
    seal, _ = cups(field, centre, normal)
    assert seal.sealed[0] and seal.target[0] == 1
    assert seal.strain[0] < 1e-3
    np.testing.assert_allclose(seal.centre[0], centre, atol=2e-5)


@pytest.mark.parametrize("off_deg", [5.0, 10.0, 13.0, 15.0, 20.0])
def test_a_cup_tilted_on_a_flat_plate_stretches_its_cone_as_the_closed_form_says(off_deg):
    """Approach `off_deg` from the plate's normal: the lip vertex on the low side lies r tan β below the lip's
    plane, so its cone spring stretches to sqrt(r² + (h + r tan β)²) (sealed below 10 %: β < 13.9°)."""
    field, centre, _ = plate(0.0)
    seal, _ = cups(field, centre, tilted(off_deg))
    expected = cone_strain(R * math.tan(math.radians(off_deg)))
    assert seal.strain[0] == pytest.approx(expected, abs=6e-4)  # lip and centre found to 16 µm along a: 5e-4 of strain
    assert seal.sealed[0] == (expected <= SPEC.strain_limit)
    assert (seal.failure[0] == STRAIN) == (expected > SPEC.strain_limit)


@pytest.mark.parametrize("radius_m", [0.02, 0.04, 0.08])
def test_a_sphere_seals_where_its_cap_under_the_lip_is_shallow_enough(radius_m):
    """On the top of a ball the lip lies δ = R - sqrt(R² - r²) below the centre all round: only the cone springs
    stretch, to sqrt(r² + (h + δ)²)."""
    seal, _ = cups(sphere(radius_m), [0.0, 0.0, 2 * radius_m], [0.0, 0.0, 1.0])
    depth = radius_m - math.sqrt(radius_m**2 - R**2)
    assert seal.strain[0] == pytest.approx(cone_strain(depth), abs=1.5e-3)  # the search's 16 µm and the icosphere's facets
    assert seal.sealed[0] == (cone_strain(depth) <= SPEC.strain_limit)


def test_a_box_edge_and_a_thin_rods_top_do_not_seal():
    cube = box()
    top, _ = cups(cube, [0.0, 0.0, 2 * BOX_HALF_M], [0.0, 0.0, 1.0])
    assert top.sealed[0]
    edge, _ = cups(cube, [BOX_HALF_M - 0.002, 0.0, 2 * BOX_HALF_M], [0.0, 0.0, 1.0])
    assert not edge.sealed[0] and edge.failure[0] & RING_OFF_TARGET and edge.failure[0] & HOLE
    rod = trimesh.creation.cylinder(radius=0.0025, height=0.05, sections=64)
    thin, _ = cups(field_of([(rod, pose(mesh=rod))]), [0.0, 0.0, 0.05], [0.0, 0.0, 1.0])
    assert thin.target[0] == 1 and not thin.sealed[0] and thin.failure[0] & RING_OFF_TARGET


def test_a_hole_under_the_lip_breaks_the_seal_and_one_outside_it_does_not():
    field = holed_plate(hole_radius_m=0.002, thickness_m=0.005, raised_m=0.02)  # 60 mm square, its top at 25 mm
    top = 0.025
    inside, _ = cups(field, [0.0075, 0.0, top], [0.0, 0.0, 1.0])  # the hole halfway between the centre and the lip
    assert not inside.sealed[0] and inside.failure[0] == HOLE
    outside, _ = cups(field, [0.013, 0.013, top], [0.0, 0.0, 1.0])  # the hole 18.4 mm from the centre: outside the lip
    assert outside.sealed[0], outside.failure
    on_hole, _ = cups(field, [0.0, 0.0, top], [0.0, 0.0, 1.0])
    assert on_hole.failure[0] & NO_TARGET  # the centre line falls through to the table


def test_a_cone_that_hits_a_neighbour_does_not_seal():
    """A 2 mm post inside the lip, between its rays (11.8 mm from the centre, 11.25° round), rising 40 mm above the
    face: the lip and the surface under it are clear, the cone's face is not."""
    low = trimesh.creation.box((0.1, 0.1, 0.02))
    post = trimesh.creation.box((0.002, 0.002, 0.06))
    at = np.array([-0.004, 0.0]) + 0.0118 * np.array([math.cos(math.radians(11.25)), math.sin(math.radians(11.25))])
    field = field_of([(low, pose(mesh=low)), (post, pose(mesh=post, xy=tuple(at)))])
    seal, _ = cups(field, [-0.004, 0.0, 0.02], [0.0, 0.0, 1.0])
    assert seal.failure[0] == COLLISION and not seal.sealed[0]


@pytest.mark.parametrize("offset_m", [0.0, 0.004, 0.008])
def test_wrench_resistance_on_a_flat_plate_comes_from_the_offset_alone(offset_m):
    """A sealed cup on a level top face, the mass centre `offset_m` beside it: the gravity torque d m g bends the
    lip, which carries at most (r / 2)(V - f_z), so the weight can grow by V / (m g (1 + 2 d / r)) (friction and
    the vacuum's pull allow V / (m g)); with no disturbances the quality is 1 - m g (1 + 2 d / r) / V."""
    seal, poses = cups(box(), [offset_m, 0.0, 2 * BOX_HALF_M], [0.0, 0.0, 1.0])
    assert seal.sealed[0]
    results = cup_results(seal, poses, SPEC)
    mass = 1.0
    context = QualityContext(masses_kg={1: mass}, centres_m={1: np.array([0.0, 0.0, BOX_HALF_M])}, centres_px={1: np.zeros(2)},
                             object_ids=np.ones((4, 4), np.int32), uv=np.zeros((1, 2)))
    weight = mass * STANDARD_GRAVITY_M_S2
    margin = SPEC.vacuum_force_n / (weight * (1.0 + 2.0 * offset_m / R))
    quality = wrench_resistance(results, context, DisturbanceConfig(force_fraction=0.0, lever_m=0.0))
    assert quality[0] == pytest.approx(1.0 - 1.0 / margin, abs=2e-5)
    assert grasp_holds(results, context)[0] == (margin >= SPEC.safety)
    disturbed = wrench_resistance(results, context)
    assert 0.0 < disturbed[0] < quality[0]  # the disturbance set only takes margin away
    heavy = QualityContext(**{**context.__dict__, "masses_kg": {1: 10.0}})
    assert wrench_resistance(results, heavy)[0] == 0.0 and not grasp_holds(results, heavy)[0]  # 98 N > V = 42 N


def test_labels_seal_flat_faces_and_approach_along_the_smoothed_normal(builtin_scenes, builtin_pipeline):
    from biggrasp.plugin_manager import load_registry
    from biggrasp.labelling import label_view

    registry = load_registry()
    scene = builtin_scenes[0]
    view = builtin_pipeline.render(scene)
    labels = label_view(registry.gripper("suction"), SuctionContactModel(SPEC), view, scene)
    m, mask = labels.maps, labels.mask
    assert np.allclose(np.linalg.norm(m["approach"][:, mask], axis=0), 1.0, atol=1e-5)
    assert (m["approach"][2][mask] >= math.cos(SPEC.max_tilt_rad) - 1e-6).all()
    sealed = m["sealed"][mask] > 0
    assert 0.05 < sealed.mean() < 0.95
    assert (m["quality"][mask][~sealed] == 0).all() and (m["quality"][mask][sealed] > 0).any()
    assert (m["seal_failure"][mask][sealed] == 0).all() and (m["seal_failure"][mask][~sealed] > 0).all()
    assert (m["holds"][mask] <= m["sealed"][mask]).all()
    assert (m["strain"][mask][sealed] <= SPEC.strain_limit + 1e-6).all()
