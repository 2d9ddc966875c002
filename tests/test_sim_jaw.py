"""The parallel jaw in SAPIEN: two force-limited fingers hold by PhysX friction alone, up to 2 μ F."""

from __future__ import annotations

import numpy as np
import pytest

from biggrasp.objects.collision import DecompositionConfig, collision_parts
from biggrasp.plugins.jaw.executor import FingerConfig, JawExecutor
from biggrasp.plugins.jaw.spec import JawSpec
from biggrasp.quality import STANDARD_GRAVITY_M_S2
from biggrasp.sim import Grasp, PickSimulation, pick_once
from biggrasp.sim.pick import DROPPED, NO_GRIP, SUCCESS, TOO_WEAK
from biggrasp.sim.scenes import builtin_objects_scene

UP = np.array([0.0, 0.0, 1.0])
CUBE_M = 0.057  # the built-in cube's side
SQUEEZE_N = 5.0  # F per finger: with μ = 0.5 the fingers hold at most 2 μ F = 5 N, a 0.51 kg cube


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("sim_jaw_cache")


def cube_scene(cache, density_kg_m3: float):
    scene, objects = builtin_objects_scene([("cube", (0.0, 0.0))], density_kg_m3=density_kg_m3, cache_dir=cache)
    return scene, (lambda model: collision_parts(objects, model, DecompositionConfig()))


def side_grasp(depth_m: float = 0.02, x: float = 0.0) -> Grasp:
    return Grasp(point=np.array([x, 0.0, CUBE_M]), approach=UP, depth_m=depth_m, object_id=1, closing_axis=np.array([1.0, 0.0, 0.0]))


@pytest.mark.parametrize("density, reason", [(2000.0, SUCCESS), (2500.0, SUCCESS), (3000.0, TOO_WEAK), (3500.0, TOO_WEAK)])
def test_friction_alone_holds_up_to_two_mu_f(cache, density, reason):
    # 2 μ F = 5 N against m g = 3.61, 4.51 N (held: 72 % and 90 % of the limit) and 5.41, 6.31 N (slides out: 108 %, 126 %).
    scene, parts = cube_scene(cache, density)
    spec = JawSpec(grip_force_n=SQUEEZE_N)
    weight = scene.document.objects[0].mass_kg * STANDARD_GRAVITY_M_S2
    assert (weight < 2 * spec.friction * SQUEEZE_N) == (reason == SUCCESS)
    result = pick_once(scene, side_grasp(), JawExecutor(spec), parts)
    assert result.reason == reason, result.detail
    assert result.grip.force_limit_n == pytest.approx(2 * spec.friction * SQUEEZE_N)
    assert result.grip.weight_n == pytest.approx(weight)
    # Both fingers rest on the cube's faces: the opening is the cube's side.
    assert result.grip.evaluation["opening_m"] == pytest.approx(CUBE_M, abs=1.5e-3)
    assert result.grip.evaluation["finger_contacts"] == [[1], [1]]
    if reason == SUCCESS:
        assert 0.08 <= result.lifted_m <= 0.105  # the success criterion; the fingers creep a few mm near the limit
    else:
        assert result.lifted_m < 0.02 and result.removed_id == 0


def test_the_model_at_the_reached_pose_agrees(cache):
    scene, parts = cube_scene(cache, 2000.0)
    result = pick_once(scene, side_grasp(), JawExecutor(JawSpec()), parts)
    assert result.reason == SUCCESS
    row = result.grip.evaluation
    assert row["target"] == 1 and row["contact"] is True
    assert row["width_m"] == pytest.approx(CUBE_M, abs=1e-3)


