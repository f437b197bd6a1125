"""Ambient occlusion of a height field: horizon-based ambient occlusion (HBAO), computed, not learned.

Method. Horizon-based ambient occlusion (Bavoil, Sainz and Dimitrov, "Image-space horizon-based ambient occlusion",
SIGGRAPH 2008 talks), applied to a height field instead of a depth buffer. From each pixel the height is marched
outward in `directions` azimuths; in each azimuth the horizon is the highest elevation angle seen so far, starting
from the local tangent plane. Whenever a sample rises above the current horizon, the rise of the horizon's sine,
weighted by the falloff `W(r) = 1 - (r / radius)^2` of the sample's distance `r`, is added to that azimuth's
occlusion (the incremental form of HBAO's `1 - 1/(2 pi) * integral of (sin h(phi) - sin t(phi)) W dphi`). A plane,
tilted or not, is never occluded (its samples lie on its tangent), a peak is unoccluded, a pit or a groove is dark.

Units. The height must be in pixel units (one unit of height is one pixel width), so that the angles are the
surface's real slopes: integrate strength-1 normals with `normal_to_height(..., normalize=False)`, not the [0, 1]
normalised height, whose scale is arbitrary.

Cost. Samples sit at integer pixel offsets at distances 1, 2, 4, ... below `radius` (fine detail and wide cavities
at a logarithmic cost), read from one padded copy of the height, a strip of rows at a time so that the working
buffers stay in cache (README, Performance, has the cost of the default 8 directions x 6 distances at 1024 x 1024).

Borders. `periodic=True` wraps around (the occlusion of a tileable height tiles exactly); `periodic=False` mirrors
the height about its borders (the even extension that `normal_to_height(mode="mirror")` assumes), so the border is
neither a wall nor a cliff.
"""

from __future__ import annotations

import math

import torch

from ..utils.validation import check_bool, check_image_tensor, check_int, check_number

__all__ = [
    "DEFAULT_AMBIENT_OCCLUSION_STRENGTH",
    "DEFAULT_OCCLUSION_DIRECTIONS",
    "DEFAULT_OCCLUSION_RADIUS_FRACTION",
    "ambient_occlusion",
    "default_radius",
    "horizon_offsets",
    "horizon_occlusion",
]

# Exponent applied to the visibility: 1 is plain HBAO, larger darkens, 0 is no occlusion at all.
DEFAULT_AMBIENT_OCCLUSION_STRENGTH = 1.0
# Marching directions: the axes and the diagonals, where integer pixel offsets lie exactly on the ray.
DEFAULT_OCCLUSION_DIRECTIONS = 8
# Default radius of influence as a fraction of the map's shorter edge (64 pixels at 1024), so that a texture's
# occlusion reads the same features whatever resolution it is processed at.
DEFAULT_OCCLUSION_RADIUS_FRACTION = 1.0 / 16.0
# Pixels per strip of rows processed at once (per image of the batch): 64 rows of a 1024-wide map, whose few
# working buffers stay in a CPU core's cache.
STRIP_PIXELS = 64 * 1024


def _check_directions(directions: object) -> int:
    directions = check_int("directions", directions, 2, expected="an even integer >= 2")
    if directions % 2:
        raise ValueError(f"`directions` must be an even integer >= 2, got {directions!r}.")
    return directions


def default_radius(height: int, width: int) -> float:
    """The default radius of influence in pixels for a `height x width` map: `DEFAULT_OCCLUSION_RADIUS_FRACTION` of
    the shorter edge, at least 2 (one sample at distance 1)."""
    return max(2.0, DEFAULT_OCCLUSION_RADIUS_FRACTION * min(height, width))


