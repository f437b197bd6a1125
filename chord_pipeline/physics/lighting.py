"""Light direction from the approximate irradiance: the energy-decay heuristic (paper supp. A.2, reference
section 5).

A directional light brightens the side of the image it comes from. After heavy smoothing, the search finds the
direction `d` in the image plane that best splits the brightness: the sum over pixels on the `d` side minus the sum
on the other side is largest.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

from ..utils.validation import check_image_tensor
from .render import pixel_positions

# ITU-R BT.601 luma weights, as the reference's greyscale conversion.
_LUMA = (0.2989, 0.587, 0.114)
SHORT_SIDE = 64
BOX_SIZE = 11
MEDIAN_SIZE = 25
ANGLE_SAMPLES = 7
ANGLE_TOLERANCE = math.pi / 90
# The reference returns this elevation component without normalising the vector (length sqrt(1.5)).
LIGHT_ELEVATION = math.sqrt(0.5)


def smoothed_radiance(irradiance: torch.Tensor) -> torch.Tensor:
    """Greyscale, resize to a short side of 64, 11x11 box mean, 25x25 median, min-max: `[B, 1, h, w]` in [0, 1]."""
    weights = torch.tensor(_LUMA, dtype=irradiance.dtype, device=irradiance.device).view(1, 3, 1, 1)
    grey = (irradiance * weights).sum(dim=1, keepdim=True)  # [B,1,H,W]
    height, width = grey.shape[-2:]
    short, long = min(height, width), max(height, width)
    # The long side is truncated, as torchvision's Resize(64) computes it.
    long = int(SHORT_SIDE * long / short)
    size = (SHORT_SIDE, long) if height <= width else (long, SHORT_SIDE)
    grey = F.interpolate(grey, size=size, mode="bilinear", align_corners=False, antialias=True)  # [B,1,h,w]
    pad = BOX_SIZE // 2
    grey = F.avg_pool2d(F.pad(grey, (pad, pad, pad, pad), mode="reflect"), BOX_SIZE, stride=1)
    grey = (grey * 255.0).clamp(0.0, 255.0)
    pad = MEDIAN_SIZE // 2
    windows = F.unfold(F.pad(grey, (pad, pad, pad, pad), mode="reflect"), MEDIAN_SIZE)  # [B,625,h*w]
    grey = windows.median(dim=1).values.view_as(grey)  # odd window: the median is exact
    low = grey.amin(dim=(2, 3), keepdim=True)
    high = grey.amax(dim=(2, 3), keepdim=True)
    return (grey - low) / (high - low).clamp(min=1e-12)


def _split_scores(radiance: torch.Tensor, angles: torch.Tensor) -> torch.Tensor:
    """`score(a) = sum(radiance where p.d > 0) - sum(radiance where p.d < 0)`, `[B, A]` for angles `[B, A]`."""
    height, width = radiance.shape[-2:]
    positions = pixel_positions(height, width, device=radiance.device, dtype=torch.float64)[..., :2]  # [h,w,2]
    positions = F.normalize(positions, dim=-1).reshape(-1, 2)  # [h*w,2]
    directions = torch.stack([torch.cos(angles), torch.sin(angles)], dim=-1)  # [B,A,2]
    side = torch.sign(directions @ positions.T)  # [B,A,h*w]
    return (side * radiance.flatten(1).to(torch.float64)[:, None]).sum(dim=-1)


def estimate_light_direction(irradiance: torch.Tensor) -> torch.Tensor:
    """Estimates the directional light of each image from its approximate irradiance (reference section 5).

    A coarse-to-fine search over the azimuth: 7 angles over the current interval, keep the best, shrink the interval
    around it, until it is narrower than 2 degrees. Runs per image (the reference averages scores over a batch).

    Args:
        irradiance: `[B, 3, H, W]` approximate irradiance in [0, 1] (see `approximate_irradiance`), H, W >= 2.

    Returns:
        `[B, 3]` light directions `(cos a, sin a, sqrt(0.5))` in the renderer's (row, col, z) frame. As in the
        reference, the vector is *not* normalised (length sqrt(1.5)) and the grid search uses it as such.
    """
    check_image_tensor("irradiance", irradiance, channels=3, min_size=2)
    radiance = smoothed_radiance(irradiance)  # [B,1,h,w]
    batch = irradiance.shape[0]
    lo = torch.zeros(batch, dtype=torch.float64, device=irradiance.device)
    hi = torch.full_like(lo, 2 * math.pi)
    steps = torch.arange(ANGLE_SAMPLES, dtype=torch.float64, device=irradiance.device)
    azimuth = torch.zeros_like(lo)
    while True:
        active = hi - lo > ANGLE_TOLERANCE  # [B]
        if not active.any():
            break
        width = hi - lo
        angles = lo[:, None] + steps * width[:, None] / (ANGLE_SAMPLES - 1)  # [B,7]
        scores = _split_scores(radiance, angles)  # [B,7]
        best = angles.gather(1, scores.argmax(dim=1, keepdim=True)).squeeze(1)  # first maximum
        new_lo = best - width / (ANGLE_SAMPLES - 1)
        # The reference computes the new upper bound from the *updated* lower bound.
        new_hi = best + (hi - new_lo) / (ANGLE_SAMPLES - 1)
        azimuth = torch.where(active, best, azimuth)
        lo = torch.where(active, new_lo, lo)
        hi = torch.where(active, new_hi, hi)
    elevation = torch.full_like(azimuth, LIGHT_ELEVATION)
    return torch.stack([torch.cos(azimuth), torch.sin(azimuth), elevation], dim=-1).to(irradiance.dtype)