def test_fingers_closing_beside_the_object_grip_nothing(cache):
    scene, parts = cube_scene(cache, 500.0)
    sim = PickSimulation(scene, parts, JawExecutor(JawSpec()))
    # 80 mm off the cube's centre along the closing axis, the fingertips 20 mm above the table: they close on air.
    result = sim.pick(Grasp(point=np.array([0.0, 0.09, 0.03]), approach=UP, depth_m=0.0, object_id=1, closing_axis=np.array([1.0, 0.0, 0.0])))
    assert result.reason == NO_GRIP and not result.grip.held
    assert result.grip.evaluation["opening_m"] < 0.005  # closed on nothing
    again = sim.pick(side_grasp())  # the fingers opened again for the next attempt
    assert again.reason == SUCCESS and sim.remaining() == []


def light_can_scene(cache):
    # A 1.7 g can (radius 5 mm, 15 mm tall: the YCB marker's weight at the object set's density), standing.
    scene, objects = builtin_objects_scene([("can", (0.0, 0.0))], scale=0.15, density_kg_m3=1500.0, cache_dir=cache)
    return scene, (lambda model: collision_parts(objects, model, DecompositionConfig()))


def mass_centre_in_tcp(result, scene, stage: str) -> np.ndarray:
    """(3,) the object's mass centre at `stage` in the frame of the TCP the arm reached, metres."""
    state = next(s for s in result.states if s["stage"] == stage)
    T = np.asarray(state["objects"][1])
    centre = T[:3, :3] @ scene.models[0].centre_of_mass + T[:3, 3]
    return (np.linalg.inv(np.asarray(result.reached_tcp_T)) @ np.r_[centre, 1.0])[:3]


@pytest.mark.parametrize("yaw", [0.0, 0.5, 1.0, 1.5])
def test_a_light_object_between_closing_fingers_is_never_closed_through(cache, yaw):
    # Pressed by the closing drive's full squeeze, this can ended beyond a finger (13-22 mm off the TCP's axis,
    # the fingers fully closed on nothing) at every one of these yaws; closing gently and squeezing once the
    # fingers have stopped on it, it stays between them, as wide apart as the can.
    scene, parts = light_can_scene(cache)
    assert scene.document.objects[0].mass_kg == pytest.approx(0.0017, abs=0.0002)
    top = float(np.max(scene.models[0].vertices @ np.asarray(scene.document.objects[0].pose)[:3, :3].T[:, 2] + np.asarray(scene.document.objects[0].pose)[2, 3]))
    grasp = Grasp(point=np.array([0.0, 0.0, top]), approach=UP, depth_m=0.009, object_id=1, closing_axis=np.array([np.cos(yaw), np.sin(yaw), 0.0]))
    result = pick_once(scene, grasp, JawExecutor(JawSpec()), parts)
    row = result.grip.evaluation
    spec = JawSpec()
    start, centre = mass_centre_in_tcp(result, scene, "start"), mass_centre_in_tcp(result, scene, "grip")
    assert abs(start[0]) < 0.001 and abs(start[1]) < 0.001  # it stood on the TCP's axis, between the open fingers
    # never through: not beyond a closed finger's outer face in the fingers' path, and a finger that touches it
    # has not closed past it
    in_path = abs(centre[1]) < spec.finger_width_m / 2.0 + 0.005
    assert not (row["opening_m"] < 0.001 and in_path and abs(centre[0]) > spec.finger_thickness_m), (row["opening_m"], centre)
    if any(1 in f for f in row["finger_contacts"]):
        assert row["opening_m"] > 0.005, row
        assert abs(centre[0]) < row["opening_m"] / 2.0 + 0.001, centre
    # here it is held: both fingers on it, lifted and kept
    assert result.reason == SUCCESS, result.detail
    assert row["finger_contacts"] == [[1], [1]]


BALL_SCALE = 0.2  # the built-in ball at 0.2: 13.2 mm across, 0.60 g at the object set's 500 kg/m^3


