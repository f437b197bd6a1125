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
- **Parameters declared once.** Each family states each parameter once, in the `@_family(...)` above its body: a
  `Param` with its default, its valid values, what `sample_params` draws and a description
  (`chord_pipeline.procedural.params`). The family function's signature, the *Args* of its docstring, its argument
  checks and `sample_params` all come from these declarations (`FAMILY_PARAMS`); adding a parameter is one `Param`
  and one keyword of the body.
"""

from __future__ import annotations

import inspect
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
from .params import UNIT, Choice, FamilyParams, Integer, IntRange, Number, OneOf, Param, Uniform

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


# ------------------------------------------------------------------------------------------- family functions

FamilyFunction = Callable[..., dict[str, torch.Tensor]]

_LEADING_PARAMETERS = [
    inspect.Parameter(
        "size", inspect.Parameter.POSITIONAL_OR_KEYWORD, default=512, annotation="int | tuple[int, int]"
    ),
    inspect.Parameter(
        "generator", inspect.Parameter.POSITIONAL_OR_KEYWORD, default=None, annotation="torch.Generator | None"
    ),
]
_LEADING_DOCS = (
    "    size: `(height, width)` or one integer, at least 16.",
    "    generator: Source of randomness (`None`: seed 0).",
)


def _normal_strength(default: float) -> Param:
    return Param(
        "normal_strength",
        default,
        Number(0.1, 100.0),
        "Relief depth of the full height range in pixels at 512 px width",
    )


def _color_variation(default: float, description: str) -> Param:
    return Param("color_variation", default, UNIT, description)


def _family(*params: Param, sample_order: tuple[str, ...] | None = None) -> Callable[[Callable], FamilyFunction]:
    """Makes a family function `(size=512, generator=None, **params) -> maps` from the family's declared parameters
    and its body `(height, width, u, v, generator, *, **params) -> maps`.

    The function checks `size`, `generator` and then every parameter in order (`FamilyParams.check`), and calls the
    body with the texture coordinates (`periodic_grid`) and the checked values. Its signature and the *Args* of its
    docstring (the body's docstring is the summary) are derived from the declarations, which it keeps as
    `parameters` (a `FamilyParams`).
    """
    declared = FamilyParams(params, sample_order)

    def decorate(body: Callable) -> FamilyFunction:
        keywords = [p.name for p in inspect.signature(body).parameters.values() if p.kind is p.KEYWORD_ONLY]
        if tuple(keywords) != declared.names:
            raise TypeError(
                f"`{body.__name__}` must take the keyword-only arguments {declared.names}, got {keywords}."
            )
        signature = inspect.Signature(
            [*_LEADING_PARAMETERS, *declared.signature_parameters()], return_annotation="dict[str, torch.Tensor]"
        )

        def family(*args: Any, **kwargs: Any) -> dict[str, torch.Tensor]:
            try:
                arguments = signature.bind(*args, **kwargs)
            except TypeError as error:  # what Python says of a call that does not fit the signature
                raise TypeError(f"{body.__name__}() {error}") from None
            arguments.apply_defaults()
            values = dict(arguments.arguments)
            height, width = check_size(values.pop("size"), min_size=16)
            generator = _check_generator(values.pop("generator"))
            u, v = periodic_grid((height, width))
            return body(height, width, u, v, generator, **declared.check(values))

        family.__name__ = family.__qualname__ = body.__name__
        family.__module__ = body.__module__
        family.__doc__ = "\n".join(
            [
                inspect.cleandoc(body.__doc__ or ""),
                "",
                "Args:",
                *_LEADING_DOCS,
                *declared.docs(),
                "",
                "Returns:",
                "    The maps (see the module docstring).",
            ]
        )
        family.__signature__ = signature  # type: ignore[attr-defined]
        family.parameters = declared  # type: ignore[attr-defined]
        return family

    return decorate


# ------------------------------------------------------------------------------------------------------- families


@_family(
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
    _color_variation(0.5, "Brick-to-brick colour variation, including a few darker over-fired bricks"),
    Param("weathering", 0.3, UNIT, "Grime and darkening in large patches", Uniform(0.0, 0.8)),
    _normal_strength(9.0),
)
def bricks(
    height: int,
    width: int,
    u: torch.Tensor,
    v: torch.Tensor,
    g: torch.Generator,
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
    shape = (height, width)
    brick = _linear(BRICK_COLORS[brick_color])
    mortar = _linear(MORTAR_COLORS[mortar_color])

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


@_family(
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
    _color_variation(0.3, "Tile-to-tile variation of the glaze"),
    Param(
        "glaze_roughness",
        0.15,
        Number(0.05, 0.5),
        "Roughness of the glaze; the grout is rough (about 0.9)",
        Uniform(0.08, 0.3),
    ),
    _normal_strength(6.0),
)
def tiles(
    height: int,
    width: int,
    u: torch.Tensor,
    v: torch.Tensor,
    g: torch.Generator,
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
    shape = (height, width)
    glaze = _linear(GLAZE_COLORS[glaze_color])
    grout = _linear(MORTAR_COLORS[grout_color])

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


@_family(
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
    _color_variation(0.5, "Plank-to-plank tone variation"),
    _normal_strength(3.0),
)
def wood_planks(
    height: int,
    width: int,
    u: torch.Tensor,
    v: torch.Tensor,
    g: torch.Generator,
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
    shape = (height, width)
    early, late = (_linear(c) for c in WOOD_COLORS[wood])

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


@_family(
    Param("stones", 7, Integer(2, 40), "Stones across the width", IntRange(5, 12)),
    Param("stone_color", "grey granite", Choice(STONE_COLORS), "Colour of the stones", OneOf(STONE_COLORS)),
    Param("dirt_color", "brown", Choice(SOIL_COLORS), "Colour of the dirt between them", OneOf(SOIL_COLORS)),
    Param(
        "gap", 0.04, Number(0.01, 0.3), "Half-width of the gaps between stones, in stone sizes", Uniform(0.04, 0.12)
    ),
    Param("roundness", 0.25, Number(0.05, 0.5), "Width of the rounded stone shoulder, in stone sizes"),
    Param("moss", 0.0, UNIT, "Coverage of moss in the gaps", OneOf((0.0, 0.0, Uniform(0.3, 0.8)))),
    _color_variation(0.5, "Stone-to-stone colour variation"),
    _normal_strength(14.0),
)
def cobblestones(
    height: int,
    width: int,
    u: torch.Tensor,
    v: torch.Tensor,
    g: torch.Generator,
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
    shape = (height, width)
    stone = _linear(STONE_COLORS[stone_color])
    dirt = _linear(SOIL_COLORS[dirt_color])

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


@_family(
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
    _normal_strength(6.0),
)
def metal_plates(
    height: int,
    width: int,
    u: torch.Tensor,
    v: torch.Tensor,
    g: torch.Generator,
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
    shape = (height, width)
    tint = _tint(METAL_TINTS[metal])
    paint_rgb = None if paint is None else _linear(PAINT_COLORS[paint])

    staggered = layout == "staggered"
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


@_family(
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
    _color_variation(0.4, "Thread-to-thread tone variation"),
    _normal_strength(2.5),
    sample_order=("color", "threads", "weave", "weft_color"),
)
def woven_fabric(
    height: int,
    width: int,
    u: torch.Tensor,
    v: torch.Tensor,
    g: torch.Generator,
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
    shape = (height, width)
    repeat = WEAVES[weave]
    warp_rgb = _linear(FABRIC_COLORS[color])
    weft_rgb = _linear(FABRIC_COLORS[color if weft_color is None else weft_color])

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


@_family(
    Param("rock_color", "grey", Choice(ROCK_COLORS), "Colour of the rock", OneOf(ROCK_COLORS)),
    Param("soil_color", "brown", Choice(SOIL_COLORS), "Colour of the soil", OneOf(SOIL_COLORS)),
    Param("rock_cover", 0.45, UNIT, "Fraction of the ground that is bare rock", Uniform(0.2, 0.7)),
    Param("pebbles", 10, Integer(2, 64), "Pebble cells across the width", IntRange(6, 16)),
    Param("pebble_density", 0.6, UNIT, "Fraction of the cells that hold a pebble", Uniform(0.2, 0.8)),
    _color_variation(0.5, "Pebble-to-pebble colour variation"),
    _normal_strength(12.0),
)
def rock_ground(
    height: int,
    width: int,
    u: torch.Tensor,
    v: torch.Tensor,
    g: torch.Generator,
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
    shape = (height, width)
    rock = _linear(ROCK_COLORS[rock_color])
    soil = _linear(SOIL_COLORS[soil_color])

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


@_family(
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
    _color_variation(0.5, "Strength of the low-frequency tone variation"),
    _normal_strength(3.0),
)
def leather(
    height: int,
    width: int,
    u: torch.Tensor,
    v: torch.Tensor,
    g: torch.Generator,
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
    shape = (height, width)
    base = _linear(LEATHER_COLORS[color])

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


@_family(
    Param("color", "brown", Choice(BARK_COLORS), "Colour of the bark", OneOf(BARK_COLORS)),
    Param("ridges", 7, Integer(2, 32), "Main fissures across the width", IntRange(4, 10)),
    Param("fissure_depth", 0.7, Number(0.1, 1.0), "Depth of the fissures relative to the plates", Uniform(0.4, 1.0)),
    Param("lichen", 0.0, UNIT, "Coverage of pale green-grey lichen on the plates", OneOf((0.0, Uniform(0.2, 0.6)))),
    _normal_strength(16.0),
)
def bark(
    height: int,
    width: int,
    u: torch.Tensor,
    v: torch.Tensor,
    g: torch.Generator,
    *,
    color: str,
    ridges: int,
    fissure_depth: float,
    lichen: float,
    normal_strength: float,
) -> dict[str, torch.Tensor]:
    r"""Tree bark: long vertical ridges separated by deep meandering fissures, broken across now and then, with
    fibrous vertical texture on the ridges and optional lichen patches."""
    shape = (height, width)
    tops, depths = (_linear(c) for c in BARK_COLORS[color])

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


@_family(
    Param("metal", "gold", Choice(METAL_TINTS), "The metal", OneOf(("gold", "gold", "brass", "silver", "copper"))),
    Param("repeats", 3, Integer(1, 16), "Rosettes across the width", IntRange(2, 5)),
    Param("petals", 8, Integer(3, 24), "Petals per rosette", OneOf((5, 6, 8, 10, 12))),
    Param("wear", 0.5, UNIT, "Tarnish in the recesses and rubbing on the raised parts", Uniform(0.1, 0.9)),
    _normal_strength(8.0),
)
def gold_ornament(
    height: int,
    width: int,
    u: torch.Tensor,
    v: torch.Tensor,
    g: torch.Generator,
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
    shape = (height, width)
    tint = _tint(METAL_TINTS[metal])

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


@_family(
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
    _normal_strength(4.0),
)
def hammered_copper(
    height: int,
    width: int,
    u: torch.Tensor,
    v: torch.Tensor,
    g: torch.Generator,
    *,
    metal: str,
    dents: int,
    tarnish: float,
    normal_strength: float,
) -> dict[str, torch.Tensor]:
    r"""A hand-hammered metal sheet, fully metallic: shallow overlapping dents (cellular bowls) on a gently
    wavy sheet, each dent with its own polish."""
    shape = (height, width)
    tint = _tint(METAL_TINTS[metal])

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
    return FAMILY_PARAMS[family].sample(_check_generator(generator))
