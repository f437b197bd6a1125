"""The maps of a material and the targets of Chord's chain, each stated once.

In the spirit of Marigold's `target_properties`, two tables drive saving, loading, checking and display:

- `MAP_PROPERTIES`: per PBR map of a `Material`, its channels, colour space, default PNG bit depth and label.
- `TARGET_PROPERTIES`: per chain target (paper section 4.2.2, reference section 3), in chain order, the input kinds
  its prediction is conditioned on, its prompt, and that prompt's ids under SD 2's CLIP tokenizer.

The `rou_met` target carries two maps in one 3-channel image: roughness in channel 0, metalness in channel 1,
channel 2 unused (zero when packed, ignored when split; reference sections 6 and 8). `pack_rou_met` and
`split_rou_met` are the only places that know this layout; the grid search's `approxRM` input uses it too.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import torch

__all__ = [
    "CHAIN_STEPS",
    "INPUT_KINDS",
    "MAP_CHANNELS",
    "MAP_COLOR_SPACES",
    "MAP_LABELS",
    "MAP_NAMES",
    "MAP_PROPERTIES",
    "REQUIRED_MAPS",
    "NOISE_INPUT",
    "SD2_PROMPT_TOKEN_IDS",
    "TARGETS",
    "TARGET_PROMPTS",
    "TARGET_PROPERTIES",
    "MapProperties",
    "TargetProperties",
    "pack_rou_met",
    "split_rou_met",
]

ColorSpace = Literal["srgb", "linear", "non-color"]


@dataclass(frozen=True)
class MapProperties:
    """What one map of a material is.

    Args:
        channels: 3 for an RGB map, 1 for a scalar map.
        color_space: How a renderer reads the values: `"srgb"` (a colour, sRGB encoded), `"linear"` (a linear
            scalar) or `"non-color"` (data: a normal or a height, Blender's "Non-Color").
        png_bit_depth: The default bit depth of the map's PNG file (8 or 16).
        label: A short human-readable name.
    """

    channels: int
    color_space: ColorSpace
    png_bit_depth: int
    label: str


# Height and normal default to 16-bit PNGs: 8 bits band a gentle relief and its shading.
MAP_PROPERTIES: dict[str, MapProperties] = {
    "basecolor": MapProperties(channels=3, color_space="srgb", png_bit_depth=8, label="Base colour"),
    "normal": MapProperties(channels=3, color_space="non-color", png_bit_depth=16, label="Normal"),
    "height": MapProperties(channels=1, color_space="non-color", png_bit_depth=16, label="Height"),
    "roughness": MapProperties(channels=1, color_space="linear", png_bit_depth=8, label="Roughness"),
    "metalness": MapProperties(channels=1, color_space="linear", png_bit_depth=8, label="Metalness"),
    "ambient_occlusion": MapProperties(channels=1, color_space="linear", png_bit_depth=8, label="Ambient occlusion"),
}
MAP_NAMES: tuple[str, ...] = tuple(MAP_PROPERTIES)
MAP_CHANNELS: dict[str, int] = {name: spec.channels for name, spec in MAP_PROPERTIES.items()}
MAP_COLOR_SPACES: dict[str, str] = {name: spec.color_space for name, spec in MAP_PROPERTIES.items()}
MAP_LABELS: dict[str, str] = {name: spec.label for name, spec in MAP_PROPERTIES.items()}
# The maps a `Material` requires: every map but ambient occlusion.
REQUIRED_MAPS: tuple[str, ...] = MAP_NAMES[:5]


@dataclass(frozen=True)
class TargetProperties:
    """One step of Chord's chain: the target the LEGO UNet predicts and what it is conditioned on.

    Args:
        inputs: The input kinds whose latents are averaged into the UNet's first features (paper eq. 2), in order.
        prompt: The target's text prompt; its embedding is constant, computed once at conversion.
        sd2_token_ids: The prompt's ids under SD 2's CLIP tokenizer, before padding (start and end tokens included).
    """

    inputs: tuple[str, ...]
    prompt: str
    sd2_token_ids: tuple[int, ...]


# The input kinds: `render` is the texture image; `approxIrr` the approximate irradiance computed after the
# basecolor step (paper eq. 3); `approxRM` the grid search's roughness/metalness, packed like `rou_met`, computed
# after the normal step (paper eqs. 4-6); `noise` the noisy target latent of diffusion pre-training only.
NOISE_INPUT = "noise"
INPUT_KINDS: tuple[str, ...] = ("render", "approxIrr", "approxRM", NOISE_INPUT)

# In chain order (reference sections 1 and 3).
TARGET_PROPERTIES: dict[str, TargetProperties] = {
    "basecolor": TargetProperties(inputs=("render",), prompt="Basecolor", sd2_token_ids=(49406, 2776, 3140, 49407)),
    "normal": TargetProperties(inputs=("render", "approxIrr"), prompt="Normal", sd2_token_ids=(49406, 5967, 49407)),
    "rou_met": TargetProperties(
        inputs=("render", "approxRM"),
        prompt="Roughness and Metallic",
        sd2_token_ids=(49406, 11699, 1294, 537, 17257, 49407),
    ),
}
TARGETS: tuple[str, ...] = tuple(TARGET_PROPERTIES)
# (target, input kinds) per step, in chain order.
CHAIN_STEPS: tuple[tuple[str, tuple[str, ...]], ...] = tuple(
    (name, spec.inputs) for name, spec in TARGET_PROPERTIES.items()
)
TARGET_PROMPTS: dict[str, str] = {name: spec.prompt for name, spec in TARGET_PROPERTIES.items()}
SD2_PROMPT_TOKEN_IDS: dict[str, tuple[int, ...]] = {
    name: spec.sd2_token_ids for name, spec in TARGET_PROPERTIES.items()
}


def pack_rou_met(roughness: torch.Tensor, metalness: torch.Tensor) -> torch.Tensor:
    """Roughness and metalness `[B, 1, H, W]` -> the `rou_met` image `[B, 3, H, W]`: `[roughness, metalness, 0]`."""
    if roughness.shape != metalness.shape or roughness.ndim != 4 or roughness.shape[1] != 1:
        raise ValueError(
            f"`roughness` and `metalness` must both be [B, 1, H, W] of one shape, got {tuple(roughness.shape)} and "
            f"{tuple(metalness.shape)}."
        )
    return torch.cat([roughness, metalness, torch.zeros_like(roughness)], dim=1)


def split_rou_met(rou_met: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The `rou_met` image `[B, 3, H, W]` -> `(roughness, metalness)`, each `[B, 1, H, W]` (channel 2 is ignored)."""
    if rou_met.ndim != 4 or rou_met.shape[1] != 3:
        raise ValueError(f"`rou_met` must be [B, 3, H, W], got {tuple(rou_met.shape)}.")
    return rou_met[:, 0:1], rou_met[:, 1:2]