def sphere_box_penetration(centre: np.ndarray, radius: float, box_T: np.ndarray, half: np.ndarray) -> float:
    """How deep a sphere reaches into a box (metres; <= 0: apart): its radius less the distance from its
    centre to the box (0 for a centre inside the box)."""
    local = np.linalg.inv(box_T) @ np.r_[centre, 1.0]
    outside = np.maximum(np.abs(local[:3]) - half, 0.0)
    return radius - float(np.linalg.norm(outside))


@pytest.mark.parametrize("yaw_index", [0, 3, 6, 9])
def test_a_sub_gram_ball_is_squeezed_on_its_surface_not_inside_it(cache, yaw_index):
    # With the spec's 48 g fingers and 5 N / 40 N forces this 0.6 g ball ended with a finger 4-6 mm inside it
    # (its 6.6 mm radius) at every yaw, reported as held; fingers scaled down with it (FingerConfig.scale_below_kg)
    # rest on its surface through the grip, the lift and the hold.
    from biggrasp.grasps import GraspPoses
    from biggrasp.plugins.jaw.executor import _entity_T
    from biggrasp.plugins.jaw.model import JawContactModel
    from biggrasp.plugins.jaw.rules import yaw_angles
    from biggrasp.render.heightfield import surface_above
    from biggrasp.render.raycast import MeshBank

    scene, objects = builtin_objects_scene([("ball", (0.0, 0.0))], scale=BALL_SCALE, cache_dir=cache)
    parts = lambda model: collision_parts(objects, model, DecompositionConfig())  # noqa: E731
    ball = scene.models[0]
    assert ball.mass_kg == pytest.approx(0.0006, abs=0.00005)
    radius = float(np.max(np.linalg.norm(ball.mesh.vertices - ball.centre_of_mass, axis=1)))
    spec = JawSpec()
    half = np.array([spec.finger_thickness_m, spec.finger_width_m, spec.finger_depth_m]) / 2.0
    # the jaw model's own grasp at the ball's top, at one of its yaws
    _, top, _ = surface_above(scene.geometry(MeshBank("cpu")), np.zeros(2), spec.field_margin_m, spec.heightfield_cell_m)
    results = JawContactModel(spec).evaluate(scene, GraspPoses.from_approach(top, UP[None], yaw_angles(spec.angles)[yaw_index]))
    assert bool(results.contact[0])
    deepest: list[float] = []

    class Watched(JawExecutor):
        def penetration(self, world) -> float:
            centre = world.centre_of_mass(1)
            return max(sphere_box_penetration(centre, radius, _entity_T(e), half) for e in self.fingers.entities)

        def grip(self, world, pose, depth_m):
            grip = super().grip(world, pose, depth_m)
            deepest.append(self.penetration(world))
            return grip

        def holding(self, world, grip) -> bool:
            deepest.append(self.penetration(world))
            return super().holding(world, grip)

    executor = Watched(spec)
    result = pick_once(scene, executor.grasp(results, 0), executor, parts)
    row = result.grip.evaluation
    assert row["finger_contacts"] == [[1], [1]], row
    assert row["opening_m"] == pytest.approx(2 * radius, abs=1e-3)
    assert max(deepest) < 1e-3, (deepest[0], max(deepest))
    assert result.reason == SUCCESS, result.detail
    # squeezed with F scaled by m / 20 g: its friction still holds hundreds of times its weight
    assert result.grip.force_limit_n == pytest.approx(spec.pull_force_n * ball.mass_kg / FingerConfig().scale_below_kg, rel=1e-6)
    assert result.grip.force_limit_n > 100 * result.grip.weight_n