def horizon_offsets(
    radius: float, directions: int, max_offset: int
) -> list[tuple[float, float, list[tuple[int, int]]]]:
    """Where the horizon search samples: per direction, its unit vector and its integer pixel offsets.

    Direction `i` has the azimuth `2 pi i / directions`, measured from the +column axis towards +row. Its samples
    are at distances 1, 2, 4, ... strictly below `radius`, each rounded to the nearest pixel offset (so the distance
    used for a sample is that of its rounded offset); offsets that round to zero, repeat, or exceed `max_offset` along
    an axis are dropped.

    Args:
        radius: Radius of influence in pixels, > 1.
        directions: Number of azimuths, even (each direction's opposite is marched as well).
        max_offset: Largest offset allowed along either axis (the padding available around the map).

    Returns:
        A list of `(d_row, d_col, offsets)`, one per direction: the unit direction and its `(row, col)` offsets in
        order of increasing distance.
    """
    radius = check_number("radius", radius, 1.0, exclusive_minimum=True)
    directions = _check_directions(directions)
    distances = [2.0**k for k in range(math.ceil(math.log2(radius)))]
    plan = []
    for index in range(directions):
        angle = 2.0 * math.pi * index / directions
        d_row, d_col = math.sin(angle), math.cos(angle)
        offsets: list[tuple[int, int]] = []
        for distance in distances:
            offset = (round(distance * d_row), round(distance * d_col))
            if offset != (0, 0) and offset not in offsets and max(abs(offset[0]), abs(offset[1])) <= max_offset:
                offsets.append(offset)
        plan.append((d_row, d_col, offsets))
    return plan


def _extend(height: torch.Tensor, pad: int, periodic: bool) -> torch.Tensor:
    """`height` `[B, 1, H, W]` extended by `pad <= min(H, W)` pixels on every side: wrapped around, or mirrored about
    its borders (half-sample symmetric: the border pixel is repeated, the even extension of the height solver)."""
    if pad == 0:
        return height
    for dim in (-1, -2):
        size = height.shape[dim]
        head, tail = height.narrow(dim, 0, pad), height.narrow(dim, size - pad, pad)
        if periodic:
            height = torch.cat([tail, height, head], dim=dim)
        else:
            height = torch.cat([head.flip(dim), height, tail.flip(dim)], dim=dim)
    return height


