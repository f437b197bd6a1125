"""A small built-in example material, made in code so the package needs no downloaded asset to show what it does.

Glazed ceramic tiles with copper inlays on a 4 x 4 grid: periodic by construction (a whole number of tiles across
the map, and the periodic noise of the procedural families, `chord_pipeline.procedural.noise`), with a height field
whose normals are exact, dielectric tiles and mortar, and metallic inlays with a tinted basecolor.
"""

from __future__ import annotations

import torch

from .physics.height import height_to_normal
from .procedural.families.common import METAL_TINTS, bond_layout, f0_color, lerp
from .procedural.noise import fbm, normalize, periodic_grid, smoothstep
from .utils.validation import check_int


def example_maps(size: int = 256, tiles: int = 4, seed: int = 0) -> dict[str, torch.Tensor]:
    """The example's maps as `[C, H, W]` tensors in [0, 1]: basecolor (sRGB), normal (DirectX), height,
    roughness, metalness."""
    expected = f"an integer >= 16 and a multiple of `tiles` ({tiles})"
    check_int("size", size, 16, expected=expected)
    if size % tiles:
        raise ValueError(f"`size` must be {expected}, got {size!r}.")
    generator = torch.Generator().manual_seed(seed)
    cell = size // tiles
    u, v = periodic_grid(size)
    # Shifted by half a tile, so the wrap-around runs through tile centres and the tiled preview shows it.
    layout = bond_layout(u + 0.5 / tiles, v + 0.5 / tiles, tiles, tiles, torch.zeros(tiles), (cell, cell))
    # Tiles are raised squares with rounded bevels; mortar is the groove between them.
    tile_mask = smoothstep(0.0, 0.08 * cell, layout.edge)
    # Copper inlay: a round boss in the tiles of one checkerboard colour.
    radius = torch.sqrt((layout.x - 0.5) ** 2 + (layout.y - 0.5) ** 2)
    checker = (layout.row + layout.cell % tiles) % 2 == 0
    inlay = checker.float() * (0.16 - radius).clamp(0, 0.02) / 0.02
    grain = normalize(fbm(u, v, 4, generator, octaves=3))
    height = 0.55 * tile_mask + 0.25 * inlay + 0.06 * grain

    hues = torch.rand(3, tiles * tiles, generator=generator) * 0.25
    glaze = torch.tensor([0.18, 0.42, 0.55]).view(3, 1) + hues  # teal-blue glaze with per-tile variation
    tile_color = glaze[:, layout.cell] * (0.85 + 0.3 * grain)
    mortar = torch.tensor([0.55, 0.52, 0.47]).view(3, 1, 1) * (0.8 + 0.4 * grain)
    basecolor = lerp(lerp(mortar, tile_color, tile_mask), f0_color(METAL_TINTS["copper"]), inlay)
    roughness = lerp(torch.full_like(grain, 0.85), 0.18 + 0.15 * grain, tile_mask)
    roughness = lerp(roughness, torch.full_like(roughness, 0.35), inlay)
    normal = height_to_normal(height[None, None], strength=size / 24)[0]
    return {
        "basecolor": basecolor.clamp(0, 1),
        "normal": normal,
        "height": normalize(height)[None],
        "roughness": roughness.clamp(0, 1)[None],
        "metalness": (inlay > 0.5).float()[None],
    }
