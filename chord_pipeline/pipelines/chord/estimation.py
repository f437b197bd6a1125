"""What every material estimator shares (`ChordPipeline` and the classic estimator), importable without diffusers:
the output (`ChordPipelineOutput`), the estimator protocol (`MaterialEstimator`), the settings' choices, the argument
checks and the chain's last step (`finalize_chain_output`: height and ambient occlusion from the normal).

Kept apart from `pipeline_chord.py` so that the classic estimator, and `chord estimate --estimator classic` with it,
never import diffusers and transformers (seconds at start-up). `ChordPipelineOutput` is therefore a plain dataclass
rather than diffusers' `BaseOutput` (its `to_tuple()` kept). `pipeline_chord` re-exports every name.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import TYPE_CHECKING, Any, Literal, Protocol, runtime_checkable

import numpy as np
import PIL.Image
import torch

from ...maps import split_rou_met
from ...materials import Material
from ...physics.height import normal_to_height, normalize_height
from ...physics.normals import renormalize_normal
from ...physics.occlusion import DEFAULT_AMBIENT_OCCLUSION_STRENGTH, ambient_occlusion
from ...utils.validation import check_light_direction, check_number
from .image_processor import ChordImageProcessor, PipelineImageInput

if TYPE_CHECKING:
    from ...models.seamless import ConvPaddingMode

__all__ = [
    "GRID_SEARCH_VIEWS",
    "NON_PERIODIC_PADDING",
    "OUTPUT_TYPES",
    "PADDING_MODES",
    "PADDING_PLAN",
    "ChainInterrupted",
    "ChordPipelineOutput",
    "MaterialEstimator",
    "PaddingMode",
    "check_ambient_occlusion_strength",
    "check_estimation_arguments",
    "check_tileable_override",
    "finalize_chain_output",
    "prepare_estimation_inputs",
]

# The pipeline's `padding` option: a preset naming which of its networks pad circularly, not a convolution's
# `ConvPaddingMode` ("zeros" and "circular" name the UNet's padding; the VAE pads circularly in all three).
PaddingMode = Literal["seamless", "zeros", "circular"]
OUTPUT_TYPES: tuple[str, ...] = ("pil", "np", "pt")
GRID_SEARCH_VIEWS: tuple[str, ...] = ("perspective", "orthographic")

# What each preset sets: (VAE convolutions, VAE encoder hand pad circular, UNet convolutions).
PADDING_PLAN: dict[str, tuple[ConvPaddingMode, bool, ConvPaddingMode]] = {
    # Everything periodic: the chain is equivariant to circular shifts, so the maps tile.
    "seamless": ("circular", True, "circular"),
    # The reference demo/CLI: VAE convolutions circular, the hand pad constant, the UNet zero-padded.
    "zeros": ("circular", False, "zeros"),
    # The reference ComfyUI node: VAE and UNet convolutions circular, the hand pad constant.
    "circular": ("circular", False, "circular"),
}
PADDING_MODES: tuple[str, ...] = tuple(PADDING_PLAN)
# The preset a seamless `ChordPipeline` call uses for an input that does not tile (`tileable=False`): the reference
# demo's, whose UNet and VAE encoder hand pad do not wrap around.
NON_PERIODIC_PADDING = "zeros"


class ChainInterrupted(Exception):
    """A `callback_on_step_end` interrupted a call (`pipe._interrupt = True`): a material needs every chain step, so
    the call stops with this instead of returning part of one."""


@dataclass
class ChordPipelineOutput:
    """
    Output of the Chord pipeline (and of every `MaterialEstimator`). With `output_type="pt"` each map is a
    `torch.Tensor` `[B, C, H, W]` with values in [0, 1]; with `"np"` a `np.ndarray` `[B, H, W, C]`; with `"pil"` a
    list of `B` PIL images (8-bit).

    Args:
        basecolor: `C = 3`, sRGB.
        normal: `C = 3`, encoded normal map (`2 * value - 1` is a unit vector), DirectX (Y-down) convention.
        roughness: `C = 1`.
        metalness: `C = 1`.
        height: `C = 1`, integrated from the normal; periodic (tiles) with `padding="seamless"`; 0 lowest, 1 highest.
        light_direction: `torch.Tensor` `[B, 3]`, the light used by the grid search, in the renderer's (row, col, z)
            frame (see `chord_pipeline.physics.render`).
        ambient_occlusion: `C = 1`, 1 = unoccluded, or `None` (asked for with strength 0). Computed from the
            integrated height by horizon-based ambient occlusion (`chord_pipeline.physics.occlusion`), not estimated
            by the network; periodic when the height is.
    """

    basecolor: np.ndarray | torch.Tensor | list[PIL.Image.Image]
    normal: np.ndarray | torch.Tensor | list[PIL.Image.Image]
    roughness: np.ndarray | torch.Tensor | list[PIL.Image.Image]
    metalness: np.ndarray | torch.Tensor | list[PIL.Image.Image]
    height: np.ndarray | torch.Tensor | list[PIL.Image.Image]
    light_direction: torch.Tensor
    ambient_occlusion: np.ndarray | torch.Tensor | list[PIL.Image.Image] | None = None

    def to_materials(self, tileable: bool = True, metadata: dict[str, Any] | None = None) -> list:
        """One `chord_pipeline.Material` per image (needs `output_type` "pt" or "np"), with the ambient occlusion
        when the output has one."""
        maps = {}
        for name in ("basecolor", "normal", "height", "roughness", "metalness", "ambient_occlusion"):
            value = getattr(self, name)
            if value is None:
                continue
            if isinstance(value, np.ndarray):
                value = torch.from_numpy(value).permute(0, 3, 1, 2)
            elif not isinstance(value, torch.Tensor):
                raise ValueError("`to_materials` needs the output of `output_type='pt'` or `'np'`, not PIL images.")
            maps[name] = value.float().cpu()
        return [
            Material.from_batch(maps, index=index, metadata=dict(metadata or {}), tileable=tileable)
            for index in range(maps["basecolor"].shape[0])
        ]

    def to_tuple(self) -> tuple:
        """The fields that are set, in order (the ambient occlusion last, only when computed): what the estimators
        return with `return_dict=False`."""
        return tuple(value for value in (getattr(self, f.name) for f in fields(self)) if value is not None)

    def __contains__(self, name: object) -> bool:
        """Whether the map `name` was computed (diffusers' outputs: a field left at `None` is not in the output)."""
        return any(f.name == name for f in fields(self)) and getattr(self, str(name)) is not None


# The processing resolution of a call that gives none: the resolution Chord v1 was trained at.
DEFAULT_PROCESSING_RESOLUTION = 1024


@runtime_checkable
class MaterialEstimator(Protocol):
    """What every material estimator implements (`ChordPipeline`, `ClassicChordEstimator`): one call from texture
    images to a `ChordPipelineOutput`, so the CLI, the app and the generator take either. Every implementation
    accepts every argument below, by keyword, with these meanings (`tests/test_estimator_contract.py`):

    - `processing_resolution`: the longer edge to work at (a multiple of `size_multiple`; `None`: the estimator's
      default, `DEFAULT_PROCESSING_RESOLUTION` unless configured otherwise; 0: native).
      Tileable inputs are resampled periodically (never wrap-padded by a partial period), so the maps tile.
    - `light_direction`: `[3]` or `[B, 3]`, the light in the renderer's frame; estimated when `None`.
    - `grid_search_view`: the camera of a per-pixel roughness/metalness grid search (`GRID_SEARCH_VIEWS`; `None`:
      the estimator's default). An estimator that searches no per-pixel grid checks it and has nothing to apply
      it to.
    - `tiled`: keep native detail for inputs larger than `processing_resolution` (Chord: overlapping tiles; the
      classic estimator, whose cost is linear in pixels: the whole image at native size).
    - `output_type` (`"pil"`, `"np"`, `"pt"`), `return_dict`: as in diffusers.
    - `ambient_occlusion_strength` (0: no map): the strength of the ambient occlusion computed from the integrated
      height (see `finalize_chain_output`).
    - `tileable`: `False` for an input that does not tile (no wrap-around for this call: Chord pads with
      `NON_PERIODIC_PADDING`, the classic estimator mirrors); `None` keeps the estimator's own setting.

    `size_multiple` is the multiple a `processing_resolution` must be (1: any size). Estimators may take further
    keyword arguments of their own (`ChordPipeline`: `batch_size`, `tile_overlap`, `padding`,
    `callback_on_step_end`). None draws noise (the chain is single-step and deterministic), so none takes a
    `generator`.
    """

    size_multiple: int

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
    ) -> ChordPipelineOutput | tuple: ...


