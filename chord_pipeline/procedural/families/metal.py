"""Metal families: `metal_plates` (riveted panels, optionally painted and rusted), `gold_ornament` (embossed
rosettes) and `hammered_copper` (a hand-hammered sheet). Bare metal has metalness 1 and its tint (F0) as basecolor;
paint and rust are dielectric covers with hard edges."""

from __future__ import annotations

import math

import torch

from ..noise import blur, fbm, smoothstep
from ..params import UNIT, Choice, Integer, IntRange, Number, OneOf, Param, Uniform
from .common import (
    METAL_TINTS,
    PAINT_COLORS,
    PLATE_LAYOUTS,
    RUST_COLORS,
    Canvas,
    bond_layout,
    f0_color,
    fbm_across,
    lerp,
    normal_strength_param,
    procedural_family,
    resolvable,
    rows_for,
    srgb_color,
    surface_maps,
    top_fraction,
    voronoi_cells,
)


def _nearest_rivet(t: torch.Tensor, inset: float, steps: int) -> torch.Tensor:
    """The nearest of `steps + 1` rivet positions evenly spaced from `inset` to `1 - inset` along a plate's border,
    for a position `t` in [0, 1) across the plate."""
    span = 1 - 2 * inset
    return inset + ((t - inset) * steps / span).round().clamp(0, steps) * (span / steps)


