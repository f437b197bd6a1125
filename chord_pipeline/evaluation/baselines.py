"""Baselines the benchmark compares estimators with.

`PreviousClassicEstimator` is the classic estimator of release 0.1.0.dev0 before issue 12 (the algorithm of
`chord_pipeline.pipelines.classic` at commit cffbe71), kept only as a benchmark baseline, so that `chord eval
--procedural` can show the new classic against the old one. It is frozen: its knobs are constants here, and it must
not be tuned or used to make materials (use `ClassicChordEstimator` for that).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from ..maps import TARGETS, pack_rou_met
from ..physics.appearance import shading_height
from ..physics.color import linear_to_srgb, srgb_to_linear
from ..physics.grid_search import search_roughness_metalness
from ..physics.height import height_to_normal
from ..physics.lighting import chord_light
from ..physics.render import Lights, render
from ..pipelines.chord.estimation import (
    DEFAULT_PROCESSING_RESOLUTION,
    ChordPipelineOutput,
    check_estimation_arguments,
    finalize_chain_output,
    prepare_estimation_inputs,
)
from ..pipelines.chord.image_processor import ChordImageProcessor, PipelineImageInput
from ..utils import image_ops
from ..utils.image_ops import gaussian_blur

PREVIOUS_CLASSIC_NAME = "classic (no weights), before issue 12"


@dataclass(frozen=True)
class PreviousClassicSettings:
    """The previous classic estimator's knobs, frozen at their released values.

    Args:
        low_frequency_sigma: Blur (as a fraction of the image's shorter edge) that defines low-frequency shading.
        low_frequency_strength: Exponent of the low-frequency shading correction.
        detail_sigma: Blur (pixels) separating shading detail from its local mean.
        shading_weight: Weight of the shading term in the normal solve.
        luminance_height: Height (pixels per unit of log-luminance detail) of the "dark is low" prior.
        prior_weight: Weight of that prior.
        normal_strength: Scale applied to the solved height before taking its normal.
        roughness_sigma: Smoothing of the grid-searched roughness (pixels).
        roughness_detail: How much of the per-pixel roughness is kept around the image's median.
        metalness_sigma: Smoothing before the metalness majority vote (pixels).
    """

    low_frequency_sigma: float = 0.15
    low_frequency_strength: float = 1.0
    detail_sigma: float = 6.0
    shading_weight: float = 1.0
    luminance_height: float = 1.0
    prior_weight: float = 0.3
    normal_strength: float = 1.0
    roughness_sigma: float = 4.0
    roughness_detail: float = 1.0
    metalness_sigma: float = 4.0


class PreviousClassicEstimator:
    """The classic estimator of release 0.1.0.dev0 before issue 12, kept only as a benchmark baseline.

    The chain, with analytic steps: the light is Chord's top-left light (or the one given); the normal is the height
    whose first-order Lambertian shading explains the image's log-luminance detail, regularised toward that detail
    ("dark is low"), solved in closed form in the Fourier domain; the basecolor is the image over the reference
    shading of white on that normal and over its low-frequency shading; roughness and metalness come from the grid
    search with the perspective view, the roughness smoothed and the metalness majority-filtered. Its output has no
    ambient occlusion (that release computed none). Same call shape as `ClassicChordEstimator`.

    Args:
        tileable (`bool`, defaults to `True`): Treat inputs as tileable (periodic filtering and height); `False`
            mirrors at the borders instead.
    """

    name = PREVIOUS_CLASSIC_NAME
    size_multiple = 1

    def __init__(self, tileable: bool = True):
        if not isinstance(tileable, bool):
            raise ValueError(f"`tileable` must be a bool, got {tileable!r}.")
        self.settings = PreviousClassicSettings()
        self.tileable = tileable
        self.image_processor = ChordImageProcessor()

    @torch.no_grad()
    def __call__(
        self,
        image: PipelineImageInput,
        processing_resolution: int | None = None,
        light_direction: torch.Tensor | None = None,
        grid_search_view: str = "perspective",
        output_type: str = "np",
        return_dict: bool = True,
    ) -> ChordPipelineOutput | tuple:
        """Estimates the material of each image (arguments as `ClassicChordEstimator.__call__`)."""
        if processing_resolution is None:
            processing_resolution = DEFAULT_PROCESSING_RESOLUTION
        images, light_direction = prepare_estimation_inputs(image, light_direction)  # [N,3,H,W], [N,3] or None
        check_estimation_arguments(images, processing_resolution, light_direction, output_type, grid_search_view)
        height, width = images.shape[-2:]
        work = images
        if processing_resolution and max(height, width) > processing_resolution:
            size = self.image_processor.processing_size(height, width, processing_resolution, 1)
            work = self.image_processor.resize(images, size, self.tileable)
        maps = self.estimate(work, light_direction, grid_search_view)
        for name in TARGETS:
            maps[name] = self.image_processor.resize(maps[name], (height, width), self.tileable)
        output = finalize_chain_output(maps, self.tileable, output_type, ambient_occlusion_strength=0.0)
        return output if return_dict else output.to_tuple()

    def estimate(
        self, image: torch.Tensor, light_direction: torch.Tensor | None = None, grid_search_view: str = "perspective"
    ) -> dict[str, torch.Tensor]:
        """The chain on `[B, 3, H, W]` sRGB; returns raw `basecolor`, `normal`, `rou_met`, `light_direction`."""
        s = self.settings
        periodic = self.tileable
        linear = srgb_to_linear(image)  # [B,3,H,W]
        if light_direction is None:
            # Chord's light from the top-left, as the light search returns it: (cos a, sin a, sqrt(0.5)).
            light_direction = chord_light().vectors.expand(image.shape[0], -1)  # [B,3]
        normal = self._normal(linear, light_direction, periodic)
        basecolor = self._basecolor(linear, normal, light_direction, periodic)
        rm = search_roughness_metalness(image, basecolor, normal, light_direction, view=grid_search_view)
        roughness = gaussian_blur(rm[:, :1], s.roughness_sigma, periodic)
        median = roughness.flatten(1).median(dim=1).values.view(-1, 1, 1, 1)
        roughness = (median + s.roughness_detail * (roughness - median)).clamp(0, 1)
        metalness = (gaussian_blur(rm[:, 1:], s.metalness_sigma, periodic) > 0.5).float()
        rou_met = pack_rou_met(roughness, metalness)
        return {"basecolor": basecolor, "normal": normal, "rou_met": rou_met, "light_direction": light_direction}

    def _basecolor(
        self, linear: torch.Tensor, normal: torch.Tensor, light: torch.Tensor, periodic: bool
    ) -> torch.Tensor:
        """Linear image / (reference shading of white on `normal`) / low-frequency shading -> sRGB basecolor."""
        s = self.settings
        light = light.expand(linear.shape[0], -1)
        shading = render(
            torch.ones_like(linear),
            normal,
            torch.ones_like(linear[:, :1]),
            torch.zeros_like(linear[:, :1]),
            Lights.directional(light[:, None, :], normalize=False),
        )[:, 0]  # [B,3,H,W] radiance of albedo 1
        albedo = linear / shading.clamp(min=1e-3)
        low = gaussian_blur(image_ops.luminance(albedo), s.low_frequency_sigma * min(linear.shape[-2:]), periodic)
        low = low / low.mean(dim=(-2, -1), keepdim=True).clamp(min=1e-6)
        albedo = albedo / low.clamp(min=1e-3) ** s.low_frequency_strength
        return linear_to_srgb(albedo.clamp(0, 1))

    def _normal(self, linear: torch.Tensor, light: torch.Tensor, periodic: bool) -> torch.Tensor:
        """`shading_height` of the unscaled luminance detail, on the torus whatever `periodic` (as released)."""
        s = self.settings
        log_luminance = torch.log(image_ops.luminance(linear).clamp(min=1e-4))  # [B,1,H,W]
        detail = log_luminance - gaussian_blur(log_luminance, s.detail_sigma, periodic)
        solved = shading_height(detail, light, s.shading_weight, s.prior_weight, s.luminance_height).float()
        return height_to_normal(solved * s.normal_strength, strength=1.0)
