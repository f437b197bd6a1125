"""Masonry families: `bricks` (a running bond of bricks in recessed mortar) and `tiles` (glazed ceramic tiles, square
or hexagonal, in recessed grout)."""

from __future__ import annotations

import math

import torch

from ..noise import aspect_cells, fbm, smoothstep, value_noise, worley
from ..params import UNIT, Choice, Integer, IntRange, Number, OneOf, Param, Uniform
from .common import (
    BRICK_COLORS,
    GLAZE_COLORS,
    MORTAR_COLORS,
    TILE_PATTERNS,
    Canvas,
    bond_layout,
    color_variation_param,
    fbm_across,
    lerp,
    normal_strength_param,
    per_cell_color,
    procedural_family,
    rows_for,
    srgb_color,
    surface_maps,
)


def _even(x: float) -> int:
    """The nearest even integer >= 2 (a running bond or checkerboard must wrap with matching parity)."""
    return max(2, 2 * round(x / 2))


@procedural_family(
    Param("columns", 4, Integer(1, 32), "Bricks across the width", IntRange(3, 6)),
    Param(
        "brick_aspect",
        3.0,
        Number(1.0, 6.0),
        "Brick length over brick height; the number of rows is the nearest even count (a running bond repeats every"
        " two rows) that keeps this shape",
    ),
    Param("brick_color", "red", Choice(BRICK_COLORS), "Colour of the bricks", OneOf(BRICK_COLORS)),
    Param("mortar_color", "light grey", Choice(MORTAR_COLORS), "Colour of the mortar", OneOf(MORTAR_COLORS)),
    Param(
        "mortar_width", 0.14, Number(0.02, 0.4), "Joint width as a fraction of the brick height", Uniform(0.08, 0.2)
    ),
    Param("chipping", 0.5, UNIT, "How much the brick edges are chipped", Uniform(0.1, 0.9)),
    color_variation_param(0.5, "Brick-to-brick colour variation, including a few darker over-fired bricks"),
    Param("weathering", 0.3, UNIT, "Grime and darkening in large patches", Uniform(0.0, 0.8)),
    normal_strength_param(9.0),
)
def bricks(
    canvas: Canvas,
    *,
    columns: int,
    brick_aspect: float,
    brick_color: str,
    mortar_color: str,
    mortar_width: float,
    chipping: float,
    color_variation: float,
    weathering: float,
    normal_strength: float,
) -> dict[str, torch.Tensor]:
    r"""A brick wall in running bond: recessed mortar joints, chipped brick edges, per-brick colour variation."""
    height, width, u, v, g = canvas
    shape = (height, width)
    brick = srgb_color(BRICK_COLORS[brick_color])
    mortar = srgb_color(MORTAR_COLORS[mortar_color])

    rows = _even(columns * brick_aspect * height / width)
    brick_h, brick_w = height / rows, width / columns
    # Running bond: odd rows shifted by half a brick, plus a little hand-laid irregularity per row.
    row_shift = 0.5 * (torch.arange(rows) % 2) + 0.06 * (torch.rand(rows, generator=g) - 0.5)
    # A quarter brick puts the wrap-around half-way between the head joints of both row parities.
    row_shift = row_shift + 0.25 + torch.randint(columns, (1,), generator=g)
    layout = bond_layout(u, v + 0.5 / rows, rows, columns, row_shift, (brick_h, brick_w), corner_px=0.08 * brick_h)
    n = rows * columns

    joint = 0.5 * mortar_width * brick_h
    bevel = max(1.0, 0.12 * brick_h)
    chips = fbm_across(u, v, round(columns * brick_aspect * 2), g, shape, octaves=3)
    chip_depth = (1.6 * chips - 0.3).clamp(min=0.0) * chipping * 0.45 * brick_h
    face = smoothstep(joint, joint + bevel, layout.edge - chip_depth)

    surface = fbm_across(u, v, columns * 6, g, shape)
    pits = smoothstep(0.72, 0.9, value_noise(u, v, aspect_cells(columns * 40, shape), g))
    offset = 0.05 * (torch.rand(n, generator=g) - 0.5)
    brick_height = 0.8 + 0.05 * surface + offset[layout.cell] - 0.08 * pits
    sand = fbm(u, v, aspect_cells(max(8, width // 6), shape), g, octaves=2)
    mortar_height = 0.12 + 0.05 * sand
    relief = lerp(mortar_height, brick_height, face)

    per_brick = per_cell_color(brick, n, g, 0.25 * color_variation, 0.07 * color_variation)
    burnt = torch.rand(n, generator=g) < 0.12 * color_variation
    per_brick = per_brick * torch.where(burnt, 0.55, 1.0)
    mottle = 1.0 + 0.18 * fbm_across(u, v, columns * 3, g, shape)
    grime = smoothstep(-0.1, 0.6, fbm_across(u, v, 2, g, shape, octaves=4)) * weathering
    brick_rgb = per_brick[:, layout.cell] * mottle * (1.0 - 0.3 * pits)
    brick_rgb = lerp(brick_rgb, 0.5 * brick_rgb.mean(0, keepdim=True), 0.6 * grime)
    mortar_rgb = mortar * (1.0 + 0.2 * sand) * (1.0 - 0.4 * grime)
    basecolor = lerp(mortar_rgb, brick_rgb, face)
    roughness = lerp(0.95 + 0.03 * sand, 0.8 + 0.05 * surface + 0.05 * grime, face)
    return surface_maps(basecolor, relief, roughness, torch.zeros_like(u), normal_strength)


@procedural_family(
    Param(
        "pattern",
        "square",
        Choice(TILE_PATTERNS),
        "Tile shape (a hexagonal lattice needs an even number of rows; it is stretched slightly to fit whole tiles)",
        OneOf(TILE_PATTERNS),
    ),
    Param("count", 6, Integer(1, 32), "Tiles across the width", IntRange(4, 10)),
    Param("glaze_color", "white", Choice(GLAZE_COLORS), "Colour of the glaze", OneOf(GLAZE_COLORS)),
    Param("grout_color", "light grey", Choice(MORTAR_COLORS), "Colour of the grout", OneOf(MORTAR_COLORS)),
    Param("grout_width", 0.05, Number(0.01, 0.3), "Grout line width as a fraction of the tile size"),
    Param("bevel", 0.1, Number(0.01, 0.4), "Width of the rounded tile edge as a fraction of the tile size"),
    color_variation_param(0.3, "Tile-to-tile variation of the glaze"),
    Param(
        "glaze_roughness",
        0.15,
        Number(0.05, 0.5),
        "Roughness of the glaze; the grout is rough (about 0.9)",
        Uniform(0.08, 0.3),
    ),
    normal_strength_param(6.0),
)
def tiles(
    canvas: Canvas,
    *,
    pattern: str,
    count: int,
    glaze_color: str,
    grout_color: str,
    grout_width: float,
    bevel: float,
    color_variation: float,
    glaze_roughness: float,
    normal_strength: float,
) -> dict[str, torch.Tensor]:
    r"""Glazed ceramic tiles, square or hexagonal, with rounded bevels and recessed grout."""
    height, width, u, v, g = canvas
    shape = (height, width)
    glaze = srgb_color(GLAZE_COLORS[glaze_color])
    grout = srgb_color(MORTAR_COLORS[grout_color])

    tile_px = width / count
    if pattern == "square":
        rows = rows_for(count, height, width)
        layout = bond_layout(
            u + 0.5 / count, v + 0.5 / rows, rows, count, torch.zeros(rows), (height / rows, tile_px), 0.08 * tile_px
        )
        edge, cell, n = layout.edge, layout.cell, rows * count
    else:
        # Staggered rows of a hexagonal lattice are sqrt(3) / 2 tile widths apart.
        rows = _even(count * height / width * 2.0 / math.sqrt(3.0))
        aspect = (height / rows) / tile_px
        # A tile centred on the origin keeps the grout lines off the wrap-around.
        cells = worley(u, v, (rows, count), g, jitter=0.0, stagger=0.5, aspect=aspect, phase=(0.0, 0.0))
        edge, cell, n = cells.edge * tile_px, cells.cell_id, rows * count
    grout_px = 0.5 * grout_width * tile_px
    bevel_px = max(1.0, bevel * tile_px)
    rise = ((edge - grout_px) / bevel_px).clamp(0.0, 1.0)
    rounded = torch.sqrt(1.0 - (1.0 - rise) ** 2)  # quarter-circle bevel
    is_tile = smoothstep(0.0, 0.25, rise)

    wave = fbm_across(u, v, 3, g, shape, octaves=3)
    tile_offset = 0.04 * (torch.rand(n, generator=g) - 0.5)
    sand = fbm(u, v, aspect_cells(max(8, width // 6), shape), g, octaves=2)
    relief = lerp(0.1 + 0.04 * sand, 0.85 + 0.02 * wave + tile_offset[cell], rounded)

    per_tile = per_cell_color(glaze, n, g, 0.12 * color_variation, 0.05 * color_variation)
    mottle = 1.0 + 0.06 * fbm_across(u, v, count * 2, g, shape)
    # Glaze runs thin over the bevel, so the edge shows a slightly lighter, body-coloured rim.
    rim = 0.25 * (1.0 - smoothstep(0.2, 0.9, rise))
    tile_rgb = lerp(per_tile[:, cell] * mottle, torch.full_like(glaze, 0.75), rim)
    grout_rgb = grout * (1.0 + 0.2 * sand)
    basecolor = lerp(grout_rgb, tile_rgb, is_tile)
    roughness = lerp(0.92 + 0.04 * sand, glaze_roughness + 0.04 * (wave + 1.0) * 0.5, is_tile)
    return surface_maps(basecolor, relief, roughness, torch.zeros_like(u), normal_strength)
