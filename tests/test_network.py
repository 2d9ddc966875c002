"""BIG-Net: the paper's numbers, the authors' parameter count, full-resolution outputs at 240 and 480 px,
output ranges from the declared activations, heads from every plugin, seeded weights, input errors."""

from __future__ import annotations

import dataclasses

import pytest
import torch
from torch import nn

from biggrasp.errors import NetworkError
from biggrasp.heads import NetworkHeadSpec
from biggrasp.network import BigNetConfig, ResidualBlock, bignet, count_parameters
from biggrasp.network.blocks import CBAM, Up

AUTHORS_PARAMETERS = 2_409_161  # the authors' released BIG_Net with its three chameleon heads
HOLDS_HEAD_PARAMETERS = 128 * 3 * 3 + 1  # ours: the holds output's 3x3 conv on the quality branch's 128 channels, and its bias
GRIPPER = "chameleon_dhef"


def papers_text_arrangement(head: NetworkHeadSpec) -> NetworkHeadSpec:
    """The chameleon head with CBAM where the paper's text puts it: the direction branch only."""
    data = head.model_dump()
    for branch in data["branches"]:
        branch["attention"] = branch["name"] == "direction"
    return NetworkHeadSpec.model_validate(data)


@pytest.fixture(scope="module")
def chameleon_net(registry):
    return bignet(GRIPPER, registry=registry).eval()


def test_chameleon_network_has_the_authors_parameter_count_plus_the_holds_head(chameleon_net):
    # the plugin's head follows the authors' code (CBAM in the quality and step branches): their count exactly
    # for Q, D and S, plus one 3x3 conv for the holds output ours adds to the quality branch
    holds = chameleon_net.branches["quality"].heads["holds"]
    assert count_parameters(holds) == HOLDS_HEAD_PARAMETERS == 1_153
    assert count_parameters(chameleon_net) - count_parameters(holds) == AUTHORS_PARAMETERS
    n = count_parameters(chameleon_net)
    assert n == 2_410_314 and abs(n - AUTHORS_PARAMETERS) <= 0.02 * AUTHORS_PARAMETERS


def test_the_papers_text_arrangement_is_within_2_percent_of_the_authors_count(chameleon_net):
    n = count_parameters(bignet(head=papers_text_arrangement(chameleon_net.head)))
    assert n == 2_408_615 + HOLDS_HEAD_PARAMETERS and abs(n - AUTHORS_PARAMETERS) <= 0.02 * AUTHORS_PARAMETERS


def test_the_papers_numbers_are_the_layers(chameleon_net):
    convs = [m for m in chameleon_net.encoder.modules() if isinstance(m, nn.Conv2d)]
    assert [(c.in_channels, c.out_channels, c.kernel_size, c.stride) for c in convs] == [
        (1, 128, (9, 9), (2, 2)), (128, 64, (3, 3), (2, 2)), (64, 32, (3, 3), (2, 2))]
    assert len(chameleon_net.trunk) == 3 and all(isinstance(b, ResidualBlock) and b.cbam is None for b in chameleon_net.trunk)
    assert set(chameleon_net.branches) == {"quality", "direction", "step"}
    for name, branch in chameleon_net.branches.items():
        assert len(branch.blocks) == 3
        assert all((b.cbam is not None) == (name in ("quality", "step")) for b in branch.blocks)  # the head declares attention there
        ups = [m[0] for m in branch.decoder if isinstance(m, Up)]
        assert [(u.in_channels, u.out_channels, u.kernel_size, u.stride) for u in ups] == [
            (32, 32, (3, 3), (2, 2)), (32, 64, (3, 3), (2, 2)), (64, 128, (9, 9), (2, 2))]
        assert all(h.kernel_size == (3, 3) and h.in_channels == 128 for h in branch.heads.values())
    assert {name: list(b.heads) for name, b in chameleon_net.branches.items()} == {
        "quality": ["quality", "holds"], "direction": ["direction"], "step": ["step"]}


def test_maps_come_out_at_full_resolution_for_240_and_480_px_inputs(chameleon_net):
    model = chameleon_net.to(memory_format=torch.channels_last)
    for size in (240, 480):
        depth = 0.7 + 0.05 * torch.rand(1, 1, size, size)
        with torch.no_grad():
            out = model(depth.to(memory_format=torch.channels_last))
        assert list(out) == ["quality", "holds", "direction", "step"]
        assert out["quality"].shape == (1, 1, size, size)
        assert out["holds"].shape == (1, 1, size, size)
        assert out["direction"].shape == (1, 3, size, size)
        assert out["step"].shape == (1, 1, size, size)


