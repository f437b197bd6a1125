"""Lights: the light sets the renderer takes, Chord's light and the paper's evaluation lights (each stated once),
and the light-direction search from the approximate irradiance (paper supp. A.2, reference section 5).

Chord's light is the directional light from the top-left of the image: the reference's prior light, the light its
estimator assumes for generated textures, the light of the generation fine-tune's texture library. Its direction
`CHORD_LIGHT` is given in the renderer's (row, col, z) frame (see `chord_pipeline.physics.geometry`); on screen it
sits at azimuth `CHORD_LIGHT_AZIMUTH` (135 degrees) and about 35.3 degrees of elevation, the elevation the light
search returns.

The paper renders every test material "under four directional lights positioned at the image corners" and
measures *Relit* under "nine predefined point lights and directional lights" without listing them; the nine here
are this project's definition: the four corner directional lights, four point lights above the middle of each
edge, and one point light above the centre, all in Chord's light colour.

The light search: a directional light brightens the side of the image it comes from. After heavy smoothing, the
search finds the direction `d` in the image plane that best splits the brightness: the sum over pixels on the `d`
side minus the sum on the other side is largest.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F

from ..utils.image_ops import REC601, luminance, median_filter
from ..utils.validation import check_image_tensor
from .geometry import CAMERA_POSITION, pixel_positions

__all__ = [
    "CHORD_DISTANT_POWER",
    "CHORD_LIGHT",
    "CHORD_LIGHT_AZIMUTH",
    "CHORD_LIGHT_COLOR",
    "CHORD_POINT_POWER",
    "CORNER_AZIMUTHS",
    "LIGHT_ELEVATION",
    "Lights",
    "chord_light",
    "corner_lights",
    "estimate_light_direction",
    "random_training_light",
    "relit_lights",
    "smoothed_radiance",
]

# The reference's lights (reference section 7): one colour, a power for distant and one for point lights.
CHORD_LIGHT_COLOR = (23.47, 21.31, 20.79)
CHORD_DISTANT_POWER = 0.1
CHORD_POINT_POWER = 10.0
# Chord's light: the direction towards it, (row, col, z), as the reference's prior light states it (the reference
# normalises it; so does `Lights.directional` by default).
CHORD_LIGHT: tuple[float, float, float] = (-1.0, -1.0, 1.0)
# Its azimuth on screen, in the convention of `Lights.from_angles` ("up" on screen is -row): 135 degrees.
CHORD_LIGHT_AZIMUTH = math.degrees(math.atan2(-CHORD_LIGHT[0], CHORD_LIGHT[1]))
# The light search returns (cos a, sin a, sqrt(0.5)) without normalising the vector (length sqrt(1.5)), reference
# section 5.9; Chord's light has this elevation.
LIGHT_ELEVATION = math.sqrt(0.5)
# The paper's evaluation lights: directional, from the four image corners (screen azimuths, degrees).
CORNER_AZIMUTHS = (45.0, 135.0, 225.0, 315.0)
# The relit point lights: this high above the plane, the edge ones this far from the centre (the plane's units).
POINT_LIGHT_HEIGHT = 6.0
EDGE_OFFSET = 3.5


@dataclass(frozen=True)
class Lights:
    """A set of `L` lights in the renderer's (row, col, z) frame.

    Args:
        vectors: `[L, 3]` (shared by the batch) or `[B, L, 3]` (per image): the direction towards the light for a
            directional light, the position for a point light.
        intensity: `[L, 3]` or `[B, L, 3]`: colour times power, per RGB channel. Point lights fall off with the
            squared distance.
        is_point: `[L]` booleans, `True` for point lights.
    """

    vectors: torch.Tensor
    intensity: torch.Tensor
    is_point: torch.Tensor

    def __post_init__(self) -> None:
        for name in ("vectors", "intensity"):
            value = getattr(self, name)
            if not isinstance(value, torch.Tensor) or value.ndim not in (2, 3) or value.shape[-1] != 3:
                shape = tuple(value.shape) if isinstance(value, torch.Tensor) else type(value).__name__
                raise ValueError(f"`{name}` must be a tensor of shape [L, 3] or [B, L, 3], got {shape}.")
        if self.vectors.shape != self.intensity.shape or self.is_point.shape != (self.vectors.shape[-2],):
            raise ValueError(
                "`vectors` and `intensity` must have the same shape and `is_point` one entry per light, got shapes "
                f"{tuple(self.vectors.shape)}, {tuple(self.intensity.shape)} and {tuple(self.is_point.shape)}."
            )

    @property
    def num_lights(self) -> int:
        return self.vectors.shape[-2]

    @classmethod
    def directional(
        cls,
        direction: torch.Tensor | tuple[float, float, float] = CHORD_LIGHT,
        color: tuple[float, float, float] | torch.Tensor = CHORD_LIGHT_COLOR,
        power: float = CHORD_DISTANT_POWER,
        normalize: bool = True,
    ) -> Lights:
        """Directional lights from `direction` `[3]`, `[L, 3]` or `[B, L, 3]` (towards the light).

        `normalize=False` keeps the vector's length, as the reference does with its estimated light (section 5.9).
        """
        vectors = _as_light_tensor("direction", direction)
        if normalize:
            vectors = torch.nn.functional.normalize(vectors, dim=-1)
        return cls._make(vectors, color, power, is_point=False)

    @classmethod
    def point(
        cls,
        position: torch.Tensor | tuple[float, float, float] = CAMERA_POSITION,
        color: tuple[float, float, float] | torch.Tensor = CHORD_LIGHT_COLOR,
        power: float = CHORD_POINT_POWER,
    ) -> Lights:
        """Point lights at `position` `[3]`, `[L, 3]` or `[B, L, 3]` in the plane's units (it spans 10 x 10)."""
        return cls._make(_as_light_tensor("position", position), color, power, is_point=True)

    @classmethod
    def from_angles(
        cls,
        azimuth: float | torch.Tensor,
        elevation: float | torch.Tensor = 45.0,
        color: tuple[float, float, float] | torch.Tensor = CHORD_LIGHT_COLOR,
        power: float = CHORD_DISTANT_POWER,
    ) -> Lights:
        """Directional lights from angles in degrees, as an artist reads them on screen.

        `azimuth` 0 is a light from the right of the image, 90 from the top, 135 from the top-left (Chord's
        convention), counter-clockwise as seen on screen; `elevation` 90 is straight above.
        """
        azimuth = torch.deg2rad(torch.as_tensor(azimuth, dtype=torch.float32)).reshape(-1)
        elevation = torch.deg2rad(torch.as_tensor(elevation, dtype=torch.float32)).reshape(-1)
        azimuth, elevation = torch.broadcast_tensors(azimuth, elevation)
        # The frame is (row, col, z): "up" on screen is -row.
        direction = torch.stack(
            [
                -torch.sin(azimuth) * torch.cos(elevation),
                torch.cos(azimuth) * torch.cos(elevation),
                torch.sin(elevation),
            ],
            dim=-1,
        )
        return cls.directional(direction, color, power)

    @classmethod
    def cat(cls, lights: list[Lights]) -> Lights:
        """Concatenates light sets along the light dimension (per-image sets must share the batch size)."""
        if not lights:
            raise ValueError("`lights` must be a non-empty list of `Lights`.")
        batches = {light.vectors.shape[0] for light in lights if light.vectors.ndim == 3}
        if len(batches) > 1:
            raise ValueError(f"`lights` mixes per-image light sets of different batch sizes {sorted(batches)}.")
        batched, batch = bool(batches), next(iter(batches), 1)

        def expand(tensor: torch.Tensor) -> torch.Tensor:
            return tensor.expand(batch, -1, -1) if batched and tensor.ndim == 2 else tensor

        return cls(
            vectors=torch.cat([expand(light.vectors) for light in lights], dim=-2),
            intensity=torch.cat([expand(light.intensity) for light in lights], dim=-2),
            is_point=torch.cat([light.is_point for light in lights]),
        )

    @classmethod
    def _make(cls, vectors: torch.Tensor, color, power: float, is_point: bool) -> Lights:
        color = torch.as_tensor(color, dtype=vectors.dtype, device=vectors.device)
        if color.shape[-1] != 3:
            raise ValueError(f"`color` must have 3 (RGB) components, got shape {tuple(color.shape)}.")
        intensity = (color * power).expand_as(vectors).clone()
        flags = torch.full((vectors.shape[-2],), is_point, dtype=torch.bool, device=vectors.device)
        return cls(vectors=vectors, intensity=intensity, is_point=flags)

    def to(self, device: torch.device | str, dtype: torch.dtype) -> Lights:
        return Lights(self.vectors.to(device, dtype), self.intensity.to(device, dtype), self.is_point.to(device))


