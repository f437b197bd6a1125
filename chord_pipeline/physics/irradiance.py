"""The approximate irradiance image that conditions Chord's normal step (paper eq. 3, reference section 4)."""

from __future__ import annotations

import torch

from ..utils.validation import check_image_tensor, check_same_size
from .color import srgb_to_linear

ALBEDO_FLOOR = 1e-4
DISPLAY_GAMMA = 2.2


def approximate_irradiance(image: torch.Tensor, basecolor: torch.Tensor) -> torch.Tensor:
    """`I_IRR = I_RGB / b` (paper eq. 3), tone-mapped as the published weights expect (reference section 4).

    `q = lin(image) / clamp(lin(basecolor), 1e-4, 1)` per channel, then `(1 - exp(-q)) ** (1 / 2.2)`, which maps the
    unbounded ratio back into [0, 1).

    Args:
        image: `[B, 3, H, W]` the texture image, sRGB in [0, 1].
        basecolor: `[B, 3, H, W]` its (predicted) basecolor, sRGB in [0, 1].

    Returns:
        `[B, 3, H, W]` in [0, 1).
    """
    check_image_tensor("image", image, channels=3)
    check_image_tensor("basecolor", basecolor, channels=3)
    check_same_size(image=image, basecolor=basecolor)
    ratio = srgb_to_linear(image) / srgb_to_linear(basecolor).clamp(ALBEDO_FLOOR, 1.0)
    return (1.0 - torch.exp(-ratio)) ** (1.0 / DISPLAY_GAMMA)
