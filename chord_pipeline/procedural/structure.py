"""A material from a structure control map, without a ControlNet: the offline path of structure-to-material.

`material_from_control(control, "lineart", "red brick wall")` reads a control image, as
`chord_pipeline.pipelines.generation.control.control_image` makes it, as the material's relief, and dresses that
relief in the palette of the procedural family the prompt names (`match_prompt`):

- `"depth"`: the control is a height map already (white = high, nearest the viewer of a top-down texture); it is
  the height, after a sub-pixel blur that smooths 8-bit terraces.
- `"edges"` and `"lineart"`: the control is white lines on black; the lines become grooves with rounded shoulders
  (the lines blurred at two scales) cut into a gently undulating surface, like mortar joints or engraved lines.

Then, as the procedural families do: a little periodic surface grain, the height rescaled to [0, 1], the normal its
exact periodic gradient (`height_to_normal`, at the family's relief depth) and the ambient occlusion computed from
it (`chord_pipeline.physics.occlusion`). The base colour blends the family's colours of the raised parts and of the
recesses by height and darkens in the cavities, so the structure shows in the colour too; roughness blends the same
way; a metal family is metallic, exactly 0 or 1 (rust or paint is not). Every step is periodic (Fourier blurs,
periodic noise, wrapped differences), so a control map that tiles gives a material that tiles.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import torch

from ..materials import Material
from ..physics.color import linear_to_srgb
from ..physics.height import height_to_normal
from ..physics.occlusion import ambient_occlusion
from ..utils.image_ops import luminance, resize
from ..utils.validation import check_int
from .families import (
    BARK_COLORS,
    BRICK_COLORS,
    FABRIC_COLORS,
    FAMILY_PARAMS,
    GLAZE_COLORS,
    LEATHER_COLORS,
    METAL_TINTS,
    MORTAR_COLORS,
    PAINT_COLORS,
    ROCK_COLORS,
    RUST_COLORS,
    SOIL_COLORS,
    STONE_COLORS,
    WOOD_COLORS,
    relief_strength,
)
from .families.common import f0_color, srgb_color
from .noise import aspect_cells, blur, check_size, fbm, normalize, periodic_grid, smoothstep
from .prompts import match_prompt

__all__ = ["STRUCTURE_KINDS", "material_from_control"]

# The control kinds read here: those of `chord_pipeline.pipelines.generation.control.CONTROL_KINDS`.
STRUCTURE_KINDS: tuple[str, ...] = ("edges", "lineart", "depth")

_MAX_SEED = 2**63 - 1
# Roughness of the dielectric covers (moss, rust, lichen) and of a painted metal, raised and recessed.
_COVER_ROUGHNESS = 0.9
_PAINT_ROUGHNESS = (0.5, 0.6)
# Colours of the covers, as the families paint them (sRGB).
_MOSS = (0.25, 0.35, 0.12)
_LICHEN = (0.56, 0.62, 0.48)
# Roughness of each wood finish, as `wood_planks` documents them.
_WOOD_ROUGHNESS = {"varnished": 0.35, "matte": 0.6, "weathered": 0.8}


@dataclasses.dataclass(frozen=True)
class _Palette:
    raised: torch.Tensor  # [3, 1, 1] linear colour of the raised parts
    recessed: torch.Tensor  # [3, 1, 1] linear colour of the recesses
    roughness: tuple[float, float]  # (raised, recessed)
    metallic: bool
    cover: torch.Tensor | None = None  # [3, 1, 1] linear colour of what gathers in the recesses
    cover_amount: float = 0.0
    grime: float = 0.0  # darkening in large patches (weathering, tarnish, wear)


def _palette(family: str, p: dict[str, Any]) -> _Palette:
    """The colours, roughness and metalness of `family` with its parameters `p`, for a relief of any shape."""
    if family == "bricks":
        return _Palette(
            srgb_color(BRICK_COLORS[p["brick_color"]]),
            srgb_color(MORTAR_COLORS[p["mortar_color"]]),
            (0.85, 0.95),
            False,
            grime=p["weathering"],
        )
    if family == "tiles":
        glaze, grout = GLAZE_COLORS[p["glaze_color"]], MORTAR_COLORS[p["grout_color"]]
        return _Palette(srgb_color(glaze), srgb_color(grout), (p["glaze_roughness"], 0.9), False)
    if family == "wood_planks":
        early, late = WOOD_COLORS[p["wood"]]
        rough = _WOOD_ROUGHNESS[p["finish"]]
        return _Palette(srgb_color(early), srgb_color(late), (rough, min(1.0, rough + 0.1)), False)
    if family == "cobblestones":
        stone, dirt = STONE_COLORS[p["stone_color"]], SOIL_COLORS[p["dirt_color"]]
        return _Palette(srgb_color(stone), srgb_color(dirt), (0.8, 0.95), False, srgb_color(_MOSS), p["moss"])
    if family == "metal_plates":
        rust = srgb_color(RUST_COLORS[1])
        if p["paint"] is not None:
            paint = PAINT_COLORS[p["paint"]]
            return _Palette(srgb_color(paint), srgb_color(paint) * 0.6, _PAINT_ROUGHNESS, False, rust, p["rust"])
        tint = METAL_TINTS[p["metal"]]
        return _Palette(f0_color(tint), f0_color(tint) * 0.7, (0.35, 0.5), True, rust, p["rust"])
    if family == "woven_fabric":
        weft = FABRIC_COLORS[p["weft_color"] or p["color"]]
        return _Palette(srgb_color(FABRIC_COLORS[p["color"]]), srgb_color(weft) * 0.6, (0.85, 0.95), False)
    if family == "rock_ground":
        rock, soil = ROCK_COLORS[p["rock_color"]], SOIL_COLORS[p["soil_color"]]
        return _Palette(srgb_color(rock), srgb_color(soil), (0.85, 0.95), False)
    if family == "leather":
        color, rough = LEATHER_COLORS[p["color"]], 0.65 - 0.3 * p["gloss"]
        return _Palette(srgb_color(color), srgb_color(color) * 0.6, (rough, rough + 0.1), False)
    if family == "bark":
        ridge, fissure = BARK_COLORS[p["color"]]
        return _Palette(srgb_color(ridge), srgb_color(fissure), (0.85, 0.95), False, srgb_color(_LICHEN), p["lichen"])
    if family == "gold_ornament":
        tint = METAL_TINTS[p["metal"]]
        return _Palette(f0_color(tint), f0_color(tint) * (1.0 - 0.5 * p["wear"]), (0.2, 0.2 + 0.3 * p["wear"]), True)
    tint = METAL_TINTS[p["metal"]]  # hammered_copper
    return _Palette(f0_color(tint), f0_color(tint) * 0.8, (0.25, 0.35), True, grime=p["tarnish"])


# ------------------------------------------------------------------------------------------------------ arguments


def _check_control(control: object) -> torch.Tensor:
    """`control` as a float32 `[1, 1, H, W]` grey map in [0, 1]."""
    shape = tuple(control.shape) if isinstance(control, torch.Tensor) else type(control).__name__
    if not isinstance(control, torch.Tensor) or not control.is_floating_point() or control.ndim not in (3, 4):
        raise ValueError(f"`control` must be a floating-point [3, H, W] or [1, 3, H, W] tensor, got {shape}.")
    batch = control if control.ndim == 4 else control[None]
    if batch.shape[0] != 1 or batch.shape[1] not in (1, 3):
        raise ValueError(f"`control` must be one image, [3, H, W] or [1, 3, H, W] (or one channel), got {shape}.")
    if min(batch.shape[-2:]) < 16:
        raise ValueError(f"`control` must be at least 16x16 pixels, got {shape}.")
    batch = batch.detach().to("cpu", torch.float32)
    if not torch.isfinite(batch).all() or batch.min() < 0 or batch.max() > 1:
        raise ValueError("`control` must hold finite values in [0, 1].")
    return luminance(batch) if batch.shape[1] == 3 else batch


def _check_arguments(kind: object, prompt: object, seed: object, size: object) -> tuple[int, int] | None:
    if kind not in STRUCTURE_KINDS:
        raise ValueError(f"`kind` must be one of {STRUCTURE_KINDS}, got {kind!r}.")
    if not isinstance(prompt, str):
        raise ValueError(f"`prompt` must be a str, got {type(prompt).__name__}.")
    check_int("seed", seed, 0, _MAX_SEED, expected="an integer in [0, 2**63 - 1]")
    return None if size is None else check_size(size, min_size=16)


# ------------------------------------------------------------------------------------------------------ the relief


def _relief(gray: torch.Tensor, kind: str, generator: torch.Generator) -> torch.Tensor:
    """The unnormalised height `[H, W]` of a grey control map `[H, W]`: the depth itself, or grooves along lines."""
    height, width = gray.shape
    u, v = periodic_grid((height, width))
    grain = fbm(u, v, aspect_cells(max(8, width // 8), (height, width)), generator, octaves=3)
    if kind == "depth":
        return blur(gray, 0.75) + 0.01 * grain
    sigma = max(1.0, width / 256)
    near, wide = blur(gray, sigma), blur(gray, 4 * sigma)
    groove = 0.65 * near / near.amax().clamp(min=1e-6) + 0.35 * wide / wide.amax().clamp(min=1e-6)
    undulation = fbm(u, v, aspect_cells(3, (height, width)), generator, octaves=3)
    return 1.0 - groove + 0.08 * undulation + 0.02 * grain


def material_from_control(
    control: torch.Tensor,
    kind: str,
    prompt: str,
    seed: int = 0,
    size: int | tuple[int, int] | None = None,
) -> Material:
    """A tileable material whose relief is a control map's structure and whose look is the prompt's family.

    The offline stand-in for SDXL + ControlNet: no weights, a few tenths of a second. See the module docstring for
    how each kind is read.

    Args:
        control: The control image, float `[3, H, W]` or `[1, 3, H, W]` in [0, 1] (grey, as `control_image` makes
            it; a one-channel map is read as its grey), at least 16x16.
        kind: `"edges"` or `"lineart"` (white lines on black: grooves) or `"depth"` (white = high).
        prompt: Free text; `match_prompt` picks the family whose colours, roughness and metalness dress the relief
            (`"copper"`: metallic copper; `"moss"`: stones with moss in the recesses; no keyword: rocky ground).
        seed: Seed of the surface grain, the tone variation and the covers' patches.
        size: Output `(height, width)` or one integer, at least 16; the control is resampled to it periodically.
            `None` keeps the control's size.

    Returns:
        A `Material` (DirectX normals, `tileable=True`, with `ambient_occlusion`) whose metadata holds
        `generator`, `control_kind`, `prompt`, `prompt_match` (`PromptMatch.describe()`), `prompt_keywords`,
        `palette` (the family) with `palette_params` (what the prompt set), `seed`, `normal_from_height=True` and
        `normal_strength` (the `height_to_normal` strength, in height units per pixel).
    """
    gray = _check_control(control)  # [1,1,H,W]
    target = _check_arguments(kind, prompt, seed, size)
    if target is not None:
        gray = resize(gray, target, periodic=True, resample="bicubic").clamp(0.0, 1.0)
    match = match_prompt(prompt)
    family_params = FAMILY_PARAMS[match.family]
    params = family_params.check({**family_params.defaults(), **match.params})
    palette = _palette(match.family, params)
    generator = torch.Generator().manual_seed(seed)
    height, width = gray.shape[-2:]
    shape = (height, width)
    u, v = periodic_grid(shape)

    # 1. Relief: the height in [0, 1], its exact normal and its occlusion.
    relief = normalize(_relief(gray[0, 0], kind, generator))  # [H,W]
    strength = relief_strength(params["normal_strength"], width)
    normal = height_to_normal(relief[None, None], strength=strength)[0]  # [3,H,W]
    occlusion = ambient_occlusion(relief[None, None] * strength)[0]  # [1,H,W]

    # 2. Where the surface is raised, and where covers (moss, rust, lichen) and grime gather.
    raised = smoothstep(0.25, 0.75, relief)  # [H,W]
    tone = fbm(u, v, aspect_cells(6, shape), generator, octaves=4)  # [H,W], about [-1, 1]
    patches = normalize(fbm(u, v, aspect_cells(3, shape), generator, octaves=4))
    amount = palette.cover_amount
    cover = smoothstep(0.6 - 1.2 * amount, 0.8 - 1.2 * amount, patches) * (1.0 - raised) if amount > 0 else None
    grime = 1.0 - 0.5 * palette.grime * smoothstep(0.4, 0.8, patches)

    # 3. Colour, roughness and metalness: blended by height, darkened in the cavities.
    linear = palette.recessed + (palette.raised - palette.recessed) * raised  # [3,H,W]
    linear = linear * (1.0 + 0.12 * tone) * grime * (0.7 + 0.3 * occlusion)
    rough_raised, rough_recessed = palette.roughness
    roughness = rough_recessed + (rough_raised - rough_recessed) * raised + 0.03 * tone
    metalness = torch.full_like(relief, 1.0 if palette.metallic else 0.0)
    if cover is not None:
        linear = linear + (palette.cover * (0.85 + 0.15 * tone) - linear) * cover
        roughness = roughness + (_COVER_ROUGHNESS - roughness) * cover
        metalness = torch.where(cover > 0.5, torch.zeros_like(metalness), metalness)  # binary: a cover is no metal

    metadata = {
        "generator": "chord_pipeline.procedural.structure",
        "control_kind": kind,
        "prompt": prompt,
        "prompt_match": match.describe(),
        "prompt_keywords": list(match.keywords),
        "palette": match.family,
        "palette_params": dict(match.params),
        "seed": seed,
        "normal_from_height": True,
        "normal_strength": strength,
    }
    return Material(
        basecolor=linear_to_srgb(linear.clamp(0.0, 1.0)),
        normal=normal,
        height=relief[None],
        roughness=roughness.clamp(0.0, 1.0)[None],
        metalness=metalness[None],
        ambient_occlusion=occlusion.clamp(0.0, 1.0),
        normal_convention="directx",
        metadata=metadata,
        tileable=True,
    )
