"""The chameleon head's ``holds`` output in planning: predicted maps are decoded with the predicted holds
(never a peak predicted not to hold), in `plan` and in the picking simulation's bignet planner, and a
checkpoint whose head predates the output loads and plans on its quality alone, as before."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch import nn

from biggrasp.heads import NetworkHeadSpec
from biggrasp.network import BigNetConfig, bignet
from biggrasp.network.checkpoint import load_model, save_checkpoint
from biggrasp.network.plan import decode, network_maps, plan_network
from biggrasp.plugins.chameleon_dhef.executor import ChameleonExecutor
from biggrasp.plugins.chameleon_dhef.spec import ChameleonSpec
from biggrasp.render.camera import CameraConfig, overhead_camera
from biggrasp.render.raycast import MeshBank
from biggrasp.render.view import render_view
from biggrasp.robots.iiwa14 import RobotPlacement
from biggrasp.sim.planners import BigNetPlanner
from biggrasp.sim.scenes import builtin_objects_scene

GRIPPER = "chameleon_dhef"
SLIM = BigNetConfig(encoder_channels=(16, 8, 8))
T_WORLD_ROBOT = RobotPlacement().base_T()


def without_holds(head: NetworkHeadSpec) -> NetworkHeadSpec:
    """The chameleon head as it was before it predicted ``holds`` (what older checkpoints store)."""
    data = head.model_dump(mode="json")
    for branch in data["branches"]:
        branch["outputs"] = [o for o in branch["outputs"] if o["map"] != "holds"]
    return NetworkHeadSpec.model_validate(data)


class FixedLogits(nn.Module):
    """Stands in for the holds head's conv: the same logits image (1, 1, H, W) for every input."""

    def __init__(self, logits: torch.Tensor) -> None:
        super().__init__()
        self.register_buffer("logits", logits)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.logits.expand(x.shape[0], -1, -1, -1).to(x.dtype)


def with_holds_logits(model, logits: np.ndarray):
    """`model` with its predicted holds fixed to sigmoid(`logits`) ((H, W)), everything else its own."""
    model.branches["quality"].heads["holds"] = FixedLogits(torch.as_tensor(logits, dtype=torch.float32)[None, None])
    return model


@pytest.fixture(scope="module")
def scene_view(tmp_path_factory):
    scene, _ = builtin_objects_scene([("cube", (0.0, 0.0)), ("can", (-0.09, 0.08)), ("ball", (0.08, -0.06))],
                                     cache_dir=tmp_path_factory.mktemp("holds"))
    view = render_view(scene.geometry(MeshBank("cpu")), overhead_camera(CameraConfig(), scene.table_size_m))
    return scene, view


@pytest.fixture(scope="module")
def model(registry):
    return bignet(GRIPPER, registry=registry, config=SLIM, seed=2).eval()


def test_the_head_predicts_holds_beside_quality_and_decodes_with_it(model):
    quality = model.branches["quality"]
    assert list(quality.heads) == ["quality", "holds"]
    holds = model.outputs["holds"]
    assert (holds.channels, holds.activation, holds.loss) == (1, "sigmoid", "masked_bce") and 0.0 < holds.loss_weight <= 1.0
    assert model.head.decoding.holds_map == "holds"
    depth = 0.6 + 0.05 * torch.rand(1, 1, 64, 64, generator=torch.Generator().manual_seed(0))
    with torch.no_grad():
        out = model(depth)
    assert out["holds"].shape == (1, 1, 64, 64) and 0.0 <= float(out["holds"].min()) <= float(out["holds"].max()) <= 1.0


