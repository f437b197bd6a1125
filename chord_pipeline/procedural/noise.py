"""Periodic (tileable) noise on the torus.

Every function here is evaluated on texture coordinates `(u, v)`: `u` runs along the columns and `v` down the rows,
one texture period being `[0, 1)` on each axis (see `periodic_grid`). Lattices have an integer number of cells
across that period and their indices are taken modulo that number, so every pattern repeats exactly after one
period: the value at `u = 1` is the value at `u = 0` by construction, whatever the image size (non-square and
non-power-of-two sizes included). Coordinates outside `[0, 1)` (after domain warping, say) simply wrap.

Randomness comes only from the `torch.Generator` passed in: each call draws its lattice tables from it, so the same
seed and the same sequence of calls give identical results.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

import torch

# The Gaussian blur on the torus the families use (periodic by default).
from ..utils.image_ops import gaussian_blur as blur
from ..utils.validation import check_int, check_int_pair, check_number

__all__ = [
    "WorleyCells",
    "aspect_cells",
    "blur",
    "domain_warp",
    "fbm",
    "gradient_noise",
    "normalize",
    "periodic_grid",
    "ridged_fbm",
    "smoothstep",
    "value_noise",
    "worley",
]

Cells = int | tuple[int, int]


# ------------------------------------------------------------------------------------------------------- arguments


def check_size(size: object, name: str = "size", min_size: int = 8) -> tuple[int, int]:
    """Validates an image size given as `int` (square) or `(height, width)` and returns `(height, width)`."""
    return check_int_pair(name, size, min_size, f"an integer >= {min_size} or a (height, width) pair of them")


def _check_cells(cells: object, name: str = "cells") -> tuple[int, int]:
    """`cells` as `(rows, cols)`: lattice cells down the rows and along the columns of one period."""
    return check_int_pair(name, cells, 1, "a positive integer or a (rows, cols) pair of them")


def _check_generator(generator: object) -> torch.Generator:
    if not isinstance(generator, torch.Generator):
        raise ValueError(f"`generator` must be a torch.Generator, got {type(generator).__name__}.")
    return generator


def _check_coordinates(u: object, v: object) -> None:
    for name, value in (("u", u), ("v", v)):
        if not isinstance(value, torch.Tensor) or not value.is_floating_point():
            raise ValueError(f"`{name}` must be a floating-point torch.Tensor, got {type(value).__name__}.")
    if u.shape != v.shape:
        raise ValueError(f"`u` and `v` must have the same shape, got {tuple(u.shape)} and {tuple(v.shape)}.")


# ---------------------------------------------------------------------------------------------------- coordinates


def periodic_grid(
    size: int | tuple[int, int], dtype: torch.dtype = torch.float32
) -> tuple[torch.Tensor, torch.Tensor]:
    """Texture coordinates of every pixel of an image of `size`.

    Args:
        size: `(height, width)` in pixels, or one integer for a square image.
        dtype: Floating dtype of the coordinates.

    Returns:
        `(u, v)`, each `[H, W]`: `u = col / W` along the columns and `v = row / H` down the rows, both in `[0, 1)`,
        so that one period of every lattice spans the image exactly and column `W` would land on column 0.
    """
    height, width = check_size(size, min_size=1)
    v = torch.arange(height, dtype=dtype) / height
    u = torch.arange(width, dtype=dtype) / width
    grid_v, grid_u = torch.meshgrid(v, u, indexing="ij")
    return grid_u, grid_v


def aspect_cells(count: int, size: int | tuple[int, int], multiple: int = 1) -> tuple[int, int]:
    """Lattice cells `(rows, cols)` for `count` cells across the width, with cells as close to square as whole
    numbers allow.

    Args:
        count: Cells along the width.
        size: `(height, width)` of the image (or one integer for a square one).
        multiple: Both counts are rounded to a multiple of this (a pattern that repeats every two rows, such as a
            running bond, needs an even number of rows to wrap around consistently).

    Returns:
        `(rows, cols)`, each at least `multiple`.
    """
    height, width = check_size(size, min_size=1)
    check_int("count", count, 1, expected="a positive integer")
    check_int("multiple", multiple, 1, expected="a positive integer")
    cols = max(multiple, round(count / multiple) * multiple)
    rows = max(multiple, round(count * height / width / multiple) * multiple)
    return rows, cols


# --------------------------------------------------------------------------------------------------------- helpers


def smoothstep(edge0: float | torch.Tensor, edge1: float | torch.Tensor, x: torch.Tensor) -> torch.Tensor:
    """Hermite step from 0 at `edge0` to 1 at `edge1` (`edge1 < edge0` gives the falling step)."""
    t = ((x - edge0) / (edge1 - edge0)).clamp(0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def normalize(x: torch.Tensor) -> torch.Tensor:
    """Rescales `x` to span [0, 1] (a constant input gives 0)."""
    low, high = x.amin(), x.amax()
    return (x - low) / (high - low).clamp(min=1e-12)


def _fade(t: torch.Tensor) -> torch.Tensor:
    # Perlin's quintic: zero first and second derivatives at the lattice points, so octaves show no creases.
    return t * t * t * (t * (t * 6.0 - 15.0) + 10.0)


def _lattice(u: torch.Tensor, v: torch.Tensor, rows: int, cols: int, generator: torch.Generator):
    """Integer lattice corners (wrapped) and fractional position of every sample.

    The lattice is offset by a random fraction of a cell: the octaves of an fBm all have lattice lines through
    u = 0 and v = 0 otherwise, where Perlin noise is pinned to zero at every lattice point and value noise has zero
    slope across the line, which would make the wrap-around statistically unlike the rest of the texture.
    """
    offset = torch.rand(2, generator=generator, dtype=torch.float64).tolist()
    x, y = u * cols + offset[0], v * rows + offset[1]
    x0, y0 = torch.floor(x), torch.floor(y)
    fx, fy = x - x0, y - y0
    # `%` on integer tensors is a floor modulo (non-negative for a positive divisor), so warped negative
    # coordinates wrap correctly.
    i0 = x0.long() % cols
    j0 = y0.long() % rows
    return i0, (i0 + 1) % cols, j0, (j0 + 1) % rows, fx, fy


def _lattice_noise(
    u: torch.Tensor,
    v: torch.Tensor,
    cells: Cells,
    generator: torch.Generator,
    draw_table: Callable[[int, torch.Generator, torch.dtype], torch.Tensor],
    corner: Callable[[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor], torch.Tensor],
) -> torch.Tensor:
    """Noise on a wrapping `cells` lattice: `draw_table(rows * cols, generator, u.dtype)` draws a random table (one
    entry per lattice point), `corner(table, k, dx, dy)` is the contribution of lattice point `k` (`row * cols +
    col`) at offset `(dx, dy)` from it, and the four contributions around every sample are blended with the quintic
    fade."""
    _check_coordinates(u, v)
    rows, cols = _check_cells(cells)
    table = draw_table(rows * cols, _check_generator(generator), u.dtype)
    i0, i1, j0, j1, fx, fy = _lattice(u, v, rows, cols, generator)
    row0, row1 = j0 * cols, j1 * cols
    sx, sy = _fade(fx), _fade(fy)
    fx1, fy1 = fx - 1.0, fy - 1.0
    top = torch.lerp(corner(table, row0 + i0, fx, fy), corner(table, row0 + i1, fx1, fy), sx)
    bottom = torch.lerp(corner(table, row1 + i0, fx, fy1), corner(table, row1 + i1, fx1, fy1), sx)
    return torch.lerp(top, bottom, sy)


def _unit_gradients(count: int, generator: torch.Generator, dtype: torch.dtype) -> torch.Tensor:
    """`count` random unit gradients, stored as complex numbers: one gather fetches both components (the gathers
    dominate the cost of gradient noise)."""
    angles = torch.rand(count, generator=generator, dtype=torch.float64) * (2 * math.pi)
    complex_dtype = torch.complex64 if dtype != torch.float64 else torch.complex128
    return torch.polar(torch.ones_like(angles), angles).to(complex_dtype)


def _gradient_corner(gradients: torch.Tensor, k: torch.Tensor, dx: torch.Tensor, dy: torch.Tensor) -> torch.Tensor:
    gradient = gradients[k]
    return gradient.real * dx + gradient.imag * dy


def _uniform_values(count: int, generator: torch.Generator, dtype: torch.dtype) -> torch.Tensor:
    return torch.rand(count, generator=generator).to(dtype)


def _value_corner(values: torch.Tensor, k: torch.Tensor, dx: torch.Tensor, dy: torch.Tensor) -> torch.Tensor:
    return values[k]


# ------------------------------------------------------------------------------------------------------- noise


def gradient_noise(u: torch.Tensor, v: torch.Tensor, cells: Cells, generator: torch.Generator) -> torch.Tensor:
    """Periodic gradient (Perlin) noise: random unit gradients on a `cells` lattice that wraps around.

    Args:
        u: Column coordinates (one period is `[0, 1)`), any shape.
        v: Row coordinates, same shape as `u`.
        cells: Lattice cells per period, `(rows, cols)` or one integer for both.
        generator: Source of the random gradients.

    Returns:
        Noise of the shape of `u`, in about [-1, 1].
    """
    # 2D Perlin noise with unit gradients peaks at sqrt(1/2); scale it to about [-1, 1].
    return math.sqrt(2.0) * _lattice_noise(u, v, cells, generator, _unit_gradients, _gradient_corner)


def value_noise(u: torch.Tensor, v: torch.Tensor, cells: Cells, generator: torch.Generator) -> torch.Tensor:
    """Periodic value noise: uniform random values on a wrapping `cells` lattice, smoothly interpolated.

    Args:
        u: Column coordinates (one period is `[0, 1)`), any shape.
        v: Row coordinates, same shape as `u`.
        cells: Lattice cells per period, `(rows, cols)` or one integer for both.
        generator: Source of the random values.

    Returns:
        Noise of the shape of `u`, in [0, 1].
    """
    return _lattice_noise(u, v, cells, generator, _uniform_values, _value_corner)


def _octave_sum(
    u: torch.Tensor,
    cells: Cells,
    octaves: int,
    gain: float,
    lacunarity: int,
    weighted_layer: Callable[[tuple[int, int], float], torch.Tensor],
) -> torch.Tensor:
    """The sum over the octaves of `weighted_layer(octave_cells, amplitude)`, the amplitude starting at 1 and
    multiplied by `gain` from one octave to the next, each octave with `lacunarity` times more cells, normalised by
    the total amplitude."""
    check_number("gain", gain, 0.0, 1.0, exclusive_minimum=True, expected="a number in (0, 1]")
    cells = _check_cells(cells)
    check_int("octaves", octaves, 1, expected="a positive integer")
    # An integer lacunarity keeps every octave's lattice periodic over the same texture period.
    check_int("lacunarity", lacunarity, 2, expected="an integer >= 2")
    total = torch.zeros_like(u)
    amplitude, norm = 1.0, 0.0
    for octave in range(octaves):
        total = total + weighted_layer((cells[0] * lacunarity**octave, cells[1] * lacunarity**octave), amplitude)
        norm += amplitude
        amplitude *= gain
    return total / norm


def fbm(
    u: torch.Tensor,
    v: torch.Tensor,
    cells: Cells,
    generator: torch.Generator,
    octaves: int = 5,
    gain: float = 0.5,
    lacunarity: int = 2,
    kind: str = "gradient",
) -> torch.Tensor:
    """Fractional Brownian motion: a sum of periodic noise octaves, each with `lacunarity` times more cells.

    Args:
        u: Column coordinates (one period is `[0, 1)`), any shape.
        v: Row coordinates, same shape as `u`.
        cells: Cells of the first (coarsest) octave, `(rows, cols)` or one integer.
        generator: Source of randomness (each octave draws its own lattice).
        octaves: Number of octaves.
        gain: Amplitude ratio between successive octaves.
        lacunarity: Integer cell-count ratio between successive octaves (2 doubles the frequency).
        kind: `"gradient"` (Perlin) or `"value"` noise.

    Returns:
        Noise of the shape of `u`, normalised by the total amplitude: in about [-1, 1], zero mean.
    """
    if kind not in ("gradient", "value"):
        raise ValueError(f"`kind` must be 'gradient' or 'value', got {kind!r}.")

    def layer(octave_cells: tuple[int, int], amplitude: float) -> torch.Tensor:
        if kind == "gradient":
            return amplitude * gradient_noise(u, v, octave_cells, generator)
        return amplitude * (2.0 * value_noise(u, v, octave_cells, generator) - 1.0)

    return _octave_sum(u, cells, octaves, gain, lacunarity, layer)


def ridged_fbm(
    u: torch.Tensor,
    v: torch.Tensor,
    cells: Cells,
    generator: torch.Generator,
    octaves: int = 5,
    gain: float = 0.5,
    lacunarity: int = 2,
) -> torch.Tensor:
    """Ridged multifractal-style noise: octaves of `(1 - |gradient noise|)^2`, sharp crests along the noise's zero
    lines (rock ridges, bark fibres, leather creases).

    Args:
        u: Column coordinates (one period is `[0, 1)`), any shape.
        v: Row coordinates, same shape as `u`.
        cells: Cells of the first octave, `(rows, cols)` or one integer.
        generator: Source of randomness.
        octaves: Number of octaves.
        gain: Amplitude ratio between successive octaves.
        lacunarity: Integer cell-count ratio between successive octaves.

    Returns:
        Noise of the shape of `u`, in [0, 1] (1 on the crests).
    """

    def layer(octave_cells: tuple[int, int], amplitude: float) -> torch.Tensor:
        crest = 1.0 - gradient_noise(u, v, octave_cells, generator).abs().clamp(max=1.0)
        return amplitude * crest * crest

    return _octave_sum(u, cells, octaves, gain, lacunarity, layer)


def domain_warp(
    u: torch.Tensor,
    v: torch.Tensor,
    generator: torch.Generator,
    amount: float | tuple[float, float] = 0.05,
    cells: Cells = 4,
    octaves: int = 3,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Displaces coordinates by periodic fBm, so that whatever is evaluated on them is distorted but still tiles.

    Args:
        u: Column coordinates, any shape.
        v: Row coordinates, same shape as `u`.
        generator: Source of randomness.
        amount: Largest typical displacement in texture periods, one value or `(along v, along u)`.
        cells: Cells of the displacement noise's first octave.
        octaves: Octaves of the displacement noise.

    Returns:
        The displaced `(u, v)`. The displacement is a periodic function of `(u, v)`, so a periodic function of the
        displaced coordinates is periodic in the original ones.
    """
    amount_v, amount_u = (amount, amount) if isinstance(amount, (int, float)) else amount
    du = fbm(u, v, cells, generator, octaves=octaves)
    dv = fbm(u, v, cells, generator, octaves=octaves)
    return u + amount_u * du, v + amount_v * dv


