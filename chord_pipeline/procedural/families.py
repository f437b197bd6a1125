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
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, NamedTuple

import torch

from ..physics.color import linear_to_srgb, srgb_to_linear
from ..physics.height import height_to_normal
from .noise import (
    aspect_cells,
    blur,
    check_size,
    domain_warp,
    fbm,
    normalize,
    periodic_grid,
    ridged_fbm,
    smoothstep,
    value_noise,
    worley,
)

REFERENCE_WIDTH = 512

# ------------------------------------------------------------------------------------------------------ palettes
# Dielectric colours are sRGB as an artist would pick them; metal tints are linear reflectance (F0), the physical
# quantity, and are converted to sRGB only for the basecolor map.

BRICK_COLORS: dict[str, tuple[float, float, float]] = {
    "red": (0.56, 0.23, 0.17),
    "dark red": (0.40, 0.15, 0.12),
    "orange": (0.72, 0.40, 0.24),
    "brown": (0.42, 0.28, 0.21),
    "yellow": (0.80, 0.68, 0.47),
    "grey": (0.55, 0.54, 0.52),
    "white": (0.86, 0.84, 0.80),
}
MORTAR_COLORS: dict[str, tuple[float, float, float]] = {
    "light grey": (0.70, 0.69, 0.66),
    "dark grey": (0.34, 0.34, 0.33),
    "white": (0.88, 0.87, 0.83),
    "sandy": (0.72, 0.64, 0.50),
    "black": (0.12, 0.12, 0.12),
}
GLAZE_COLORS: dict[str, tuple[float, float, float]] = {
    "white": (0.92, 0.92, 0.90),
    "cream": (0.90, 0.85, 0.72),
    "black": (0.06, 0.06, 0.07),
    "cobalt blue": (0.10, 0.22, 0.58),
    "teal": (0.12, 0.45, 0.47),
    "green": (0.20, 0.45, 0.25),
    "terracotta": (0.72, 0.36, 0.22),
    "yellow": (0.93, 0.78, 0.25),
}
WOOD_COLORS: dict[str, tuple[tuple[float, float, float], tuple[float, float, float]]] = {
    # (earlywood, latewood)
    "oak": ((0.70, 0.53, 0.34), (0.46, 0.31, 0.17)),
    "walnut": ((0.45, 0.31, 0.21), (0.24, 0.15, 0.09)),
    "pine": ((0.86, 0.71, 0.49), (0.66, 0.45, 0.25)),
    "cherry": ((0.68, 0.38, 0.25), (0.45, 0.22, 0.13)),
    "maple": ((0.88, 0.78, 0.60), (0.74, 0.59, 0.41)),
    "ebony": ((0.22, 0.16, 0.13), (0.08, 0.06, 0.05)),
    "driftwood": ((0.64, 0.60, 0.54), (0.42, 0.38, 0.33)),
}
STONE_COLORS: dict[str, tuple[float, float, float]] = {
    "grey granite": (0.56, 0.55, 0.53),
    "sandstone": (0.72, 0.60, 0.45),
    "dark basalt": (0.28, 0.28, 0.29),
    "red porphyry": (0.52, 0.30, 0.26),
    "pale limestone": (0.78, 0.75, 0.68),
}
SOIL_COLORS: dict[str, tuple[float, float, float]] = {
    "brown": (0.35, 0.26, 0.18),
    "dark brown": (0.20, 0.15, 0.11),
    "sandy": (0.66, 0.56, 0.42),
    "grey": (0.40, 0.39, 0.37),
    "reddish": (0.50, 0.30, 0.20),
}
METAL_TINTS: dict[str, tuple[float, float, float]] = {
    "iron": (0.56, 0.57, 0.58),
    "steel": (0.56, 0.57, 0.58),
    "aluminium": (0.91, 0.92, 0.92),
    "copper": (0.95, 0.64, 0.54),
    "gold": (1.00, 0.78, 0.34),
    "silver": (0.97, 0.96, 0.91),
    "brass": (0.91, 0.78, 0.42),
}
PAINT_COLORS: dict[str, tuple[float, float, float]] = {
    "green": (0.22, 0.36, 0.22),
    "blue": (0.16, 0.28, 0.50),
    "red": (0.60, 0.12, 0.10),
    "yellow": (0.85, 0.68, 0.12),
    "grey": (0.45, 0.47, 0.48),
    "white": (0.85, 0.85, 0.82),
    "orange": (0.85, 0.40, 0.10),
}
RUST_COLORS: tuple[tuple[float, float, float], ...] = ((0.26, 0.12, 0.06), (0.48, 0.22, 0.09), (0.68, 0.35, 0.13))
FABRIC_COLORS: dict[str, tuple[float, float, float]] = {
    "beige": (0.76, 0.68, 0.55),
    "white": (0.90, 0.89, 0.86),
    "grey": (0.50, 0.50, 0.50),
    "charcoal": (0.18, 0.18, 0.19),
    "navy": (0.10, 0.13, 0.28),
    "indigo": (0.13, 0.20, 0.40),
    "red": (0.60, 0.10, 0.12),
    "green": (0.20, 0.38, 0.22),
    "mustard": (0.78, 0.60, 0.16),
    "burgundy": (0.40, 0.08, 0.14),
}
ROCK_COLORS: dict[str, tuple[float, float, float]] = {
    "grey": (0.50, 0.49, 0.47),
    "tan": (0.62, 0.53, 0.42),
    "dark": (0.28, 0.27, 0.26),
    "red": (0.55, 0.33, 0.25),
}
LEATHER_COLORS: dict[str, tuple[float, float, float]] = {
    "brown": (0.40, 0.24, 0.14),
    "tan": (0.66, 0.45, 0.27),
    "black": (0.08, 0.07, 0.07),
    "oxblood": (0.33, 0.08, 0.08),
    "dark green": (0.12, 0.22, 0.15),
    "cognac": (0.55, 0.28, 0.12),
}
BARK_COLORS: dict[str, tuple[tuple[float, float, float], tuple[float, float, float]]] = {
    # (ridge tops, fissure depths)
    "brown": ((0.42, 0.33, 0.25), (0.14, 0.10, 0.07)),
    "grey": ((0.52, 0.50, 0.46), (0.18, 0.17, 0.15)),
    "reddish brown": ((0.50, 0.30, 0.20), (0.16, 0.09, 0.06)),
    "dark": ((0.26, 0.22, 0.19), (0.08, 0.06, 0.05)),
}
WEAVES: dict[str, int] = {"plain": 2, "twill": 4, "basket": 4}  # weave -> repeat (threads)
TILE_PATTERNS: tuple[str, ...] = ("square", "hexagonal")
WOOD_FINISHES: tuple[str, ...] = ("varnished", "matte", "weathered")
PLATE_LAYOUTS: tuple[str, ...] = ("grid", "staggered")

# ----------------------------------------------------------------------------------------------- argument checks


def _check_number(name: str, value: object, low: float, high: float) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not low <= value <= high:
        raise ValueError(f"`{name}` must be a number in [{low}, {high}], got {value!r}.")
    return float(value)