def test_a_peak_predicted_not_to_hold_is_never_proposed(registry, scene_view):
    scene, view = scene_view
    net = bignet(GRIPPER, registry=registry, config=SLIM, seed=2).eval()
    shape = view.depth.shape
    with_holds_logits(net, np.full(shape, 20.0))  # everything predicted to hold: the quality alone ranks
    everything = plan_network(net, view, T_WORLD_ROBOT, top=20, scene=scene)
    maps = network_maps(net, view.depth)
    quality_only = decode({k: v for k, v in maps.items() if k != "holds"}, view.mask, view, net.head.decoding, T_WORLD_ROBOT, 20, scene)
    assert [g.pixel for g in everything] == [g.pixel for g in quality_only] and len(everything) >= 2
    assert all(g.holds == pytest.approx(1.0) for g in everything)

    # the network now predicts that the best grasp's object does not hold: none of its peaks is proposed
    u, v = everything[0].pixel
    best_object = view.object_ids[v, u]
    logits = np.where(view.object_ids == best_object, -20.0, 20.0)
    with_holds_logits(net, logits)
    gated = plan_network(net, view, T_WORLD_ROBOT, top=20, scene=scene)
    assert gated and all(view.object_ids[g.pixel[1], g.pixel[0]] != best_object for g in gated)
    assert all(g.holds >= 0.5 for g in gated)
    others = {int(view.object_ids[g.pixel[1], g.pixel[0]]) for g in everything} - {int(best_object)}
    assert {int(view.object_ids[g.pixel[1], g.pixel[0]]) for g in gated} == others  # the other objects' grasps remain

    with_holds_logits(net, np.full(shape, -20.0))  # nothing holds: no grasp, not a grasp that would drop
    assert plan_network(net, view, T_WORLD_ROBOT, top=20, scene=scene) == []


def test_the_picking_planner_uses_the_predicted_holds(registry, scene_view, tmp_path):
    scene, view = scene_view
    path = save_checkpoint(tmp_path / "net", bignet(GRIPPER, registry=registry, config=SLIM, seed=2).eval())
    executor = ChameleonExecutor(ChameleonSpec())
    planner = BigNetPlanner(str(path), GRIPPER)
    first = planner.choose(view, scene, executor.model, executor, np.random.default_rng(0)).grasp
    u, v = first.pixel
    with_holds_logits(planner.network, np.where(view.object_ids == view.object_ids[v, u], -20.0, 20.0))
    other = planner.choose(view, scene, executor.model, executor, np.random.default_rng(0)).grasp
    assert other is not None and other.object_id != first.object_id
    with_holds_logits(planner.network, np.full(view.depth.shape, -20.0))
    assert planner.choose(view, scene, executor.model, executor, np.random.default_rng(0)).grasp is None


def test_a_checkpoint_from_before_the_holds_output_loads_and_plans_on_its_quality_alone(registry, scene_view, tmp_path):
    scene, view = scene_view
    head = without_holds(bignet(GRIPPER, registry=registry).head)
    old = bignet(head=head, config=SLIM, gripper=GRIPPER, spec=ChameleonSpec().model_dump(mode="json"), seed=2).eval()
    path = save_checkpoint(tmp_path / "old", old)
    loaded = load_model(path)
    assert [o.map for o in loaded.head.outputs] == ["quality", "direction", "step"]  # the head it was trained with
    assert loaded.head.decoding.holds_map == "holds"  # its decoding names holds, which its maps do not carry
    maps = network_maps(loaded, view.depth)
    assert "holds" not in maps
    grasps = plan_network(loaded, view, T_WORLD_ROBOT, top=10, scene=scene)
    plain = decode(maps, view.mask, view, loaded.head.decoding.with_updates(holds_map=None), T_WORLD_ROBOT, 10, scene)
    assert grasps and [g.pixel for g in grasps] == [g.pixel for g in plain] and all(g.holds is None for g in grasps)
    executor = ChameleonExecutor(ChameleonSpec())
    choice = BigNetPlanner(str(path), GRIPPER).choose(view, scene, executor.model, executor, np.random.default_rng(0))
    assert choice.grasp is not None and choice.grasp.pixel == grasps[0].pixel


def test_a_predicted_approach_pointing_down_is_turned_up(model, scene_view):
    scene, view = scene_view
    maps = network_maps(model, view.depth)
    down = np.array([0.6, 0.0, -0.8], np.float32)
    maps["direction"] = np.broadcast_to(down[:, None, None], maps["direction"].shape).copy()
    grasps = decode(maps, view.mask, view, model.head.decoding, T_WORLD_ROBOT, 5, scene)
    assert grasps and all(np.allclose(g.direction_world, -down, atol=1e-6) for g in grasps)
