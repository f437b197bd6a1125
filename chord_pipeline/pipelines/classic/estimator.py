"""A classic (non-learned) Chord estimator: the same chain, with analytic steps instead of the diffusion model.

It runs anywhere in seconds and returns the same `ChordPipelineOutput` as `ChordPipeline`, so the CLI and the app
use it when no weights are present (labelled as such). The steps follow the chain:

1. basecolor: the image divided by the shading of the reference renderer for a white material on the estimated
   surface, after removing low-frequency shading;
2. light direction: Chord's convention (textures generated for Chord are lit from the top-left) or, with
   `light="estimate"`, from the approximate irradiance (`estimate_light_direction`). The search reads the
   image-wide gradient a directional light leaves; with an analytic basecolor, albedo variation at the same scale
   swamps it (on the procedural set its azimuth error is near chance), which is why it is not the default here;
   with Chord's learned basecolor it works;
3. normal from shading and luminance detail: the height whose derivative along the light explains the shading
   (first-order Lambertian shading, `N.l / N0.l - 1 = -(dh/dl) / l_z`), regularised toward the luminance detail
   ("dark is low"), solved in closed form in the Fourier domain on the torus (periodic, so it tiles);
4. height by periodic integration of the normal, roughness/metalness by the grid search, then cleaned up
   (smoothed roughness, majority-filtered metalness).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from ...maps import TARGETS, pack_rou_met
from ...physics.color import linear_to_srgb, srgb_to_linear
from ...physics.grid_search import search_roughness_metalness
from ...physics.height import height_to_normal
from ...physics.irradiance import approximate_irradiance
from ...physics.lighting import chord_light, estimate_light_direction
from ...physics.render import Lights, render
from ...utils import image_ops
from ...utils.image_ops import gaussian_blur
from ..chord.image_processor import ChordImageProcessor, PipelineImageInput
from ..chord.pipeline_chord import ChordPipelineOutput, check_estimation_arguments, finalize_chain_output

MODEL_NAME = "classic (no weights)"
LIGHT_SOURCES: tuple[str, ...] = ("chord", "estimate")


@dataclass
class ClassicSettings:
    """Knobs of the classic estimator, tuned on the procedural test set (`chord eval --procedural`).

    Args:
        low_frequency_sigma: Blur (as a fraction of the image's shorter edge) that defines low-frequency shading.
        light_search_sigma: The same for the first basecolor, made only to estimate the light.
        low_frequency_strength: Exponent of the low-frequency shading correction (0 = none, 1 = full).
        detail_sigma: Blur (pixels) separating shading detail from its local mean.
        shading_weight: Weight of the shading term in the normal solve.
        luminance_height: Height (pixels per unit of log-luminance detail) of the "dark is low" prior.
        prior_weight: Weight of that prior.
        normal_strength: Scale applied to the solved height before taking its normal.
        roughness_sigma: Smoothing of the grid-searched roughness (pixels).
        roughness_detail: How much of the per-pixel roughness to keep around the image's median (0 = the median
            everywhere): the search is ambiguous where specular reflection is weak, so its per-pixel picks are noisy.
        metalness_sigma: Smoothing before the metalness majority vote (pixels).
    """

    low_frequency_sigma: float = 0.15
    light_search_sigma: float = 0.3
    low_frequency_strength: float = 1.0
    detail_sigma: float = 6.0
    shading_weight: float = 1.0
    luminance_height: float = 1.0
    prior_weight: float = 0.3
    normal_strength: float = 1.0
    roughness_sigma: float = 4.0
    roughness_detail: float = 1.0
    metalness_sigma: float = 4.0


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
        processing_resolution: int | None = 1024,
        light_direction: torch.Tensor | None = None,
        grid_search_view: str = "perspective",
        output_type: str = "np",
        return_dict: bool = True,
        tileable: bool | None = None,
    ) -> ChordPipelineOutput | tuple:
        """Estimates the material of each image (the `MaterialEstimator` call; arguments as `ChordPipeline.__call__`,
        which also takes `batch_size`, `tiled`, `tile_overlap` and `generator`: the classic steps run on whole
        images and draw no noise).

        `tileable` overrides the estimator's own setting for this call (`None`: keep it): `False` for an input that
        does not tile (its borders are mirrored instead of wrapped, and the maps do not tile either)."""
        if tileable is None:
            tileable = self.tileable
        elif not isinstance(tileable, bool):
            raise ValueError(f"`tileable` must be a bool or None, got {tileable!r}.")
        if processing_resolution is None:
            processing_resolution = 0
        images, light_direction = check_estimation_arguments(
            image, processing_resolution, light_direction, output_type, grid_search_view
        )  # [N,3,H,W], [N,3] or None
        height, width = images.shape[-2:]
        work = images
        if processing_resolution and max(height, width) > processing_resolution:
            size = self.image_processor.processing_size(height, width, processing_resolution, 1)
            work = self.image_processor.resize(images, size, tileable)
        maps = self.estimate(work, light_direction, grid_search_view, tileable)
        for name in TARGETS:
            maps[name] = self.image_processor.resize(maps[name], (height, width), tileable)
        output = finalize_chain_output(maps, tileable, output_type)
        return output if return_dict else output.to_tuple()

    def estimate(
        self,
        image: torch.Tensor,
        light_direction: torch.Tensor | None = None,
        grid_search_view: str = "perspective",
        periodic: bool | None = None,
    ) -> dict[str, torch.Tensor]:
        """The classic chain on `[B, 3, H, W]`; returns raw `basecolor`, `normal`, `rou_met`, `light_direction`.
        `periodic` defaults to the estimator's `tileable`."""
        s = self.settings
        periodic = self.tileable if periodic is None else periodic
        linear = srgb_to_linear(image)  # [B,3,H,W]
        # 1. The light: given, Chord's convention, or searched on the irradiance of a first basecolor (the image
        # over a flat white surface's shading, low-frequency shading removed).
        if light_direction is None and self.light == "chord":
            # Chord's light from the top-left, in the form the light search returns: (cos a, sin a, sqrt(0.5)).
            light_direction = chord_light().vectors.expand(image.shape[0], -1)  # [B,3]
        elif light_direction is None:
            flat = torch.tensor([0.5, 0.5, 1.0]).view(1, 3, 1, 1).expand_as(image)
            first = self._basecolor(linear, flat, chord_light().vectors, s.light_search_sigma, periodic)
            light_direction = estimate_light_direction(approximate_irradiance(image, first))  # [B,3]
        # 2. Normal from shading and luminance detail, under that light.
        normal = self._normal(linear, light_direction, periodic)
        # 3. Basecolor again, now dividing out the estimated surface's shading too.
        basecolor = self._basecolor(linear, normal, light_direction, s.low_frequency_sigma, periodic)
        # 4. Roughness and metalness by the grid search, cleaned up.
        rm = search_roughness_metalness(image, basecolor, normal, light_direction, view=grid_search_view)
        roughness = gaussian_blur(rm[:, :1], s.roughness_sigma, periodic)
        median = roughness.flatten(1).median(dim=1).values.view(-1, 1, 1, 1)
        roughness = (median + s.roughness_detail * (roughness - median)).clamp(0, 1)
        metalness = (gaussian_blur(rm[:, 1:], s.metalness_sigma, periodic) > 0.5).float()
        rou_met = pack_rou_met(roughness, metalness)
        return {"basecolor": basecolor, "normal": normal, "rou_met": rou_met, "light_direction": light_direction}

    def _basecolor(
        self,
        linear: torch.Tensor,
        normal: torch.Tensor,
        light: torch.Tensor,
        low_frequency_sigma: float,
        periodic: bool,
    ) -> torch.Tensor:
        """Linear image / (reference shading of white on `normal`) / low-frequency shading -> sRGB basecolor.

        The light search needs the image-wide brightness gradient a directional light leaves (mostly through the
        perspective highlight), so its first basecolor removes only the shading at scales above
        `light_search_sigma`, where albedo variation has averaged out."""
        s = self.settings
        light = light.expand(linear.shape[0], -1)
        white = torch.ones_like(linear)
        shading = render(
            white,
            normal,
            torch.ones_like(linear[:, :1]),
            torch.zeros_like(linear[:, :1]),
            Lights.directional(light[:, None, :], normalize=False),
        )[:, 0]  # [B,3,H,W] radiance of albedo 1
        albedo = linear / shading.clamp(min=1e-3)
        luminance = image_ops.luminance(albedo)
        sigma = low_frequency_sigma * min(linear.shape[-2:])
        low = gaussian_blur(luminance, sigma, periodic)
        low = low / low.mean(dim=(-2, -1), keepdim=True).clamp(min=1e-6)
        albedo = albedo / low.clamp(min=1e-3) ** s.low_frequency_strength
        return linear_to_srgb(albedo.clamp(0, 1))

    def _normal(self, linear: torch.Tensor, light: torch.Tensor, periodic: bool) -> torch.Tensor:
        """Closed-form least squares on the torus: `min |D_l h + l_z S|^2 + mu |h - h_lum|^2`."""
        s = self.settings
        height, width = linear.shape[-2:]
        log_luminance = torch.log(image_ops.luminance(linear).clamp(min=1e-4))  # [B,1,H,W]
        detail = log_luminance - gaussian_blur(log_luminance, s.detail_sigma, periodic)
        unit = torch.nn.functional.normalize(light, dim=-1)  # [B,3] in (row, col, z)
        l_row, l_col, l_z = (unit[:, i].view(-1, 1, 1) for i in range(3))
        # Forward-difference symbols, the discretisation of `height_to_normal`.
        w_row = torch.fft.fftfreq(height, dtype=torch.float64)[:, None] * 2 * math.pi
        w_col = torch.fft.rfftfreq(width, dtype=torch.float64)[None, :] * 2 * math.pi
        d_row, d_col = torch.exp(1j * w_row) - 1, torch.exp(1j * w_col) - 1  # [H,1], [1,W']
        d_light = l_row * d_row + l_col * d_col  # [B,H,W']
        target = torch.fft.rfft2((-(l_z * s.shading_weight)[:, None] * detail).double())  # [B,1,H,W']
        prior = torch.fft.rfft2((s.luminance_height * detail).double())
        numerator = s.shading_weight * d_light.conj()[:, None] * target + s.prior_weight * prior
        denominator = s.shading_weight**2 * (d_light.abs() ** 2)[:, None] + s.prior_weight
        solved = torch.fft.irfft2(numerator / denominator, s=(height, width)).float()  # [B,1,H,W] pixel units
        return height_to_normal(solved * s.normal_strength, strength=1.0)