def check_tileable_override(tileable: object) -> bool | None:
    """Checks the estimators' per-call `tileable` (a bool, or `None` for the estimator's own setting)."""
    if tileable is not None and not isinstance(tileable, bool):
        raise ValueError(f"`tileable` must be a bool or None, got {tileable!r}.")
    return tileable


def check_estimation_arguments(
    images: torch.Tensor,
    processing_resolution: int,
    light_direction: torch.Tensor | None,
    output_type: str,
    grid_search_view: str,
) -> None:
    """The argument checks every estimator shares (`ChordPipeline`, the classic one), on the images as the image
    processor gave them (`[N, 3, H, W]`): raises a `ValueError` that names the argument; converts nothing."""
    if not isinstance(processing_resolution, int) or processing_resolution < 0:
        raise ValueError(
            f"`processing_resolution` must be a non-negative integer (0 = native), got {processing_resolution!r}."
        )
    if output_type not in OUTPUT_TYPES:
        raise ValueError(f"`output_type` must be one of {OUTPUT_TYPES}, got {output_type!r}.")
    if grid_search_view not in GRID_SEARCH_VIEWS:
        raise ValueError(f"`grid_search_view` must be one of {GRID_SEARCH_VIEWS}, got {grid_search_view!r}.")
    if light_direction is not None:
        check_light_direction(light_direction, images.shape[0])


