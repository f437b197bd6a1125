"""Materials of kinds the procedural families never make, with exact ground truth: a test of generalisation.

The procedural test set (`procedural_test_set`) holds out seeds, not kinds: an estimator tuned on it may still have
learnt the families. `unseen_test_set()` holds out the kinds themselves. Each kind of `UNSEEN_KINDS` is built here,
from the same periodic noise (`chord_pipeline.procedural.noise`), and none of them is a procedural family:

- `rusty_metal_plate`: a bare steel sheet with rust patches and pitting (metal with dielectric rust: the material
  on which issue 12 measures the IoU of the metal);
- `crackle_glaze`: glossy glazed ceramic with a network of fine crazing cracks;
- `concrete`: rough grey concrete with pores and aggregate;
- `sand_ripples`: sand shaped into wind ripples;
- `studded_rubber`: a rubber floor with raised round studs;
- `chipped_paint_wall`: a painted plaster wall whose paint has chipped off in places;
- `brushed_metal`: brushed aluminium or steel (metal everywhere);
- `polished_marble`: polished marble with veins.

Conventions are those of the procedural families: every map tiles exactly (integer counts across the period,
periodic noise only), the normal is `height_to_normal` of the height (periodic forward differences, the relief
given in pixels at 512 px as `normal_strength`), metalness is exactly 0 or 1, metals have their linear reflectance
at normal incidence (F0) as basecolor, dielectrics a plausible albedo, and roughness a realistic range for the kind
(glossy 0.05-0.35, rough 0.6-0.95). Everything, the kind's parameters included, is drawn from the seed: the same
seed gives identical maps. Each material's metadata holds `kind` (as a procedural material holds `family`, so a
benchmark groups by it), `seed`, `params` and `caption`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import torch

from ..materials import Material
from ..procedural.families.common import (
    METAL_TINTS,
    f0_color,
    fbm_across,
    relief_strength,
    srgb_color,
    surface_maps,
    top_fraction,
)
from ..procedural.noise import (
    aspect_cells,
    blur,
    check_size,
    domain_warp,
    fbm,
    periodic_grid,
    ridged_fbm,
    smoothstep,
    worley,
)
from ..utils.validation import check_int
from .benchmark import TEST_SEEDS, check_names, check_seeds


class Surface(NamedTuple):
    """What a kind builds, before the maps are assembled (`assemble_maps`).

    Attributes:
        basecolor: `[3, H, W]` linear base colour.
        height: `[H, W]` height, any range (rescaled to [0, 1]).
        roughness: `[H, W]` perceptual roughness.
        metal: `[H, W]` bool, where the surface is metal.
        normal_strength: Relief depth of the full height range in pixels at 512 px width.
        params: The parameters drawn from the seed (JSON-serialisable), recorded in the metadata.
        caption: A short English description.
    """

    basecolor: torch.Tensor
    height: torch.Tensor
    roughness: torch.Tensor
    metal: torch.Tensor
    normal_strength: float
    params: dict[str, Any]
    caption: str


Kind = Callable[[tuple[int, int], torch.Generator], Surface]

# The metals of `brushed_metal`: their linear reflectance at normal incidence (F0), as the families tint them.
METAL_F0: dict[str, tuple[float, float, float]] = {name: METAL_TINTS[name] for name in ("steel", "aluminium")}


# --------------------------------------------------------------------------------------------------- helpers


def _uniform(generator: torch.Generator, low: float, high: float) -> float:
    """A number drawn uniformly from `[low, high)`, rounded to 4 digits (so that `params` reads well)."""
    return round(low + (high - low) * float(torch.rand((), generator=generator, dtype=torch.float64)), 4)


def _integer(generator: torch.Generator, low: int, high: int) -> int:
    """An integer drawn uniformly from `[low, high]`."""
    return int(torch.randint(low, high + 1, (), generator=generator))


def _choice(generator: torch.Generator, options: Sequence[str]) -> str:
    return options[_integer(generator, 0, len(options) - 1)]


def _noise(u: torch.Tensor, v: torch.Tensor, count: int, generator: torch.Generator, octaves: int = 6) -> torch.Tensor:
    """Periodic fBm in about [-1, 1] with `count` cells across the width (square cells; fewer where a cell would be
    narrower than two pixels), at most `octaves` octaves and none finer than about two pixels (`fbm_across`)."""
    size = tuple(u.shape)
    return fbm_across(u, v, min(count, max(1, size[1] // 2)), generator, size, octaves=octaves)


def _soft(mask: torch.Tensor) -> torch.Tensor:
    """A boolean mask as a blend weight whose edges are smoothed over about a pixel (at 512 px, two), so that a
    colour or height edge is not a one-pixel step."""
    return blur(mask.float(), max(0.7, mask.shape[-1] / 256))


def assemble_maps(surface: Surface) -> dict[str, torch.Tensor]:
    """The `Material` maps of a `Surface`: sRGB basecolor, height rescaled to [0, 1] with its exact normal
    (`height_to_normal`, periodic), clamped roughness and a 0/1 metalness (`surface_maps`, without the occlusion)."""
    return surface_maps(
        surface.basecolor, surface.height, surface.roughness, surface.metal, surface.normal_strength, occlusion=False
    )


# ------------------------------------------------------------------------------------------------------ kinds

RUST_COLORS = ((0.30, 0.14, 0.07), (0.50, 0.24, 0.10), (0.66, 0.36, 0.15))  # sRGB, dark to bright
GLAZE_COLORS: dict[str, tuple[float, float, float]] = {
    "celadon": (0.62, 0.74, 0.64),
    "cream": (0.90, 0.86, 0.76),
    "cobalt": (0.14, 0.24, 0.55),
    "white": (0.88, 0.88, 0.86),
    "oxblood": (0.50, 0.10, 0.09),
    "turquoise": (0.25, 0.62, 0.64),
}
SAND_COLORS: dict[str, tuple[float, float, float]] = {
    "desert": (0.80, 0.66, 0.47),
    "beach": (0.84, 0.77, 0.62),
    "ochre": (0.72, 0.55, 0.36),
    "volcanic": (0.34, 0.32, 0.30),
}
RUBBER_COLORS: dict[str, tuple[float, float, float]] = {
    "black": (0.14, 0.14, 0.14),
    "charcoal": (0.2, 0.2, 0.21),
    "blue": (0.11, 0.17, 0.32),
    "red": (0.40, 0.09, 0.08),
    "green": (0.10, 0.24, 0.14),
}
PAINT_COLORS: dict[str, tuple[float, float, float]] = {
    "white": (0.88, 0.87, 0.83),
    "cream": (0.86, 0.80, 0.64),
    "pale green": (0.62, 0.72, 0.60),
    "sky blue": (0.55, 0.68, 0.80),
    "terracotta": (0.72, 0.42, 0.30),
    "grey": (0.60, 0.60, 0.58),
}
PLASTER_COLOR = (0.74, 0.70, 0.63)
MARBLE_COLORS: dict[str, tuple[tuple[float, float, float], tuple[float, float, float]]] = {
    # (ground, veins), sRGB
    "white": ((0.88, 0.88, 0.86), (0.45, 0.46, 0.48)),
    "black": ((0.13, 0.13, 0.14), (0.82, 0.82, 0.80)),
    "green": ((0.16, 0.30, 0.22), (0.76, 0.80, 0.75)),
    "pink": ((0.78, 0.60, 0.55), (0.55, 0.35, 0.32)),
}


def _per_cell(values: torch.Tensor, cells: tuple[int, int], generator: torch.Generator) -> torch.Tensor:
    """A uniform random number in [0, 1) per cell of a `cells` lattice, looked up at `values` (cell indices)."""
    return torch.rand(cells[0] * cells[1], generator=generator)[values]


def rusty_metal_plate(size: tuple[int, int], generator: torch.Generator) -> Surface:
    """A bare steel sheet with blotches of rust and rust pits: metal (the F0 of steel, semi-glossy) where it is
    bare, rough orange-brown dielectric rust, slightly raised, elsewhere."""
    g = generator
    u, v = periodic_grid(size)
    params = {
        "rust_fraction": _uniform(g, 0.25, 0.45),
        "metal_roughness": _uniform(g, 0.25, 0.4),
        "rust_roughness": _uniform(g, 0.78, 0.88),
        "blotches": _integer(g, 3, 5),
        "brightness": _uniform(g, 0.95, 1.05),
    }
    blotches = params["blotches"]
    pit_cells = aspect_cells(blotches * 8, size)
    pits = worley(u, v, pit_cells, g, jitter=0.75)
    pit = smoothstep(0.3, 0.05, pits.f1) * _per_cell(pits.cell_id, pit_cells, g)  # round pits that rust first
    is_rust = top_fraction(_noise(u, v, blotches, g) + 0.35 * pit, params["rust_fraction"])
    crust = _noise(u, v, blotches * 12, g, octaves=3)
    grain = _noise(u, v, blotches * 24, g, octaves=2)
    dents = _noise(u, v, blotches * 2, g, octaves=3)
    mix = (0.5 + 0.7 * crust).clamp(0.0, 1.0)
    dark, middle, bright = (srgb_color(rgb) for rgb in RUST_COLORS)
    rust = torch.where(mix < 0.5, torch.lerp(dark, middle, mix * 2.0), torch.lerp(middle, bright, mix * 2.0 - 1.0))
    steel = f0_color(METAL_F0["steel"]) * params["brightness"] * (0.97 + 0.03 * grain)
    cover = _soft(is_rust)
    basecolor = torch.lerp(steel, rust, cover)
    roughness = torch.lerp(
        params["metal_roughness"] + 0.04 * grain + 0.03 * dents, params["rust_roughness"] + 0.07 * crust, cover
    )
    height = 0.05 * dents + cover * (0.3 + 0.15 * crust)
    caption = "bare steel plate with rust patches and pitting"
    return Surface(basecolor, height, roughness, ~is_rust, 3.0, params, caption)


def crackle_glaze(size: tuple[int, int], generator: torch.Generator) -> Surface:
    """Glossy glazed ceramic crazed by a network of fine cracks (darker, slightly recessed and less glossy), on a
    gently undulating surface."""
    g = generator
    u, v = periodic_grid(size)
    params = {
        "color": _choice(g, tuple(GLAZE_COLORS)),
        "roughness": _uniform(g, 0.06, 0.16),
        "cracks": _integer(g, 5, 9),
    }
    cells = aspect_cells(params["cracks"], size)
    crazing = worley(*domain_warp(u, v, g, amount=0.01, cells=4), cells, g, jitter=0.75)
    crack_px = size[1] / cells[1]  # one cell's width in pixels (worley distances are in cells)
    crack = smoothstep(1.6, 0.2, crazing.edge * crack_px)
    tone = _noise(u, v, 3, g, octaves=3)
    glaze = srgb_color(GLAZE_COLORS[params["color"]]) * (0.95 + 0.05 * tone) * (1.0 - 0.45 * crack)
    roughness = params["roughness"] + 0.01 * tone + 0.2 * crack
    height = 0.25 * _noise(u, v, 2, g, octaves=3) - 0.2 * crack
    metal = torch.zeros(size, dtype=torch.bool)
    caption = f"glossy {params['color']} crackle-glazed ceramic"
    return Surface(glaze, height, roughness, metal, 1.5, params, caption)


def concrete(size: tuple[int, int], generator: torch.Generator) -> Surface:
    """Rough grey concrete: mottled cement with lighter and darker aggregate and small dark pores."""
    g = generator
    u, v = periodic_grid(size)
    params = {
        "grey": _uniform(g, 0.42, 0.6),
        "warmth": _uniform(g, 0.0, 0.04),
        "roughness": _uniform(g, 0.78, 0.86),
        "pores": _integer(g, 10, 16),
    }
    pore_cells = aspect_cells(params["pores"], size)
    pores = worley(u, v, pore_cells, g, jitter=0.75)
    radius = 0.1 + 0.12 * _per_cell(pores.cell_id, pore_cells, g)
    pore = smoothstep(radius, radius - 0.06, pores.f1) * (_per_cell(pores.cell_id, pore_cells, g) < 0.6)
    mottle = _noise(u, v, 4, g)
    aggregate = _noise(u, v, 48, g, octaves=2)
    grey = params["grey"]
    cement = srgb_color((grey + params["warmth"], grey + params["warmth"] / 2, grey))
    basecolor = cement * (1.0 + 0.12 * mottle + 0.1 * aggregate) * (1.0 - 0.55 * pore)
    roughness = params["roughness"] + 0.04 * aggregate + 0.05 * pore
    height = 0.3 * aggregate + 0.1 * mottle - 0.8 * pore
    metal = torch.zeros(size, dtype=torch.bool)
    return Surface(basecolor, height, roughness, metal, 2.0, params, "rough grey concrete with pores")


def sand_ripples(size: tuple[int, int], generator: torch.Generator) -> Surface:
    """Sand shaped by the wind into asymmetric ripples (a whole number of them across the period, along a
    direction that wraps), with darker heavy minerals in the troughs and a fine grain."""
    g = generator
    u, v = periodic_grid(size)
    params = {
        "color": _choice(g, tuple(SAND_COLORS)),
        "ripples": _integer(g, 5, 9),
        "skew": _integer(g, 0, 2),
        "roughness": _uniform(g, 0.84, 0.9),
    }
    wu, wv = domain_warp(u, v, g, amount=0.05, cells=3)
    # Integer wave numbers along both axes keep the ripples periodic; the noise makes them meander.
    phase = 2 * math.pi * (params["skew"] * wu + params["ripples"] * wv + 0.6 * _noise(u, v, 2, g, octaves=3))
    ripple = torch.sin(phase) + 0.3 * torch.sin(2 * phase)
    grain = _noise(u, v, 96, g, octaves=1)
    trough = smoothstep(0.2, -0.9, ripple)
    basecolor = srgb_color(SAND_COLORS[params["color"]]) * (1.0 + 0.08 * grain) * (1.0 - 0.2 * trough)
    roughness = params["roughness"] + 0.03 * grain
    height = ripple + 0.08 * grain
    metal = torch.zeros(size, dtype=torch.bool)
    return Surface(basecolor, height, roughness, metal, 4.0, params, f"{params['color']} sand with wind ripples")


def studded_rubber(size: tuple[int, int], generator: torch.Generator) -> Surface:
    """A rubber floor covered with raised round studs on a square or staggered grid; their tops are worn a little
    smoother than the floor between them."""
    g = generator
    u, v = periodic_grid(size)
    params = {
        "color": _choice(g, tuple(RUBBER_COLORS)),
        "studs": 2 * _integer(g, 3, 6),  # even, so that a staggered grid wraps
        "staggered": bool(_integer(g, 0, 1)),
        "radius": _uniform(g, 0.26, 0.36),
        "roughness": _uniform(g, 0.62, 0.75),
    }
    rows, cols = aspect_cells(params["studs"], size, multiple=2)
    # Half a cell over, the wrap-around runs through the middle of a row and a column of studs.
    y = v * rows + 0.5
    row = torch.floor(y)
    x = u * cols + 0.5 + (0.5 * (row % 2) if params["staggered"] else 0.0)
    cell_w, cell_h = size[1] / cols, size[0] / rows
    dx, dy = (x - torch.floor(x) - 0.5) * cell_w, (y - row - 0.5) * cell_h
    distance = torch.sqrt(dx * dx + dy * dy) / cell_w  # in cells
    radius = params["radius"]
    stud = smoothstep(radius, radius - 0.06, distance)
    texture = _noise(u, v, 64, g, octaves=2)
    wear = _noise(u, v, 4, g, octaves=3)
    basecolor = srgb_color(RUBBER_COLORS[params["color"]]) * (1.0 + 0.08 * texture + 0.06 * wear) * (1.0 + 0.1 * stud)
    roughness = params["roughness"] + 0.04 * texture - 0.12 * stud
    height = stud + 0.03 * texture
    metal = torch.zeros(size, dtype=torch.bool)
    caption = f"{params['color']} studded rubber flooring"
    return Surface(basecolor, height, roughness, metal, 5.0, params, caption)


def chipped_paint_wall(size: tuple[int, int], generator: torch.Generator) -> Surface:
    """A painted plaster wall (satin paint with faint brush marks) where the paint has chipped off in ragged
    patches, showing the rough plaster underneath one paint layer lower."""
    g = generator
    u, v = periodic_grid(size)
    params = {
        "color": _choice(g, tuple(PAINT_COLORS)),
        "chipped": _uniform(g, 0.08, 0.2),
        "paint_roughness": _uniform(g, 0.4, 0.55),
        "plaster_roughness": _uniform(g, 0.8, 0.9),
        "patches": _integer(g, 3, 6),
    }
    plaster_relief = _noise(u, v, 16, g)
    ragged = _noise(u, v, params["patches"] * 10, g, octaves=3)
    is_chip = top_fraction(_noise(u, v, params["patches"], g) + 0.25 * ragged, params["chipped"])
    brush = fbm(u, v, (max(4, size[0] // 4), 4), g, octaves=2)  # streaks along the rows
    mottle = _noise(u, v, 3, g, octaves=3)
    paint = srgb_color(PAINT_COLORS[params["color"]]) * (0.97 + 0.03 * mottle)
    plaster = srgb_color(PLASTER_COLOR) * (1.0 + 0.1 * plaster_relief + 0.05 * mottle)
    painted = 1.0 - _soft(is_chip)
    basecolor = torch.lerp(plaster, paint, painted)
    roughness = torch.lerp(
        params["plaster_roughness"] + 0.04 * plaster_relief, params["paint_roughness"] + 0.03 * brush, painted
    )
    height = 0.15 * plaster_relief + painted * (0.35 + 0.02 * brush)
    metal = torch.zeros(size, dtype=torch.bool)
    caption = f"{params['color']} painted plaster wall with chipped paint"
    return Surface(basecolor, height, roughness, metal, 2.0, params, caption)


def brushed_metal(size: tuple[int, int], generator: torch.Generator) -> Surface:
    """A brushed sheet of aluminium or steel: metal everywhere, fine streaks along the rows or the columns in its
    brightness, roughness and relief, and a few shallow dents."""
    g = generator
    u, v = periodic_grid(size)
    params = {
        "metal": _choice(g, tuple(METAL_F0)),
        "vertical": bool(_integer(g, 0, 1)),
        "roughness": _uniform(g, 0.22, 0.35),
    }
    height_px, width_px = size
    cells = (8, max(8, width_px // 2)) if params["vertical"] else (max(8, height_px // 2), 8)
    streak = fbm(u, v, cells, g, octaves=2)
    dents = _noise(u, v, 3, g, octaves=3)
    basecolor = f0_color(METAL_F0[params["metal"]]) * (0.96 + 0.04 * streak)
    roughness = params["roughness"] + 0.05 * streak + 0.02 * dents
    height = 0.15 * streak + dents
    metal = torch.ones(size, dtype=torch.bool)
    direction = "vertically" if params["vertical"] else "horizontally"
    caption = f"{direction} brushed {params['metal']} sheet"
    return Surface(basecolor, height, roughness, metal, 0.8, params, caption)


def polished_marble(size: tuple[int, int], generator: torch.Generator) -> Surface:
    """Polished marble: a clouded ground crossed by winding veins, glossy and nearly flat (the veins are a hair
    lower and a little less polished)."""
    g = generator
    u, v = periodic_grid(size)
    params = {
        "color": _choice(g, tuple(MARBLE_COLORS)),
        "veins": _integer(g, 2, 4),
        "roughness": _uniform(g, 0.06, 0.15),
    }
    wu, wv = domain_warp(u, v, g, amount=0.12, cells=2, octaves=4)
    crest = ridged_fbm(wu, wv, aspect_cells(params["veins"], size), g, octaves=4)
    vein = smoothstep(0.55, 0.8, crest)
    clouds = _noise(u, v, 3, g, octaves=4)
    ground_rgb, vein_rgb = MARBLE_COLORS[params["color"]]
    basecolor = torch.lerp(srgb_color(ground_rgb) * (1.0 + 0.08 * clouds), srgb_color(vein_rgb), vein)
    roughness = params["roughness"] + 0.01 * clouds + 0.06 * vein
    height = 0.1 * clouds - 0.3 * vein
    metal = torch.zeros(size, dtype=torch.bool)
    return Surface(basecolor, height, roughness, metal, 0.5, params, f"polished {params['color']} veined marble")


UNSEEN_KINDS: dict[str, Kind] = {
    "rusty_metal_plate": rusty_metal_plate,
    "crackle_glaze": crackle_glaze,
    "concrete": concrete,
    "sand_ripples": sand_ripples,
    "studded_rubber": studded_rubber,
    "chipped_paint_wall": chipped_paint_wall,
    "brushed_metal": brushed_metal,
    "polished_marble": polished_marble,
}


def unseen_material(kind: str, size: int | tuple[int, int] = 256, seed: int = 0) -> Material:
    """One material of a kind in `UNSEEN_KINDS`.

    Args:
        kind: A name in `UNSEEN_KINDS`.
        size: `(height, width)` in pixels or one integer for a square texture, at least 16.
        seed: Seed of everything random, the kind's parameters included.

    Returns:
        A tileable `Material` (DirectX normals) whose metadata holds `kind`, `seed`, `params`, `caption`,
        `normal_from_height=True` and `normal_strength` (the `height_to_normal` strength of its normal map).
    """
    if not isinstance(kind, str) or kind not in UNSEEN_KINDS:
        raise ValueError(f"`kind` must be one of {tuple(UNSEEN_KINDS)}, got {kind!r}.")
    size = check_size(size, min_size=16)
    check_int("seed", seed, 0, 2**63 - 1, expected="an integer in [0, 2**63 - 1]")
    surface = UNSEEN_KINDS[kind](size, torch.Generator().manual_seed(seed))
    metadata = {
        "generator": "chord_pipeline.evaluation.unseen",
        "kind": kind,
        "seed": seed,
        "params": surface.params,
        "caption": surface.caption,
        "normal_from_height": True,
        "normal_strength": relief_strength(surface.normal_strength, size[1]),
    }
    return Material(**assemble_maps(surface), normal_convention="directx", metadata=metadata, tileable=True)


def unseen_test_set(
    size: int | tuple[int, int] = 256, seeds: Sequence[int] = TEST_SEEDS, kinds: Sequence[str] | None = None
) -> list[tuple[str, Material]]:
    """Materials of kinds no procedural family makes: one per kind and seed, named `<kind>_<seed>`.

    Args:
        size: Map size in pixels, one integer (square) or `(height, width)`, at least 16.
        seeds: Material seeds (distinct, non-negative).
        kinds: Names from `UNSEEN_KINDS` (default: all, in their order).

    Returns:
        `(name, material)` pairs, kinds in the given order, seeds within each kind (see `unseen_material`).
    """
    check_seeds(seeds)
    return [
        (f"{kind}_{seed}", unseen_material(kind, size, seed))
        for kind in check_names(kinds, tuple(UNSEEN_KINDS), "kinds")
        for seed in seeds
    ]
