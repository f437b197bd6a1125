"""Wood families: `wood_planks` (a floor of sawn planks with growth rings and knots) and `bark` (a tree's bark,
ridged and fissured)."""

from __future__ import annotations

import torch

from ..noise import domain_warp, fbm, ridged_fbm, smoothstep, worley
from ..params import UNIT, Choice, Integer, IntRange, Number, OneOf, Param, Uniform
from .common import (
    BARK_COLORS,
    WOOD_COLORS,
    WOOD_FINISHES,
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


@procedural_family(
    Param(
        "planks",
        6,
        Integer(1, 32),
        "Plank rows across a square texture; along the height they follow the aspect ratio",
        IntRange(4, 9),
    ),
    Param("segments", 1, Integer(1, 8), "Planks end to end along the width", IntRange(1, 3)),
    Param(
        "wood",
        "oak",
        Choice(WOOD_COLORS),
        "Species, which sets the earlywood and latewood colours",
        OneOf(WOOD_COLORS),
    ),
    Param(
        "finish",
        "varnished",
        Choice(WOOD_FINISHES),
        '`"varnished"` (roughness about 0.35), `"matte"` (about 0.6) or `"weathered"` (greyed, rough, raised grain)',
        OneOf(WOOD_FINISHES),
    ),
    Param("seam_width", 0.025, Number(0.0, 0.2), "Seam width as a fraction of the plank width"),
    Param("ring_scale", 1.0, Number(0.25, 4.0), "Ring frequency multiplier", Uniform(0.6, 1.8)),
    Param("knots", 0.3, UNIT, "Probability that a plank has a knot", Uniform(0.0, 0.6)),
    color_variation_param(0.5, "Plank-to-plank tone variation"),
    normal_strength_param(3.0),
)
def wood_planks(
    canvas: Canvas,
    *,
    planks: int,
    segments: int,
    wood: str,
    finish: str,
    seam_width: float,
    ring_scale: float,
    knots: float,
    color_variation: float,
    normal_strength: float,
) -> dict[str, torch.Tensor]:
    r"""Wooden floor planks running along the width: growth rings bent into cathedral arches and warped by noise,
    pores along the grain, plank seams and end joints at random offsets per row, per-plank tone."""
    height, width, u, v, g = canvas
    shape = (height, width)
    early, late = (srgb_color(c) for c in WOOD_COLORS[wood])

    rows = rows_for(planks, height, width)
    plank_h, plank_w = height / rows, width / segments
    # End joints at random places along each row, but not within a tenth of a plank of the wrap-around.
    row_shift = 0.1 + 0.8 * torch.rand(rows, generator=g)
    layout = bond_layout(u, v + 0.5 / rows, rows, segments, row_shift, (plank_h, plank_w))
    n = rows * segments
    cell = layout.cell

    # Rings, in plank widths: distance from a pith far outside the board plus a parabola along the board (the
    # cathedral figure of flat-sawn wood), warped by noise that varies slowly along the grain.
    pith = (torch.rand(n, generator=g) - 0.5) * 6.0
    spacing = (0.05 + 0.05 * torch.rand(n, generator=g)) / ring_scale
    arch = 0.2 + 0.8 * torch.rand(n, generator=g)
    phase_u = torch.rand(n, generator=g)
    along = (layout.x - 0.5) * 2.0
    warp = fbm(u + phase_u[cell], v, (rows * 4, 2 * segments), g, octaves=4)
    rings = (layout.y - 0.5 + pith[cell] + arch[cell] * along * along) / spacing[cell] + 2.5 * warp

    has_knot = torch.rand(n, generator=g) < knots
    knot_x, knot_y = 0.15 + 0.7 * torch.rand(n, generator=g), 0.25 + 0.5 * torch.rand(n, generator=g)
    dx = (layout.x - knot_x[cell]) * plank_w / plank_h
    dy = layout.y - knot_y[cell]
    knot_r = torch.sqrt(dx * dx + (1.6 * dy) ** 2)
    near_knot = torch.exp(-((knot_r / 0.22) ** 2)) * has_knot[cell]
    # Rings swirl around a knot: blend towards rings centred on it.
    rings = lerp(rings, knot_r / (0.5 * spacing[cell]), near_knot)
    ring = rings - torch.floor(rings)
    latewood = smoothstep(0.55, 0.92, ring) * (1.0 - smoothstep(0.96, 1.0, ring))
    latewood = torch.maximum(latewood, smoothstep(0.07, 0.0, knot_r) * has_knot[cell])

    pores = fbm(u, v, (max(8, height // 3), 4 * segments), g, octaves=2)
    tone = per_cell_color(torch.ones(3, 1, 1), n, g, 0.25 * color_variation, 0.05 * color_variation)
    wood_rgb = lerp(early, late, (0.8 * latewood + 0.15 * (pores > 0.25).float()).clamp(0.0, 1.0))
    wood_rgb = wood_rgb * tone[:, cell] * (1.0 + 0.06 * fbm_across(u, v, 3, g, shape, octaves=3))

    seam_px = 0.5 * seam_width * plank_h
    bevel_px = max(1.0, 0.06 * plank_h)
    board = smoothstep(seam_px, seam_px + bevel_px, layout.edge)
    grain_relief = {"varnished": 0.01, "matte": 0.02, "weathered": 0.06}[finish]
    offset = 0.04 * (torch.rand(n, generator=g) - 0.5)
    relief = board * (0.85 + offset[cell] + grain_relief * latewood - 0.02 * pores.clamp(min=0.0)) + 0.05

    basecolor = lerp(0.35 * late, wood_rgb, board)
    if finish == "weathered":
        # Sun and rain bleach wood towards a silvery grey.
        basecolor = lerp(basecolor, 1.05 * basecolor.mean(0, keepdim=True), 0.55)
        rough = 0.78 + 0.08 * latewood
    elif finish == "matte":
        rough = 0.58 + 0.06 * latewood + 0.04 * pores
    else:
        basecolor = basecolor * 0.92  # varnish deepens the colour a little
        rough = 0.32 + 0.06 * latewood + 0.03 * pores
    roughness = lerp(torch.full_like(rough, 0.9), rough, board)
    return surface_maps(basecolor, relief, roughness, torch.zeros_like(u), normal_strength)


@procedural_family(
    Param("color", "brown", Choice(BARK_COLORS), "Colour of the bark", OneOf(BARK_COLORS)),
    Param("ridges", 7, Integer(2, 32), "Main fissures across the width", IntRange(4, 10)),
    Param("fissure_depth", 0.7, Number(0.1, 1.0), "Depth of the fissures relative to the plates", Uniform(0.4, 1.0)),
    Param("lichen", 0.0, UNIT, "Coverage of pale green-grey lichen on the plates", OneOf((0.0, Uniform(0.2, 0.6)))),
    normal_strength_param(16.0),
)
def bark(
    canvas: Canvas,
    *,
    color: str,
    ridges: int,
    fissure_depth: float,
    lichen: float,
    normal_strength: float,
) -> dict[str, torch.Tensor]:
    r"""Tree bark: long vertical ridges separated by deep meandering fissures, broken across now and then, with
    fibrous vertical texture on the ridges and optional lichen patches."""
    height, width, u, v, g = canvas
    shape = (height, width)
    tops, depths = (srgb_color(c) for c in BARK_COLORS[color])

    # Fissures are the zero lines of noise stretched vertically (two lattice cells down the height, `ridges`
    # across), which meander up and down and merge now and then; plates rise with the distance from them. Cells
    # of a Voronoi pattern stretched the same way add the occasional horizontal break across a plate.
    wu, wv = domain_warp(u, v, g, amount=(0.02, 0.4 / ridges), cells=(3, ridges), octaves=3)
    fissure_noise = fbm(wu, wv, (rows_for(2, height, width), ridges), g, octaves=2)
    # A smoothstep has zero slope at 0, so fissures have rounded bottoms rather than V-shaped creases.
    plate = smoothstep(0.0, 0.3, fissure_noise.abs())
    breaks = worley(wu, wv, (rows_for(ridges / 2.0, height, width), ridges), g, jitter=0.75, aspect=1.0)
    plate = plate * (0.85 + 0.15 * smoothstep(0.0, 0.06, breaks.edge))
    fibres = ridged_fbm(wu, wv, (2, ridges * 5), g, octaves=3)
    fine = fbm(u, v, (max(2, height // 64), max(8, width // 4)), g, octaves=2)
    relief = fissure_depth * plate + 0.15 * fibres * plate + 0.03 * fine

    exposure = plate * (0.7 + 0.3 * fibres)
    basecolor = lerp(depths, tops, exposure) * (1.0 + 0.12 * fine)
    roughness = 0.9 - 0.05 * exposure + 0.03 * fine
    if lichen > 0:
        patches = fbm_across(u, v, 4, g, shape, octaves=4) + 0.3 * fine
        cover = smoothstep(0.55 - 1.1 * lichen, 0.65 - 1.1 * lichen, patches) * smoothstep(0.4, 0.7, plate)
        basecolor = lerp(basecolor, srgb_color((0.56, 0.62, 0.48)) * (0.85 + 0.3 * fibres), cover)
        relief = relief + 0.04 * cover
        roughness = lerp(roughness, torch.full_like(roughness, 0.95), cover)
    return surface_maps(basecolor, relief, roughness, torch.zeros_like(u), normal_strength)
