"""What the procedural families share: their palettes, the declaration that makes a family function, and the
helpers their bodies are made of (colours, noise at a given scale, cell layouts, thresholds, the final maps).

A family's body is a function `(canvas, *, **params) -> maps`: `procedural_family(*params)` above it declares its
parameters (`chord_pipeline.procedural.params`) and turns it into the public function
`(size=512, generator=None, **params) -> maps`, with the signature, the docstring's *Args*, the argument checks and
the sampler derived from the declarations. The body paints on a `Canvas` (the texture's size, its periodic
coordinates and the generator) and hands its linear colour, height, roughness and metalness to `surface_maps`, which
makes the maps every family returns (see `chord_pipeline.procedural.families` for their conventions).

Other generators of periodic materials reuse these helpers rather than repeat them: the unseen kinds of the
evaluation (`chord_pipeline.evaluation.unseen`, whose maps are `surface_maps(..., occlusion=False)`), the built-in
example (`chord_pipeline.examples`) and the structure-to-material path (`chord_pipeline.procedural.structure`).
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Callable
from typing import Any, NamedTuple

import torch

from ...physics.color import linear_to_srgb, srgb_to_linear
from ...physics.height import height_to_normal
from ..noise import WorleyCells, aspect_cells, blur, check_size, fbm, normalize, periodic_grid, worley
from ..params import UNIT, FamilyParams, Number, Param

RGB = tuple[float, float, float]
FamilyFunction = Callable[..., dict[str, torch.Tensor]]

REFERENCE_WIDTH = 512

# ------------------------------------------------------------------------------------------------------ palettes
# Dielectric colours are sRGB as an artist would pick them; metal tints are linear reflectance (F0), the physical
# quantity, and are converted to sRGB only for the basecolor map.

BRICK_COLORS: dict[str, RGB] = {
    "red": (0.56, 0.23, 0.17),
    "dark red": (0.40, 0.15, 0.12),
    "orange": (0.72, 0.40, 0.24),
    "brown": (0.42, 0.28, 0.21),
    "yellow": (0.80, 0.68, 0.47),
    "grey": (0.55, 0.54, 0.52),
    "white": (0.86, 0.84, 0.80),
}
MORTAR_COLORS: dict[str, RGB] = {
    "light grey": (0.70, 0.69, 0.66),
    "dark grey": (0.34, 0.34, 0.33),
    "white": (0.88, 0.87, 0.83),
    "sandy": (0.72, 0.64, 0.50),
    "black": (0.12, 0.12, 0.12),
}
GLAZE_COLORS: dict[str, RGB] = {
    "white": (0.92, 0.92, 0.90),
    "cream": (0.90, 0.85, 0.72),
    "black": (0.06, 0.06, 0.07),
    "cobalt blue": (0.10, 0.22, 0.58),
    "teal": (0.12, 0.45, 0.47),
    "green": (0.20, 0.45, 0.25),
    "terracotta": (0.72, 0.36, 0.22),
    "yellow": (0.93, 0.78, 0.25),
}
WOOD_COLORS: dict[str, tuple[RGB, RGB]] = {
    # (earlywood, latewood)
    "oak": ((0.70, 0.53, 0.34), (0.46, 0.31, 0.17)),
    "walnut": ((0.45, 0.31, 0.21), (0.24, 0.15, 0.09)),
    "pine": ((0.86, 0.71, 0.49), (0.66, 0.45, 0.25)),
    "cherry": ((0.68, 0.38, 0.25), (0.45, 0.22, 0.13)),
    "maple": ((0.88, 0.78, 0.60), (0.74, 0.59, 0.41)),
    "ebony": ((0.22, 0.16, 0.13), (0.08, 0.06, 0.05)),
    "driftwood": ((0.64, 0.60, 0.54), (0.42, 0.38, 0.33)),
}
STONE_COLORS: dict[str, RGB] = {
    "grey granite": (0.56, 0.55, 0.53),
    "sandstone": (0.72, 0.60, 0.45),
    "dark basalt": (0.28, 0.28, 0.29),
    "red porphyry": (0.52, 0.30, 0.26),
    "pale limestone": (0.78, 0.75, 0.68),
}
SOIL_COLORS: dict[str, RGB] = {
    "brown": (0.35, 0.26, 0.18),
    "dark brown": (0.20, 0.15, 0.11),
    "sandy": (0.66, 0.56, 0.42),
    "grey": (0.40, 0.39, 0.37),
    "reddish": (0.50, 0.30, 0.20),
}
METAL_TINTS: dict[str, RGB] = {
    "iron": (0.56, 0.57, 0.58),
    "steel": (0.56, 0.57, 0.58),
    "aluminium": (0.91, 0.92, 0.92),
    "copper": (0.95, 0.64, 0.54),
    "gold": (1.00, 0.78, 0.34),
    "silver": (0.97, 0.96, 0.91),
    "brass": (0.91, 0.78, 0.42),
}
PAINT_COLORS: dict[str, RGB] = {
    "green": (0.22, 0.36, 0.22),
    "blue": (0.16, 0.28, 0.50),
    "red": (0.60, 0.12, 0.10),
    "yellow": (0.85, 0.68, 0.12),
    "grey": (0.45, 0.47, 0.48),
    "white": (0.85, 0.85, 0.82),
    "orange": (0.85, 0.40, 0.10),
}
RUST_COLORS: tuple[RGB, ...] = ((0.26, 0.12, 0.06), (0.48, 0.22, 0.09), (0.68, 0.35, 0.13))
FABRIC_COLORS: dict[str, RGB] = {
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
ROCK_COLORS: dict[str, RGB] = {
    "grey": (0.50, 0.49, 0.47),
    "tan": (0.62, 0.53, 0.42),
    "dark": (0.28, 0.27, 0.26),
    "red": (0.55, 0.33, 0.25),
}
LEATHER_COLORS: dict[str, RGB] = {
    "brown": (0.40, 0.24, 0.14),
    "tan": (0.66, 0.45, 0.27),
    "black": (0.08, 0.07, 0.07),
    "oxblood": (0.33, 0.08, 0.08),
    "dark green": (0.12, 0.22, 0.15),
    "cognac": (0.55, 0.28, 0.12),
}
BARK_COLORS: dict[str, tuple[RGB, RGB]] = {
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

# ------------------------------------------------------------------------------------------------------ colours


def srgb_color(rgb: RGB) -> torch.Tensor:
    """An sRGB triple (a dielectric's colour) as a linear `[3, 1, 1]` colour."""
    return srgb_to_linear(torch.tensor(rgb, dtype=torch.float32)).view(3, 1, 1)


def f0_color(rgb: RGB) -> torch.Tensor:
    """A linear triple (a metal's F0) as a `[3, 1, 1]` colour."""
    return torch.tensor(rgb, dtype=torch.float32).view(3, 1, 1)


def lerp(a: torch.Tensor, b: torch.Tensor, t: torch.Tensor | float) -> torch.Tensor:
    """`a + (b - a) * t`, broadcast: the families' blend (which rounds differently from `torch.lerp`)."""
    return a + (b - a) * t


def per_cell_color(
    base: torch.Tensor, count: int, generator: torch.Generator, tone: float, hue: float
) -> torch.Tensor:
    """`base` `[3, 1, 1]` varied for each of `count` cells: a log-normal brightness factor and a smaller
    per-channel (hue) factor. Returns `[3, count]`, to index with `[:, cell_id]`."""
    brightness = torch.exp(tone * torch.randn(count, generator=generator))
    shift = torch.exp(hue * torch.randn(3, count, generator=generator))
    return base.view(3, 1) * brightness * shift


# ---------------------------------------------------------------------------------------------- noise and cells


def _octaves(cells: int, width: int, finest_px: float = 2.0, most: int = 7) -> int:
    """Octaves of an fBm whose first octave has `cells` cells across `width` pixels, stopping near `finest_px`."""
    if cells * finest_px >= width:
        return 1
    return max(1, min(most, 1 + int(math.log2(width / (cells * finest_px)))))


def fbm_across(
    u: torch.Tensor,
    v: torch.Tensor,
    count: int,
    generator: torch.Generator,
    size: tuple[int, int],
    octaves: int | None = None,
    **kwargs: Any,
) -> torch.Tensor:
    """fBm (`noise.fbm`, `kwargs` passed on) with `count` cells across the width of an image of `size` (square-ish
    cells), with octaves down to about two pixels (at most `octaves`)."""
    cells = aspect_cells(count, size)
    finest = _octaves(cells[1], size[1])
    octaves = finest if octaves is None else min(octaves, finest)
    return fbm(u, v, cells, generator, octaves=octaves, **kwargs)


def resolvable(count: int, width: int, min_px: float) -> int:
    """`count` elements across `width` pixels, reduced so that each is at least `min_px` pixels wide (a thread or
    grain cell narrower than that is only aliasing)."""
    return max(1, min(count, int(width / min_px)))


def rows_for(count: float, height: int, width: int, multiple: int = 1) -> int:
    """Rows for `count` cells across the width, for cells that keep their shape on a non-square image."""
    return max(multiple, multiple * round(count * height / width / multiple))


def voronoi_cells(
    u: torch.Tensor, v: torch.Tensor, count: int, generator: torch.Generator, size: tuple[int, int]
) -> tuple[WorleyCells, int]:
    """Irregular cells (`worley`, jitter 0.75): `count` across the width of an image of `size` and as many rows as
    keep them about square (`rows_for`), distances in pixels' proportions. Returns the cells and their number."""
    height, width = size
    rows = rows_for(count, height, width)
    cells = worley(u, v, (rows, count), generator, jitter=0.75, aspect=(height / rows) / (width / count))
    return cells, rows * count


def quantile(field: torch.Tensor, q: float) -> torch.Tensor:
    """The `q`-quantile of `field`'s values (`kthvalue`, which unlike `torch.quantile` has no size limit)."""
    flat = field.flatten()
    return flat.kthvalue(min(flat.numel(), max(1, round(q * flat.numel())))).values


def top_fraction(field: torch.Tensor, fraction: float) -> torch.Tensor:
    """Boolean mask of the `fraction` of pixels where `field` is highest (a hard threshold: binary masks)."""
    if fraction <= 0.0:
        return torch.zeros_like(field, dtype=torch.bool)
    return field > quantile(field, 1.0 - fraction)


class BondLayout(NamedTuple):
    """The cell of every pixel in a `bond_layout`."""

    row: torch.Tensor  # wrapped row index (int64)
    cell: torch.Tensor  # wrapped cell index, row * cols + col (int64)
    x: torch.Tensor  # position across the cell, [0, 1)
    y: torch.Tensor  # position down the cell, [0, 1)
    edge: torch.Tensor  # distance to the cell border, in pixels


def bond_layout(
    u: torch.Tensor,
    v: torch.Tensor,
    rows: int,
    cols: int,
    row_shift: torch.Tensor,
    cell_px: tuple[float, float],
    corner_px: float = 0.0,
) -> BondLayout:
    """Rectangular cells in rows, each row shifted along the columns by `row_shift[row]` cells (a running bond
    with 0.5 on odd rows, a grid with zeros), `cell_px` `(height, width)` pixels each, with corners rounded to
    `corner_px` pixels. Both indices wrap, so the layout tiles whatever the shifts are."""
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
    return BondLayout(row=row, cell=row * cols + col, x=local_x, y=local_y, edge=edge)


# -------------------------------------------------------------------------------------------------------- maps


def relief_strength(normal_strength: float, width: int) -> float:
    """The `height_to_normal` strength (height units per pixel) of a family's `normal_strength` at `width` pixels.

    `normal_strength` is the relief depth of the full [0, 1] height range in pixels of a 512-pixel-wide texture;
    a wider texture spreads the same shape over more pixels, so its per-pixel strength grows in proportion.
    """
    return float(normal_strength) * width / REFERENCE_WIDTH


def surface_maps(
    basecolor: torch.Tensor,
    height: torch.Tensor,
    roughness: torch.Tensor,
    metalness: torch.Tensor,
    normal_strength: float,
    occlusion: bool = True,
) -> dict[str, torch.Tensor]:
    """The float32 maps of a surface, as every family returns them.

    Args:
        basecolor: Linear colour `[3, H, W]`; the map is its sRGB, clamped to [0, 1].
        height: `[H, W]`, any range; the map is rescaled to [0, 1] (`[1, H, W]`), with its exact normal
            (`height_to_normal` at `relief_strength(normal_strength, W)`, periodic).
        roughness: `[H, W]`; the map is clamped to [0, 1] (`[1, H, W]`).
        metalness: `[H, W]`, 0/1 or bool; the map is `[1, H, W]`.
        normal_strength: Relief depth of the full height range in pixels at 512 px width.
        occlusion: Whether to add `ambient_occlusion`, the `cavity_occlusion` of the height.

    Returns:
        `basecolor`, `normal`, `height`, `roughness`, `metalness` (and `ambient_occlusion`).
    """
    strength = relief_strength(normal_strength, height.shape[-1])
    height = normalize(height.to(torch.float32))
    maps = {
        "basecolor": linear_to_srgb(basecolor.clamp(0.0, 1.0)).to(torch.float32),
        "normal": height_to_normal(height[None, None], strength=strength)[0],
        "height": height[None],
        "roughness": roughness.clamp(0.0, 1.0)[None].to(torch.float32),
        "metalness": metalness.to(torch.float32)[None],
    }
    if occlusion:
        maps["ambient_occlusion"] = cavity_occlusion(height, strength)
    return maps


def cavity_occlusion(height: torch.Tensor, strength: float) -> torch.Tensor:
    """An ambient occlusion `[1, H, W]` in [0, 1] estimated from the cavities of a height `[H, W]` in [0, 1] whose
    normal has `height_to_normal` strength `strength`.

    A pixel is occluded by how far it sits below its blurred neighbourhood, in pixels of depth relative to the blur
    radius (roughly the tangent of the horizon angle); periodic because the blur is.
    """
    sigma = max(1.0, height.shape[-1] / 96)
    depth = (blur(height, sigma) - height).clamp(min=0.0) * strength / sigma
    occlusion = 1.0 / (1.0 + 2.0 * depth)
    return occlusion.clamp(0.0, 1.0)[None]


# -------------------------------------------------------------------------------------------------- declaration


class Canvas(NamedTuple):
    """What a family's body paints on: the texture's size, its coordinates (`periodic_grid`) and the generator."""

    height: int
    width: int
    u: torch.Tensor
    v: torch.Tensor
    generator: torch.Generator


def check_generator(generator: torch.Generator | None) -> torch.Generator:
    """`generator` itself, or a generator seeded with 0 for `None`; anything else is a `ValueError`."""
    if generator is None:
        return torch.Generator().manual_seed(0)
    if not isinstance(generator, torch.Generator):
        raise ValueError(f"`generator` must be a torch.Generator or None, got {type(generator).__name__}.")
    return generator


def normal_strength_param(default: float) -> Param:
    """The `normal_strength` every family declares, with its own default."""
    return Param(
        "normal_strength",
        default,
        Number(0.1, 100.0),
        "Relief depth of the full height range in pixels at 512 px width",
    )


def color_variation_param(default: float, description: str) -> Param:
    """A `color_variation` amount in [0, 1], not sampled."""
    return Param("color_variation", default, UNIT, description)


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


def procedural_family(
    *params: Param, sample_order: tuple[str, ...] | None = None
) -> Callable[[Callable], FamilyFunction]:
    """Makes a family function `(size=512, generator=None, **params) -> maps` from the family's declared parameters
    and its body `(canvas, *, **params) -> maps`.

    The function checks `size`, `generator` and then every parameter in order (`FamilyParams.check`), and calls the
    body with a `Canvas` (the size, the texture coordinates of `periodic_grid` and the generator) and the checked
    values. Its signature and the *Args* of its docstring (the body's docstring is the summary) are derived from the
    declarations, which it keeps as `parameters` (a `FamilyParams`).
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
            generator = check_generator(values.pop("generator"))
            u, v = periodic_grid((height, width))
            return body(Canvas(height, width, u, v, generator), **declared.check(values))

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
                "    The maps (see `chord_pipeline.procedural.families`).",
            ]
        )
        family.__signature__ = signature  # type: ignore[attr-defined]
        family.parameters = declared  # type: ignore[attr-defined]
        return family

    return decorate
