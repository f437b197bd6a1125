"""What a single texture image shows of its material: shading, highlights and their statistics.

The classic estimator (`chord_pipeline.pipelines.classic`) reads the material from these measurements, without a
network. Every function here is position-independent: it depends on a pixel's neighbourhood, never on where the
pixel sits in the image, so estimating a circularly shifted tileable image gives the shifted maps. Neighbourhoods
wrap around the borders (`periodic=True`, for tileable inputs) or are mirrored (`periodic=False`).

Under one directional light and the reference renderer (`chord_pipeline.physics.render`), a pixel's linear radiance
is `b * (a + (1 - F) E cos(N, L) / pi) + specular` for a dielectric, and `a b + specular(F0 = b)` for a metal
(`a = 0.3`, the reference's ambient). Two consequences drive the estimator:

- Lambertian shading of relief is roughly symmetric around its local mean and darkens cavities, so the
  high-pass log-luminance of a dielectric leans negative (skewness below about 0.3 on the procedural set). A
  metal has no diffuse term: its relief shows only through specular highlights, sparse and bright, so its
  high-pass log-luminance is strongly positively skewed (2.4 to 5 on the procedural metals).
- A highlight is a narrow bright excess over the albedo times the diffuse shading; a de-lit basecolor must not
  keep it.
"""

from __future__ import annotations

import math

import torch

from ..utils.image_ops import gaussian_blur, luminance
from .render import Lights, render

LOG_FLOOR = 1e-4


def diffuse_shading(normal: torch.Tensor, light_direction: torch.Tensor) -> torch.Tensor:
    """Radiance of a white, fully rough dielectric on `normal` under one directional light, `[B, 3, H, W]`.

    The reference renderer (ambient included) with an orthographic view, so the shading depends on the normal and
    the light only. Dividing a linear image by it removes the shading the normal explains.

    Args:
        normal: `[B, 3, H, W]` encoded normal map (DirectX).
        light_direction: `[B, 3]` light vectors in the renderer's (row, col, z) frame, used as given.
    """
    ones = torch.ones_like(normal[:, :1])
    lights = Lights.directional(light_direction[:, None, :], normalize=False)
    return render(torch.ones_like(normal), normal, ones, torch.zeros_like(ones), lights, view="orthographic")[:, 0]


def log_luminance_detail(linear: torch.Tensor, sigma: float, periodic: bool = True) -> torch.Tensor:
    """High-pass log-luminance `log Y - blur(log Y, sigma)`, `[B, 1, H, W]`: relative brightness detail at scales
    below `sigma` pixels, independent of the image's exposure."""
    log_y = torch.log(luminance(linear).clamp(min=LOG_FLOOR))
    return log_y - gaussian_blur(log_y, sigma, periodic)


def local_skewness(detail: torch.Tensor, sigma: float, periodic: bool = True) -> torch.Tensor:
    """Skewness of a zero-mean detail image over Gaussian windows of `sigma` pixels, `[B, 1, H, W]`:
    `E[d^3] / E[d^2]^(3/2)`, 0 where the window holds no detail."""
    second = gaussian_blur(detail**2, sigma, periodic)
    third = gaussian_blur(detail**3, sigma, periodic)
    return third / second.clamp(min=1e-10) ** 1.5


def suppress_highlights(albedo: torch.Tensor, sigma: float, tolerance: float, periodic: bool = True) -> torch.Tensor:
    """Removes narrow bright excesses from a linear albedo estimate.

    A pixel whose luminance exceeds the geometric mean of its neighbourhood (Gaussian window of `sigma` pixels) by
    more than the factor `1 + tolerance` is scaled down to that bound, its chromaticity kept. Albedo detail within
    the tolerance is untouched.

    Returns:
        The albedo without the highlights, `[B, 3, H, W]`.
    """
    y = luminance(albedo).clamp(min=LOG_FLOOR)
    bound = torch.exp(gaussian_blur(torch.log(y), sigma, periodic)) * (1.0 + tolerance)
    return albedo * (torch.minimum(y, bound) / y)


def saturation(rgb: torch.Tensor) -> torch.Tensor:
    """HSV saturation `(max - min) / max` of `[B, 3, H, W]`, `[B, 1, H, W]` (0 where the pixel is black)."""
    high, low = rgb.amax(dim=1, keepdim=True), rgb.amin(dim=1, keepdim=True)
    return (high - low) / high.clamp(min=1e-3)


def region_vote(mask: torch.Tensor, sigma: float, periodic: bool = True) -> torch.Tensor:
    """Majority vote of a binary map over Gaussian windows of `sigma` pixels: isolated picks vanish and regions
    keep smooth borders."""
    return (gaussian_blur(mask.float(), sigma, periodic) > 0.5).float()


def shading_height(
    detail: torch.Tensor,
    light_direction: torch.Tensor,
    shading_weight: float = 1.0,
    prior_weight: float = 0.3,
    luminance_height: float = 1.0,
) -> torch.Tensor:
    """The height whose shading explains a log-luminance detail image, in closed form on the torus.

    First-order Lambertian shading makes the relative brightness detail `S` the slope along the light:
    `N.l / N0.l - 1 = -(dh/dl) / l_z`. Along the light that fixes `h`; across it, nothing does, so a prior pulls `h`
    toward `luminance_height * S` ("dark is low"):
    `min_h |D_l h + l_z S|^2 * shading_weight^2 + prior_weight |h - luminance_height S|^2`, solved per frequency
    with the forward-difference symbols of `chord_pipeline.physics.height.height_to_normal` (so the height's
    normal is exactly what the fit saw). Periodic by construction; mirror-extend `detail` for an image that does not
    tile.

    Args:
        detail: `[B, 1, H, W]` high-pass log-luminance (`log_luminance_detail`).
        light_direction: `[B, 3]` light vectors in the renderer's (row, col, z) frame (normalised here).

    Returns:
        `[B, 1, H, W]` height in pixel units (for a normal of strength 1), in `detail`'s dtype.
    """
    height, width = detail.shape[-2:]
    unit = torch.nn.functional.normalize(light_direction, dim=-1)  # [B,3] in (row, col, z)
    l_row, l_col, l_z = (unit[:, i].view(-1, 1, 1) for i in range(3))
    w_row = torch.fft.fftfreq(height, dtype=torch.float64)[:, None] * 2 * math.pi
    w_col = torch.fft.rfftfreq(width, dtype=torch.float64)[None, :] * 2 * math.pi
    d_row, d_col = torch.exp(1j * w_row) - 1, torch.exp(1j * w_col) - 1  # [H,1], [1,W']
    d_light = l_row * d_row + l_col * d_col  # [B,H,W']
    target = torch.fft.rfft2((-(l_z * shading_weight)[:, None] * detail).double())  # [B,1,H,W']
    prior = torch.fft.rfft2((luminance_height * detail).double())
    numerator = shading_weight * d_light.conj()[:, None] * target + prior_weight * prior
    denominator = shading_weight**2 * (d_light.abs() ** 2)[:, None] + prior_weight
    return torch.fft.irfft2(numerator / denominator, s=(height, width)).to(detail.dtype)
