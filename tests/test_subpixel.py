"""A stride-2 transposed conv as one conv and a pixel shuffle: the same outputs and gradients."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from biggrasp.network.subpixel import FixedSubPixel, SubPixelConvTranspose2d, subpixel_conv_transpose, subpixel_decoders


@pytest.mark.parametrize("kernel", [3, 5, 7, 9])
@pytest.mark.parametrize("size", [(1, 1), (5, 8), (12, 7)])
def test_the_subpixel_form_equals_the_transposed_conv_and_its_gradients(kernel, size):
    torch.manual_seed(kernel)
    conv = nn.ConvTranspose2d(3, 4, kernel, stride=2, padding=(kernel - 1) // 2, output_padding=1).double()
    x = torch.randn(2, 3, *size, dtype=torch.float64, requires_grad=True)
    expected = conv(x)
    got = subpixel_conv_transpose(x, conv.weight, conv.bias, conv.padding[0])
    assert got.shape == expected.shape == (2, 4, 2 * size[0], 2 * size[1])
    assert torch.allclose(got, expected, atol=1e-12, rtol=0)
    upstream = torch.randn_like(expected)
    gx, gw, gb = torch.autograd.grad(expected, (x, conv.weight, conv.bias), upstream)
    hx, hw, hb = torch.autograd.grad(got, (x, conv.weight, conv.bias), upstream)
    for a, b in ((gx, hx), (gw, hw), (gb, hb)):
        assert torch.allclose(a, b, atol=1e-11, rtol=0)


def test_fixed_subpixel_equals_the_conv_it_was_made_from_and_odd_layers_are_refused():
    torch.manual_seed(0)
    conv = nn.ConvTranspose2d(4, 2, 9, stride=2, padding=4, output_padding=1).double()
    x = torch.randn(1, 4, 6, 9, dtype=torch.float64)
    assert torch.allclose(FixedSubPixel(conv)(x), conv(x), atol=1e-12, rtol=0)
    for bad in (nn.ConvTranspose2d(4, 2, 4, stride=2, padding=1), nn.ConvTranspose2d(4, 2, 3, stride=1, padding=1),
                nn.ConvTranspose2d(4, 2, 3, stride=2, padding=0, output_padding=1), nn.Conv2d(4, 2, 3)):
        with pytest.raises(ValueError, match="stride-2 transposed conv"):
            SubPixelConvTranspose2d(bad)


def test_bignet_with_subpixel_decoders_keeps_its_state_dict_and_its_outputs():
    from biggrasp.network import bignet
    from biggrasp.network.inference import for_inference

    model = bignet("chameleon_dhef", seed=0).eval()
    swapped = subpixel_decoders(model)
    assert list(swapped.state_dict()) == list(model.state_dict())
    assert not any(isinstance(m, nn.ConvTranspose2d) for m in swapped.modules())
    assert any(isinstance(m, nn.ConvTranspose2d) for m in model.modules())  # the original is untouched
    x = 0.7 + 0.05 * torch.rand(1, 1, 64, 64, generator=torch.Generator().manual_seed(1))
    fixed = subpixel_decoders(for_inference(model, channels_last=False), copy_model=False, fixed=True)
    with torch.no_grad():
        expected, a, b = model(x), swapped(x), fixed(x)
    for name in expected:
        scale = float(expected[name].abs().max()) + 1e-6
        assert float((a[name] - expected[name]).abs().max()) <= 1e-5 * scale, name
        assert float((b[name] - expected[name]).abs().max()) <= 1e-4 * scale, name
