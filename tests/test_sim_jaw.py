"""The parallel jaw in SAPIEN: two force-limited fingers hold by PhysX friction alone, up to 2 μ F."""

from __future__ import annotations

import numpy as np
import pytest

from biggrasp.objects.collision import DecompositionConfig, collision_parts
from biggrasp.plugins.jaw.executor import JawExecutor
from biggrasp.plugins.jaw.spec import JawSpec
from biggrasp.quality import STANDARD_GRAVITY_M_S2
from biggrasp.sim import Grasp, PickSimulation, pick_once
from biggrasp.sim.pick import NO_GRIP, SUCCESS, TOO_WEAK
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
