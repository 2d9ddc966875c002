"""Single picks with the chameleon in SAPIEN: what lifts, what does not, and the reason every time."""

from __future__ import annotations

import math

import numpy as np
import pytest

from biggrasp.objects.collision import DecompositionConfig, collision_parts
from biggrasp.plugins.chameleon_dhef.spec import ChameleonSpec
from biggrasp.quality import STANDARD_GRAVITY_M_S2
from biggrasp.robots.motion import COLLISION, UNREACHABLE
from biggrasp.plugins.chameleon_dhef.executor import ChameleonExecutor
from biggrasp.sim import REASONS, Grasp, PickSimulation, pick_once
from biggrasp.sim.pick import DROPPED, NO_SEAL, SUCCESS, TOO_WEAK, WRONG_OBJECT
from biggrasp.sim.scenes import builtin_objects_scene

UP = np.array([0.0, 0.0, 1.0])
CAN_HEIGHT_M = 0.1  # the built-in soup can: radius 33 mm, height 100 mm


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("sim_pick_cache")


def can_scene(cache, density_kg_m3: float = 500.0, extra=()):
    scene, objects = builtin_objects_scene([("can", (0.0, 0.0)), *extra], density_kg_m3=density_kg_m3, cache_dir=cache)
    return scene, (lambda model: collision_parts(objects, model, DecompositionConfig()))


def top_grasp(x: float = 0.0, y: float = 0.0, z: float = CAN_HEIGHT_M, object_id: int = 1) -> Grasp:
    return Grasp(point=np.array([x, y, z]), approach=UP, depth_m=0.0, object_id=object_id)


def sealed_top_force(spec: ChameleonSpec) -> float:
    """F_vac on a flat sealed top: p_air times the area of the 20-gon of radius r_G the pad's face covers
    (the face stops at r_G on a plane; no wrap, no inflation on the cap)."""
    n = spec.rays
    return spec.p_air_pa * 0.5 * n * spec.head_radius_m**2 * math.sin(2.0 * math.pi / n)


def test_a_can_is_lifted_and_held(cache):
    scene, parts = can_scene(cache)
    spec = ChameleonSpec()
    result = pick_once(scene, top_grasp(), ChameleonExecutor(spec), parts)
    assert result.reason == SUCCESS and result.success
    assert result.removed_id == 1
    assert result.lifted_m == pytest.approx(0.10, abs=0.005)
    assert result.tcp_error_m < 1e-3 and result.max_tracking_error_rad < 0.02
    assert result.grip.force_limit_n == pytest.approx(sealed_top_force(spec), rel=1e-3)
    assert result.grip.weight_n == pytest.approx(scene.document.objects[0].mass_kg * STANDARD_GRAVITY_M_S2)
    # The contact model ran at the pose the arm reached: its grasp point lies on the axis through the TCP.
    reached = result.reached_tcp_T
    point = np.array(result.grip.evaluation["grasp_point_m"])
    assert np.linalg.norm(np.cross(point - reached[:3, 3], reached[:3, 2])) < 1e-4
    assert result.timings["physics"] > 0 and result.sim_time_s > 3.0


@pytest.mark.parametrize("density, reason", [(3500.0, SUCCESS), (5000.0, TOO_WEAK)])
def test_holding_force_against_weight_decides(cache, density, reason):
    # F_z = 13.75 N: a can of 3500 kg/m^3 weighs 11.7 N and is held, one of 5000 kg/m^3 weighs 16.7 N and is not.
    scene, parts = can_scene(cache, density)
    result = pick_once(scene, top_grasp(), ChameleonExecutor(ChameleonSpec()), parts)
    assert result.reason == reason
    if reason == TOO_WEAK:
        assert result.grip.force_limit_n < result.grip.weight_n
        assert result.removed_id == 0 and result.lifted_m < 0.02


def test_a_too_weak_spec_fails_with_its_reason(cache):
    scene, parts = can_scene(cache)
    weak = ChameleonSpec(p_air_pa=5.0e3)  # F_vac 1.55 N against the can's 1.67 N
    result = pick_once(scene, top_grasp(), ChameleonExecutor(weak), parts)
    assert result.reason == TOO_WEAK and not result.success
    none = pick_once(scene, top_grasp(), ChameleonExecutor(ChameleonSpec(p_air_pa=0.0)), parts)
    assert none.reason == NO_SEAL and none.grip.force_limit_n == 0.0


def test_the_bare_table_holds_nothing(cache):
    scene, parts = can_scene(cache)
    result = pick_once(scene, top_grasp(0.1, 0.1, 0.0), ChameleonExecutor(ChameleonSpec()), parts)
    assert result.reason == NO_SEAL and not result.grip.held and int(result.grip.result.target[0]) == 0


def test_an_unreachable_grasp_moves_nothing(cache):
    scene, parts = can_scene(cache)
    result = pick_once(scene, top_grasp(0.9, 0.0, 0.0), ChameleonExecutor(ChameleonSpec()), parts)
    assert result.reason == UNREACHABLE and result.grip is None
    assert result.sim_time_s == 0.0


