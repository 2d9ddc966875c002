"""The suction cup in SAPIEN: held by a force-limited attachment at the vacuum's pull V = ΔP π r²."""

from __future__ import annotations

import numpy as np
import pytest

from biggrasp.objects.collision import DecompositionConfig, collision_parts
from biggrasp.plugins.suction.executor import SuctionExecutor
from biggrasp.plugins.suction.spec import SuctionSpec
from biggrasp.quality import STANDARD_GRAVITY_M_S2
from biggrasp.sim import Grasp, pick_once
from biggrasp.sim.pick import NO_SEAL, SUCCESS, TOO_WEAK
from biggrasp.sim.scenes import builtin_objects_scene

UP = np.array([0.0, 0.0, 1.0])


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("sim_suction_cache")


def can_scene(cache, density_kg_m3: float):
    scene, objects = builtin_objects_scene([("can", (0.0, 0.0))], density_kg_m3=density_kg_m3, cache_dir=cache)
    return scene, (lambda model: collision_parts(objects, model, DecompositionConfig()))


@pytest.mark.parametrize("vacuum_pa, reason", [(6.0e4, SUCCESS), (6.0e2, TOO_WEAK)])
def test_the_vacuum_pull_against_the_weight_decides(cache, vacuum_pa, reason):
    # The 500 kg/m^3 can weighs 1.67 N: 60 kPa on the 15 mm lip pulls 42.4 N, 0.6 kPa only 0.42 N.
    spec = SuctionSpec(vacuum_pa=vacuum_pa)
    scene, parts = can_scene(cache, 500.0)
    result = pick_once(scene, Grasp(point=np.array([0.0, 0.0, 0.1]), approach=UP, depth_m=0.0, object_id=1), SuctionExecutor(spec), parts)
    assert result.reason == reason, result.detail
    assert result.grip.force_limit_n == pytest.approx(spec.vacuum_force_n, rel=1e-5)
    assert result.grip.weight_n == pytest.approx(scene.document.objects[0].mass_kg * STANDARD_GRAVITY_M_S2)
    assert result.grip.evaluation["sealed"] is True and abs(result.grip.evaluation["gap_m"]) < 1e-3
    if reason == SUCCESS:
        assert result.lifted_m == pytest.approx(0.10, abs=0.005)


def test_a_cup_over_the_rim_does_not_seal(cache):
    # Half the lip over the can's edge (radius 33 mm): the ring leaves the surface and nothing is held.
    scene, parts = can_scene(cache, 500.0)
    result = pick_once(scene, Grasp(point=np.array([0.033, 0.0, 0.1]), approach=UP, depth_m=0.0, object_id=1), SuctionExecutor(SuctionSpec()), parts)
    assert result.reason == NO_SEAL, result.detail
    assert not result.grip.held and result.grip.evaluation["failure"] != 0 and result.grip.force_limit_n == 0.0