@procedural_family(
    Param("plates", 3, Integer(1, 16), "Plates across the width", IntRange(2, 4)),
    Param("metal", "steel", Choice(METAL_TINTS), "The bare metal", OneOf(("steel", "steel", "aluminium", "iron"))),
    Param(
        "layout",
        "grid",
        Choice(PLATE_LAYOUTS),
        '`"staggered"` shifts odd rows by half a plate (and needs an even number of rows)',
        OneOf(PLATE_LAYOUTS),
    ),
    Param(
        "rivets_per_side",
        5,
        Integer(2, 16, off=0),
        "Rivets along each plate edge, corners included (0: none); fewer on small textures, so that rivets stay at"
        " least four radii apart",
        OneOf((0, 4, 5, 7)),
    ),
    Param("rivet_radius", 0.02, Number(0.005, 0.08), "Rivet radius as a fraction of the plate width"),
    Param(
        "rust",
        0.2,
        Number(0.0, 0.9),
        "Fraction of the area covered by rust, concentrated along seams and around rivets",
        Uniform(0.0, 0.5),
    ),
    Param(
        "paint",
        None,
        Choice(PAINT_COLORS, optional=True),
        "Colour of the paint (`None`: bare metal)",
        OneOf((None, *PAINT_COLORS)),
    ),
    Param(
        "chipping",
        0.35,
        Number(0.0, 0.9),
        "Fraction of the painted area chipped back to bare metal, mostly along the edges",
        Uniform(0.15, 0.5),
    ),
    normal_strength_param(6.0),
)
def metal_plates(
    canvas: Canvas,
    *,
    plates: int,
    metal: str,
    layout: str,
    rivets_per_side: int,
    rivet_radius: float,
    rust: float,
    paint: str | None,
    chipping: float,
    normal_strength: float,
) -> dict[str, torch.Tensor]:
    r"""Brushed metal panels with riveted borders and recessed seams, optionally painted (chipped at the edges to
    bare metal) and rusted.

    Bare metal has metalness 1 and the metal's tint as basecolor (brightness varies a little with the brushing);
    rust (orange-brown, rough, slightly raised) and paint (a dielectric coat) have metalness 0. Both masks are
    thresholded, so metalness is exactly 0 or 1.
    """
    height, width, u, v, g = canvas
    shape = (height, width)
    tint = f0_color(METAL_TINTS[metal])
    paint_rgb = None if paint is None else srgb_color(PAINT_COLORS[paint])

    staggered = layout == "staggered"
    rows = rows_for(plates, height, width, multiple=2 if staggered else 1)
    plate_h, plate_w = height / rows, width / plates
    shift = 0.5 * (torch.arange(rows) % 2) if staggered else torch.zeros(rows)
    # Rivets: the nearest of `rivets_per_side` evenly spaced positions along each border, inset from the edge;
    # at least 1.5 pixels in radius, so that a rivet never shrinks to a lone bright pixel.
    rivet_px = max(1.5, rivet_radius * plate_w)
    inset_x, inset_y = 3.0 * rivet_px / plate_w, 3.0 * rivet_px / plate_h
    # Rivets at least four radii apart: small textures get fewer of them rather than a row of touching blobs.
    room = (1.0 - 2.0 * max(inset_x, inset_y)) * min(plate_w, plate_h)
    rivets_per_side = min(rivets_per_side, max(2, int(room / (4.0 * rivet_px)) + 1)) if rivets_per_side else 0
    steps = max(1, rivets_per_side - 1)
    # The wrap-around runs through the middle of the plates, between two rivets (with an odd count one rivet sits
    # in the middle of each border, so the line moves half a rivet spacing over).
    odd = rivets_per_side % 2 == 1
    origin_x = 0.5 + (0.5 * (1 - 2 * inset_x) / steps if odd else 0.0)
    origin_y = 0.5 + (0.5 * (1 - 2 * inset_y) / steps if odd else 0.0)
    cells = bond_layout(
        u + origin_x / plates, v + origin_y / rows, rows, plates, shift, (plate_h, plate_w), 0.02 * plate_w
    )
    n = rows * plates
    seam_px = max(0.75, 0.006 * plate_w)
    plate = smoothstep(seam_px, seam_px + max(1.0, 0.01 * plate_w), cells.edge)

    rivet_dist = torch.full_like(u, math.inf)
    if rivets_per_side:
        along_x, along_y = _nearest_rivet(cells.x, inset_x, steps), _nearest_rivet(cells.y, inset_y, steps)
        for cx, cy in ((along_x, inset_y), (along_x, 1 - inset_y), (inset_x, along_y), (1 - inset_x, along_y)):
            d = torch.sqrt(((cells.x - cx) * plate_w) ** 2 + ((cells.y - cy) * plate_h) ** 2)
            rivet_dist = torch.minimum(rivet_dist, d)
    rivet = torch.sqrt((1.0 - (rivet_dist / rivet_px) ** 2).clamp(min=0.0))

    # Brushing: streaks stretched along the rows or the columns, the direction chosen per plate.
    streak_h = fbm(u, v, (max(4, height // 3), 3), g, octaves=2)
    streak_v = fbm(u, v, (3, max(4, width // 3)), g, octaves=2)
    vertical = torch.rand(n, generator=g) < 0.5
    streak = torch.where(vertical[cells.cell], streak_v, streak_h)
    plate_tone = 0.93 + 0.06 * torch.rand(n, generator=g)
    dent = fbm_across(u, v, plates * 2, g, shape, octaves=3)

    near_seam = torch.exp(-cells.edge / (0.06 * plate_w))
    near_rivet = torch.exp(-rivet_dist / (2.5 * rivet_px))
    blotch = fbm_across(u, v, max(3, plates * 2), g, shape, gain=0.6)
    is_rust = top_fraction(blotch + 0.25 * near_seam + 0.3 * near_rivet, rust)
    if paint_rgb is not None:
        chips = fbm_across(u, v, plates * 8, g, shape, octaves=3) + 0.8 * near_seam + 0.3 * near_rivet
        is_paint = ~top_fraction(chips, chipping) & ~is_rust
    else:
        is_paint = torch.zeros_like(is_rust)
    is_metal = ~is_rust & ~is_paint

    crust = fbm_across(u, v, plates * 16, g, shape, octaves=3)
    relief = 0.1 + 0.45 * plate + 0.01 * dent + 0.003 * streak + 0.3 * rivet
    relief = relief + 0.025 * is_paint + is_rust * (0.02 + 0.025 * (crust + 1.0))

    metal_rgb = tint * (plate_tone[cells.cell] * (0.95 + 0.05 * streak) * (0.75 + 0.25 * plate))
    rust_mix = (0.5 + 0.6 * crust).clamp(0.0, 1.0)
    rust_rgb = torch.where(
        rust_mix < 0.5,
        lerp(srgb_color(RUST_COLORS[0]), srgb_color(RUST_COLORS[1]), rust_mix * 2.0),
        lerp(srgb_color(RUST_COLORS[1]), srgb_color(RUST_COLORS[2]), rust_mix * 2.0 - 1.0),
    )
    basecolor = torch.where(is_rust, rust_rgb, metal_rgb)
    roughness = torch.where(is_rust, 0.8 + 0.1 * crust, 0.34 + 0.06 * streak + 0.1 * (1.0 - plate) + 0.03 * dent)
    if paint_rgb is not None:
        paint_color = paint_rgb * (0.95 + 0.1 * dent) * (0.8 + 0.2 * plate)
        basecolor = torch.where(is_paint, paint_color, basecolor)
        roughness = torch.where(is_paint, 0.5 + 0.05 * dent, roughness)
    return surface_maps(basecolor, relief, roughness, is_metal, normal_strength)


@procedural_family(
    Param("metal", "gold", Choice(METAL_TINTS), "The metal", OneOf(("gold", "gold", "brass", "silver", "copper"))),
    Param("repeats", 3, Integer(1, 16), "Rosettes across the width", IntRange(2, 5)),
    Param("petals", 8, Integer(3, 24), "Petals per rosette", OneOf((5, 6, 8, 10, 12))),
    Param("wear", 0.5, UNIT, "Tarnish in the recesses and rubbing on the raised parts", Uniform(0.1, 0.9)),
    normal_strength_param(8.0),
)
def gold_ornament(
    canvas: Canvas,
    *,
    metal: str,
    repeats: int,
    petals: int,
    wear: float,
    normal_strength: float,
) -> dict[str, torch.Tensor]:
    r"""An embossed metal ornament, fully metallic: a lattice of rosettes (boss, petals, beaded ring) in raised
    frames, polished on the raised parts and tarnished darker in the recesses (the tint only darkens, so the
    basecolor stays the metal's colour)."""
    height, width, u, v, g = canvas
    shape = (height, width)
    tint = f0_color(METAL_TINTS[metal])

    rows = rows_for(repeats, height, width)
    cell_h, cell_w = height / rows, width / repeats
    # Shifted by a quarter of a rosette, so that the wrap-around runs neither along a frame nor through a boss.
    layout = bond_layout(u + 0.25 / repeats, v + 0.25 / rows, rows, repeats, torch.zeros(rows), (cell_h, cell_w))
    n = rows * repeats
    # Hand-made variation: each rosette a little rotated and sized differently.
    rotation = (torch.rand(n, generator=g) - 0.5) * (0.3 * math.pi / petals)
    scale = 1.0 + 0.06 * (torch.rand(n, generator=g) - 0.5)
    px = (layout.x - 0.5) * cell_w / min(cell_w, cell_h)
    py = (layout.y - 0.5) * cell_h / min(cell_w, cell_h)
    radius = torch.sqrt(px * px + py * py) / scale[layout.cell]
    angle = torch.atan2(py, px) + rotation[layout.cell]

    boss = torch.sqrt((1.0 - (radius / 0.09) ** 2).clamp(min=0.0))
    petal_radius = 0.12 + 0.24 * torch.cos(0.5 * petals * angle).abs() ** 1.5
    inside = radius / petal_radius
    petal = 0.7 * torch.sqrt((1.0 - inside**2).clamp(min=0.0)) * smoothstep(0.06, 0.1, radius)
    vein = 1.0 - 0.25 * smoothstep(0.0, 0.25, torch.sin(0.5 * petals * angle).abs())
    ring = 0.6 * torch.exp(-(((radius - 0.42) / 0.018) ** 2)) * (0.6 + 0.4 * torch.cos(petals * 4 * angle).abs())
    frame_dist = layout.edge / min(cell_w, cell_h)
    frame = 0.8 * smoothstep(0.035, 0.015, frame_dist) * (1.0 - 0.4 * smoothstep(0.012, 0.0, frame_dist))
    hammer = fbm_across(u, v, repeats * 20, g, shape, octaves=2)
    relief = torch.maximum(torch.maximum(boss, petal * vein), torch.maximum(ring, frame)) + 0.015 * hammer

    raised = smoothstep(0.05, 0.45, relief)
    rub = fbm_across(u, v, repeats * 4, g, shape, octaves=3)
    brightness = (1.0 - 0.55 * wear * (1.0 - raised)) * (0.95 + 0.05 * rub)
    basecolor = tint * brightness
    roughness = 0.2 + 0.25 * (1.0 - raised) * (0.5 + wear) + 0.04 * rub
    return surface_maps(basecolor, relief, roughness, torch.ones_like(u), normal_strength)


@procedural_family(
    Param("metal", "copper", Choice(METAL_TINTS), "The metal", OneOf(("copper", "copper", "brass", "silver"))),
    Param(
        "dents",
        14,
        Integer(3, 64),
        "Hammer dents across the width; fewer on small textures (at least 6 pixels per dent)",
        IntRange(8, 24),
    ),
    Param(
        "tarnish",
        0.3,
        UNIT,
        "Darkening in patches (brightness only: the colour stays the metal's tint)",
        Uniform(0.0, 0.7),
    ),
    normal_strength_param(4.0),
)
def hammered_copper(
    canvas: Canvas,
    *,
    metal: str,
    dents: int,
    tarnish: float,
    normal_strength: float,
) -> dict[str, torch.Tensor]:
    r"""A hand-hammered metal sheet, fully metallic: shallow overlapping dents (cellular bowls) on a gently
    wavy sheet, each dent with its own polish."""
    height, width, u, v, g = canvas
    shape = (height, width)
    tint = f0_color(METAL_TINTS[metal])

    dents = resolvable(dents, width, 6.0)
    cells, n = voronoi_cells(u, v, dents, g, shape)
    # The position inside the dent, 0 at its centre and 1 on its rim, makes a bowl whatever the cell's size.
    inside = cells.f1 / (cells.f1 + cells.edge).clamp(min=1e-6)
    depth = 0.6 + 0.4 * torch.rand(n, generator=g)
    bowl = depth[cells.cell_id] * inside * inside
    wave = fbm_across(u, v, 2, g, shape, octaves=3)
    relief = bowl + 0.6 * wave

    # Per-dent polish and roughness, blurred a little so that they change smoothly (antialiased) across the ridges.
    polish = blur((0.85 + 0.15 * torch.rand(n, generator=g))[cells.cell_id], 0.7)
    dent_roughness = blur((0.25 + 0.1 * torch.rand(n, generator=g))[cells.cell_id], 0.7)
    patches = smoothstep(-0.2, 0.5, fbm_across(u, v, 3, g, shape, octaves=4))
    basecolor = tint * polish * (1.0 - 0.4 * tarnish * patches)
    roughness = dent_roughness + 0.12 * tarnish * patches
    return surface_maps(basecolor, relief, roughness, torch.ones_like(u), normal_strength)