def _as_light_tensor(name: str, value: torch.Tensor | tuple[float, ...]) -> torch.Tensor:
    tensor = torch.as_tensor(value, dtype=torch.float32) if not isinstance(value, torch.Tensor) else value.float()
    if tensor.ndim == 1:
        tensor = tensor[None]
    if tensor.ndim not in (2, 3) or tensor.shape[-1] != 3 or not torch.isfinite(tensor).all():
        raise ValueError(f"`{name}` must be finite with shape [3], [L, 3] or [B, L, 3], got {tuple(tensor.shape)}.")
    return tensor


def chord_light(azimuth_degrees: torch.Tensor | float = CHORD_LIGHT_AZIMUTH) -> Lights:
    """Chord's directional light (by default) or the same light turned to other azimuths (degrees, screen
    convention of `Lights.from_angles`), with the unnormalised elevation component `sqrt(0.5)` that the reference's
    light search returns (reference section 5.9), so a rendering made with it is what the estimator expects."""
    azimuth = torch.deg2rad(torch.as_tensor(azimuth_degrees, dtype=torch.float32)).reshape(-1)
    # Screen azimuth -> (row, col): "up" on screen is -row.
    direction = torch.stack(
        [-torch.sin(azimuth), torch.cos(azimuth), torch.full_like(azimuth, LIGHT_ELEVATION)], dim=-1
    )
    return Lights.directional(direction, normalize=False)


