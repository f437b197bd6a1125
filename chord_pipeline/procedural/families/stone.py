"""Stone and ground families: `cobblestones` (a pavement of domed Voronoi stones with dirt in the gaps) and
`rock_ground` (rock outcrops, soil, pebbles and grit)."""

from __future__ import annotations

import math

import torch

from ..noise import aspect_cells, blur, domain_warp, fbm, ridged_fbm, smoothstep, value_noise
from ..params import UNIT, Choice, Integer, IntRange, Number, OneOf, Param, Uniform
from .common import (
    ROCK_COLORS,
    SOIL_COLORS,
    STONE_COLORS,
    Canvas,
    color_variation_param,
    fbm_across,
    lerp,
    normal_strength_param,
    per_cell_color,
    procedural_family,
    quantile,
    resolvable,
    srgb_color,
    surface_maps,
    voronoi_cells,
)


@procedural_family(
    Param("stones", 7, Integer(2, 40), "Stones across the width", IntRange(5, 12)),
    Param("stone_color", "grey granite", Choice(STONE_COLORS), "Colour of the stones", OneOf(STONE_COLORS)),
    Param("dirt_color", "brown", Choice(SOIL_COLORS), "Colour of the dirt between them", OneOf(SOIL_COLORS)),
    Param(
        "gap", 0.04, Number(0.01, 0.3), "Half-width of the gaps between stones, in stone sizes", Uniform(0.04, 0.12)
    ),
    Param("roundness", 0.25, Number(0.05, 0.5), "Width of the rounded stone shoulder, in stone sizes"),
    Param("moss", 0.0, UNIT, "Coverage of moss in the gaps", OneOf((0.0, 0.0, Uniform(0.3, 0.8)))),
    color_variation_param(0.5, "Stone-to-stone colour variation"),
    normal_strength_param(14.0),
)
def cobblestones(
    canvas: Canvas,
    *,
    stones: int,
    stone_color: str,
    dirt_color: str,
    gap: float,
    roundness: float,
    moss: float,
    color_variation: float,
    normal_strength: float,
) -> dict[str, torch.Tensor]:
    r"""A cobblestone pavement: irregular Voronoi stones with rounded, domed tops and dirt in the gaps."""
    height, width, u, v, g = canvas
    shape = (height, width)
    stone = srgb_color(STONE_COLORS[stone_color])
    dirt = srgb_color(SOIL_COLORS[dirt_color])

    cell_px = width / stones
    wu, wv = domain_warp(u, v, g, amount=0.15 / stones, cells=aspect_cells(stones, shape), octaves=2)
    cells, n = voronoi_cells(wu, wv, stones, g, shape)
    shoulder = ((cells.edge - gap) / roundness).clamp(0.0, 1.0)
    dome = torch.sqrt(1.0 - (1.0 - shoulder) ** 2)
    # Position across the stone, 0 on its border and 1 at its centre, whatever its size: the crown of the dome.
    centre = (cells.edge / (cells.edge + cells.f1).clamp(min=1e-6)).clamp(0.0, 1.0)
    # Blurred, because this position has a crease along each stone's medial axis (a pyramid, not a dome).
    crown = blur(1.0 - (1.0 - centre) ** 2, 0.08 * cell_px)

    surface = fbm_across(u, v, stones * 3, g, shape)
    stone_lift = 0.7 + 0.3 * torch.rand(n, generator=g)
    soil = fbm_across(u, v, stones * 2, g, shape)
    grit = value_noise(u, v, aspect_cells(max(8, width // 4), shape), g)
    dirt_height = 0.05 + 0.05 * soil + 0.04 * grit
    stone_height = 0.3 + 0.6 * crown * stone_lift[cells.cell_id] + 0.03 * surface
    relief = lerp(dirt_height, stone_height, dome)

    per_stone = per_cell_color(stone, n, g, 0.22 * color_variation, 0.06 * color_variation)
    speckle = value_noise(u, v, aspect_cells(max(8, width // 3), shape), g)
    stone_rgb = per_stone[:, cells.cell_id] * (0.85 + 0.3 * speckle) * (1.0 + 0.1 * surface)
    stone_rgb = stone_rgb * (0.85 + 0.2 * dome * crown)  # worn tops are a little lighter
    dirt_rgb = dirt * (1.0 + 0.3 * soil) * (0.7 + 0.6 * grit)
    if moss > 0:
        moss_field = fbm_across(u, v, stones, g, shape, octaves=4)
        moss_mask = smoothstep(0.6 - 1.2 * moss, 0.8 - 1.2 * moss, moss_field) * (1.0 - dome)
        dirt_rgb = lerp(dirt_rgb, srgb_color((0.25, 0.35, 0.12)) * (0.8 + 0.4 * speckle), moss_mask)
    is_stone = smoothstep(0.0, 0.3, shoulder)
    basecolor = lerp(dirt_rgb, stone_rgb, is_stone)
    roughness = lerp(0.95 + 0.03 * soil, 0.82 - 0.14 * dome * crown + 0.04 * surface, is_stone)
    return surface_maps(basecolor, relief, roughness, torch.zeros_like(u), normal_strength)


@procedural_family(
    Param("rock_color", "grey", Choice(ROCK_COLORS), "Colour of the rock", OneOf(ROCK_COLORS)),
    Param("soil_color", "brown", Choice(SOIL_COLORS), "Colour of the soil", OneOf(SOIL_COLORS)),
    Param("rock_cover", 0.45, UNIT, "Fraction of the ground that is bare rock", Uniform(0.2, 0.7)),
    Param("pebbles", 10, Integer(2, 64), "Pebble cells across the width", IntRange(6, 16)),
    Param("pebble_density", 0.6, UNIT, "Fraction of the cells that hold a pebble", Uniform(0.2, 0.8)),
    color_variation_param(0.5, "Pebble-to-pebble colour variation"),
    normal_strength_param(12.0),
)
def rock_ground(
    canvas: Canvas,
    *,
    rock_color: str,
    soil_color: str,
    rock_cover: float,
    pebbles: int,
    pebble_density: float,
    color_variation: float,
    normal_strength: float,
) -> dict[str, torch.Tensor]:
    r"""Rocky ground: warped fBm rock outcrops with ridged cracks, soil in the hollows, scattered elliptical
    pebbles and grit."""
    height, width, u, v, g = canvas
    shape = (height, width)
    rock = srgb_color(ROCK_COLORS[rock_color])
    soil = srgb_color(SOIL_COLORS[soil_color])

    # Outcrops: where smooth, warped low-frequency noise is high. Their outline uses only the coarse octaves, so it
    # reads as a rock edge rather than a cloud; the rock itself gets facets split by cracks and fine detail.
    wu, wv = domain_warp(u, v, g, amount=0.06, cells=aspect_cells(2, shape), octaves=3)
    ground = fbm_across(wu, wv, 2, g, shape, octaves=3)
    if rock_cover >= 1.0:
        threshold = ground.amin() - 1.0
    elif rock_cover <= 0.0:
        threshold = ground.amax() + 1.0
    else:
        threshold = quantile(ground, 1.0 - rock_cover)
    detail = fbm_across(wu, wv, 8, g, shape)
    rockness = smoothstep(threshold - 0.02, threshold + 0.04, ground + 0.08 * detail)
    cu, cv = domain_warp(wu, wv, g, amount=0.02, cells=aspect_cells(12, shape), octaves=2)
    facets, n_facets = voronoi_cells(cu, cv, 6, g, shape)
    # Only some of the facet borders crack open, so the rock does not look like crazy paving.
    open_crack = smoothstep(-0.1, 0.3, fbm_across(u, v, 6, g, shape, octaves=3))
    crack = (1.0 - smoothstep(0.0, 0.035, facets.edge)) * open_crack
    tilt = torch.rand(2, n_facets, generator=g) - 0.5
    facet = tilt[0][facets.cell_id] * facets.dx + tilt[1][facets.cell_id] * facets.dy
    grooves = ridged_fbm(wu, wv, aspect_cells(6, shape), g, octaves=4)
    rock_height = 0.45 + 0.8 * (ground - threshold).clamp(min=0.0) + 0.06 * facet + 0.08 * detail
    rock_height = rock_height - 0.1 * crack - 0.05 * grooves

    fine = fbm(u, v, aspect_cells(max(8, width // 8), shape), g, octaves=2)
    soil_height = 0.2 + 0.04 * detail + 0.02 * fine
    relief = lerp(soil_height, rock_height, rockness)

    def scatter(count: int, density: float, size_range: tuple[float, float], lift: float):
        cells, n = voronoi_cells(u, v, count, g, shape)
        present = torch.rand(n, generator=g) < density
        radius_a = size_range[0] + (size_range[1] - size_range[0]) * torch.rand(n, generator=g)
        radius_b = radius_a * (0.55 + 0.45 * torch.rand(n, generator=g))
        angle = torch.rand(n, generator=g) * math.pi
        k = cells.cell_id
        cos, sin = torch.cos(angle)[k], torch.sin(angle)[k]
        along = (cells.dx * cos + cells.dy * sin) / radius_a[k]
        across = (-cells.dx * sin + cells.dy * cos) / radius_b[k]
        dome = torch.sqrt((1.0 - along**2 - across**2).clamp(min=0.0)) * present[k]
        return dome, lift * radius_a[k] / size_range[1], k, n

    # Pebbles lie on the soil, partly buried (their dome starts below the soil surface).
    pebble, pebble_lift, pebble_id, n_pebbles = scatter(pebbles, pebble_density, (0.2, 0.4), 0.22)
    grit, grit_lift, grit_id, n_grit = scatter(resolvable(pebbles * 4, width, 4.0), 0.55, (0.2, 0.4), 0.06)
    pebble_top = soil_height - 0.03 + (pebble_lift + 0.03) * pebble
    grit_top = soil_height - 0.01 + (grit_lift + 0.01) * grit
    on_grit = (grit_top > relief) & (grit > 0)
    relief = torch.maximum(relief, grit_top)
    on_pebble = (pebble_top > relief) & (pebble > 0)
    relief = torch.maximum(relief, pebble_top)

    strata = fbm_across(wu, wv * 5.0, 5, g, shape, octaves=3)
    speckle = value_noise(u, v, aspect_cells(max(8, width // 3), shape), g)
    rock_rgb = rock * (0.8 + 0.2 * strata + 0.15 * detail) * (0.9 + 0.2 * speckle) * (1.0 - 0.45 * crack)
    soil_rgb = soil * (0.85 + 0.2 * detail) * (0.75 + 0.5 * speckle)
    pebble_base = lerp(rock, soil, 0.35)
    per_pebble = per_cell_color(pebble_base, n_pebbles, g, 0.3 * color_variation, 0.1 * color_variation)
    per_grit = per_cell_color(pebble_base, n_grit, g, 0.3 * color_variation, 0.1 * color_variation)
    stone_texture = (0.85 + 0.25 * speckle) * (0.8 + 0.2 * torch.maximum(pebble, grit))
    basecolor = lerp(soil_rgb, rock_rgb, rockness)
    basecolor = torch.where(on_grit, per_grit[:, grit_id] * stone_texture, basecolor)
    basecolor = torch.where(on_pebble, per_pebble[:, pebble_id] * stone_texture, basecolor)
    roughness = lerp(0.95 + 0.03 * fine, 0.8 + 0.06 * strata, rockness)
    roughness = torch.where(on_pebble | on_grit, 0.7 + 0.05 * fine, roughness)
    # The pebble outlines are hard masks; a sub-pixel blur antialiases them.
    basecolor, roughness = blur(basecolor, 0.6), blur(roughness, 0.6)
    return surface_maps(basecolor, relief, roughness, torch.zeros_like(u), normal_strength)