def horizon_occlusion(
    height: torch.Tensor,
    radius: float | None = None,
    directions: int = DEFAULT_OCCLUSION_DIRECTIONS,
    periodic: bool = True,
) -> torch.Tensor:
    """The occluded fraction of the sky above each pixel of a height field, by horizon-based AO (Bavoil et al. 2008).

    Per direction, the horizon starts at the tangent plane (the slope along the direction, from central differences)
    and each sample at distance `r` that rises above it adds `W(r) * (sin(new horizon) - sin(old horizon))` with
    `W(r) = 1 - (r / radius)^2`; the occlusion is the mean over the directions. The directions come in opposite
    pairs, whose tangent elevations cancel, so the mean lies in [0, 1].

    Args:
        height: Height `[B, 1, H, W]` in pixel units (larger = closer to the viewer), `H, W >= 2`.
        radius: Radius of influence in pixels, > 1; by default `DEFAULT_OCCLUSION_RADIUS_FRACTION` of the shorter
            edge (at least 2).
        directions: Number of marching azimuths, even.
        periodic: Wrap around the borders (tileable heights) or mirror the height about them.

    Returns:
        Occlusion `[B, 1, H, W]` in [0, 1] (0 = open sky), in the dtype and on the device of `height`; no gradient
        flows through it.
    """
    check_image_tensor("height", height, channels=1, value_range=None, min_size=2)
    check_bool("periodic", periodic)
    height = height.detach()  # the march writes into preallocated buffers, which autograd cannot follow
    rows, cols = height.shape[-2:]
    if radius is None:
        radius = default_radius(rows, cols)
    plan = horizon_offsets(radius, directions, max_offset=min(rows, cols))
    pad = max([1] + [max(abs(r), abs(c)) for _, _, offsets in plan for r, c in offsets])
    extended = _extend(height, pad, periodic)
    # Strips of rows keep the working buffers in the CPU's cache (the march is memory-bound, not arithmetic-bound).
    strip = max(1, STRIP_PIXELS // cols)
    occlusion = torch.cat(
        [
            _strip_occlusion(extended, pad, start, min(start + strip, rows), cols, plan, radius)
            for start in range(0, rows, strip)
        ],
        dim=-2,
    )
    return (occlusion / len(plan)).clamp(0.0, 1.0)


def _strip_occlusion(
    extended: torch.Tensor,
    pad: int,
    start: int,
    stop: int,
    cols: int,
    plan: list[tuple[float, float, list[tuple[int, int]]]],
    radius: float,
) -> torch.Tensor:
    """The summed occlusion of all directions for rows `start:stop` of the map that `extended` pads by `pad`."""

    def shifted(d_row: int, d_col: int) -> torch.Tensor:
        return extended[..., pad + start + d_row : pad + stop + d_row, pad + d_col : pad + d_col + cols]

    height = shifted(0, 0)
    slope_row = (shifted(1, 0) - shifted(-1, 0)) / 2.0
    slope_col = (shifted(0, 1) - shifted(0, -1)) / 2.0
    occlusion = torch.zeros_like(height)
    horizon, rise, elevation = torch.empty_like(height), torch.empty_like(height), torch.empty_like(height)
    for d_row, d_col, offsets in plan:
        if not offsets:
            continue
        # The horizon's sine starts at the tangent plane's elevation along the direction.
        torch.add(d_row * slope_row, slope_col, alpha=d_col, out=horizon)
        horizon.mul_(torch.rsqrt(1.0 + horizon * horizon))
        weights = [max(0.0, 1.0 - (row**2 + col**2) / radius**2) for row, col in offsets]  # W(r), HBAO falloff
        # sum_k w_k (h_k - h_(k-1)) = sum_k (w_k - w_(k+1)) h_k - w_1 h_0 (with w_(K+1) = 0): one add per sample.
        occlusion.sub_(horizon, alpha=weights[0])
        for (offset_row, offset_col), weight, next_weight in zip(offsets, weights, [*weights[1:], 0.0], strict=True):
            torch.sub(shifted(offset_row, offset_col), height, out=rise)
            torch.mul(rise, rise, out=elevation)
            elevation.add_(float(offset_row**2 + offset_col**2)).rsqrt_().mul_(rise)  # sine of the sample's elevation
            torch.maximum(horizon, elevation, out=horizon)
            occlusion.add_(horizon, alpha=weight - next_weight)
    return occlusion


def ambient_occlusion(
    height: torch.Tensor,
    strength: float = DEFAULT_AMBIENT_OCCLUSION_STRENGTH,
    radius: float | None = None,
    directions: int = DEFAULT_OCCLUSION_DIRECTIONS,
    periodic: bool = True,
) -> torch.Tensor:
    """Ambient occlusion map of a height field: `(1 - horizon_occlusion(height)) ** strength`.

    Computed from the geometry by horizon-based ambient occlusion (Bavoil, Sainz and Dimitrov 2008; see the module
    docstring), not estimated by a network. Cavities are dark, peaks and planes (tilted ones included) stay white.

    Args:
        height: Height `[B, 1, H, W]` in pixel units (integrate strength-1 normals with
            `normal_to_height(..., normalize=False)`), `H, W >= 2`.
        strength: Exponent on the visibility, finite and >= 0: 0 gives an all-white map, 1 plain HBAO, larger
            values darker cavities. Darkening is monotone in `strength`.
        radius: Radius of influence in pixels, > 1; by default 1/16 of the shorter edge (at least 2).
        directions: Number of marching azimuths, even; 8 (the axes and diagonals) by default.
        periodic: `True` wraps around the borders, so the map tiles when the height does; `False` mirrors the
            height about them.

    Returns:
        Ambient occlusion `[B, 1, H, W]` in [0, 1], 1 = unoccluded, in the dtype and on the device of `height`.
    """
    strength = check_number("strength", strength, 0.0)
    visibility = 1.0 - horizon_occlusion(height, radius=radius, directions=directions, periodic=periodic)
    return visibility.pow(strength)
