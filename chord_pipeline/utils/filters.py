"""Filters that respect tiling: Gaussian smoothing computed in the Fourier domain on the torus (or on the mirror
extension for images that do not tile)."""

from __future__ import annotations

import math

import torch


def _frequencies(size: int, device, dtype) -> torch.Tensor:
    return torch.fft.fftfreq(size, device=device, dtype=dtype) * 2 * math.pi


def gaussian_blur(image: torch.Tensor, sigma: float, periodic: bool = True) -> torch.Tensor:
    """Gaussian blur of `[B, C, H, W]` with standard deviation `sigma` pixels, exact on the torus (`periodic`) or on
    the image's mirror extension (no seams, no dark borders from zero padding)."""
    if sigma <= 0:
        return image
    if not periodic:
        height, width = image.shape[-2:]
        mirrored = torch.cat([image, image.flip(-2)], dim=-2)
        mirrored = torch.cat([mirrored, mirrored.flip(-1)], dim=-1)
        return gaussian_blur(mirrored, sigma, periodic=True)[..., :height, :width]
    height, width = image.shape[-2:]
    real = image.float() if image.dtype in (torch.float16, torch.bfloat16) else image
    rows = _frequencies(height, image.device, real.dtype)
    cols = torch.fft.rfftfreq(width, device=image.device, dtype=real.dtype) * 2 * math.pi
    # Transfer function of a sampled Gaussian: exp(-sigma^2 w^2 / 2).
    transfer = torch.exp(-0.5 * sigma**2 * (rows[:, None] ** 2 + cols[None, :] ** 2))
    blurred = torch.fft.irfft2(torch.fft.rfft2(real) * transfer, s=(height, width))
    return blurred.to(image.dtype)
