"""The sub-pixel upsampler (`chord_pipeline.models.upsampling`): the same function as nearest 2x upsampling followed
by a 3x3 convolution, in every padding and layout, and only where it is exactly that."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F
from chord_support import tiny_vae
from diffusers.models.upsampling import Upsample2D
from torch import nn

from chord_pipeline.models.seamless import periodic_pad, set_conv_padding
from chord_pipeline.models.upsampling import set_fast_upsampling, subpixel_kernels, upsample_conv


def _reference(x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor, periodic: bool) -> torch.Tensor:
    upsampled = F.interpolate(x, scale_factor=2.0, mode="nearest")
    padded = periodic_pad(upsampled, (1, 1, 1, 1)) if periodic else F.pad(upsampled, (1, 1, 1, 1))
    return F.conv2d(padded, weight, bias)


@pytest.mark.parametrize("periodic", [False, True], ids=["zeros", "periodic"])
@pytest.mark.parametrize("channels_last", [False, True], ids=["contiguous", "channels-last"])
@pytest.mark.parametrize("size", [(5, 7), (8, 8)])
def test_the_subpixel_form_is_the_upsampled_convolution(periodic, channels_last, size):
    generator = torch.Generator().manual_seed(0)
    x = torch.randn(2, 3, *size, generator=generator, dtype=torch.float64)
    weight = torch.randn(4, 3, 3, 3, generator=generator, dtype=torch.float64)
    bias = torch.randn(4, generator=generator, dtype=torch.float64)
    if channels_last:
        x = x.contiguous(memory_format=torch.channels_last)
    out = upsample_conv(x, weight, bias, periodic)
    assert out.shape == (2, 4, 2 * size[0], 2 * size[1])
    assert torch.allclose(out, _reference(x, weight, bias, periodic), rtol=0, atol=1e-12)
    assert out.is_contiguous(memory_format=torch.channels_last if channels_last else torch.contiguous_format)


def test_subpixel_kernels_fold_the_taps_that_read_one_pixel():
    weight = torch.arange(9.0).view(1, 1, 3, 3)  # rows (0 1 2), (3 4 5), (6 7 8)
    kernels = subpixel_kernels(weight)
    # Phase (0, 0) reads rows and columns at offsets (-1, 0): the first tap alone, then the other two summed.
    assert kernels[0, 0][0, 0].tolist() == [[0.0, 1 + 2], [3 + 6, 4 + 5 + 7 + 8]]
    assert kernels[1, 1][0, 0].tolist() == [[0 + 1 + 3 + 4, 2 + 5], [6 + 7, 8.0]]
    assert sum(kernel.sum() for kernel in kernels.values()) == 4 * weight.sum()  # each tap used once per phase
    with pytest.raises(ValueError, match="`weight`"):
        subpixel_kernels(torch.zeros(1, 1, 5, 5))


@pytest.mark.parametrize("mode", ["zeros", "circular"])
def test_a_decoder_with_fast_upsampling_decodes_the_same_and_switches_back(mode):
    vae = tiny_vae().double()
    set_conv_padding(vae, mode)
    latent = torch.randn(1, 4, 6, 5, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
    with torch.no_grad():
        expected = vae.decode(latent).sample
        assert set_fast_upsampling(vae) == 1
        fast = vae.decode(latent).sample
        assert set_fast_upsampling(vae, enabled=False) == 1
        again = vae.decode(latent).sample
    assert torch.allclose(fast, expected, rtol=0, atol=1e-10)
    assert torch.equal(again, expected)
    assert not any("forward" in module.__dict__ for module in vae.modules() if isinstance(module, Upsample2D))


def test_anything_but_the_plain_case_runs_the_original_forward(monkeypatch):
    upsampler = Upsample2D(3, use_conv=True).double()
    x = torch.randn(1, 3, 4, 4, dtype=torch.float64)
    set_fast_upsampling(upsampler)
    calls = []
    import chord_pipeline.models.upsampling as upsampling

    original = upsampling.upsample_conv
    monkeypatch.setattr(
        upsampling, "upsample_conv", lambda *args, **kwargs: calls.append(1) or original(*args, **kwargs)
    )
    plain = upsampler(x)
    assert len(calls) == 1
    # An explicit output size other than 2x, a hook on the convolution, or a wrapped convolution: the original.
    assert upsampler(x, output_size=(9, 9)).shape[-2:] == (9, 9) and len(calls) == 1
    handle = upsampler.conv.register_forward_hook(lambda module, args, output: output * 2)
    assert torch.allclose(upsampler(x), 2 * plain) and len(calls) == 1
    handle.remove()

    class Wrapped(nn.Conv2d):
        pass

    wrapped = Wrapped(3, 3, 3, padding=1).double()
    wrapped.load_state_dict(upsampler.conv.state_dict())
    upsampler.conv = wrapped
    assert torch.allclose(upsampler(x), plain) and len(calls) == 1
    with pytest.raises(ValueError, match="`enabled`"):
        set_fast_upsampling(upsampler, enabled="yes")
