"""A classic (non-learned) Chord estimator: the same chain, with analytic steps instead of the diffusion model.

It runs anywhere in seconds and returns the same `ChordPipelineOutput` as `ChordPipeline`, so the CLI and the app
use it when no weights are present (labelled as such). Every step is position-independent (neighbourhoods, an
orthographic view; no step knows where a pixel sits), so a circularly shifted tileable input gives the shifted
maps, and every map of a tileable input tiles. The steps follow the chain:

1. light direction: Chord's convention (textures generated for Chord are lit from the top-left) or, with
   `light="estimate"`, from the approximate irradiance (`estimate_light_direction`). The search reads the
   image-wide gradient a directional light leaves; with an analytic basecolor, albedo variation at the same scale
   swamps it (on the procedural set its azimuth error is near chance), which is why it is not the default here;
2. normal from shading and luminance detail: the height whose derivative along the light explains the shading
   (first-order Lambertian shading, `N.l / N0.l - 1 = -(dh/dl) / l_z`), regularised toward the luminance detail
   ("dark is low"), solved in closed form in the Fourier domain on the torus (or on the mirror extension of an
   input that does not tile);
3. metalness, decided per region from the skewness of the high-pass log-luminance
   (`chord_pipeline.physics.appearance`): a metal shows its relief through sparse bright highlights only; or from
   an untinted grey (the reference renderer tints a dielectric's diffuse term with the light's warm colour, not a
   metal's ambient term);
4. basecolor de-lit: the image over the diffuse shading of the estimated normal (or, on metal, over the ambient
   term, a metal having no diffuse reflection), without the low-frequency light falloff, highlights suppressed;
5. roughness: a level per region (metal or dielectric), lowered where highlights dominate (sharp, sparse
   highlights: glossy); where the image shows no highlight the region keeps the typical level instead of
   per-pixel noise;
6. height by periodic integration of the normal, ambient occlusion from the height (as for Chord).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from ...maps import TARGETS, pack_rou_met
from ...physics.appearance import (
    diffuse_shading,
    local_skewness,
    log_luminance_detail,
    region_vote,
    saturation,
    shading_height,
    suppress_highlights,
)
from ...physics.color import linear_to_srgb, srgb_to_linear
from ...physics.height import height_to_normal
from ...physics.irradiance import approximate_irradiance
from ...physics.lighting import chord_light, estimate_light_direction
from ...physics.occlusion import DEFAULT_AMBIENT_OCCLUSION_STRENGTH
from ...physics.render import REFERENCE_AMBIENT
from ...utils import image_ops
from ...utils.image_ops import gaussian_blur
from ..chord.estimation import (
    DEFAULT_PROCESSING_RESOLUTION,
    GRID_SEARCH_VIEWS,
    ChordPipelineOutput,
    check_estimation_arguments,
    check_tileable_override,
    finalize_chain_output,
    prepare_estimation_inputs,
)
from ..chord.image_processor import ChordImageProcessor, PipelineImageInput

MODEL_NAME = "classic (no weights)"
LIGHT_SOURCES: tuple[str, ...] = ("chord", "estimate")
# What each map of the classic estimator is good for (the README's benchmark gives the figures); the app shows it.
MAP_NOTES: dict[str, str] = {
    "basecolor": "de-lit: shading and highlights removed; usable",
    "normal": "from shading and luminance detail; usable for relief that the light shows",
    "height": "integrated from the normal; tiles",
    "roughness": "a per-region level: flat glossy and flat rough dielectrics look alike under one light, so both "
    "read as the typical level; glossier where highlights dominate",
    "metalness": "only where the image shows metal (highlight-dominated relief, or a metal's untinted grey)",
    "ambient_occlusion": "computed from the height, not estimated",
}


@dataclass
class ClassicSettings:
    """Knobs of the classic estimator, tuned on the procedural test set (`chord eval --procedural`); lengths in
    pixels are at a 256-pixel image and scale with the image's shorter edge.

    Args:
        low_frequency_sigma: Blur (as a fraction of the image's shorter edge) that defines low-frequency shading.
        light_search_sigma: The same for the first basecolor, made only to estimate the light.
        low_frequency_strength: Exponent of the low-frequency shading correction (0 = none, 1 = full).
        detail_sigma: Blur separating shading detail from its local mean (normal solve).
        shading_weight: Weight of the shading term in the normal solve.
        luminance_height: Height (pixels per unit of log-luminance detail) of the "dark is low" prior.
        prior_weight: Weight of that prior.
        normal_strength: Scale applied to the solved height before taking its normal.
        delight_strength: How much of the estimated normal's shading the basecolor loses (0 = none, 1 = all); the
            normal is only an estimate, and dividing by the shading of a wrong normal prints it into the basecolor.
        highlight_sigma: Neighbourhood of the highlight suppression.
        highlight_tolerance: Relative brightness over the neighbourhood above which a basecolor pixel is a
            highlight.
        metal_detail_sigma: Blur separating the detail whose skewness marks metal.
        metal_window: Window (Gaussian sigma) of that skewness, and of the majority vote that makes regions.
        metal_skewness: Skewness above which a region is metal.
        metal_saturation: Saturation below which a region is metal: a metal's colour is its own (the
            reference's ambient term is not tinted by the light), while a dielectric's diffuse reflection takes
            the light's warm tint, so only the neutral metals (steel, aluminium, chrome) look exactly grey.
        metal_color_sigma: Blur before that colour is read.
        roughness_level: Roughness of a dielectric region whose detail shows no highlights (skewness 0 or less):
            flat glossy and flat rough dielectrics look alike under one light, so this is a prior, the typical
            level.
        metal_roughness: The same for a metal region.
        roughness_slope: Roughness lost per unit of positive skewness (highlight-dominated regions are glossier).
        roughness_range: The roughness level's bounds.
        roughness_window: Window (Gaussian sigma) over which the level is read.
    """

    low_frequency_sigma: float = 0.3
    light_search_sigma: float = 0.3
    low_frequency_strength: float = 1.0
    detail_sigma: float = 6.0
    shading_weight: float = 1.0
    luminance_height: float = 1.0
    prior_weight: float = 0.3
    normal_strength: float = 1.0
    delight_strength: float = 1.0
    highlight_sigma: float = 3.0
    highlight_tolerance: float = 0.3
    metal_detail_sigma: float = 3.0
    metal_window: float = 16.0
    metal_skewness: float = 1.2
    metal_saturation: float = 0.03
    metal_color_sigma: float = 2.0
    roughness_level: float = 0.8
    metal_roughness: float = 0.4
    roughness_slope: float = 0.05
    roughness_range: tuple[float, float] = (0.25, 0.9)
    roughness_window: float = 32.0


class ClassicChordEstimator:
    """Same call shape and output as `ChordPipeline`, no weights, CPU in seconds.

    Args:
        settings (`ClassicSettings`, *optional*): The estimator's knobs.
        tileable (`bool`, defaults to `True`): Treat inputs as tileable (periodic filtering and height); `False`
            mirrors at the borders instead.
        light (`str`, defaults to `"chord"`): Light to assume when the call gives none: `"chord"`, the top-left light
            of Chord's generation convention, or `"estimate"`, the irradiance-based search.
    """

    name = MODEL_NAME
    size_multiple = 1  # any processing resolution

    def __init__(self, settings: ClassicSettings | None = None, tileable: bool = True, light: str = "chord"):
        if light not in LIGHT_SOURCES:
            raise ValueError(f"`light` must be one of {LIGHT_SOURCES}, got {light!r}.")
        self.settings = settings or ClassicSettings()
        self.tileable = tileable
        self.light = light
        self.image_processor = ChordImageProcessor()

    @torch.no_grad()
    def __call__(
        self,
        image: PipelineImageInput,
        processing_resolution: int | None = None,
        light_direction: torch.Tensor | None = None,
        grid_search_view: str | None = None,
        tiled: bool = False,
        output_type: str = "np",
        return_dict: bool = True,
        ambient_occlusion_strength: float = DEFAULT_AMBIENT_OCCLUSION_STRENGTH,
        tileable: bool | None = None,
    ) -> ChordPipelineOutput | tuple:
        """Estimates the material of each image: the `MaterialEstimator` call, every argument with the meaning the
        protocol gives it.

        The classic steps search no per-pixel roughness/metalness grid, so `grid_search_view` is checked and has
        nothing to apply to. Their cost is linear in the pixels and they see the whole image at once, so `tiled`
        (native detail for inputs larger than `processing_resolution`) estimates the whole image at native size.
        `tileable` overrides the estimator's own setting for this call (`None`: keep it): `False` for an input that
        does not tile (its borders are mirrored instead of wrapped, and the maps do not tile either)."""
        tileable = check_tileable_override(tileable)
        if tileable is None:
            tileable = self.tileable
        if not isinstance(tiled, bool):
            raise ValueError(f"`tiled` must be a bool, got {tiled!r}.")
        if processing_resolution is None:
            processing_resolution = DEFAULT_PROCESSING_RESOLUTION
        images, light_direction = prepare_estimation_inputs(image, light_direction)  # [N,3,H,W], [N,3] or None
        view = grid_search_view or GRID_SEARCH_VIEWS[0]
        check_estimation_arguments(images, processing_resolution, light_direction, output_type, view)
        height, width = images.shape[-2:]
        work = images
        if processing_resolution and not tiled and max(height, width) > processing_resolution:
            size = self.image_processor.processing_size(height, width, processing_resolution, 1)
            work = self.image_processor.resize(images, size, tileable)
        maps = self.estimate(work, light_direction, tileable)
        for name in TARGETS:
            maps[name] = self.image_processor.resize(maps[name], (height, width), tileable)
        output = finalize_chain_output(maps, tileable, output_type, ambient_occlusion_strength)
        return output if return_dict else output.to_tuple()

    def estimate(
        self, image: torch.Tensor, light_direction: torch.Tensor | None = None, periodic: bool | None = None
    ) -> dict[str, torch.Tensor]:
        """The classic chain on `[B, 3, H, W]`; returns raw `basecolor`, `normal`, `rou_met`, `light_direction`.
        `periodic` defaults to the estimator's `tileable`."""
        s = self.settings
        periodic = self.tileable if periodic is None else periodic
        scale = min(image.shape[-2:]) / 256  # the settings' pixel lengths are at 256 pixels
        linear = srgb_to_linear(image)  # [B,3,H,W]
        # 1. The light: given, Chord's convention, or searched on the irradiance of a first basecolor (the image
        # over a flat white surface's shading, low-frequency shading removed).
        if light_direction is None and self.light == "chord":
            # Chord's light from the top-left, in the form the light search returns: (cos a, sin a, sqrt(0.5)).
            light_direction = chord_light().vectors.expand(image.shape[0], -1)  # [B,3]
        elif light_direction is None:
            flat = torch.tensor([0.5, 0.5, 1.0]).view(1, 3, 1, 1).expand_as(image)
            first = self._delit(linear, flat, chord_light().vectors, s.light_search_sigma, periodic)
            light_direction = estimate_light_direction(
                approximate_irradiance(image, linear_to_srgb(first.clamp(0, 1)))
            )
        light_direction = light_direction.expand(image.shape[0], -1)
        # 2. Normal from shading and luminance detail, under that light.
        normal = self._normal(linear, light_direction, periodic, scale)
        # 3. Metal regions: highlight-dominated detail, or a metal's untinted grey.
        detail = log_luminance_detail(linear, s.metal_detail_sigma * scale, periodic)
        skewness = local_skewness(detail, s.metal_window * scale, periodic)  # [B,1,H,W]
        neutral = saturation(gaussian_blur(image, s.metal_color_sigma * scale, periodic)) < s.metal_saturation
        metalness = region_vote((skewness > s.metal_skewness) | neutral, s.metal_window * scale, periodic)
        # 4. Basecolor: de-lit, highlights suppressed; a metal's visible colour is its ambient term alone.
        albedo = self._delit(linear, normal, light_direction, s.low_frequency_sigma, periodic)
        albedo = suppress_highlights(albedo, s.highlight_sigma * scale, s.highlight_tolerance, periodic)
        shading = diffuse_shading(normal, light_direction)
        metal_albedo = albedo * shading / REFERENCE_AMBIENT
        basecolor = linear_to_srgb(torch.lerp(albedo, metal_albedo, metalness).clamp(0, 1))
        # 5. Roughness: the level the regional skewness and metalness read.
        roughness = self._roughness(skewness, metalness, periodic, scale)
        rou_met = pack_rou_met(roughness, metalness)
        return {"basecolor": basecolor, "normal": normal, "rou_met": rou_met, "light_direction": light_direction}

    def _roughness(
        self, skewness: torch.Tensor, metalness: torch.Tensor, periodic: bool, scale: float
    ) -> torch.Tensor:
        """Roughness per region: the metal's or the dielectric's level, lowered where the regional skewness says
        highlights dominate."""
        s = self.settings
        regional = gaussian_blur(skewness, s.roughness_window * scale, periodic)
        base = torch.lerp(
            torch.full_like(metalness, s.roughness_level), torch.full_like(metalness, s.metal_roughness), metalness
        )
        low, high = s.roughness_range
        return (base - s.roughness_slope * regional.clamp(min=0)).clamp(low, high)

    def _delit(
        self,
        linear: torch.Tensor,
        normal: torch.Tensor,
        light: torch.Tensor,
        low_frequency_sigma: float,
        periodic: bool,
    ) -> torch.Tensor:
        """Linear image / (diffuse shading of white on `normal`) / low-frequency shading -> linear albedo.

        The light search needs the image-wide brightness gradient a directional light leaves, so its first
        basecolor removes only the shading at scales above `light_search_sigma`, where albedo variation has
        averaged out."""
        s = self.settings
        light = light.expand(linear.shape[0], -1)
        shading = diffuse_shading(normal.expand_as(linear), light)
        flat = diffuse_shading(torch.tensor([0.5, 0.5, 1.0]).view(1, 3, 1, 1).expand_as(linear), light)
        shading = flat * (shading / flat.clamp(min=1e-3)) ** s.delight_strength
        albedo = linear / shading.clamp(min=1e-3)
        luminance = image_ops.luminance(albedo)
        sigma = low_frequency_sigma * min(linear.shape[-2:])
        low = gaussian_blur(luminance, sigma, periodic)
        low = low / low.mean(dim=(-2, -1), keepdim=True).clamp(min=1e-6)
        return albedo / low.clamp(min=1e-3) ** s.low_frequency_strength

    def _normal(self, linear: torch.Tensor, light: torch.Tensor, periodic: bool, scale: float) -> torch.Tensor:
        """The normal of `shading_height` on the torus, or on the mirror extension of an input that does not tile
        (so its borders carry no wrap-around slope)."""
        s = self.settings
        log_luminance = torch.log(image_ops.luminance(linear).clamp(min=1e-4))  # [B,1,H,W]
        detail = log_luminance - gaussian_blur(log_luminance, s.detail_sigma * scale, periodic)
        if not periodic:
            detail = torch.cat([detail, detail.flip(-1)], dim=-1)
            detail = torch.cat([detail, detail.flip(-2)], dim=-2)
        solved = shading_height(detail, light, s.shading_weight, s.prior_weight, s.luminance_height)  # pixel units
        normal = height_to_normal(solved * s.normal_strength, strength=1.0)
        return normal[..., : linear.shape[-2], : linear.shape[-1]]