def prepare_estimation_inputs(
    image: PipelineImageInput, light_direction: torch.Tensor | None
) -> tuple[torch.Tensor, torch.Tensor | None]:
    """The conversions every estimator shares: the images as `[N, 3, H, W]` float32 in [0, 1] (the image
    processor), the light as `[N, 3]` float32 (or `None`). Raises a `ValueError` naming a bad `image` or light."""
    images = ChordImageProcessor.to_tensor(image)  # [N,3,H,W]
    if light_direction is not None:
        light_direction = check_light_direction(light_direction, images.shape[0]).float()
    return images, light_direction


def check_ambient_occlusion_strength(ambient_occlusion_strength: object) -> float:
    """Checks the estimators' `ambient_occlusion_strength` (a finite number >= 0) and returns it as a float."""
    value = ambient_occlusion_strength
    return check_number("ambient_occlusion_strength", value, 0.0)


def finalize_chain_output(
    maps: dict[str, torch.Tensor],
    periodic: bool,
    output_type: str,
    ambient_occlusion_strength: float = DEFAULT_AMBIENT_OCCLUSION_STRENGTH,
) -> ChordPipelineOutput:
    """Raw chain maps at the input's size (`basecolor`, `normal`, `rou_met`, `light_direction`) -> the output: normal
    renormalised, roughness and metalness split out (reference section 8), height integrated from the normal
    (Simchony et al. 1990; periodic for tileable inputs, mirrored otherwise), converted to `output_type`.

    The ambient occlusion is computed, not estimated: horizon-based AO (Bavoil et al. 2008,
    `chord_pipeline.physics.occlusion`) of the integrated height in pixel units (the normal read as strength 1, so the
    occlusion follows the normal's real slopes, not the [0, 1] height's arbitrary scale), with the same borders as the
    height. `ambient_occlusion_strength` is its exponent; 0 leaves the output's `ambient_occlusion` at `None`."""
    strength = check_ambient_occlusion_strength(ambient_occlusion_strength)
    normal = renormalize_normal(maps["normal"])  # [N,3,H,W]
    roughness, metalness = split_rou_met(maps["rou_met"])
    relief = normal_to_height(
        normal, mode="periodic" if periodic else "mirror", normalize=False, sampling="centered"
    )  # [N,1,H,W], zero mean, pixel units
    result = {
        "basecolor": maps["basecolor"],
        "normal": normal,
        "roughness": roughness,  # [N,1,H,W]
        "metalness": metalness,
        "height": normalize_height(relief),
    }
    if strength > 0:
        result["ambient_occlusion"] = ambient_occlusion(relief, strength, periodic=periodic)  # [N,1,H,W]
    if output_type == "np":
        result = {name: ChordImageProcessor.to_numpy(value) for name, value in result.items()}
    elif output_type == "pil":
        result = {name: ChordImageProcessor.to_pil(value) for name, value in result.items()}
    else:
        result = {name: value.cpu() for name, value in result.items()}
    return ChordPipelineOutput(**result, light_direction=maps["light_direction"].cpu())