def test_a_grasp_beside_a_tall_object_collides_on_approach(cache):
    scene, parts = can_scene(cache)
    result = pick_once(scene, top_grasp(0.045, 0.0, 0.0, object_id=1), ChameleonExecutor(ChameleonSpec()), parts)
    assert result.reason == COLLISION and "object 1" in result.detail


def test_the_wrong_object_lifted_is_a_failure_but_leaves_the_pile(cache):
    scene, parts = can_scene(cache, extra=[("cube", (0.1, 0.0))])
    cube_top = max(v[:, 2].max() for oid, v, _ in scene.world_meshes() if oid == 2)
    sim = PickSimulation(scene, parts, ChameleonExecutor(ChameleonSpec()))
    result = sim.pick(top_grasp(0.1, 0.0, cube_top, object_id=1))
    assert result.reason == WRONG_OBJECT and not result.success
    assert result.removed_id == 2 and sim.remaining() == [1]
    again = sim.pick(top_grasp())  # the same world goes on: the can is picked next
    assert again.success and sim.remaining() == []


def test_every_reason_is_declared():
    assert len(set(REASONS)) == len(REASONS) == 9


def test_malformed_grasps_are_refused():
    with pytest.raises(ValueError, match="zero"):
        Grasp(point=np.zeros(3), approach=np.zeros(3), depth_m=0.0, object_id=1)
    with pytest.raises(ValueError, match="finite"):
        Grasp(point=np.array([np.nan, 0.0, 0.0]), approach=UP, depth_m=0.0, object_id=1)
    with pytest.raises(ValueError, match="depth_m"):
        Grasp(point=np.zeros(3), approach=UP, depth_m=-0.01, object_id=1)
    assert np.linalg.norm(Grasp(point=np.zeros(3), approach=np.array([0.0, 0.0, 2.0]), depth_m=0.0, object_id=1).approach) == pytest.approx(1.0)


@pytest.mark.parametrize("lift_speed, reason", [(0.25, SUCCESS), (0.45, DROPPED)])
def test_lifting_too_fast_pulls_the_object_out_of_the_grip(cache, lift_speed, reason):
    # A minimum-jerk lift of h = 0.1 m at peak speed v lasts T = 1.875 h / v and peaks at a = 5.7735 h / T^2.
    # The 3500 kg/m^3 can (1.194 kg) needs m (g + a) <= F_z = 13.75 N, i.e. a <= 1.71 m/s^2, v <= 0.32 m/s:
    # 0.25 m/s (a = 1.03 m/s^2, 12.9 N) holds, 0.45 m/s (a = 3.33 m/s^2, 15.7 N) does not.
    from biggrasp.sim import PickConfig

    scene, parts = can_scene(cache, 3500.0)
    config = PickConfig.parse({"motion": {"lift_speed_m_s": lift_speed}})
    result = pick_once(scene, top_grasp(), ChameleonExecutor(ChameleonSpec()), parts, config)
    assert result.reason == reason
    assert result.grip.force_limit_n > result.grip.weight_n


def test_planning_first_moves_nothing_and_the_attempt_follows_that_plan(cache):
    from biggrasp.robots.motion import ApproachPlan, MotionFailure

    scene, parts = can_scene(cache)
    executor = ChameleonExecutor(ChameleonSpec())
    sim = PickSimulation(scene, parts, executor)
    poses, q = sim.object_poses(), sim.world.q()
    far = sim.plan(top_grasp(0.9, 0.0, 0.0))
    beside = sim.plan(top_grasp(0.045, 0.0, 0.0, object_id=1))
    assert isinstance(far, MotionFailure) and far.reason == UNREACHABLE
    assert isinstance(beside, MotionFailure) and beside.reason == COLLISION and "object 1" in beside.detail
    top = sim.plan(top_grasp())
    assert isinstance(top, ApproachPlan)
    np.testing.assert_array_equal(sim.world.q(), q)  # planning simulates nothing
    assert all(np.array_equal(T, sim.object_poses()[oid]) for oid, T in poses.items()) and sim.world.time_s == 0.0
    planned = sim.pick(top_grasp(), top)
    alone = pick_once(scene, top_grasp(), ChameleonExecutor(ChameleonSpec()), parts)
    assert planned.reason == alone.reason == SUCCESS
    np.testing.assert_array_equal(planned.reached_tcp_T, alone.reached_tcp_T)  # the same motions as planning inside the attempt
    assert planned.sim_time_s == alone.sim_time_s


class _Script:
    """A planner that proposes the given grasps in turn (None: no grasp) and notes the pixels it was kept off."""

    name = "script"

    def __init__(self, grasps):
        self.grasps, self.excluded = list(grasps), []

    def choose(self, view, scene, model, executor, rng, exclude=None):
        from biggrasp.sim.planners import Choice

        self.excluded.append(None if exclude is None else int(exclude.sum()))
        return Choice(self.grasps.pop(0), 1)


