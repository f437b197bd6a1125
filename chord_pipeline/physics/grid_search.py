"""Per-pixel grid search of roughness and metalness (paper eqs. 4-6, reference section 6).

For every pixel, render the predicted basecolor and normal under the estimated light with each of the 82
candidates `(r, m)` and keep the one closest to the texture image. The reference renders the full candidate grid
at once (about 4 GB at 1024x1024); here everything that does not depend on `(r, m)` is computed once per chunk of
pixels, and each candidate then costs a handful of fused operations, so memory stays flat in the number of
candidates and in the image size.

With `m` in {0, 1} the rendering is affine in the specular lobe `S(r) = D(r) G(r) / (4 cos(N,V) cos(N,L) + eps)`:
`R(r, m) = a_m + S(r) * c_m` per channel, with `a_m` (diffuse + ambient) and `c_m` (Fresnel times irradiance)
independent of `r`.
"""

from __future__ import annotations

import math

import torch

from ..utils.validation import check_image_tensor, check_light_direction, check_same_size
from .color import srgb_to_linear
from .lighting import CHORD_DISTANT_POWER, CHORD_LIGHT_COLOR
from .render import (
    REFERENCE_AMBIENT,
    ViewMode,
    clamped_dot,
    ggx_distribution,
    normal_map_to_frame,
    schlick_fresnel,
    schlick_ggx_geometry,
    specular_denominator,
    view_directions,
)

# Paper eq. 5: 41 roughness values (25 + 5i) / 255 and binary metalness, in r-major order.
ROUGHNESS_CANDIDATES: tuple[float, ...] = tuple((25 + 5 * i) / 255 for i in range(41))
METALNESS_CANDIDATES: tuple[float, ...] = (0.0, 1.0)
# Chunks small enough to stay in a CPU's cache; on an accelerator, large enough to keep kernel launches few.
CPU_CHUNK_PIXELS = 1 << 16
ACCELERATOR_CHUNK_PIXELS = 1 << 22


def search_roughness_metalness(
    image: torch.Tensor,
    basecolor: torch.Tensor,
    normal: torch.Tensor,
    light_direction: torch.Tensor,
    view: ViewMode = "perspective",
    chunk_pixels: int | None = None,
) -> torch.Tensor:
    """The roughness/metalness pair that best re-renders each pixel (paper eq. 6).

    The error is `sum over RGB of |lin(image) - R(b, n, r, m)|` with the reference renderer (Chord's distant light
    of power 0.1, ambient `0.3 * albedo`), and ties go to the earliest candidate in r-major order, as in the
    reference.

    Args:
        image: `[B, 3, H, W]` the texture image, sRGB in [0, 1].
        basecolor: `[B, 3, H, W]` predicted basecolor, sRGB in [0, 1].
        normal: `[B, 3, H, W]` predicted normal map, encoded in [0, 1] (DirectX); it need not be unit length.
        light_direction: `[B, 3]` or `[3]` light vector in the renderer's (row, col, z) frame, used as given (see
            `estimate_light_direction`).
        view: `"perspective"` (the reference's camera at (0, 0, 10)) or `"orthographic"`, a position-independent
            view that makes the search shift-equivariant; it deviates from what Chord v1 was trained with.
        chunk_pixels: Pixels processed at a time; bounds the working memory (default: 65,536 on CPU, 4M on an
            accelerator).

    Returns:
        `[B, 2, H, W]`: roughness (channel 0) and metalness (channel 1).
    """
    check_image_tensor("image", image, channels=3)
    check_image_tensor("basecolor", basecolor, channels=3)
    check_image_tensor("normal", normal, channels=3)
    check_same_size(image=image, basecolor=basecolor, normal=normal)
    light_direction = check_light_direction(light_direction, image.shape[0]).to(image.device, image.dtype)
    if chunk_pixels is None:
        chunk_pixels = CPU_CHUNK_PIXELS if image.device.type == "cpu" else ACCELERATOR_CHUNK_PIXELS
    if not isinstance(chunk_pixels, int) or chunk_pixels < 1:
        raise ValueError(f"`chunk_pixels` must be a positive integer, got {chunk_pixels!r}.")
    batch, _, height, width = image.shape
    device, dtype = image.device, image.dtype

    # Everything per pixel, flattened to [B, C, H*W] so that chunks are contiguous slices.
    def flat(tensor: torch.Tensor) -> torch.Tensor:
        return tensor.reshape(tensor.shape[0], tensor.shape[1], -1)

    target = flat(srgb_to_linear(image))  # [B,3,HW]
    albedo = flat(srgb_to_linear(basecolor))  # [B,3,HW]
    normals = normal_map_to_frame(normal).reshape(batch, -1, 3)  # [B,HW,3]
    views = view_directions(height, width, view, device, dtype).reshape(1, -1, 3)  # [1,HW,3]
    irradiance = torch.tensor(CHORD_LIGHT_COLOR, device=device, dtype=dtype).view(1, 3, 1) * CHORD_DISTANT_POWER
    light = light_direction[:, None, :]  # [B,1,3]

    roughness = torch.empty(batch, height * width, device=device, dtype=dtype)
    metalness = torch.empty_like(roughness)
    for start in range(0, height * width, chunk_pixels):
        chunk = slice(start, start + chunk_pixels)
        roughness[:, chunk], metalness[:, chunk] = _search_chunk(
            target[..., chunk], albedo[..., chunk], normals[:, chunk], views[:, chunk], light, irradiance
        )
    return torch.stack([roughness, metalness], dim=1).view(batch, 2, height, width)