def corner_lights() -> Lights:
    """The paper's four evaluation lights: directional, from the image corners, at Chord's elevation."""
    return chord_light(torch.tensor(CORNER_AZIMUTHS))


def relit_lights() -> Lights:
    """Nine lights for the *Relit* metric: 4 corner directional, 4 edge point lights, 1 central point light."""
    edges = torch.tensor(
        [[-EDGE_OFFSET, 0.0], [EDGE_OFFSET, 0.0], [0.0, -EDGE_OFFSET], [0.0, EDGE_OFFSET], [0.0, 0.0]]
    )
    positions = torch.cat([edges, torch.full((5, 1), POINT_LIGHT_HEIGHT)], dim=1)
    # Point lights fall off with the squared distance: scale the power so the centre is as bright as Chord's
    # reference point light at the camera, (0, 0, 10).
    power = CHORD_POINT_POWER * (POINT_LIGHT_HEIGHT / CAMERA_POSITION[2]) ** 2
    return Lights.cat([corner_lights(), Lights.point(positions, CHORD_LIGHT_COLOR, power)])


def random_training_light(generator: torch.Generator | None = None) -> Lights:
    """Chord's light turned to a uniformly random azimuth (the paper's training setup)."""
    azimuth = torch.rand((), generator=generator) * 360.0
    return chord_light(azimuth)


# --- the light search ------------------------------------------------------------------------------------------

SHORT_SIDE = 64
BOX_SIZE = 11
MEDIAN_SIZE = 25
ANGLE_SAMPLES = 7
ANGLE_TOLERANCE = math.pi / 90


def smoothed_radiance(irradiance: torch.Tensor) -> torch.Tensor:
    """Greyscale, resize to a short side of 64, 11x11 box mean, 25x25 median, min-max: `[B, 1, h, w]` in [0, 1]."""
    # Rec. 601 luma weights, as the reference's greyscale conversion.
    grey = luminance(irradiance, REC601)  # [B,1,H,W]
    height, width = grey.shape[-2:]
    short, long = min(height, width), max(height, width)
    # The long side is truncated, as torchvision's Resize(64) computes it.
    long = int(SHORT_SIDE * long / short)
    size = (SHORT_SIDE, long) if height <= width else (long, SHORT_SIDE)
    grey = F.interpolate(grey, size=size, mode="bilinear", align_corners=False, antialias=True)  # [B,1,h,w]
    pad = BOX_SIZE // 2
    grey = F.avg_pool2d(F.pad(grey, (pad, pad, pad, pad), mode="reflect"), BOX_SIZE, stride=1)
    grey = (grey * 255.0).clamp(0.0, 255.0)
    grey = median_filter(grey, MEDIAN_SIZE)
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