def test_a_sub_gram_ball_keeps_its_grip_when_the_start_moves_by_far_below_a_micrometre(cache):
    # Squeezed at two vertices of its hull at different heights, this 0.6 g ball rolled out of the fingers during
    # the lift at some yaws, and which ones changed with a 1e-11 m shift of its start (47 of 180 picks at 18 yaws
    # and 10 offsets dropped; yaws 5, 11 and 15 unshifted). Damped while held, like a real pad's rolling resistance,
    # it is lifted and held at each of them.
    from biggrasp.grasps import GraspPoses
    from biggrasp.plugins.jaw.model import JawContactModel
    from biggrasp.plugins.jaw.rules import yaw_angles
    from biggrasp.render.heightfield import surface_above
    from biggrasp.render.raycast import MeshBank

    scene, objects = builtin_objects_scene([("ball", (0.0, 0.0))], scale=BALL_SCALE, cache_dir=cache)
    parts = lambda model: collision_parts(objects, model, DecompositionConfig())  # noqa: E731
    spec = JawSpec()
    _, top, _ = surface_above(scene.geometry(MeshBank("cpu")), np.zeros(2), spec.field_margin_m, spec.heightfield_cell_m)
    obj = scene.document.objects[0]
    outcomes = {}
    for yaw_index in (4, 5, 11, 15):
        results = JawContactModel(spec).evaluate(scene, GraspPoses.from_approach(top, UP[None], yaw_angles(spec.angles)[yaw_index]))
        assert bool(results.contact[0])
        for d in (0.0, 1e-11, 1e-9, 1e-7):
            T = np.asarray(obj.pose, dtype=np.float64).copy()
            T[0, 3] += d
            T[1, 3] += 0.7 * d
            shifted = type(scene)(document=scene.document.model_copy(update={"objects": [obj.model_copy(update={"pose": T.tolist()})]}), models=scene.models)
            executor = JawExecutor(spec)
            result = pick_once(shifted, executor.grasp(results, 0), executor, parts)
            outcomes[(yaw_index, d)] = (result.reason, round(result.lifted_m, 3))
    assert all(reason == SUCCESS for reason, _ in outcomes.values()), outcomes


@pytest.mark.parametrize("light", [True, False])
def test_only_a_light_object_squeezed_by_the_fingers_is_damped_and_only_until_released(cache, light):
    if light:
        scene, objects = builtin_objects_scene([("ball", (0.0, 0.0))], scale=BALL_SCALE, cache_dir=cache)
        parts = lambda model: collision_parts(objects, model, DecompositionConfig())  # noqa: E731
    else:
        scene, parts = cube_scene(cache, 2000.0)  # 0.37 kg, above FingerConfig.scale_below_kg
    config = FingerConfig()
    sim = PickSimulation(scene, parts, JawExecutor(JawSpec(), config))
    body = sim.world.bodies[1].body
    own = float(body.angular_damping)
    assert own == pytest.approx(0.05)  # the pile's
    sim.executor.damp(sim.world, 1)
    assert float(body.angular_damping) == pytest.approx(config.held_angular_damping_per_s if light else own)
    sim.executor.release(sim.world, None)
    assert float(body.angular_damping) == pytest.approx(own)
    off = PickSimulation(scene, parts, JawExecutor(JawSpec(), FingerConfig(held_angular_damping_per_s=None)))
    off.executor.damp(off.world, 1)
    assert float(off.world.bodies[1].body.angular_damping) == pytest.approx(own)


def _held_world(centre_of_mass: np.ndarray, object_T: np.ndarray):
    """A stand-in world for `JawExecutor.holding`: the TCP at the origin, one object (id 1) whose model's mass
    centre is `centre_of_mass` (its mesh frame) and whose pose is now `object_T`."""
    from types import SimpleNamespace

    body = SimpleNamespace(model=SimpleNamespace(centre_of_mass=np.asarray(centre_of_mass, dtype=np.float64)))
    return SimpleNamespace(bodies={1: body}, tcp_T=lambda: np.eye(4), object_T=lambda oid: object_T)


def _turned_about(point: np.ndarray, angle: float) -> np.ndarray:
    """(4, 4) a turn by `angle` about the approach axis (z) through `point`."""
    c, s = np.cos(angle), np.sin(angle)
    T = np.eye(4)
    T[:3, :3] = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
    T[:3, 3] = point - T[:3, :3] @ point
    return T


