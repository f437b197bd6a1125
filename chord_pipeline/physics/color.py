"""sRGB transfer functions (IEC 61966-2-1)."""

from __future__ import annotations

import torch

_SRGB_KNEE = 0.04045
_LINEAR_KNEE = 0.0031308


def srgb_to_linear(image: torch.Tensor) -> torch.Tensor:
    """sRGB-encoded values in [0, 1] to linear values (the piecewise IEC curve, reference section 0)."""
    # `clamp(min=knee)` keeps the power's gradient finite on the linear segment.
    curve = ((image.clamp(min=_SRGB_KNEE) + 0.055) / 1.055) ** 2.4
    return torch.where(image <= _SRGB_KNEE, image / 12.92, curve)


def linear_to_srgb(image: torch.Tensor) -> torch.Tensor:
    """Linear values to sRGB encoding; values above 1 are clipped, as a display would."""
    image = image.clamp(0.0, 1.0)
    curve = 1.055 * image.clamp(min=_LINEAR_KNEE) ** (1.0 / 2.4) - 0.055
    return torch.where(image <= _LINEAR_KNEE, image * 12.92, curve)