def _search_chunk(
    target: torch.Tensor,
    albedo: torch.Tensor,
    normal: torch.Tensor,
    view: torch.Tensor,
    light: torch.Tensor,
    irradiance: torch.Tensor,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Grid search over one chunk: `target`, `albedo` `[B,3,n]`; `normal` `[B,n,3]`, `view` `[1,n,3]`, `light`
    `[B,1,3]`; returns roughness and metalness `[B, n]`."""
    half = torch.nn.functional.normalize(light + view, dim=-1)  # [B,n,3]

    def cosine(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
        return clamped_dot(a, b).transpose(1, 2)  # [B,1,n]

    cos_nl, cos_nv, cos_nh, cos_hv = (
        cosine(normal, light),
        cosine(normal, view),
        cosine(normal, half),
        cosine(half, view),
    )
    shading = irradiance * cos_nl  # [B,3,n]
    ambient = REFERENCE_AMBIENT * albedo
    # m = 0: dielectric, F0 = 0.04; m = 1: metal, F0 = albedo and no diffuse.
    fresnel_dielectric = schlick_fresnel(torch.full_like(cos_hv, 0.04), cos_hv)  # [B,1,n]
    fresnel_metal = schlick_fresnel(albedo, cos_hv)  # [B,3,n]
    diffuse = (1.0 - fresnel_dielectric) * albedo / math.pi
    # R(r, m) = a_m + S(r) c_m, so the residual is (target - a_m) - S(r) c_m.
    residual_base = (target - ambient - diffuse * shading, target - ambient)
    lobe_scale = (fresnel_dielectric * shading, fresnel_metal * shading)
    denominator = specular_denominator(cos_nl, cos_nv)

    best_error = torch.full_like(cos_nl[:, 0], math.inf)  # [B,n]
    best_index = torch.zeros_like(best_error, dtype=torch.long)
    residual = torch.empty_like(target)
    index = 0
    for r in ROUGHNESS_CANDIDATES:
        lobe = ggx_distribution(cos_nh, r) * schlick_ggx_geometry(cos_nl, cos_nv, r) / denominator  # [B,1,n]
        for m in range(len(METALNESS_CANDIDATES)):
            torch.addcmul(residual_base[m], lobe, lobe_scale[m], value=-1.0, out=residual)
            error = residual.abs_().sum(dim=1)  # [B,n]
            better = error < best_error  # strict: ties keep the earlier candidate
            best_error = torch.where(better, error, best_error)
            best_index.masked_fill_(better, index)
            index += 1
    candidates_r = torch.tensor(ROUGHNESS_CANDIDATES, device=target.device, dtype=target.dtype)
    candidates_m = torch.tensor(METALNESS_CANDIDATES, device=target.device, dtype=target.dtype)
    num_m = len(METALNESS_CANDIDATES)
    return candidates_r[best_index // num_m], candidates_m[best_index % num_m]