def test_the_slip_is_measured_at_the_mass_centre_not_at_the_meshs_origin():
    # A box whose mesh origin lies 88 mm from its mass centre (the YCB sugar box's) turned 6.4 degrees in the fingers,
    # about its mass centre, re-seating itself flat against them: its origin moved 9.8 mm, the mass centre not at all.
    # Measured at the origin, a turn of 7 degrees (10.7 mm there) was a drop; at the mass centre it is held, and a
    # mass centre that lags 11 mm is a slip either way.
    from biggrasp.executor import Grip

    centre = np.array([0.0, 0.088, 0.0])  # in the mesh frame; the object frame is the TCP's at the grip (handle = I)
    grip = Grip(1, None, None, force_limit_n=40.0, weight_n=3.0, evaluation={}, handle=np.eye(4))
    now, before = JawExecutor(JawSpec()), JawExecutor(JawSpec(), FingerConfig(slip_at_mass_centre=False))
    turned = _turned_about(centre, np.radians(7.0))
    assert np.linalg.norm(turned[:3, 3]) == pytest.approx(0.0107, abs=2e-4)  # the origin's move
    assert now.holding(_held_world(centre, turned), grip)
    assert not before.holding(_held_world(centre, turned), grip)
    lagging = np.eye(4)
    lagging[2, 3] = -0.011  # the whole object 11 mm below where the fingers hold it
    assert not now.holding(_held_world(centre, lagging), grip)
    assert not before.holding(_held_world(centre, lagging), grip)
    # a turn past the tolerance is a slip wherever it is measured
    assert not now.holding(_held_world(centre, _turned_about(centre, FingerConfig().slip_tolerance_rad + 0.01)), grip)


@pytest.mark.parametrize("friction, reason", [(0.5, SUCCESS), (0.4, DROPPED)])
def test_sloped_faces_are_held_or_slide_out_as_coulombs_cone_says(cache, friction, reason):
    # The built-in pyramid (42 g) squeezed 20 mm below its apex on two opposite faces: their normals lie 23.2 degrees
    # from the closing axis. Lifting needs friction of tan 23.2 = 0.43 of the normal force at each finger: inside
    # mu = 0.5's cone (Coulomb leaves 2 F (mu - tan) / (1 + mu tan), about 4.7 N, against m g = 0.41 N), outside mu = 0.4's
    # (no squeeze lifts it). Solved with the closing's 32 position iterations while held, the fingers slid up the faces
    # at mu = 0.5 as well (friction near the edge of its cone, docs/picking.md); with 128 PhysX lands on the closed form.
    scene, objects = builtin_objects_scene([("pyramid", (0.0, 0.0))], cache_dir=cache)
    parts = lambda model: collision_parts(objects, model, DecompositionConfig())  # noqa: E731
    pyramid = scene.models[0]
    sides = pyramid.mesh.face_normals[np.abs(pyramid.mesh.face_normals[:, 2]) < 0.9]
    slope = float(np.arctan2(sides[0, 2], np.linalg.norm(sides[0, :2])))
    assert np.degrees(slope) == pytest.approx(23.2, abs=0.1)
    assert (np.tan(slope) < friction) == (reason == SUCCESS)
    top = float(np.max(pyramid.vertices[:, 2] + np.asarray(scene.document.objects[0].pose)[2, 3]))
    grasp = Grasp(point=np.array([0.0, 0.0, top]), approach=UP, depth_m=0.02, object_id=1, closing_axis=np.array([1.0, 0.0, 0.0]))
    result = pick_once(scene, grasp, JawExecutor(JawSpec(friction=friction), FingerConfig(held_position_iterations=128)), parts)
    assert result.grip.evaluation["finger_contacts"] == [[1], [1]]
    assert result.reason == reason, result.detail
    if reason == SUCCESS:
        assert result.lifted_m > 0.08
    else:
        assert result.lifted_m < 0.02