# ---------------------------------------------------------------------------------------------------- cellular


class WorleyCells(NamedTuple):
    """The result of `worley`; distances are in units of one cell's width.

    Attributes:
        f1: Distance to the nearest feature point.
        f2: Distance to the second nearest feature point.
        edge: Distance to the border of the nearest point's Voronoi cell (0 on the border).
        cell_id: Index (`row * cols + col`, wrapped) of the nearest point's cell, `int64`; use it to look up
            per-cell random values.
        dx: Column offset from the sample to its nearest point.
        dy: Row offset from the sample to its nearest point.
    """

    f1: torch.Tensor
    f2: torch.Tensor
    edge: torch.Tensor
    cell_id: torch.Tensor
    dx: torch.Tensor
    dy: torch.Tensor


def worley(
    u: torch.Tensor,
    v: torch.Tensor,
    cells: Cells,
    generator: torch.Generator,
    jitter: float = 1.0,
    stagger: float = 0.0,
    aspect: float = 1.0,
    phase: tuple[float, float] | None = None,
) -> WorleyCells:
    """Periodic Worley (cellular) noise: one feature point per cell of a wrapping lattice.

    Candidate points come from the cells around each sample with their *unwrapped* positions (cell index plus
    offset) and their random jitter looked up at the wrapped index, so distances across the wrap-around are right
    by construction.

    Args:
        u: Column coordinates (one period is `[0, 1)`), any shape.
        v: Row coordinates, same shape as `u`.
        cells: Lattice cells per period, `(rows, cols)` or one integer.
        generator: Source of the feature points.
        jitter: How far points stray from their cell centre, in [0, 1]: each lies within `jitter / 2` cells of it
            along each axis (0: a regular lattice).
        stagger: Column shift of every odd row, in cells (0.5 with `jitter=0` gives a hexagonal lattice); needs an
            even number of rows when non-zero, so that the rows' parity wraps around consistently.
        aspect: Height of a cell over its width in pixels (`(H / rows) / (W / cols)`), so that distances are
            Euclidean in the image rather than in lattice units.
        phase: Where the lattice sits, as `(along u, along v)` fractions of a cell: the centre of cell `(0, 0)` is
            at `u = phase[0] / cols`, `v = phase[1] / rows`. `None` draws it from `generator`, so that the lattice
            lines, around which the cell borders crowd when the jitter is small, fall nowhere in particular (in
            particular not systematically on the wrap-around, nor on the same pixel column in every cell).

    Returns:
        A `WorleyCells` of tensors shaped like `u`.
    """
    _check_coordinates(u, v)
    rows, cols = _check_cells(cells)
    check_number("jitter", jitter, 0.0, 1.0, expected="a number in [0, 1]")
    check_number("stagger", stagger, 0.0, 1.0, exclusive_maximum=True, expected="a number in [0, 1)")
    if stagger and rows % 2:
        raise ValueError(f"`cells` must have an even number of rows when `stagger` is non-zero, got {rows}.")
    check_number("aspect", aspect, 0.0, exclusive_minimum=True, expected="a positive number")
    if phase is None:
        phase = tuple(torch.rand(2, generator=_check_generator(generator), dtype=torch.float64).tolist())
    elif not (
        isinstance(phase, (tuple, list))
        and len(phase) == 2
        and all(isinstance(p, (int, float)) and math.isfinite(p) for p in phase)
    ):
        raise ValueError(f"`phase` must be None or a pair of finite numbers, got {phase!r}.")
    offsets = torch.rand(2, rows * cols, generator=_check_generator(generator)).to(u.dtype) - 0.5
    # Feature point of cell (i, j) sits at lattice position (i + 0.5, j + 0.5) + jitter, so shifting the samples by
    # half a cell minus the phase puts cell centres at (i + phase_u) / cols.
    x, y = u * cols + 0.5 - phase[0], v * rows + 0.5 - phase[1]
    row0 = torch.floor(y)
    # A strongly jittered point can be nearest from two cells away (and the border of the nearest cell depends on
    # that cell's own neighbours), so above a jitter of 0.75 the search covers 5 x 5 cells instead of 3 x 3 (about
    # four times slower); up to 0.75 the 3 x 3 search is exact in practice.
    reach = 1 if jitter <= 0.75 else 2
    # With cells taller than wide a point several columns away can be nearer than the one in the next row (and the
    # other way round), so the search widens along the short side of the cell.
    reach_x = reach * max(1, math.ceil(aspect - 1e-6))
    reach_y = reach * max(1, math.ceil(1.0 / aspect - 1e-6))
    candidates = []
    for dj in range(-reach_y, reach_y + 1):
        row = row0 + dj
        row_index = row.long() % rows
        shift = stagger * (row_index % 2).to(u.dtype)
        col0 = torch.floor(x - shift)
        for di in range(-reach_x, reach_x + 1):
            col = col0 + di
            k = row_index * cols + col.long() % cols
            cand_x = col + shift + 0.5 + jitter * offsets[0, k] - x
            cand_y = (row + 0.5 + jitter * offsets[1, k] - y) * aspect
            candidates.append((cand_x, cand_y, k))
    # Streaming minima over the candidates (rather than a sort of all of them) keep memory and time small.
    inf = torch.full_like(x, math.inf)
    nearest2, second2 = inf, inf
    ax, ay, cell_id = torch.zeros_like(x), torch.zeros_like(x), torch.zeros_like(row0, dtype=torch.long)
    for cand_x, cand_y, k in candidates:
        dist2 = cand_x * cand_x + cand_y * cand_y
        closer = dist2 < nearest2
        second2 = torch.where(closer, nearest2, torch.minimum(second2, dist2))
        nearest2 = torch.where(closer, dist2, nearest2)
        ax, ay = torch.where(closer, cand_x, ax), torch.where(closer, cand_y, ay)
        cell_id = torch.where(closer, k, cell_id)
    # Distance to the bisector between the nearest point a and another point b, seen from the sample at the
    # origin: (|b|^2 - |a|^2) / (2 |b - a|). The nearest cell is the intersection of these half-planes, so the
    # smallest such distance is the exact distance to its border.
    edge = inf
    for cand_x, cand_y, _ in candidates:
        separation = torch.sqrt((cand_x - ax) ** 2 + (cand_y - ay) ** 2)
        bisector = (cand_x * cand_x + cand_y * cand_y - nearest2) / (2.0 * separation.clamp(min=1e-12))
        edge = torch.minimum(edge, torch.where(separation > 1e-9, bisector, inf))
    return WorleyCells(f1=torch.sqrt(nearest2), f2=torch.sqrt(second2), edge=edge, cell_id=cell_id, dx=ax, dy=ay)