def _check_int(name: str, value: object, low: int, high: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        raise ValueError(f"`{name}` must be an integer in [{low}, {high}], got {value!r}.")
    return value


def _check_choice(name: str, value: object, choices) -> str:
    if not isinstance(value, str) or value not in choices:
        raise ValueError(f"`{name}` must be one of {tuple(choices)}, got {value!r}.")
    return value  # type: ignore[return-value]


def _check_generator(generator: torch.Generator | None) -> torch.Generator:
    if generator is None:
        return torch.Generator().manual_seed(0)
    if not isinstance(generator, torch.Generator):
        raise ValueError(f"`generator` must be a torch.Generator or None, got {type(generator).__name__}.")
    return generator


# ------------------------------------------------------------------------------------------------------- helpers


def relief_strength(normal_strength: float, width: int) -> float:
    """The `height_to_normal` strength (height units per pixel) of a family's `normal_strength` at `width` pixels.

    `normal_strength` is the relief depth of the full [0, 1] height range in pixels of a 512-pixel-wide texture;
    a wider texture spreads the same shape over more pixels, so its per-pixel strength grows in proportion.
    """
    return float(normal_strength) * width / REFERENCE_WIDTH


def _linear(rgb: tuple[float, float, float]) -> torch.Tensor:
    """An sRGB triple as a linear `[3, 1, 1]` colour."""
    return srgb_to_linear(torch.tensor(rgb, dtype=torch.float32)).view(3, 1, 1)


def _tint(rgb: tuple[float, float, float]) -> torch.Tensor:
    """A linear triple (a metal's F0) as a `[3, 1, 1]` colour."""
    return torch.tensor(rgb, dtype=torch.float32).view(3, 1, 1)


def _octaves(cells: int, width: int, finest_px: float = 2.0, most: int = 7) -> int:
    """Octaves of an fBm whose first octave has `cells` cells across `width` pixels, stopping near `finest_px`."""
    if cells * finest_px >= width:
        return 1
    return max(1, min(most, 1 + int(math.log2(width / (cells * finest_px)))))


def _fbm(
    u: torch.Tensor,
    v: torch.Tensor,
    count: int,
    generator: torch.Generator,
    size: tuple[int, int],
    octaves: int | None = None,
    **kwargs: Any,
) -> torch.Tensor:
    """fBm with `count` cells across the width of an image of `size` (square-ish cells), with octaves down to
    about two pixels (at most `octaves`)."""
    cells = aspect_cells(count, size)
    finest = _octaves(cells[1], size[1])
    octaves = finest if octaves is None else min(octaves, finest)
    return fbm(u, v, cells, generator, octaves=octaves, **kwargs)


def _even(x: float) -> int:
    """The nearest even integer >= 2 (a running bond or checkerboard must wrap with matching parity)."""
    return max(2, 2 * round(x / 2))


def _resolvable(count: int, width: int, min_px: float) -> int:
    """`count` elements across `width` pixels, reduced so that each is at least `min_px` pixels wide (a thread or
    grain cell narrower than that is only aliasing)."""
    return max(1, min(count, int(width / min_px)))


def _quantile(field: torch.Tensor, q: float) -> torch.Tensor:
    """The `q`-quantile of `field`'s values (`kthvalue`, which unlike `torch.quantile` has no size limit)."""
    flat = field.flatten()
    return flat.kthvalue(min(flat.numel(), max(1, round(q * flat.numel())))).values


def _top_fraction(field: torch.Tensor, fraction: float) -> torch.Tensor:
    """Boolean mask of the `fraction` of pixels where `field` is highest (a hard threshold: binary masks)."""
    if fraction <= 0.0:
        return torch.zeros_like(field, dtype=torch.bool)
    return field > _quantile(field, 1.0 - fraction)


def _rows_for(count: float, height: int, width: int, multiple: int = 1) -> int:
    """Rows for `count` cells across the width, for cells that keep their shape on a non-square image."""
    return max(multiple, multiple * round(count * height / width / multiple))


class _Layout(NamedTuple):
    row: torch.Tensor  # wrapped row index (int64)
    cell: torch.Tensor  # wrapped cell index, row * cols + col (int64)
    x: torch.Tensor  # position across the cell, [0, 1)
    y: torch.Tensor  # position down the cell, [0, 1)
    edge: torch.Tensor  # distance to the cell border, in pixels


def _bond_layout(
    u: torch.Tensor,
    v: torch.Tensor,
    rows: int,
    cols: int,
    row_shift: torch.Tensor,
    cell_px: tuple[float, float],
    corner_px: float = 0.0,
) -> _Layout:
    """Rectangular cells in rows, each row shifted along the columns by `row_shift[row]` cells (a running bond
    with 0.5 on odd rows, a grid with zeros). Both indices wrap, so the layout tiles whatever the shifts are."""
    y = v * rows
    row_f = torch.floor(y)
    row = row_f.long() % rows
    x = u * cols + row_shift[row]
    col_f = torch.floor(x)
    col = col_f.long() % cols
    local_x, local_y = x - col_f, y - row_f
    cell_h, cell_w = cell_px
    to_x = torch.minimum(local_x, 1.0 - local_x) * cell_w
    to_y = torch.minimum(local_y, 1.0 - local_y) * cell_h
    edge = torch.minimum(to_x, to_y)
    if corner_px > 0:
        # Rounded corners: inside the corner square the border is a quarter circle of radius `corner_px`.
        in_corner = (to_x < corner_px) & (to_y < corner_px)
        arc = corner_px - torch.sqrt((corner_px - to_x) ** 2 + (corner_px - to_y) ** 2)
        edge = torch.where(in_corner, arc, edge)
    return _Layout(row=row, cell=row * cols + col, x=local_x, y=local_y, edge=edge)


def _per_cell_color(
    base: torch.Tensor, count: int, generator: torch.Generator, tone: float, hue: float
) -> torch.Tensor:
    """`base` `[3, 1, 1]` varied for each of `count` cells: a log-normal brightness factor and a smaller
    per-channel (hue) factor. Returns `[3, count]`, to index with `[:, cell_id]`."""
    brightness = torch.exp(tone * torch.randn(count, generator=generator))
    shift = torch.exp(hue * torch.randn(3, count, generator=generator))
    return base.view(3, 1) * brightness * shift


def _lerp(a: torch.Tensor, b: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    return a + (b - a) * t


def _finish(
    basecolor: torch.Tensor,
    height: torch.Tensor,
    roughness: torch.Tensor,
    metalness: torch.Tensor,
    normal_strength: float,
) -> dict[str, torch.Tensor]:
    """Assembles the maps: linear basecolor `[3, H, W]` -> sRGB, height rescaled to [0, 1] with its exact normal,
    an ambient occlusion estimated from the cavities of the height, and clamped scalar maps."""
    width = height.shape[-1]
    height = normalize(height.to(torch.float32))
    strength = relief_strength(normal_strength, width)
    normal = height_to_normal(height[None, None], strength=strength)[0]
    # Cavity occlusion: how far a pixel sits below its blurred neighbourhood, in pixels of depth relative to the
    # blur radius (roughly the tangent of the horizon angle); periodic because the blur is.
    sigma = max(1.0, width / 96)
    depth = (blur(height, sigma) - height).clamp(min=0.0) * strength / sigma
    occlusion = 1.0 / (1.0 + 2.0 * depth)
    return {
        "basecolor": linear_to_srgb(basecolor.clamp(0.0, 1.0)),
        "normal": normal,
        "height": height[None],
        "roughness": roughness.clamp(0.0, 1.0)[None].to(torch.float32),
        "metalness": metalness.to(torch.float32)[None],
        "ambient_occlusion": occlusion.clamp(0.0, 1.0)[None],
    }


def _setup(size, generator) -> tuple[int, int, torch.Tensor, torch.Tensor, torch.Generator]:
    height, width = check_size(size, min_size=16)
    u, v = periodic_grid((height, width))
    return height, width, u, v, _check_generator(generator)


# ------------------------------------------------------------------------------------------------------- families


def bricks(
    size: int | tuple[int, int] = 512,
    generator: torch.Generator | None = None,
    columns: int = 4,
    brick_aspect: float = 3.0,
    brick_color: str = "red",
    mortar_color: str = "light grey",
    mortar_width: float = 0.14,
    chipping: float = 0.5,
    color_variation: float = 0.5,
    weathering: float = 0.3,
    normal_strength: float = 9.0,
) -> dict[str, torch.Tensor]:
    r"""A brick wall in running bond: recessed mortar joints, chipped brick edges, per-brick colour variation.

    Args:
        size: `(height, width)` or one integer, at least 16.
        generator: Source of randomness (`None`: seed 0).
        columns: Bricks across the width (1-32).
        brick_aspect: Brick length over brick height (1-6); the number of rows is the nearest even count (a running
            bond repeats every two rows) that keeps this shape.
        brick_color: One of `BRICK_COLORS`.
        mortar_color: One of `MORTAR_COLORS`.
        mortar_width: Joint width as a fraction of the brick height (0.02-0.4).
        chipping: How much the brick edges are chipped (0-1).
        color_variation: Brick-to-brick colour variation, including a few darker over-fired bricks (0-1).
        weathering: Grime and darkening in large patches (0-1).
        normal_strength: Relief depth of the full height range in pixels at 512 px width.

    Returns:
        The maps (see the module docstring).
    """
    height, width, u, v, g = _setup(size, generator)
    shape = (height, width)
    columns = _check_int("columns", columns, 1, 32)
    brick_aspect = _check_number("brick_aspect", brick_aspect, 1.0, 6.0)
    brick = _linear(BRICK_COLORS[_check_choice("brick_color", brick_color, BRICK_COLORS)])
    mortar = _linear(MORTAR_COLORS[_check_choice("mortar_color", mortar_color, MORTAR_COLORS)])
    mortar_width = _check_number("mortar_width", mortar_width, 0.02, 0.4)
    chipping = _check_number("chipping", chipping, 0.0, 1.0)
    color_variation = _check_number("color_variation", color_variation, 0.0, 1.0)
    weathering = _check_number("weathering", weathering, 0.0, 1.0)
    _check_number("normal_strength", normal_strength, 0.1, 100.0)

    rows = _even(columns * brick_aspect * height / width)
    brick_h, brick_w = height / rows, width / columns
    # Running bond: odd rows shifted by half a brick, plus a little hand-laid irregularity per row.
    row_shift = 0.5 * (torch.arange(rows) % 2) + 0.06 * (torch.rand(rows, generator=g) - 0.5)
    # A quarter brick puts the wrap-around half-way between the head joints of both row parities.
    row_shift = row_shift + 0.25 + torch.randint(columns, (1,), generator=g)
    layout = _bond_layout(u, v + 0.5 / rows, rows, columns, row_shift, (brick_h, brick_w), corner_px=0.08 * brick_h)
    n = rows * columns

    joint = 0.5 * mortar_width * brick_h
    bevel = max(1.0, 0.12 * brick_h)
    chips = _fbm(u, v, round(columns * brick_aspect * 2), g, shape, octaves=3)
    chip_depth = (1.6 * chips - 0.3).clamp(min=0.0) * chipping * 0.45 * brick_h
    face = smoothstep(joint, joint + bevel, layout.edge - chip_depth)

    surface = _fbm(u, v, columns * 6, g, shape)
    pits = smoothstep(0.72, 0.9, value_noise(u, v, aspect_cells(columns * 40, shape), g))
    offset = 0.05 * (torch.rand(n, generator=g) - 0.5)
    brick_height = 0.8 + 0.05 * surface + offset[layout.cell] - 0.08 * pits
    sand = fbm(u, v, aspect_cells(max(8, width // 6), shape), g, octaves=2)
    mortar_height = 0.12 + 0.05 * sand
    relief = _lerp(mortar_height, brick_height, face)

    per_brick = _per_cell_color(brick, n, g, 0.25 * color_variation, 0.07 * color_variation)
    burnt = torch.rand(n, generator=g) < 0.12 * color_variation
    per_brick = per_brick * torch.where(burnt, 0.55, 1.0)
    mottle = 1.0 + 0.18 * _fbm(u, v, columns * 3, g, shape)
    grime = smoothstep(-0.1, 0.6, _fbm(u, v, 2, g, shape, octaves=4)) * weathering
    brick_rgb = per_brick[:, layout.cell] * mottle * (1.0 - 0.3 * pits)
    brick_rgb = _lerp(brick_rgb, 0.5 * brick_rgb.mean(0, keepdim=True), 0.6 * grime)
    mortar_rgb = mortar * (1.0 + 0.2 * sand) * (1.0 - 0.4 * grime)
    basecolor = _lerp(mortar_rgb, brick_rgb, face)
    roughness = _lerp(0.95 + 0.03 * sand, 0.8 + 0.05 * surface + 0.05 * grime, face)
    return _finish(basecolor, relief, roughness, torch.zeros_like(u), normal_strength)


def tiles(
    size: int | tuple[int, int] = 512,
    generator: torch.Generator | None = None,
    pattern: str = "square",
    count: int = 6,
    glaze_color: str = "white",
    grout_color: str = "light grey",
    grout_width: float = 0.05,
    bevel: float = 0.1,
    color_variation: float = 0.3,
    glaze_roughness: float = 0.15,
    normal_strength: float = 6.0,
) -> dict[str, torch.Tensor]:
    r"""Glazed ceramic tiles, square or hexagonal, with rounded bevels and recessed grout.

    Args:
        size: `(height, width)` or one integer, at least 16.
        generator: Source of randomness (`None`: seed 0).
        pattern: `"square"` or `"hexagonal"` (a hexagonal lattice needs an even number of rows; it is stretched
            slightly to fit whole tiles).
        count: Tiles across the width (1-32).
        glaze_color: One of `GLAZE_COLORS`.
        grout_color: One of `MORTAR_COLORS`.
        grout_width: Grout line width as a fraction of the tile size (0.01-0.3).
        bevel: Width of the rounded tile edge as a fraction of the tile size (0.01-0.4).
        color_variation: Tile-to-tile variation of the glaze (0-1).
        glaze_roughness: Roughness of the glaze (0.05-0.5); the grout is rough (about 0.9).
        normal_strength: Relief depth of the full height range in pixels at 512 px width.

    Returns:
        The maps (see the module docstring).
    """
    height, width, u, v, g = _setup(size, generator)
    shape = (height, width)
    pattern = _check_choice("pattern", pattern, TILE_PATTERNS)
    count = _check_int("count", count, 1, 32)
    glaze = _linear(GLAZE_COLORS[_check_choice("glaze_color", glaze_color, GLAZE_COLORS)])
    grout = _linear(MORTAR_COLORS[_check_choice("grout_color", grout_color, MORTAR_COLORS)])
    grout_width = _check_number("grout_width", grout_width, 0.01, 0.3)
    bevel = _check_number("bevel", bevel, 0.01, 0.4)
    color_variation = _check_number("color_variation", color_variation, 0.0, 1.0)
    glaze_roughness = _check_number("glaze_roughness", glaze_roughness, 0.05, 0.5)
    _check_number("normal_strength", normal_strength, 0.1, 100.0)

    tile_px = width / count
    if pattern == "square":
        rows = _rows_for(count, height, width)
        layout = _bond_layout(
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

    wave = _fbm(u, v, 3, g, shape, octaves=3)
    tile_offset = 0.04 * (torch.rand(n, generator=g) - 0.5)
    sand = fbm(u, v, aspect_cells(max(8, width // 6), shape), g, octaves=2)
    relief = _lerp(0.1 + 0.04 * sand, 0.85 + 0.02 * wave + tile_offset[cell], rounded)

    per_tile = _per_cell_color(glaze, n, g, 0.12 * color_variation, 0.05 * color_variation)
    mottle = 1.0 + 0.06 * _fbm(u, v, count * 2, g, shape)
    # Glaze runs thin over the bevel, so the edge shows a slightly lighter, body-coloured rim.
    rim = 0.25 * (1.0 - smoothstep(0.2, 0.9, rise))
    tile_rgb = _lerp(per_tile[:, cell] * mottle, torch.full_like(glaze, 0.75), rim)
    grout_rgb = grout * (1.0 + 0.2 * sand)
    basecolor = _lerp(grout_rgb, tile_rgb, is_tile)
    roughness = _lerp(0.92 + 0.04 * sand, glaze_roughness + 0.04 * (wave + 1.0) * 0.5, is_tile)
    return _finish(basecolor, relief, roughness, torch.zeros_like(u), normal_strength)


def wood_planks(
    size: int | tuple[int, int] = 512,
    generator: torch.Generator | None = None,
    planks: int = 6,
    segments: int = 1,
    wood: str = "oak",
    finish: str = "varnished",
    seam_width: float = 0.025,
    ring_scale: float = 1.0,
    knots: float = 0.3,
    color_variation: float = 0.5,
    normal_strength: float = 3.0,
) -> dict[str, torch.Tensor]:
    r"""Wooden floor planks running along the width: growth rings bent into cathedral arches and warped by noise,
    pores along the grain, plank seams and end joints at random offsets per row, per-plank tone.

    Args:
        size: `(height, width)` or one integer, at least 16.
        generator: Source of randomness (`None`: seed 0).
        planks: Plank rows across a square texture (1-32); along the height they follow the aspect ratio.
        segments: Planks end to end along the width (1-8).
        wood: One of `WOOD_COLORS`.
        finish: `"varnished"` (roughness about 0.35), `"matte"` (about 0.6) or `"weathered"` (greyed, rough, raised
            grain).
        seam_width: Seam width as a fraction of the plank width (0.0-0.2).
        ring_scale: Ring frequency multiplier (0.25-4).
        knots: Probability that a plank has a knot (0-1).
        color_variation: Plank-to-plank tone variation (0-1).
        normal_strength: Relief depth of the full height range in pixels at 512 px width.

    Returns:
        The maps (see the module docstring).
    """
    height, width, u, v, g = _setup(size, generator)
    shape = (height, width)
    planks = _check_int("planks", planks, 1, 32)
    segments = _check_int("segments", segments, 1, 8)
    early, late = (_linear(c) for c in WOOD_COLORS[_check_choice("wood", wood, WOOD_COLORS)])
    finish = _check_choice("finish", finish, WOOD_FINISHES)
    seam_width = _check_number("seam_width", seam_width, 0.0, 0.2)
    ring_scale = _check_number("ring_scale", ring_scale, 0.25, 4.0)
    knots = _check_number("knots", knots, 0.0, 1.0)
    color_variation = _check_number("color_variation", color_variation, 0.0, 1.0)
    _check_number("normal_strength", normal_strength, 0.1, 100.0)

    rows = _rows_for(planks, height, width)
    plank_h, plank_w = height / rows, width / segments
    # End joints at random places along each row, but not within a tenth of a plank of the wrap-around.
    row_shift = 0.1 + 0.8 * torch.rand(rows, generator=g)
    layout = _bond_layout(u, v + 0.5 / rows, rows, segments, row_shift, (plank_h, plank_w))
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
    rings = _lerp(rings, knot_r / (0.5 * spacing[cell]), near_knot)
    ring = rings - torch.floor(rings)
    latewood = smoothstep(0.55, 0.92, ring) * (1.0 - smoothstep(0.96, 1.0, ring))
    latewood = torch.maximum(latewood, smoothstep(0.07, 0.0, knot_r) * has_knot[cell])

    pores = fbm(u, v, (max(8, height // 3), 4 * segments), g, octaves=2)
    tone = _per_cell_color(torch.ones(3, 1, 1), n, g, 0.25 * color_variation, 0.05 * color_variation)
    wood_rgb = _lerp(early, late, (0.8 * latewood + 0.15 * (pores > 0.25).float()).clamp(0.0, 1.0))
    wood_rgb = wood_rgb * tone[:, cell] * (1.0 + 0.06 * _fbm(u, v, 3, g, shape, octaves=3))

    seam_px = 0.5 * seam_width * plank_h
    bevel_px = max(1.0, 0.06 * plank_h)
    board = smoothstep(seam_px, seam_px + bevel_px, layout.edge)
    grain_relief = {"varnished": 0.01, "matte": 0.02, "weathered": 0.06}[finish]
    offset = 0.04 * (torch.rand(n, generator=g) - 0.5)
    relief = board * (0.85 + offset[cell] + grain_relief * latewood - 0.02 * pores.clamp(min=0.0)) + 0.05

    basecolor = _lerp(0.35 * late, wood_rgb, board)
    if finish == "weathered":
        # Sun and rain bleach wood towards a silvery grey.
        basecolor = _lerp(basecolor, 1.05 * basecolor.mean(0, keepdim=True), 0.55)
        rough = 0.78 + 0.08 * latewood
    elif finish == "matte":
        rough = 0.58 + 0.06 * latewood + 0.04 * pores
    else:
        basecolor = basecolor * 0.92  # varnish deepens the colour a little
        rough = 0.32 + 0.06 * latewood + 0.03 * pores
    roughness = _lerp(torch.full_like(rough, 0.9), rough, board)
    return _finish(basecolor, relief, roughness, torch.zeros_like(u), normal_strength)


def cobblestones(
    size: int | tuple[int, int] = 512,
    generator: torch.Generator | None = None,
    stones: int = 7,
    stone_color: str = "grey granite",
    dirt_color: str = "brown",
    gap: float = 0.04,
    roundness: float = 0.25,
    moss: float = 0.0,
    color_variation: float = 0.5,
    normal_strength: float = 14.0,
) -> dict[str, torch.Tensor]:
    r"""A cobblestone pavement: irregular Voronoi stones with rounded, domed tops and dirt in the gaps.

    Args:
        size: `(height, width)` or one integer, at least 16.
        generator: Source of randomness (`None`: seed 0).
        stones: Stones across the width (2-40).
        stone_color: One of `STONE_COLORS`.
        dirt_color: One of `SOIL_COLORS`.
        gap: Half-width of the gaps between stones, in stone sizes (0.01-0.3).
        roundness: Width of the rounded stone shoulder, in stone sizes (0.05-0.5).
        moss: Coverage of moss in the gaps (0-1).
        color_variation: Stone-to-stone colour variation (0-1).
        normal_strength: Relief depth of the full height range in pixels at 512 px width.

    Returns:
        The maps (see the module docstring).
    """
    height, width, u, v, g = _setup(size, generator)
    shape = (height, width)
    stones = _check_int("stones", stones, 2, 40)
    stone = _linear(STONE_COLORS[_check_choice("stone_color", stone_color, STONE_COLORS)])
    dirt = _linear(SOIL_COLORS[_check_choice("dirt_color", dirt_color, SOIL_COLORS)])
    gap = _check_number("gap", gap, 0.01, 0.3)
    roundness = _check_number("roundness", roundness, 0.05, 0.5)
    moss = _check_number("moss", moss, 0.0, 1.0)
    color_variation = _check_number("color_variation", color_variation, 0.0, 1.0)
    _check_number("normal_strength", normal_strength, 0.1, 100.0)

    rows = _rows_for(stones, height, width)
    cell_px = width / stones
    wu, wv = domain_warp(u, v, g, amount=0.15 / stones, cells=aspect_cells(stones, shape), octaves=2)
    cells = worley(wu, wv, (rows, stones), g, jitter=0.75, aspect=(height / rows) / cell_px)
    n = rows * stones
    shoulder = ((cells.edge - gap) / roundness).clamp(0.0, 1.0)
    dome = torch.sqrt(1.0 - (1.0 - shoulder) ** 2)
    # Position across the stone, 0 on its border and 1 at its centre, whatever its size: the crown of the dome.
    centre = (cells.edge / (cells.edge + cells.f1).clamp(min=1e-6)).clamp(0.0, 1.0)
    # Blurred, because this position has a crease along each stone's medial axis (a pyramid, not a dome).
    crown = blur(1.0 - (1.0 - centre) ** 2, 0.08 * cell_px)

    surface = _fbm(u, v, stones * 3, g, shape)
    stone_lift = 0.7 + 0.3 * torch.rand(n, generator=g)
    soil = _fbm(u, v, stones * 2, g, shape)
    grit = value_noise(u, v, aspect_cells(max(8, width // 4), shape), g)
    dirt_height = 0.05 + 0.05 * soil + 0.04 * grit
    stone_height = 0.3 + 0.6 * crown * stone_lift[cells.cell_id] + 0.03 * surface
    relief = _lerp(dirt_height, stone_height, dome)

    per_stone = _per_cell_color(stone, n, g, 0.22 * color_variation, 0.06 * color_variation)
    speckle = value_noise(u, v, aspect_cells(max(8, width // 3), shape), g)
    stone_rgb = per_stone[:, cells.cell_id] * (0.85 + 0.3 * speckle) * (1.0 + 0.1 * surface)
    stone_rgb = stone_rgb * (0.85 + 0.2 * dome * crown)  # worn tops are a little lighter
    dirt_rgb = dirt * (1.0 + 0.3 * soil) * (0.7 + 0.6 * grit)
    if moss > 0:
        moss_field = _fbm(u, v, stones, g, shape, octaves=4)
        moss_mask = smoothstep(0.6 - 1.2 * moss, 0.8 - 1.2 * moss, moss_field) * (1.0 - dome)
        dirt_rgb = _lerp(dirt_rgb, _linear((0.25, 0.35, 0.12)) * (0.8 + 0.4 * speckle), moss_mask)
    is_stone = smoothstep(0.0, 0.3, shoulder)
    basecolor = _lerp(dirt_rgb, stone_rgb, is_stone)
    roughness = _lerp(0.95 + 0.03 * soil, 0.82 - 0.14 * dome * crown + 0.04 * surface, is_stone)
    return _finish(basecolor, relief, roughness, torch.zeros_like(u), normal_strength)


def metal_plates(
    size: int | tuple[int, int] = 512,
    generator: torch.Generator | None = None,
    plates: int = 3,
    metal: str = "steel",
    layout: str = "grid",
    rivets_per_side: int = 5,
    rivet_radius: float = 0.02,
    rust: float = 0.2,
    paint: str | None = None,
    chipping: float = 0.35,
    normal_strength: float = 6.0,
) -> dict[str, torch.Tensor]:
    r"""Brushed metal panels with riveted borders and recessed seams, optionally painted (chipped at the edges to
    bare metal) and rusted.

    Bare metal has metalness 1 and the metal's tint as basecolor (brightness varies a little with the brushing);
    rust (orange-brown, rough, slightly raised) and paint (a dielectric coat) have metalness 0. Both masks are
    thresholded, so metalness is exactly 0 or 1.

    Args:
        size: `(height, width)` or one integer, at least 16.
        generator: Source of randomness (`None`: seed 0).
        plates: Plates across the width (1-16).
        metal: One of `METAL_TINTS` (`"steel"` by default).
        layout: `"grid"` or `"staggered"` (odd rows shifted by half a plate; needs an even number of rows).
        rivets_per_side: Rivets along each plate edge, corners included (0 for none, else 2-16); fewer on small
            textures, so that rivets stay at least four radii apart.
        rivet_radius: Rivet radius as a fraction of the plate width (0.005-0.08).
        rust: Fraction of the area covered by rust (0-0.9), concentrated along seams and around rivets.
        paint: `None` for bare metal, or one of `PAINT_COLORS`.
        chipping: Fraction of the painted area chipped back to bare metal (0-0.9), mostly along the edges.
        normal_strength: Relief depth of the full height range in pixels at 512 px width.

    Returns:
        The maps (see the module docstring).
    """
    height, width, u, v, g = _setup(size, generator)
    shape = (height, width)
    plates = _check_int("plates", plates, 1, 16)
    tint = _tint(METAL_TINTS[_check_choice("metal", metal, METAL_TINTS)])
    layout_name = _check_choice("layout", layout, PLATE_LAYOUTS)
    rivets_per_side = _check_int("rivets_per_side", rivets_per_side, 0, 16)
    if rivets_per_side == 1:
        raise ValueError("`rivets_per_side` must be 0 or at least 2 (the corners), got 1.")
    rivet_radius = _check_number("rivet_radius", rivet_radius, 0.005, 0.08)
    rust = _check_number("rust", rust, 0.0, 0.9)
    paint_rgb = None if paint is None else _linear(PAINT_COLORS[_check_choice("paint", paint, PAINT_COLORS)])
    chipping = _check_number("chipping", chipping, 0.0, 0.9)
    _check_number("normal_strength", normal_strength, 0.1, 100.0)

    staggered = layout_name == "staggered"
    rows = _rows_for(plates, height, width, multiple=2 if staggered else 1)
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
    cells = _bond_layout(
        u + origin_x / plates, v + origin_y / rows, rows, plates, shift, (plate_h, plate_w), 0.02 * plate_w
    )
    n = rows * plates
    seam_px = max(0.75, 0.006 * plate_w)
    plate = smoothstep(seam_px, seam_px + max(1.0, 0.01 * plate_w), cells.edge)

    rivet_dist = torch.full_like(u, math.inf)
    if rivets_per_side:
        along_x = inset_x + ((cells.x - inset_x) * steps / (1 - 2 * inset_x)).round().clamp(0, steps) * (
            (1 - 2 * inset_x) / steps
        )
        along_y = inset_y + ((cells.y - inset_y) * steps / (1 - 2 * inset_y)).round().clamp(0, steps) * (
            (1 - 2 * inset_y) / steps
        )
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
    dent = _fbm(u, v, plates * 2, g, shape, octaves=3)

    near_seam = torch.exp(-cells.edge / (0.06 * plate_w))
    near_rivet = torch.exp(-rivet_dist / (2.5 * rivet_px))
    blotch = _fbm(u, v, max(3, plates * 2), g, shape, gain=0.6)
    is_rust = _top_fraction(blotch + 0.25 * near_seam + 0.3 * near_rivet, rust)
    if paint_rgb is not None:
        chips = _fbm(u, v, plates * 8, g, shape, octaves=3) + 0.8 * near_seam + 0.3 * near_rivet
        is_paint = ~_top_fraction(chips, chipping) & ~is_rust
    else:
        is_paint = torch.zeros_like(is_rust)
    is_metal = ~is_rust & ~is_paint

    crust = _fbm(u, v, plates * 16, g, shape, octaves=3)
    relief = 0.1 + 0.45 * plate + 0.01 * dent + 0.003 * streak + 0.3 * rivet
    relief = relief + 0.025 * is_paint + is_rust * (0.02 + 0.025 * (crust + 1.0))

    metal_rgb = tint * (plate_tone[cells.cell] * (0.95 + 0.05 * streak) * (0.75 + 0.25 * plate))
    rust_mix = (0.5 + 0.6 * crust).clamp(0.0, 1.0)
    rust_rgb = torch.where(
        rust_mix < 0.5,
        _lerp(_linear(RUST_COLORS[0]), _linear(RUST_COLORS[1]), rust_mix * 2.0),
        _lerp(_linear(RUST_COLORS[1]), _linear(RUST_COLORS[2]), rust_mix * 2.0 - 1.0),
    )
    basecolor = torch.where(is_rust, rust_rgb, metal_rgb)
    roughness = torch.where(is_rust, 0.8 + 0.1 * crust, 0.34 + 0.06 * streak + 0.1 * (1.0 - plate) + 0.03 * dent)
    if paint_rgb is not None:
        paint_color = paint_rgb * (0.95 + 0.1 * dent) * (0.8 + 0.2 * plate)
        basecolor = torch.where(is_paint, paint_color, basecolor)
        roughness = torch.where(is_paint, 0.5 + 0.05 * dent, roughness)
    return _finish(basecolor, relief, roughness, is_metal, normal_strength)


def woven_fabric(
    size: int | tuple[int, int] = 512,
    generator: torch.Generator | None = None,
    threads: int = 32,
    weave: str = "plain",
    color: str = "beige",
    weft_color: str | None = None,
    thread_width: float = 0.85,
    color_variation: float = 0.4,
    normal_strength: float = 2.5,
) -> dict[str, torch.Tensor]:
    r"""Woven cloth: warp threads (down the rows) and weft threads (along the columns) passing over and under each
    other, with rounded thread cross-sections, fibres along each thread and slub (per-thread) tone.

    Args:
        size: `(height, width)` or one integer, at least 16.
        generator: Source of randomness (`None`: seed 0).
        threads: Warp threads across the width (4-256), rounded to a multiple of the weave's repeat; fewer on small
            textures, so that a thread is at least 4 pixels wide.
        weave: `"plain"` (over one, under one), `"twill"` (2/2, diagonal ribs) or `"basket"` (pairs of threads).
        color: Warp colour, one of `FABRIC_COLORS`.
        weft_color: Weft colour (`None`: the warp colour).
        thread_width: Thread width as a fraction of the thread spacing (0.4-1).
        color_variation: Thread-to-thread tone variation (0-1).
        normal_strength: Relief depth of the full height range in pixels at 512 px width.

    Returns:
        The maps (see the module docstring).
    """
    height, width, u, v, g = _setup(size, generator)
    shape = (height, width)
    threads = _check_int("threads", threads, 4, 256)
    repeat = WEAVES[_check_choice("weave", weave, WEAVES)]
    warp_rgb = _linear(FABRIC_COLORS[_check_choice("color", color, FABRIC_COLORS)])
    weft_name = color if weft_color is None else _check_choice("weft_color", weft_color, FABRIC_COLORS)
    weft_rgb = _linear(FABRIC_COLORS[weft_name])
    thread_width = _check_number("thread_width", thread_width, 0.4, 1.0)
    color_variation = _check_number("color_variation", color_variation, 0.0, 1.0)
    _check_number("normal_strength", normal_strength, 0.1, 100.0)

    threads = _resolvable(threads, width, 4.0)
    cols = max(repeat, repeat * round(threads / repeat))
    rows = _rows_for(cols, height, width, multiple=repeat)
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
            return _lerp(warp_over(k0, across_index), warp_over(k1, across_index), blend)
        return _lerp(-warp_over(across_index, k0), -warp_over(across_index, k1), blend)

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
    return _finish(basecolor, relief, roughness, torch.zeros_like(u), normal_strength)


def rock_ground(
    size: int | tuple[int, int] = 512,
    generator: torch.Generator | None = None,
    rock_color: str = "grey",
    soil_color: str = "brown",
    rock_cover: float = 0.45,
    pebbles: int = 10,
    pebble_density: float = 0.6,
    color_variation: float = 0.5,
    normal_strength: float = 12.0,
) -> dict[str, torch.Tensor]:
    r"""Rocky ground: warped fBm rock outcrops with ridged cracks, soil in the hollows, scattered elliptical
    pebbles and grit.

    Args:
        size: `(height, width)` or one integer, at least 16.
        generator: Source of randomness (`None`: seed 0).
        rock_color: One of `ROCK_COLORS`.
        soil_color: One of `SOIL_COLORS`.
        rock_cover: Fraction of the ground that is bare rock (0-1).
        pebbles: Pebble cells across the width (2-64).
        pebble_density: Fraction of the cells that hold a pebble (0-1).
        color_variation: Pebble-to-pebble colour variation (0-1).
        normal_strength: Relief depth of the full height range in pixels at 512 px width.

    Returns:
        The maps (see the module docstring).
    """
    height, width, u, v, g = _setup(size, generator)
    shape = (height, width)
    rock = _linear(ROCK_COLORS[_check_choice("rock_color", rock_color, ROCK_COLORS)])
    soil = _linear(SOIL_COLORS[_check_choice("soil_color", soil_color, SOIL_COLORS)])
    rock_cover = _check_number("rock_cover", rock_cover, 0.0, 1.0)
    pebbles = _check_int("pebbles", pebbles, 2, 64)
    pebble_density = _check_number("pebble_density", pebble_density, 0.0, 1.0)
    color_variation = _check_number("color_variation", color_variation, 0.0, 1.0)
    _check_number("normal_strength", normal_strength, 0.1, 100.0)

    # Outcrops: where smooth, warped low-frequency noise is high. Their outline uses only the coarse octaves, so it
    # reads as a rock edge rather than a cloud; the rock itself gets facets split by cracks and fine detail.
    wu, wv = domain_warp(u, v, g, amount=0.06, cells=aspect_cells(2, shape), octaves=3)
    ground = _fbm(wu, wv, 2, g, shape, octaves=3)
    if rock_cover >= 1.0:
        threshold = ground.amin() - 1.0
    elif rock_cover <= 0.0:
        threshold = ground.amax() + 1.0
    else:
        threshold = _quantile(ground, 1.0 - rock_cover)
    detail = _fbm(wu, wv, 8, g, shape)
    rockness = smoothstep(threshold - 0.02, threshold + 0.04, ground + 0.08 * detail)
    facet_rows = _rows_for(6, height, width)
    cu, cv = domain_warp(wu, wv, g, amount=0.02, cells=aspect_cells(12, shape), octaves=2)
    facets = worley(cu, cv, (facet_rows, 6), g, jitter=0.75, aspect=(height / facet_rows) / (width / 6))
    # Only some of the facet borders crack open, so the rock does not look like crazy paving.
    open_crack = smoothstep(-0.1, 0.3, _fbm(u, v, 6, g, shape, octaves=3))
    crack = (1.0 - smoothstep(0.0, 0.035, facets.edge)) * open_crack
    tilt = torch.rand(2, facet_rows * 6, generator=g) - 0.5
    facet = tilt[0][facets.cell_id] * facets.dx + tilt[1][facets.cell_id] * facets.dy
    grooves = ridged_fbm(wu, wv, aspect_cells(6, shape), g, octaves=4)
    rock_height = 0.45 + 0.8 * (ground - threshold).clamp(min=0.0) + 0.06 * facet + 0.08 * detail
    rock_height = rock_height - 0.1 * crack - 0.05 * grooves

    fine = fbm(u, v, aspect_cells(max(8, width // 8), shape), g, octaves=2)
    soil_height = 0.2 + 0.04 * detail + 0.02 * fine
    relief = _lerp(soil_height, rock_height, rockness)

    def scatter(count: int, density: float, size_range: tuple[float, float], lift: float):
        rows = _rows_for(count, height, width)
        cells = worley(u, v, (rows, count), g, jitter=0.75, aspect=(height / rows) / (width / count))
        n = rows * count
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
    grit, grit_lift, grit_id, n_grit = scatter(_resolvable(pebbles * 4, width, 4.0), 0.55, (0.2, 0.4), 0.06)
    pebble_top = soil_height - 0.03 + (pebble_lift + 0.03) * pebble
    grit_top = soil_height - 0.01 + (grit_lift + 0.01) * grit
    on_grit = (grit_top > relief) & (grit > 0)
    relief = torch.maximum(relief, grit_top)
    on_pebble = (pebble_top > relief) & (pebble > 0)
    relief = torch.maximum(relief, pebble_top)

    strata = _fbm(wu, wv * 5.0, 5, g, shape, octaves=3)
    speckle = value_noise(u, v, aspect_cells(max(8, width // 3), shape), g)
    rock_rgb = rock * (0.8 + 0.2 * strata + 0.15 * detail) * (0.9 + 0.2 * speckle) * (1.0 - 0.45 * crack)
    soil_rgb = soil * (0.85 + 0.2 * detail) * (0.75 + 0.5 * speckle)
    pebble_base = _lerp(rock, soil, 0.35)
    per_pebble = _per_cell_color(pebble_base, n_pebbles, g, 0.3 * color_variation, 0.1 * color_variation)
    per_grit = _per_cell_color(pebble_base, n_grit, g, 0.3 * color_variation, 0.1 * color_variation)
    stone_texture = (0.85 + 0.25 * speckle) * (0.8 + 0.2 * torch.maximum(pebble, grit))
    basecolor = _lerp(soil_rgb, rock_rgb, rockness)
    basecolor = torch.where(on_grit, per_grit[:, grit_id] * stone_texture, basecolor)
    basecolor = torch.where(on_pebble, per_pebble[:, pebble_id] * stone_texture, basecolor)
    roughness = _lerp(0.95 + 0.03 * fine, 0.8 + 0.06 * strata, rockness)
    roughness = torch.where(on_pebble | on_grit, 0.7 + 0.05 * fine, roughness)
    # The pebble outlines are hard masks; a sub-pixel blur antialiases them.
    basecolor, roughness = blur(basecolor, 0.6), blur(roughness, 0.6)
    return _finish(basecolor, relief, roughness, torch.zeros_like(u), normal_strength)


def leather(
    size: int | tuple[int, int] = 512,
    generator: torch.Generator | None = None,
    color: str = "brown",
    grain: int = 40,
    crease: float = 0.5,
    gloss: float = 0.5,
    color_variation: float = 0.5,
    normal_strength: float = 3.0,
) -> dict[str, torch.Tensor]:
    r"""Pebbled leather: warped cellular grain (small domed cells between fine wrinkles), a few deeper creases and
    a low-frequency tone variation, darker in the grooves.

    Args:
        size: `(height, width)` or one integer, at least 16.
        generator: Source of randomness (`None`: seed 0).
        color: One of `LEATHER_COLORS`.
        grain: Grain cells across the width (4-128); fewer on small textures (at least 5 pixels per cell).
        crease: Depth of the large creases (0-1).
        gloss: Sheen of the grain tops (0: matte, roughness about 0.65; 1: polished, about 0.35).
        color_variation: Strength of the low-frequency tone variation (0-1).
        normal_strength: Relief depth of the full height range in pixels at 512 px width.

    Returns:
        The maps (see the module docstring).
    """
    height, width, u, v, g = _setup(size, generator)
    shape = (height, width)
    base = _linear(LEATHER_COLORS[_check_choice("color", color, LEATHER_COLORS)])
    grain = _check_int("grain", grain, 4, 128)
    crease = _check_number("crease", crease, 0.0, 1.0)
    gloss = _check_number("gloss", gloss, 0.0, 1.0)
    color_variation = _check_number("color_variation", color_variation, 0.0, 1.0)
    _check_number("normal_strength", normal_strength, 0.1, 100.0)

    grain = _resolvable(grain, width, 5.0)
    rows = _rows_for(grain, height, width)
    wu, wv = domain_warp(u, v, g, amount=0.5 / grain, cells=aspect_cells(max(2, grain // 4), shape), octaves=2)
    cells = worley(wu, wv, (rows, grain), g, jitter=0.75, aspect=(height / rows) / (width / grain))
    bump = smoothstep(0.0, 0.3, cells.edge) ** 0.7
    bump = bump * (1.0 - 0.3 * (cells.f1 / 0.7).clamp(max=1.0) ** 2)
    crease_line = smoothstep(0.75, 0.97, ridged_fbm(u, v, aspect_cells(3, shape), g, octaves=2))
    tone_field = _fbm(u, v, 2, g, shape, octaves=4)
    pores = value_noise(u, v, aspect_cells(max(8, width // 4), shape), g)
    relief = 0.5 * bump + 0.15 * (tone_field + 1.0) * 0.5 - 0.35 * crease * crease_line - 0.04 * pores

    tone = 1.0 + 0.35 * color_variation * tone_field
    groove = 1.0 - bump
    basecolor = base * tone * (1.0 - 0.35 * groove) * (1.0 - 0.25 * crease * crease_line)
    roughness = (0.65 - 0.3 * gloss) + 0.2 * groove + 0.05 * pores
    return _finish(basecolor, relief, roughness, torch.zeros_like(u), normal_strength)


def bark(
    size: int | tuple[int, int] = 512,
    generator: torch.Generator | None = None,
    color: str = "brown",
    ridges: int = 7,
    fissure_depth: float = 0.7,
    lichen: float = 0.0,
    normal_strength: float = 16.0,
) -> dict[str, torch.Tensor]:
    r"""Tree bark: long vertical ridges separated by deep meandering fissures, broken across now and then, with
    fibrous vertical texture on the ridges and optional lichen patches.

    Args:
        size: `(height, width)` or one integer, at least 16.
        generator: Source of randomness (`None`: seed 0).
        color: One of `BARK_COLORS`.
        ridges: Main fissures across the width (2-32).
        fissure_depth: Depth of the fissures relative to the plates (0.1-1).
        lichen: Coverage of pale green-grey lichen on the plates (0-1).
        normal_strength: Relief depth of the full height range in pixels at 512 px width.

    Returns:
        The maps (see the module docstring).
    """
    height, width, u, v, g = _setup(size, generator)
    shape = (height, width)
    tops, depths = (_linear(c) for c in BARK_COLORS[_check_choice("color", color, BARK_COLORS)])
    ridges = _check_int("ridges", ridges, 2, 32)
    fissure_depth = _check_number("fissure_depth", fissure_depth, 0.1, 1.0)
    lichen = _check_number("lichen", lichen, 0.0, 1.0)
    _check_number("normal_strength", normal_strength, 0.1, 100.0)

    # Fissures are the zero lines of noise stretched vertically (two lattice cells down the height, `ridges`
    # across), which meander up and down and merge now and then; plates rise with the distance from them. Cells
    # of a Voronoi pattern stretched the same way add the occasional horizontal break across a plate.
    wu, wv = domain_warp(u, v, g, amount=(0.02, 0.4 / ridges), cells=(3, ridges), octaves=3)
    fissure_noise = fbm(wu, wv, (_rows_for(2, height, width), ridges), g, octaves=2)
    # A smoothstep has zero slope at 0, so fissures have rounded bottoms rather than V-shaped creases.
    plate = smoothstep(0.0, 0.3, fissure_noise.abs())
    breaks = worley(wu, wv, (_rows_for(ridges / 2.0, height, width), ridges), g, jitter=0.75, aspect=1.0)
    plate = plate * (0.85 + 0.15 * smoothstep(0.0, 0.06, breaks.edge))
    fibres = ridged_fbm(wu, wv, (2, ridges * 5), g, octaves=3)
    fine = fbm(u, v, (max(2, height // 64), max(8, width // 4)), g, octaves=2)
    relief = fissure_depth * plate + 0.15 * fibres * plate + 0.03 * fine

    exposure = plate * (0.7 + 0.3 * fibres)
    basecolor = _lerp(depths, tops, exposure) * (1.0 + 0.12 * fine)
    roughness = 0.9 - 0.05 * exposure + 0.03 * fine
    if lichen > 0:
        patches = _fbm(u, v, 4, g, shape, octaves=4) + 0.3 * fine
        cover = smoothstep(0.55 - 1.1 * lichen, 0.65 - 1.1 * lichen, patches) * smoothstep(0.4, 0.7, plate)
        basecolor = _lerp(basecolor, _linear((0.56, 0.62, 0.48)) * (0.85 + 0.3 * fibres), cover)
        relief = relief + 0.04 * cover
        roughness = _lerp(roughness, torch.full_like(roughness, 0.95), cover)
    return _finish(basecolor, relief, roughness, torch.zeros_like(u), normal_strength)


def gold_ornament(
    size: int | tuple[int, int] = 512,
    generator: torch.Generator | None = None,
    metal: str = "gold",
    repeats: int = 3,
    petals: int = 8,
    wear: float = 0.5,
    normal_strength: float = 8.0,
) -> dict[str, torch.Tensor]:
    r"""An embossed metal ornament, fully metallic: a lattice of rosettes (boss, petals, beaded ring) in raised
    frames, polished on the raised parts and tarnished darker in the recesses (the tint only darkens, so the
    basecolor stays the metal's colour).

    Args:
        size: `(height, width)` or one integer, at least 16.
        generator: Source of randomness (`None`: seed 0).
        metal: One of `METAL_TINTS`.
        repeats: Rosettes across the width (1-16).
        petals: Petals per rosette (3-24).
        wear: Tarnish in the recesses and rubbing on the raised parts (0-1).
        normal_strength: Relief depth of the full height range in pixels at 512 px width.

    Returns:
        The maps (see the module docstring).
    """
    height, width, u, v, g = _setup(size, generator)
    shape = (height, width)
    tint = _tint(METAL_TINTS[_check_choice("metal", metal, METAL_TINTS)])
    repeats = _check_int("repeats", repeats, 1, 16)
    petals = _check_int("petals", petals, 3, 24)
    wear = _check_number("wear", wear, 0.0, 1.0)
    _check_number("normal_strength", normal_strength, 0.1, 100.0)

    rows = _rows_for(repeats, height, width)
    cell_h, cell_w = height / rows, width / repeats
    # Shifted by a quarter of a rosette, so that the wrap-around runs neither along a frame nor through a boss.
    layout = _bond_layout(u + 0.25 / repeats, v + 0.25 / rows, rows, repeats, torch.zeros(rows), (cell_h, cell_w))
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
    hammer = _fbm(u, v, repeats * 20, g, shape, octaves=2)
    relief = torch.maximum(torch.maximum(boss, petal * vein), torch.maximum(ring, frame)) + 0.015 * hammer

    raised = smoothstep(0.05, 0.45, relief)
    rub = _fbm(u, v, repeats * 4, g, shape, octaves=3)
    brightness = (1.0 - 0.55 * wear * (1.0 - raised)) * (0.95 + 0.05 * rub)
    basecolor = tint * brightness
    roughness = 0.2 + 0.25 * (1.0 - raised) * (0.5 + wear) + 0.04 * rub
    return _finish(basecolor, relief, roughness, torch.ones_like(u), normal_strength)


def hammered_copper(
    size: int | tuple[int, int] = 512,
    generator: torch.Generator | None = None,
    metal: str = "copper",
    dents: int = 14,
    tarnish: float = 0.3,
    normal_strength: float = 4.0,
) -> dict[str, torch.Tensor]:
    r"""A hand-hammered metal sheet, fully metallic: shallow overlapping dents (cellular bowls) on a gently
    wavy sheet, each dent with its own polish.

    Args:
        size: `(height, width)` or one integer, at least 16.
        generator: Source of randomness (`None`: seed 0).
        metal: One of `METAL_TINTS` (`"copper"` by default).
        dents: Hammer dents across the width (3-64); fewer on small textures (at least 6 pixels per dent).
        tarnish: Darkening in patches (brightness only: the colour stays the metal's tint) (0-1).
        normal_strength: Relief depth of the full height range in pixels at 512 px width.

    Returns:
        The maps (see the module docstring).
    """
    height, width, u, v, g = _setup(size, generator)
    shape = (height, width)
    tint = _tint(METAL_TINTS[_check_choice("metal", metal, METAL_TINTS)])
    dents = _check_int("dents", dents, 3, 64)
    tarnish = _check_number("tarnish", tarnish, 0.0, 1.0)
    _check_number("normal_strength", normal_strength, 0.1, 100.0)

    dents = _resolvable(dents, width, 6.0)
    rows = _rows_for(dents, height, width)
    cells = worley(u, v, (rows, dents), g, jitter=0.75, aspect=(height / rows) / (width / dents))
    n = rows * dents
    # The position inside the dent, 0 at its centre and 1 on its rim, makes a bowl whatever the cell's size.
    inside = cells.f1 / (cells.f1 + cells.edge).clamp(min=1e-6)
    depth = 0.6 + 0.4 * torch.rand(n, generator=g)
    bowl = depth[cells.cell_id] * inside * inside
    wave = _fbm(u, v, 2, g, shape, octaves=3)
    relief = bowl + 0.6 * wave

    # Per-dent polish and roughness, blurred a little so that they change smoothly (antialiased) across the ridges.
    polish = blur((0.85 + 0.15 * torch.rand(n, generator=g))[cells.cell_id], 0.7)
    dent_roughness = blur((0.25 + 0.1 * torch.rand(n, generator=g))[cells.cell_id], 0.7)
    patches = smoothstep(-0.2, 0.5, _fbm(u, v, 3, g, shape, octaves=4))
    basecolor = tint * polish * (1.0 - 0.4 * tarnish * patches)
    roughness = dent_roughness + 0.12 * tarnish * patches
    return _finish(basecolor, relief, roughness, torch.ones_like(u), normal_strength)


# ------------------------------------------------------------------------------------------------ registry


FamilyFunction = Callable[..., dict[str, torch.Tensor]]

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


def _choice(generator: torch.Generator, options) -> Any:
    options = list(options)
    return options[int(torch.randint(len(options), (1,), generator=generator))]


def _uniform(generator: torch.Generator, low: float, high: float, digits: int = 2) -> float:
    return round(low + (high - low) * float(torch.rand((), generator=generator)), digits)


def _integer(generator: torch.Generator, low: int, high: int) -> int:
    return int(torch.randint(low, high + 1, (1,), generator=generator))


def sample_params(family: str, generator: torch.Generator) -> dict[str, Any]:
    """Random but plausible parameters for `family` (palette entries, counts, wear), for varied datasets.

    Args:
        family: A name in `FAMILIES`.
        generator: Source of randomness.

    Returns:
        Keyword arguments for the family's function.
    """
    _check_choice("family", family, FAMILIES)
    g = _check_generator(generator)
    if family == "bricks":
        return {
            "columns": _integer(g, 3, 6),
            "brick_color": _choice(g, BRICK_COLORS),
            "mortar_color": _choice(g, MORTAR_COLORS),
            "mortar_width": _uniform(g, 0.08, 0.2),
            "chipping": _uniform(g, 0.1, 0.9),
            "weathering": _uniform(g, 0.0, 0.8),
        }
    if family == "tiles":
        return {
            "pattern": _choice(g, TILE_PATTERNS),
            "count": _integer(g, 4, 10),
            "glaze_color": _choice(g, GLAZE_COLORS),
            "grout_color": _choice(g, MORTAR_COLORS),
            "glaze_roughness": _uniform(g, 0.08, 0.3),
        }
    if family == "wood_planks":
        return {
            "planks": _integer(g, 4, 9),
            "segments": _integer(g, 1, 3),
            "wood": _choice(g, WOOD_COLORS),
            "finish": _choice(g, WOOD_FINISHES),
            "ring_scale": _uniform(g, 0.6, 1.8),
            "knots": _uniform(g, 0.0, 0.6),
        }
    if family == "cobblestones":
        return {
            "stones": _integer(g, 5, 12),
            "stone_color": _choice(g, STONE_COLORS),
            "dirt_color": _choice(g, SOIL_COLORS),
            "gap": _uniform(g, 0.04, 0.12),
            "moss": _choice(g, (0.0, 0.0, _uniform(g, 0.3, 0.8))),
        }
    if family == "metal_plates":
        return {
            "plates": _integer(g, 2, 4),
            "metal": _choice(g, ("steel", "steel", "aluminium", "iron")),
            "layout": _choice(g, PLATE_LAYOUTS),
            "rivets_per_side": _choice(g, (0, 4, 5, 7)),
            "rust": _uniform(g, 0.0, 0.5),
            "paint": _choice(g, (None, *PAINT_COLORS)),
            "chipping": _uniform(g, 0.15, 0.5),
        }
    if family == "woven_fabric":
        warp = _choice(g, FABRIC_COLORS)
        return {
            "threads": _choice(g, (16, 24, 32, 48)),
            "weave": _choice(g, WEAVES),
            "color": warp,
            "weft_color": _choice(g, (None, None, _choice(g, FABRIC_COLORS))),
        }
    if family == "rock_ground":
        return {
            "rock_color": _choice(g, ROCK_COLORS),
            "soil_color": _choice(g, SOIL_COLORS),
            "rock_cover": _uniform(g, 0.2, 0.7),
            "pebbles": _integer(g, 6, 16),
            "pebble_density": _uniform(g, 0.2, 0.8),
        }
    if family == "leather":
        return {
            "color": _choice(g, LEATHER_COLORS),
            "grain": _integer(g, 24, 64),
            "crease": _uniform(g, 0.0, 1.0),
            "gloss": _uniform(g, 0.0, 1.0),
        }
    if family == "bark":
        return {
            "color": _choice(g, BARK_COLORS),
            "ridges": _integer(g, 4, 10),
            "fissure_depth": _uniform(g, 0.4, 1.0),
            "lichen": _choice(g, (0.0, _uniform(g, 0.2, 0.6))),
        }
    if family == "gold_ornament":
        return {
            "metal": _choice(g, ("gold", "gold", "brass", "silver", "copper")),
            "repeats": _integer(g, 2, 5),
            "petals": _choice(g, (5, 6, 8, 10, 12)),
            "wear": _uniform(g, 0.1, 0.9),
        }
    return {
        "metal": _choice(g, ("copper", "copper", "brass", "silver")),
        "dents": _integer(g, 8, 24),
        "tarnish": _uniform(g, 0.0, 0.7),
    }