def test_grasps_the_arm_cannot_make_are_turned_down_and_the_planner_asked_again(cache):
    from biggrasp.render.camera import CameraConfig, overhead_camera
    from biggrasp.render.raycast import MeshBank
    from biggrasp.render.view import render_view
    from biggrasp.robots.motion import ApproachPlan, MotionFailure
    from biggrasp.sim.rounds import PileMemory, choose_planned

    scene, parts = can_scene(cache)
    executor = ChameleonExecutor(ChameleonSpec())
    sim = PickSimulation(scene, parts, executor)
    view = render_view(scene.geometry(MeshBank("cpu")), overhead_camera(CameraConfig(), scene.table_size_m))
    rng = np.random.default_rng(0)
    # on the can's top, so that the exclusion of a turned-down grasp covers pixels of the can
    unreachable = Grasp(point=np.array([0.0, 0.0, CAN_HEIGHT_M]), approach=np.array([1.0, 0.0, 0.05]), depth_m=0.0, object_id=1)
    colliding = top_grasp(0.045, 0.0, 0.0, object_id=1)
    script = _Script([unreachable, colliding, top_grasp()])
    planned = choose_planned(script, view, scene, executor.model, executor, rng, sim, PileMemory(), replans=3)
    assert planned.choice.grasp.summary() == top_grasp().summary()
    assert isinstance(planned.plan, ApproachPlan) and planned.labelled == 3
    assert [r.reason for r in planned.rejected] == [UNREACHABLE, COLLISION]
    assert planned.rejected[0].summary()["grasp"] == unreachable.summary() and planned.rejected[1].stage
    assert script.excluded[0] is None and 0 < script.excluded[1] <= script.excluded[2]  # each turned-down grasp kept off
    # at most `replans` turned down: the last choice comes back with its failed plan, to be attempted
    planned = choose_planned(_Script([unreachable, colliding]), view, scene, executor.model, executor, rng, sim, PileMemory(), replans=1)
    assert planned.choice.grasp is colliding and isinstance(planned.plan, MotionFailure) and planned.plan.reason == COLLISION
    assert [r.reason for r in planned.rejected] == [UNREACHABLE]
    result = sim.pick(planned.choice.grasp, planned.plan)
    assert result.reason == COLLISION and result.sim_time_s == 0.0
    planned = choose_planned(_Script([unreachable]), view, scene, executor.model, executor, rng, sim, PileMemory(), replans=0)
    assert planned.choice.grasp is unreachable and planned.plan.reason == UNREACHABLE and planned.rejected == ()
    # a planner that finds nothing after a turned-down grasp: no grasp
    planned = choose_planned(_Script([unreachable, None]), view, scene, executor.model, executor, rng, sim, PileMemory(), replans=3)
    assert planned.choice.grasp is None and planned.plan is None and len(planned.rejected) == 1


def test_a_planner_asked_again_reads_back_the_labels_of_the_same_view(cache):
    """The oracle labels the whole view at every ask; after a turned-down grasp the pile is the same, so
    `choose_planned` makes those labels once; another view is labelled anew."""
    import dataclasses

    from biggrasp.render.camera import CameraConfig, overhead_camera
    from biggrasp.render.raycast import MeshBank
    from biggrasp.render.view import render_view
    from biggrasp.sim.rounds import LabelledOnce, PileMemory, choose_planned

    scene, parts = can_scene(cache)
    executor = ChameleonExecutor(ChameleonSpec())
    sim = PickSimulation(scene, parts, executor)
    view = render_view(scene.geometry(MeshBank("cpu")), overhead_camera(CameraConfig(), scene.table_size_m))
    calls = []

    class Counting:
        name = "counting"

        def label(self, view, scene):
            calls.append(view)
            return executor.model.label(view, scene)

    class LabellingScript(_Script):  # labels the whole view at every ask, as the oracle does
        def choose(self, view, scene, model, executor, rng, exclude=None):
            self.seen = [*getattr(self, "seen", []), model.label(view, scene)]
            return super().choose(view, scene, model, executor, rng, exclude)

    unreachable = Grasp(point=np.array([0.0, 0.0, CAN_HEIGHT_M]), approach=np.array([1.0, 0.0, 0.05]), depth_m=0.0, object_id=1)
    script = LabellingScript([unreachable, top_grasp(0.045, 0.0, 0.0, object_id=1), top_grasp()])
    planned = choose_planned(script, view, scene, Counting(), executor, np.random.default_rng(0), sim, PileMemory(), replans=3)
    assert len(planned.rejected) == 2 and len(script.seen) == 3
    assert len(calls) == 1 and all(labels is script.seen[0] for labels in script.seen)
    np.testing.assert_array_equal(script.seen[0].maps["quality"], executor.model.label(view, scene).maps["quality"])
    once = LabelledOnce(Counting())
    first = once.label(view, scene)
    assert once.label(view, scene) is first and len(calls) == 2
    other = dataclasses.replace(view)  # equal arrays, another view: no reading back by value
    assert once.label(other, scene) is not first and len(calls) == 3
    assert once.name == "counting"  # everything but label is the model's
