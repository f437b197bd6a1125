"""The differentiable Cook-Torrance renderer of Chord (paper section 4.1, reference section 7).

Microfacet BRDF with the Trowbridge-Reitz (GGX) distribution, the Schlick-GGX geometry term and Schlick's Fresnel
approximation, evaluated per pixel on a flat plane seen from above. Everything is batched over images and over
lights and differentiable.

Geometry (the frame of the reference renderer): the texture covers a `plane_size` x `plane_size` square at z = 0;
a pixel (i, j) of an h x w map sits at `((i + 0.5) / h - 0.5, (j + 0.5) / w - 0.5) * plane_size`, the *first*
coordinate running down the rows and the second along the columns; z points out of the surface towards the camera
at `(0, 0, 10)`. Light directions and positions are given in this (row, col, z) frame: the reference's prior light
`(-1, -1, 1)` comes from the top-left. The normal map is read in the DirectX (Y-down) convention, whose G channel
is the row-axis component (see `chord_pipeline.physics.normals`).

Two modes:
- `"reference"`: exactly what Chord v1 was trained with: directional light vectors used as given (not
  normalised), and a constant ambient term `0.3 * albedo`.
- `"physical"`: unit light vectors and no ambient term.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import torch

from ..utils.validation import check_image_tensor, check_same_size
from .color import linear_to_srgb, srgb_to_linear
from .normals import convert_normal_convention

RenderMode = Literal["reference", "physical"]
ViewMode = Literal["perspective", "orthographic"]

PLANE_SIZE = 10.0
CAMERA_POSITION = (0.0, 0.0, 10.0)
# The reference's prior (distant) light: colour, power, and the direction it comes from (top-left).
CHORD_LIGHT_COLOR = (23.47, 21.31, 20.79)
CHORD_DISTANT_POWER = 0.1
CHORD_POINT_POWER = 10.0
CHORD_LIGHT_DIRECTION = (-1.0, -1.0, 1.0)
REFERENCE_AMBIENT = 0.3
_SPECULAR_EPS = 0.001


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
        direction: torch.Tensor | tuple[float, float, float] = CHORD_LIGHT_DIRECTION,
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


# The shading below keeps vectors in the last dimension ([..., H, W, 3]), as the reference does: its float32
# rounding (normalising over a contiguous last dimension) is part of what the golden vectors pin down, and specular
# peaks of low-roughness pixels amplify a one-ulp difference in cos(N, H) to 1e-4.


def pixel_positions(
    height: int, width: int, plane_size: float = PLANE_SIZE, device=None, dtype=torch.float32
) -> torch.Tensor:
    """Pixel centres on the plane, `[H, W, 3]` in the (row, col, z) frame (reference sections 5.6 and 7)."""
    rows = ((torch.arange(height, device=device, dtype=dtype) + 0.5) / height - 0.5) * plane_size
    cols = ((torch.arange(width, device=device, dtype=dtype) + 0.5) / width - 0.5) * plane_size
    grid_rows, grid_cols = torch.meshgrid(rows, cols, indexing="ij")
    return torch.stack([grid_rows, grid_cols, torch.zeros_like(grid_rows)], dim=-1)


def normal_map_to_frame(normal: torch.Tensor) -> torch.Tensor:
    """Encoded DirectX normal map `[B, 3, H, W]` -> unit normals `[B, H, W, 3]` in the (row, col, z) frame.

    The map's G channel is the row-axis component and R the column-axis one, so the first two channels swap.
    """
    vectors = (normal * 2.0 - 1.0).permute(0, 2, 3, 1)[..., [1, 0, 2]]
    return torch.nn.functional.normalize(vectors, dim=-1)


def view_directions(
    height: int, width: int, view: ViewMode = "perspective", device=None, dtype=torch.float32
) -> torch.Tensor:
    """Unit vectors towards the camera, `[H, W, 3]`: from each pixel for `"perspective"`, `(0, 0, 1)` for
    `"orthographic"` (a camera at infinity, so shading does not depend on the pixel's position)."""
    if view == "orthographic":
        return torch.tensor([0.0, 0.0, 1.0], device=device, dtype=dtype).expand(height, width, 3)
    if view != "perspective":
        raise ValueError(f"`view` must be 'perspective' or 'orthographic', got {view!r}.")
    camera = torch.tensor(CAMERA_POSITION, device=device, dtype=dtype)
    return torch.nn.functional.normalize(camera - pixel_positions(height, width, device=device, dtype=dtype), dim=-1)


def _dot(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Clamped cosine over the last dimension (`cos(x, y) = clamp(x . y, 0, 1)`, reference section 7)."""
    return (a * b).sum(dim=-1, keepdim=True).clamp(0.0, 1.0)


def light_vectors(
    lights: Lights, height: int, width: int, mode: RenderMode, device=None, dtype=torch.float32
) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-pixel light vectors and irradiance, each `[B or 1, L, H, W, 3]` (irradiance per RGB channel)."""
    lights = lights.to(device, dtype)
    vectors = lights.vectors if lights.vectors.ndim == 3 else lights.vectors[None]  # [B,L,3]
    intensity = lights.intensity if lights.intensity.ndim == 3 else lights.intensity[None]  # [B,L,3]
    vectors, intensity = vectors[:, :, None, None], intensity[:, :, None, None]  # [B,L,1,1,3]
    to_light = vectors - pixel_positions(height, width, device=device, dtype=dtype)  # [B,L,H,W,3]
    distance2 = (to_light * to_light).sum(dim=-1, keepdim=True)  # [B,L,H,W,1]
    is_point = lights.is_point.view(1, -1, 1, 1, 1)
    directional = vectors.expand_as(to_light)
    if mode == "physical":
        directional = torch.nn.functional.normalize(directional, dim=-1)
    direction = torch.where(is_point, torch.nn.functional.normalize(to_light, dim=-1), directional)
    irradiance = torch.where(is_point, intensity / distance2, intensity)  # [B,L,H,W,3]
    return direction, irradiance


def schlick_fresnel(f0: torch.Tensor, cos_hv: torch.Tensor) -> torch.Tensor:
    """Schlick's Fresnel approximation `F0 + (1 - F0) (1 - cos(H, V))^5`."""
    return f0 + (1.0 - f0) * (1.0 - cos_hv) ** 5


def ggx_distribution(cos_nh: torch.Tensor, roughness: torch.Tensor | float) -> torch.Tensor:
    """Trowbridge-Reitz (GGX) normal distribution with `alpha = roughness^2`."""
    alpha2 = roughness**4
    return alpha2 / (math.pi * (cos_nh**2 * (alpha2 - 1.0) + 1.0) ** 2)


def schlick_ggx_geometry(cos_nl: torch.Tensor, cos_nv: torch.Tensor, roughness: torch.Tensor | float) -> torch.Tensor:
    """Smith's shadowing-masking with the Schlick-GGX term for each direction, `k = (roughness + 1)^2 / 8`."""
    k = (roughness + 1.0) ** 2 / 8.0
    return cos_nl / (cos_nl * (1.0 - k) + k) * (cos_nv / (cos_nv * (1.0 - k) + k))


def specular_denominator(cos_nl: torch.Tensor, cos_nv: torch.Tensor) -> torch.Tensor:
    """`4 cos(N, V) cos(N, L)`, with the reference's 0.001 that keeps grazing angles finite."""
    return 4.0 * cos_nv * cos_nl + _SPECULAR_EPS


def cook_torrance(
    albedo: torch.Tensor,
    normal: torch.Tensor,
    roughness: torch.Tensor,
    metalness: torch.Tensor,
    light: torch.Tensor,
    view: torch.Tensor,
    irradiance: torch.Tensor,
) -> torch.Tensor:
    """Reflected radiance of the Cook-Torrance BRDF (paper section 4.1), without ambient.

    All arguments broadcast against each other with the vector/colour dimension last: `albedo` linear RGB,
    `normal`, `light` and `view` vectors in the same frame (`normal` and `view` unit length), `roughness` and
    `metalness` single-channel, `irradiance` per RGB channel.
    """
    half = torch.nn.functional.normalize(light + view, dim=-1)
    cos_nl, cos_nv, cos_nh, cos_hv = _dot(normal, light), _dot(normal, view), _dot(normal, half), _dot(half, view)
    fresnel = schlick_fresnel(0.04 + (albedo - 0.04) * metalness, cos_hv)
    diffuse = (1.0 - fresnel) * (1.0 - metalness) * albedo / math.pi
    specular = (
        ggx_distribution(cos_nh, roughness)
        * schlick_ggx_geometry(cos_nl, cos_nv, roughness)
        * fresnel
        / specular_denominator(cos_nl, cos_nv)
    )
    return (diffuse + specular) * irradiance * cos_nl


def render(
    basecolor: torch.Tensor,
    normal: torch.Tensor,
    roughness: torch.Tensor,
    metalness: torch.Tensor,
    lights: Lights,
    mode: RenderMode = "reference",
    view: ViewMode = "perspective",
) -> torch.Tensor:
    """Renders materials under a set of lights.

    Args:
        basecolor: `[B, 3, H, W]` sRGB in [0, 1].
        normal: `[B, 3, H, W]` encoded normal map in [0, 1], DirectX convention.
        roughness: `[B, 1, H, W]` in [0, 1] (perceptual roughness; alpha = roughness^2).
        metalness: `[B, 1, H, W]` in [0, 1].
        lights: `Lights` with `L` lights, shared or per image.
        mode: `"reference"` (Chord v1: directional vectors as given, ambient `0.3 * albedo`) or `"physical"`.
        view: `"perspective"` (camera at (0, 0, 10), as the reference) or `"orthographic"`.

    Returns:
        `[B, L, 3, H, W]` linear RGB radiance (not clipped).
    """
    if mode not in ("reference", "physical"):
        raise ValueError(f"`mode` must be 'reference' or 'physical', got {mode!r}.")
    if not isinstance(lights, Lights):
        raise ValueError(f"`lights` must be a `Lights`, got {type(lights).__name__}.")
    check_image_tensor("basecolor", basecolor, channels=3)
    check_image_tensor("normal", normal, channels=3)
    check_image_tensor("roughness", roughness, channels=1)
    check_image_tensor("metalness", metalness, channels=1)
    check_same_size(basecolor=basecolor, normal=normal, roughness=roughness, metalness=metalness)
    if lights.vectors.ndim == 3 and lights.vectors.shape[0] not in (1, basecolor.shape[0]):
        raise ValueError(
            f"`lights` holds {lights.vectors.shape[0]} per-image light sets for a batch of {basecolor.shape[0]}."
        )
    height, width = basecolor.shape[-2:]
    device, dtype = basecolor.device, basecolor.dtype

    def channels_last(image: torch.Tensor) -> torch.Tensor:
        return image.permute(0, 2, 3, 1)[:, None]  # [B,1,H,W,C]

    albedo = channels_last(srgb_to_linear(basecolor))  # [B,1,H,W,3]
    light, irradiance = light_vectors(lights, height, width, mode, device, dtype)  # [B|1,L,H,W,3]
    radiance = cook_torrance(
        albedo,
        normal_map_to_frame(normal)[:, None],
        channels_last(roughness),
        channels_last(metalness),
        light,
        view_directions(height, width, view, device, dtype),
        irradiance,
    )  # [B,L,H,W,3]
    if mode == "reference":
        radiance = radiance + REFERENCE_AMBIENT * albedo
    return radiance.permute(0, 1, 4, 2, 3)  # [B,L,3,H,W]


def relight(material, lights: Lights | None = None, mode: RenderMode = "physical") -> torch.Tensor:
    """Renders a `Material` for display: `[L, 3, H, W]` sRGB in [0, 1] (one image per light).

    Args:
        material: A `chord_pipeline.Material`.
        lights: The lights (default: Chord's directional light from the top-left).
        mode: Renderer mode, `"physical"` by default; `"reference"` adds Chord v1's ambient term.
    """
    lights = Lights.directional() if lights is None else lights
    normal = material.normal[None]
    if material.normal_convention != "directx":
        normal = convert_normal_convention(normal, material.normal_convention, "directx")
    radiance = render(
        material.basecolor[None],
        normal,
        material.roughness[None],
        material.metalness[None],
        lights,
        mode=mode,
    )
    return linear_to_srgb(radiance[0])
