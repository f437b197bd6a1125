"""Nearest 2x upsampling followed by a 3x3 convolution, computed at the input's resolution (the sub-pixel form).

The upsamplers of the Stable Diffusion UNets and VAE decoders (diffusers' `Upsample2D`) repeat every pixel into a 2x2
block and convolve the result with a 3x3 kernel. Each output pixel of that convolution falls in one of four phases
`(a, b)` (its row and column parity), and over the repeated image the 3x3 window of a phase reads only 2x2 distinct
input pixels, with the kernel's taps that land on the same input pixel summed:

- along one axis, phase 0 reads the input at offsets (-1, 0) with taps `(w[0], w[1] + w[2])`, phase 1 at offsets
  (0, +1) with taps `(w[0] + w[1], w[2])` (`subpixel_kernels`);
- so the upsampler is four 2x2 convolutions of the input, one per phase, interleaved (`upsample_conv`).

That is the same function (float rounding aside) for 16 instead of 36 multiply-adds per output pixel and channel
pair, and the 4x larger repeated image is never built. The padding carries over exactly: padding the repeated image
by one pixel (zeros or wrap-around) is padding the input by one pixel the same way. In the SD 2.1 VAE decoder the
upsamplers are about 28% of the multiply-adds (README, Performance, has the measured speed-up).

`set_fast_upsampling(module)` swaps the `forward` of every eligible `Upsample2D` in `module` for the sub-pixel form
(an attribute of the instance, reversible with `enabled=False`; diffusers itself is not changed). The swapped forward
checks at each call that its layer still is the plain case (no norm, a plain 3x3 `nn.Conv2d` with padding 1 and no
hooks: not a LoRA wrapper, say; the default output size) and otherwise runs the original.
"""

from __future__ import annotations

import types

import torch
import torch.nn.functional as F
from diffusers.models.upsampling import Upsample2D
from torch import nn

from .seamless import effective_padding_mode, memory_format_of, periodic_pad

__all__ = ["set_fast_upsampling", "subpixel_kernels", "upsample_conv"]


def _two_taps(weight: torch.Tensor, dim: int) -> tuple[torch.Tensor, torch.Tensor]:
    """The 3-tap kernel `weight` along `dim` folded into its two phases' 2-tap kernels (see the module docstring)."""
    first, middle, last = weight.unbind(dim)
    return torch.stack([first, middle + last], dim), torch.stack([first + middle, last], dim)


def subpixel_kernels(weight: torch.Tensor) -> dict[tuple[int, int], torch.Tensor]:
    """The four `[O, C, 2, 2]` phase kernels of a `[O, C, 3, 3]` kernel applied after nearest 2x upsampling, by
    phase `(row parity, column parity)` of the output pixel."""
    if weight.dim() != 4 or tuple(weight.shape[-2:]) != (3, 3):
        raise ValueError(f"`weight` must be a [O, C, 3, 3] kernel, got {tuple(weight.shape)}.")
    rows = _two_taps(weight, 2)
    return {(a, b): kernel for a in (0, 1) for b, kernel in enumerate(_two_taps(rows[a], 3))}


def upsample_conv(
    hidden_states: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor | None, periodic: bool
) -> torch.Tensor:
    """`conv3x3(nearest_upsample_2x(hidden_states))` with padding 1, in the sub-pixel form.

    Args:
        hidden_states: `[B, C, H, W]`.
        weight, bias: The 3x3 convolution's `[O, C, 3, 3]` weight and `[O]` bias (or None).
        periodic: Pad by wrapping around (a circular convolution) instead of with zeros.

    Returns:
        `[B, O, 2H, 2W]`, in the input's memory format.
    """
    batch, _, height, width = hidden_states.shape
    if periodic:
        padded = periodic_pad(hidden_states, (1, 1, 1, 1))
    else:
        padded = F.pad(hidden_states, (1, 1, 1, 1))
    layout = memory_format_of(hidden_states)
    out = torch.empty(
        batch,
        weight.shape[0],
        2 * height,
        2 * width,
        dtype=hidden_states.dtype,
        device=hidden_states.device,
        memory_format=layout,
    )
    for (a, b), kernel in subpixel_kernels(weight).items():
        window = padded[:, :, a : a + height + 1, b : b + width + 1]
        out[:, :, a::2, b::2] = F.conv2d(window, kernel.contiguous(memory_format=layout), bias)
    return out


def _plain_conv(upsampler: Upsample2D) -> nn.Conv2d | None:
    """The upsampler's convolution when the sub-pixel form computes exactly its forward, else None."""
    if (
        upsampler.norm is not None
        or upsampler.use_conv_transpose
        or not (upsampler.interpolate and upsampler.use_conv)
    ):
        return None
    conv = upsampler.conv if upsampler.name == "conv" else upsampler.Conv2d_0
    plain = (
        type(conv) is nn.Conv2d
        and conv.kernel_size == (3, 3)
        and conv.stride == (1, 1)
        and conv.padding == (1, 1)
        and conv.dilation == (1, 1)
        and conv.groups == 1
        and effective_padding_mode(conv) in ("zeros", "circular")
        and not (conv._forward_hooks or conv._forward_pre_hooks)
    )
    return conv if plain else None


def _fast_forward(self: Upsample2D, hidden_states: torch.Tensor, output_size=None, *args, **kwargs) -> torch.Tensor:
    conv = _plain_conv(self)
    default_size = output_size is None or tuple(output_size) == tuple(2 * s for s in hidden_states.shape[-2:])
    if conv is None or not default_size or args or kwargs or hidden_states.shape[1] != self.channels:
        return type(self).forward(self, hidden_states, output_size, *args, **kwargs)
    periodic = effective_padding_mode(conv) == "circular"  # the padding of this call's scope, if any
    return upsample_conv(hidden_states, conv.weight, conv.bias, periodic=periodic)


def set_fast_upsampling(module: nn.Module, enabled: bool = True) -> int:
    """Computes every `Upsample2D` of `module` in the sub-pixel form (`enabled=False`: the original forward again).

    Returns:
        The number of upsamplers switched.
    """
    if not isinstance(enabled, bool):
        raise ValueError(f"`enabled` must be a bool, got {enabled!r}.")
    count = 0
    for upsampler in module.modules():
        if not isinstance(upsampler, Upsample2D):
            continue
        if enabled:
            upsampler.forward = types.MethodType(_fast_forward, upsampler)
        else:
            upsampler.__dict__.pop("forward", None)  # back to the class's own
        count += 1
    return count
