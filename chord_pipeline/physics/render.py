"""The differentiable Cook-Torrance renderer of Chord (paper section 4.1, reference section 7).

Microfacet BRDF with the Trowbridge-Reitz (GGX) distribution, the Schlick-GGX geometry term and Schlick's Fresnel
approximation, evaluated per pixel on a flat plane seen from above. Everything is batched over images and over
lights and differentiable.

The scene is the reference's (`chord_pipeline.physics.geometry`): a 10 x 10 plane at z = 0 seen by a camera at
`(0, 0, 10)`, everything in its (row, col, z) frame, the first coordinate running down the rows. Lights are
`Lights` sets (`chord_pipeline.physics.lighting`, where Chord's light `CHORD_LIGHT`, from the top-left, is
defined). The normal map is read in the DirectX (Y-down) convention, whose G channel is the row-axis component
(see `chord_pipeline.physics.normals`).

Two modes:
- `"reference"`: exactly what Chord v1 was trained with: directional light vectors used as given (not
  normalised), and a constant ambient term `0.3 * albedo`.
- `"physical"`: unit light vectors and no ambient term.
"""

from __future__ import annotations

import math
from typing import Literal

import torch

from ..utils.validation import check_image_tensor, check_same_size
from .color import linear_to_srgb, srgb_to_linear
from .geometry import CAMERA_POSITION, PLANE_SIZE, pixel_positions
from .lighting import CHORD_DISTANT_POWER, CHORD_LIGHT, CHORD_LIGHT_COLOR, CHORD_POINT_POWER, Lights
from .normals import convert_normal_convention

# The scene and the lights are defined in `geometry` and `lighting`; their names stay importable from here.
__all__ = [
    "CAMERA_POSITION",
    "CHORD_DISTANT_POWER",
    "CHORD_LIGHT_COLOR",
    "CHORD_LIGHT_DIRECTION",
    "CHORD_POINT_POWER",
    "PLANE_SIZE",
    "REFERENCE_AMBIENT",
    "Lights",
    "RenderMode",
    "ViewMode",
    "clamped_dot",
    "cook_torrance",
    "ggx_distribution",
    "light_vectors",
    "normal_map_to_frame",
    "pixel_positions",
    "relight",
    "render",
    "schlick_fresnel",
    "schlick_ggx_geometry",
    "specular_denominator",
    "view_directions",
]

RenderMode = Literal["reference", "physical"]
ViewMode = Literal["perspective", "orthographic"]

# The reference's prior light (its direction comes from the top-left), under its old name.
CHORD_LIGHT_DIRECTION = CHORD_LIGHT
REFERENCE_AMBIENT = 0.3
_SPECULAR_EPS = 0.001


# The shading below keeps vectors in the last dimension ([..., H, W, 3]), as the reference does: its float32
# rounding (normalising over a contiguous last dimension) is part of what the golden vectors pin down, and specular
# peaks of low-roughness pixels amplify a one-ulp difference in cos(N, H) to 1e-4.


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


def clamped_dot(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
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
    cos_nl, cos_nv, cos_nh, cos_hv = (
        clamped_dot(normal, light),
        clamped_dot(normal, view),
        clamped_dot(normal, half),
        clamped_dot(half, view),
    )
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
        lights: The lights (default: Chord's light, `CHORD_LIGHT`, normalised).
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
