"""Procedural PBR material families: bricks, tiles, planks, cobblestones, metal, fabric, rock, leather, bark, ...

Each family is a function `(size, generator, **params) -> dict of maps` returning float32 tensors in [0, 1]:
`basecolor` `[3, H, W]` (sRGB), `normal` `[3, H, W]` (encoded, DirectX), `height`, `roughness`, `metalness` and
`ambient_occlusion` `[1, H, W]`. Shared rules:

- **Tileable by construction.** Every layout has a whole number of bricks, planks, plates, cells or threads across
  each axis of the texture (counts are chosen first and the cell size follows from the image size), per-row offsets
  come from tables indexed modulo the row count, and all noise is periodic (`chord_pipeline.procedural.noise`).
  Layouts are shifted by half a cell so that the wrap-around runs through the middle of bricks and tiles, which
  keeps the tiled preview honest. Counts are given for the width; along the height they follow the aspect ratio.
- **Height drives the normal.** The height is rescaled to span [0, 1] and the normal map is
  `height_to_normal(height, relief_strength(normal_strength, width))` with periodic differences, so the normal is
  exactly the gradient of the height. `normal_strength` is the relief depth of the full height range in pixels for
  a 512-pixel-wide texture; it scales with the width so the look does not depend on the resolution.
- **Binary metalness.** Metals have metalness exactly 1 and a basecolor that is their tint (linear reflectance at
  normal incidence, converted to sRGB, only scaled in brightness); everything else has metalness exactly 0. Where
  rust or paint covers a metal the transition is a hard threshold, not a blend, so no pixel is half metal.
- **Deterministic.** All randomness comes from the `generator`; the same seed gives identical maps. The
  per-seed variation is in layout jitter, per-element colour and wear; the named palette entries and the counts are
  parameters (see `sample_params` for randomised ones).
- **Parameters declared once.** Each family states each parameter once, in the `@procedural_family(...)` above its
  body: a `Param` with its default, its valid values, what `sample_params` draws and a description
  (`chord_pipeline.procedural.params`). The family function's signature, the *Args* of its docstring, its argument
  checks and `sample_params` all come from these declarations (`FAMILY_PARAMS`); adding a parameter is one `Param`
  and one keyword of the body.

The families live by kind of material: `masonry` (bricks, tiles), `stone` (cobblestones, rocky ground), `wood`
(planks, bark), `metal` (plates, ornament, hammered copper) and `fabric` (woven cloth, leather); what they share
(palettes, the declaration, the helpers and the final maps) is in `common`. This module is their registry.
"""

from __future__ import annotations

from typing import Any

import torch

from ..params import Choice, FamilyParams
from . import common
from .common import (
    BARK_COLORS,
    BRICK_COLORS,
    FABRIC_COLORS,
    GLAZE_COLORS,
    LEATHER_COLORS,
    METAL_TINTS,
    MORTAR_COLORS,
    PAINT_COLORS,
    PLATE_LAYOUTS,
    REFERENCE_WIDTH,
    ROCK_COLORS,
    RUST_COLORS,
    SOIL_COLORS,
    STONE_COLORS,
    TILE_PATTERNS,
    WEAVES,
    WOOD_COLORS,
    WOOD_FINISHES,
    FamilyFunction,
    relief_strength,
)
from .fabric import leather, woven_fabric
from .masonry import bricks, tiles
from .metal import gold_ornament, hammered_copper, metal_plates
from .stone import cobblestones, rock_ground
from .wood import bark, wood_planks

__all__ = [
    "BARK_COLORS",
    "BRICK_COLORS",
    "FABRIC_COLORS",
    "FAMILIES",
    "FAMILY_PARAMS",
    "GLAZE_COLORS",
    "LEATHER_COLORS",
    "METALLIC_FAMILIES",
    "METAL_TINTS",
    "MORTAR_COLORS",
    "PAINT_COLORS",
    "PLATE_LAYOUTS",
    "REFERENCE_WIDTH",
    "ROCK_COLORS",
    "RUST_COLORS",
    "SOIL_COLORS",
    "STONE_COLORS",
    "TILE_PATTERNS",
    "WEAVES",
    "WOOD_COLORS",
    "WOOD_FINISHES",
    "FamilyFunction",
    "bark",
    "bricks",
    "cobblestones",
    "gold_ornament",
    "hammered_copper",
    "leather",
    "metal_plates",
    "relief_strength",
    "rock_ground",
    "sample_params",
    "tiles",
    "wood_planks",
    "woven_fabric",
]

FAMILIES: dict[str, FamilyFunction] = {
    "bricks": bricks,
    "tiles": tiles,
    "wood_planks": wood_planks,
    "cobblestones": cobblestones,
    "metal_plates": metal_plates,
    "woven_fabric": woven_fabric,
    "rock_ground": rock_ground,
    "leather": leather,
    "bark": bark,
    "gold_ornament": gold_ornament,
    "hammered_copper": hammered_copper,
}
# Families whose bare surface is metal (metalness 1 somewhere); all others are dielectric (metalness 0).
METALLIC_FAMILIES: tuple[str, ...] = ("metal_plates", "gold_ornament", "hammered_copper")
# Every family's declared parameters: defaults, valid values, what `sample_params` draws, descriptions.
FAMILY_PARAMS: dict[str, FamilyParams] = {name: function.parameters for name, function in FAMILIES.items()}


def sample_params(family: str, generator: torch.Generator) -> dict[str, Any]:
    """Random but plausible parameters for `family` (palette entries, counts, wear), for varied datasets.

    Draws the parameters that `FAMILY_PARAMS[family]` declares a sampler for (the family function's docstring says
    what each one draws); the others are left out, so they keep their defaults.

    Args:
        family: A name in `FAMILIES`.
        generator: Source of randomness (`None`: seed 0).

    Returns:
        Keyword arguments for the family's function.
    """
    Choice(FAMILIES).check("family", family)
    return FAMILY_PARAMS[family].sample(common.check_generator(generator))
