"""Soft-goods families: `woven_fabric` (warp and weft threads in a plain, twill or basket weave) and `leather`
(pebbled grain with creases)."""

from __future__ import annotations

import torch

from ..noise import aspect_cells, domain_warp, fbm, ridged_fbm, smoothstep, value_noise
from ..params import UNIT, Choice, Integer, IntRange, Number, OneOf, Param, Uniform
from .common import (
    FABRIC_COLORS,
    LEATHER_COLORS,
    WEAVES,
    Canvas,
    color_variation_param,
    fbm_across,
    lerp,
    normal_strength_param,
    procedural_family,
    resolvable,
    rows_for,
    srgb_color,
    surface_maps,
    voronoi_cells,
)


@procedural_family(
    Param(
        "threads",
        32,
        Integer(4, 256),
        "Warp threads across the width, rounded to a multiple of the weave's repeat; fewer on small textures, so"
        " that a thread is at least 4 pixels wide",
        OneOf((16, 24, 32, 48)),
    ),
    Param(
        "weave",
        "plain",
        Choice(WEAVES),
        '`"plain"` (over one, under one), `"twill"` (2/2, diagonal ribs) or `"basket"` (pairs of threads)',
        OneOf(WEAVES),
    ),
    Param("color", "beige", Choice(FABRIC_COLORS), "Warp colour", OneOf(FABRIC_COLORS)),
    Param(
        "weft_color",
        None,
        Choice(FABRIC_COLORS, optional=True),
        "Weft colour (`None`: the warp colour)",
        OneOf((None, None, OneOf(FABRIC_COLORS))),
    ),
    Param("thread_width", 0.85, Number(0.4, 1.0), "Thread width as a fraction of the thread spacing"),
    color_variation_param(0.4, "Thread-to-thread tone variation"),
    normal_strength_param(2.5),
    sample_order=("color", "threads", "weave", "weft_color"),
)
def woven_fabric(
    canvas: Canvas,
    *,
    threads: int,
    weave: str,
    color: str,
    weft_color: str | None,
    thread_width: float,
    color_variation: float,
    normal_strength: float,
) -> dict[str, torch.Tensor]:
    r"""Woven cloth: warp threads (down the rows) and weft threads (along the columns) passing over and under each
    other, with rounded thread cross-sections, fibres along each thread and slub (per-thread) tone."""
    height, width, u, v, g = canvas
    shape = (height, width)
    repeat = WEAVES[weave]
    warp_rgb = srgb_color(FABRIC_COLORS[color])
    weft_rgb = srgb_color(FABRIC_COLORS[color if weft_color is None else weft_color])

    threads = resolvable(threads, width, 4.0)
    cols = max(repeat, repeat * round(threads / repeat))
    rows = rows_for(cols, height, width, multiple=repeat)
    # Thread coordinates (warp i covers x in [i, i + 1)), offset by half a thread so that the wrap-around runs along
    # thread axes rather than through the gaps between threads, where the height jumps.
    x, y = u * cols + 0.5, v * rows + 0.5

    def warp_over(j: torch.Tensor, i: torch.Tensor) -> torch.Tensor:
        """+1 where warp thread i passes over weft thread j, -1 where under (indices already wrapped)."""
        if weave == "plain":
            over = (i + j) % 2 == 0
        elif weave == "twill":
            over = (i - j) % 4 < 2
        else:
            over = (i // 2 + j // 2) % 2 == 0
        return over.to(u.dtype) * 2.0 - 1.0

    def undulation(along: torch.Tensor, across_index: torch.Tensor, count: int, warp: bool) -> torch.Tensor:
        """A thread's height along its length: the over/under states at the crossings (cell centres), joined
        smoothly, so the thread dips between the threads it passes over and under."""
        t = along - 0.5
        k0 = torch.floor(t)
        blend = smoothstep(0.0, 1.0, t - k0)
        k0 = k0.long() % count
        k1 = (k0 + 1) % count
        if warp:  # warp thread `across_index` crossing weft threads k0, k1
            return lerp(warp_over(k0, across_index), warp_over(k1, across_index), blend)
        return lerp(-warp_over(across_index, k0), -warp_over(across_index, k1), blend)

    col = torch.floor(x).long() % cols
    row = torch.floor(y).long() % rows
    across_warp = (x - torch.floor(x) - 0.5) / (0.5 * thread_width)
    across_weft = (y - torch.floor(y) - 0.5) / (0.5 * thread_width)
    profile_warp = torch.sqrt((1.0 - across_warp**2).clamp(min=0.0))
    profile_weft = torch.sqrt((1.0 - across_weft**2).clamp(min=0.0))
    warp_height = profile_warp * (0.6 + 0.4 * undulation(y, col, rows, warp=True))
    weft_height = profile_weft * (0.6 + 0.4 * undulation(x, row, cols, warp=False))

    # Fibres run along each thread: noise stretched along the thread, fine across it.
    fibre_warp = fbm(u, v, (max(1, rows // 2), cols * 6), g, octaves=2)
    fibre_weft = fbm(u, v, (rows * 6, max(1, cols // 2)), g, octaves=2)
    fuzz = fbm(u, v, aspect_cells(cols * 3, shape), g, octaves=2)
    warp_height = warp_height * (1.0 + 0.12 * fibre_warp)
    weft_height = weft_height * (1.0 + 0.12 * fibre_weft)
    warp_on_top = warp_height >= weft_height
    relief = torch.maximum(warp_height, weft_height) + 0.03 * fuzz

    slub_warp = torch.exp(0.12 * color_variation * torch.randn(cols, generator=g))[col]
    slub_weft = torch.exp(0.12 * color_variation * torch.randn(rows, generator=g))[row]
    warp_color = warp_rgb * slub_warp * (1.0 + 0.15 * fibre_warp)
    weft_color = weft_rgb * slub_weft * (1.0 + 0.15 * fibre_weft)
    shade = 0.55 + 0.45 * relief.clamp(0.0, 1.0)  # the gaps between threads read darker
    basecolor = torch.where(warp_on_top, warp_color, weft_color) * shade
    roughness = 0.88 + 0.05 * fuzz - 0.03 * relief
    return surface_maps(basecolor, relief, roughness, torch.zeros_like(u), normal_strength)


@procedural_family(
    Param("color", "brown", Choice(LEATHER_COLORS), "Colour of the leather", OneOf(LEATHER_COLORS)),
    Param(
        "grain",
        40,
        Integer(4, 128),
        "Grain cells across the width; fewer on small textures (at least 5 pixels per cell)",
        IntRange(24, 64),
    ),
    Param("crease", 0.5, UNIT, "Depth of the large creases", Uniform(0.0, 1.0)),
    Param(
        "gloss",
        0.5,
        UNIT,
        "Sheen of the grain tops (0: matte, roughness about 0.65; 1: polished, about 0.35)",
        Uniform(0.0, 1.0),
    ),
    color_variation_param(0.5, "Strength of the low-frequency tone variation"),
    normal_strength_param(3.0),
)
def leather(
    canvas: Canvas,
    *,
    color: str,
    grain: int,
    crease: float,
    gloss: float,
    color_variation: float,
    normal_strength: float,
) -> dict[str, torch.Tensor]:
    r"""Pebbled leather: warped cellular grain (small domed cells between fine wrinkles), a few deeper creases and
    a low-frequency tone variation, darker in the grooves."""
    height, width, u, v, g = canvas
    shape = (height, width)
    base = srgb_color(LEATHER_COLORS[color])

    grain = resolvable(grain, width, 5.0)
    wu, wv = domain_warp(u, v, g, amount=0.5 / grain, cells=aspect_cells(max(2, grain // 4), shape), octaves=2)
    cells, _ = voronoi_cells(wu, wv, grain, g, shape)
    bump = smoothstep(0.0, 0.3, cells.edge) ** 0.7
    bump = bump * (1.0 - 0.3 * (cells.f1 / 0.7).clamp(max=1.0) ** 2)
    crease_line = smoothstep(0.75, 0.97, ridged_fbm(u, v, aspect_cells(3, shape), g, octaves=2))
    tone_field = fbm_across(u, v, 2, g, shape, octaves=4)
    pores = value_noise(u, v, aspect_cells(max(8, width // 4), shape), g)
    relief = 0.5 * bump + 0.15 * (tone_field + 1.0) * 0.5 - 0.35 * crease * crease_line - 0.04 * pores

    tone = 1.0 + 0.35 * color_variation * tone_field
    groove = 1.0 - bump
    basecolor = base * tone * (1.0 - 0.35 * groove) * (1.0 - 0.25 * crease * crease_line)
    roughness = (0.65 - 0.3 * gloss) + 0.2 * groove + 0.05 * pores
    return surface_maps(basecolor, relief, roughness, torch.zeros_like(u), normal_strength)