def test_outputs_lie_in_the_ranges_their_activations_declare(registry):
    torch.manual_seed(3)
    depth = 0.6 + 0.2 * torch.rand(2, 1, 64, 64)
    for name in ("chameleon_dhef", "suction", "jaw"):
        model = bignet(name, registry=registry, seed=1).eval()
        with torch.no_grad():
            out = model(depth)
        for output in model.head.outputs:
            y = out[output.map]
            assert y.shape == (2, output.channels, 64, 64) and torch.isfinite(y).all()
            if output.activation == "sigmoid":
                assert y.min() >= 0 and y.max() <= output.scale
            elif output.activation == "tanh":
                assert y.min() >= -output.scale and y.max() <= output.scale
            elif output.activation == "l2_normalize":
                assert torch.allclose(y.norm(dim=1), torch.full((2, 64, 64), output.scale), atol=1e-5)
    spec = registry.gripper(GRIPPER).spec_model.parse({})
    step = bignet(GRIPPER, registry=registry).outputs["step"]
    assert step.activation == "sigmoid" and step.scale == spec.max_depth_m  # S in metres, up to the deepest step


def test_every_gripper_with_a_head_gets_its_own_branches(registry):
    for name, definition in registry.grippers.items():
        if definition.network_head is None:
            continue
        model = bignet(name, registry=registry)
        head = definition.network_head(definition.spec_model.parse({}))
        assert list(model.branches) == [b.name for b in head.branches]
        assert list(model.outputs) == [o.map for o in head.outputs]
        assert model.gripper == name and model.spec == definition.spec_model.parse({}).model_dump(mode="json")


def test_a_gripper_without_a_head_is_refused_by_name(registry):
    definition = dataclasses.replace(registry.gripper(GRIPPER), name="headless", network_head=None)
    fake = dataclasses.replace(registry, grippers={**registry.grippers, "headless": definition})
    with pytest.raises(NetworkError, match="'headless' declares no network head"):
        bignet("headless", registry=fake)


def test_the_seed_fixes_the_initial_weights_and_leaves_the_global_rng_alone(registry):
    torch.manual_seed(123)
    before = torch.random.get_rng_state()
    a = bignet("jaw", registry=registry, seed=5).state_dict()
    assert torch.equal(torch.random.get_rng_state(), before)
    b = bignet("jaw", registry=registry, seed=5).state_dict()
    c = bignet("jaw", registry=registry, seed=6).state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert not torch.equal(a["encoder.0.0.weight"], c["encoder.0.0.weight"])


@pytest.mark.parametrize(
    ("depth", "message"),
    [
        (torch.zeros(1, 1, 60, 64), "multiples of 8 px"),
        (torch.zeros(1, 2, 64, 64), r"shape \(N, 1, H, W\)"),
        (torch.zeros(1, 64, 64), r"shape \(N, 1, H, W\)"),
        (torch.zeros(1, 1, 64, 64, dtype=torch.int32), "float tensor"),
    ],
)
def test_bad_input_is_refused_with_a_clear_message(registry, depth, message):
    model = bignet("jaw", registry=registry)
    with pytest.raises(NetworkError, match=message):
        model(depth)


def test_cbam_gates_scale_features_by_values_in_0_1():
    torch.manual_seed(0)
    block = CBAM(32).eval()
    x = torch.rand(2, 32, 8, 8) + 0.1  # positive features: each gate may only shrink them
    y = block(x)
    assert y.shape == x.shape and (y >= 0).all() and (y <= x).all()


def test_a_smaller_backbone_is_a_configuration():
    config = BigNetConfig(encoder_channels=(16, 8), encoder_kernels=(5, 3), trunk_blocks=1)
    head = NetworkHeadSpec.model_validate({
        "branches": [{"name": "q", "blocks": 1, "outputs": [{"map": "quality", "channels": 1, "activation": "sigmoid"}]}],
        "decoding": {},
    })
    model = bignet(head=head, config=config)
    assert config.stride == 4
    with torch.no_grad():
        assert model(torch.rand(1, 1, 12, 20))["quality"].shape == (1, 1, 12, 20)
    with pytest.raises(Exception, match="kernels must be odd"):
        BigNetConfig(encoder_kernels=(4, 3, 3))


def test_folding_batchnorm_keeps_the_outputs(registry):
    from biggrasp.network.inference import for_inference

    torch.manual_seed(0)
    model = bignet(GRIPPER, registry=registry, config=BigNetConfig(encoder_channels=(32, 16, 16)))
    with torch.no_grad():  # BatchNorm statistics away from 0 / 1, so folding changes the weights
        model.train()(0.7 + 0.05 * torch.rand(4, 1, 64, 64))
    model.eval()
    fused = for_inference(model)
    assert not any(isinstance(m, nn.BatchNorm2d) for m in fused.modules())
    depth = 0.7 + 0.05 * torch.rand(2, 1, 64, 64)
    with torch.no_grad():
        a, b = model(depth), fused(depth.contiguous(memory_format=torch.channels_last))
    for name in a:
        assert torch.allclose(a[name], b[name], atol=1e-5), name
