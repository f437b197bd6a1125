"""Whether an image tiles, and making a photo tileable.

- `tileability(image)` is the image's own seam score (`chord_pipeline.materials.preview.seam_score`): the step across
  its wrap-around edges relative to the steps right beside them. A tileable texture scores about 1; a photo or a
  crop that does not tile scores well above. `is_tileable` compares it with `TILEABLE_THRESHOLD`.
- `make_tileable(image)` turns a photo that does not tile into a seamless texture of the same size, scale and look,
  without weights: the strips along its borders are replaced by its centre (its half-shifted copy, continuous
  there), the detail joined along minimum-error cuts (image quilting), the light over a wide smooth ramp.
- `decide_tiling(image, tileable, make_tileable)` is what an estimate does with its input: judge whether it tiles
  (measured, or as the caller says) and make it tileable when asked.

References:
    A. A. Efros and W. T. Freeman, "Image quilting for texture synthesis and transfer", SIGGRAPH 2001 (the
    minimum-error boundary cut by dynamic programming).
    P. J. Burt and E. H. Adelson, "A multiresolution spline with application to image mosaics", ACM Transactions on
    Graphics 2(4), 1983 (low frequencies blended over a wide transition, detail over a narrow one).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal, TypeVar

import numpy as np
import PIL.Image
import torch

from ..utils.image_ops import gaussian_blur, resize, to_image_tensor, to_pil_images
from ..utils.validation import check_image_tensor, check_number
from .preview import seam_score

__all__ = [
    "MAKE_TILEABLE_MIN_SIZE",
    "TILEABLE_CHOICES",
    "TILEABLE_THRESHOLD",
    "TilingDecision",
    "check_tileable_setting",
    "decide_tiling",
    "is_tileable",
    "make_tileable",
    "min_error_path",
    "tileability",
]

# The seam score at and above which an image is judged not to tile, from `tileability` measured on textures that
# tile and on photos and crops that do not (tests/test_tiling.py checks the clear cases):
# - tiling: the example textures (fabric, stone, wood) 0.91-1.05 at their 1024 px, 0.95-1.66 resampled periodically
#   to 64-512 px (up to 2.2 resampled ordinarily, 2.5 re-encoded as small JPEGs); the basecolors of the periodic
#   procedural materials 0.24-1.33, their renderings under Chord's light 0.28-2.10 (median 1.05);
# - not tiling: crops of the example textures 1.9-6.7 (median 3.7; two of 60 below 2, at 64 and 512 px), the metal
#   and aerial photos and their crops 2.9-8.1, at 64-1024 px.
# The renderings of the glossy procedural metals (1.5-11.6) really do not tile: the perspective camera centres their
# highlight. Crops of fine regular patterns (woven fabric, leather, planks) often score below 1.5: the score sees the
# step across the border, not the pattern's phase.
TILEABLE_THRESHOLD: float = 2.0
# How a caller says whether its input tiles: measure it, or take its word.
TILEABLE_CHOICES: tuple[object, ...] = ("auto", True, False)
# `make_tileable` needs this many pixels on each side (a band and a cut on each border).
MAKE_TILEABLE_MIN_SIZE: int = 32
# `make_tileable`'s defaults: how far into the image its cuts may reach, the scale separating light from detail (both
# as fractions of each side) and the blend across the cuts (pixels).
DEFAULT_BAND: float = 0.125
DEFAULT_DETAIL_SCALE: float = 0.25
DEFAULT_FEATHER: float = 1.0

ImageLike = TypeVar("ImageLike", PIL.Image.Image, torch.Tensor)


# ------------------------------------------------------------------------------------------------ measuring


def _single_image(image: PIL.Image.Image | torch.Tensor, name: str = "image") -> torch.Tensor:
    """A PIL image or a `[C, H, W]` / `[1, C, H, W]` tensor in [0, 1] -> `[1, C, H, W]` float32."""
    if isinstance(image, PIL.Image.Image):
        return to_image_tensor(image, name)
    if not isinstance(image, torch.Tensor):
        raise ValueError(f"`{name}` must be a PIL image or a torch.Tensor, got {type(image).__name__}.")
    batch = image[None] if image.ndim == 3 else image
    if batch.ndim == 4 and batch.shape[0] != 1:
        raise ValueError(f"`{name}` must be a single image, got a batch of {batch.shape[0]}; use seam_score.")
    return check_image_tensor(name, batch, min_size=6)


def tileability(image: PIL.Image.Image | torch.Tensor) -> float:
    """The seam score of one image (`seam_score`): about 1 when it tiles, well above when its borders do not meet.

    Args:
        image: A PIL image or a `[C, H, W]` / `[1, C, H, W]` tensor in [0, 1], at least 6x6 pixels.
    """
    return float(seam_score(_single_image(image).float())[0])


def _check_threshold(threshold: object) -> float:
    return check_number("threshold", threshold, 0.0, exclusive_minimum=True, expected="a positive number")


def is_tileable(image: PIL.Image.Image | torch.Tensor, threshold: float = TILEABLE_THRESHOLD) -> bool:
    """Whether one image tiles: its `tileability` is below `threshold` (default `TILEABLE_THRESHOLD`)."""
    threshold = _check_threshold(threshold)
    return tileability(image) < threshold


# ------------------------------------------------------------------------------------------------ the parts


# The light is computed at the resolution where its Gaussian is this many pixels wide.
_LIGHT_SIGMA_PIXELS = 4
# How far from the best open cut's first offset a closed cut may start (its search is this many times wider).
_CLOSED_START_WINDOW = 4


def _cut_tables(cost: np.ndarray, starts: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """The dynamic programme of `min_error_path` on `N` tables `cost` `[N, L, K]` at once: `acc[n, s, k]`, the
    cheapest path to offset `k` at the last step from start `starts[n, s]` (`starts=None`: from any start, one
    row), and `moves[step, n, s, k]` in {-1, 0, 1}, the offset change that reached `k` at `step`."""
    tables, steps, width = cost.shape
    if starts is None:
        acc = cost[:, None, 0].copy()
    else:
        acc = np.full((tables, starts.shape[1], width), np.inf)
        table, row = np.indices(starts.shape)
        acc[table, row, starts] = cost[table, 0, starts]
    moves = np.zeros((steps, *acc.shape), dtype=np.int8)
    padded = np.full((*acc.shape[:2], width + 2), np.inf)
    for step in range(1, steps):
        padded[..., 1:-1] = acc
        # From k - 1, k or k + 1 at the previous step; ties stay put, then prefer k - 1.
        from_left = padded[..., :-2] < acc
        best = np.where(from_left, padded[..., :-2], acc)
        from_right = padded[..., 2:] < best
        best = np.where(from_right, padded[..., 2:], best)
        moves[step] = np.where(from_right, 1, -from_left.astype(np.int8))
        acc = best + cost[:, step, None]
    return acc, moves


def _trace(moves: np.ndarray, start: np.ndarray, offset: np.ndarray) -> np.ndarray:
    """The paths `[N, L]` ending at `offset` `[N]`, from the `moves` of start rows `start` `[N]`."""
    tables = np.arange(moves.shape[1])
    path = np.empty((moves.shape[1], moves.shape[0]), dtype=np.int64)
    offset = offset.astype(np.int64)
    for step in range(moves.shape[0] - 1, -1, -1):
        path[:, step] = offset
        offset = offset + moves[step, tables, start, offset]
    return path


def min_error_path(cost: np.ndarray, closed: bool = False) -> np.ndarray:
    """The minimum-cost path through `cost` `[L, K]` (or through each of `[N, L, K]`), one offset in `[0, K)` per
    step, moving at most one offset between consecutive steps (the boundary cut of image quilting, by dynamic
    programming).

    Args:
        cost: Non-negative, finite cost of each (step, offset).
        closed: The path is a loop: its last offset is also at most one from its first (for a cut around an image
            that already wraps in the direction of the path). The cheapest loop among those that start within
            four offsets of the cheapest open path's start.

    Returns:
        `np.ndarray` `[L]` (or `[N, L]`) of int offsets.
    """
    cost = np.asarray(cost, dtype=np.float64)
    if cost.ndim not in (2, 3) or min(cost.shape) < 1 or not np.isfinite(cost).all() or (cost < 0).any():
        raise ValueError(
            f"`cost` must be a non-empty [L, K] or [N, L, K] array of non-negative finite values, got {cost.shape}."
        )
    tables = cost if cost.ndim == 3 else cost[None]
    width = tables.shape[-1]
    acc, moves = _cut_tables(tables, None)
    paths = _trace(moves, np.zeros(len(tables), dtype=np.int64), acc[:, 0].argmin(axis=-1))
    if closed:
        window = np.arange(-_CLOSED_START_WINDOW, _CLOSED_START_WINDOW + 1)
        starts = np.clip(paths[:, :1] + window, 0, width - 1)  # [N, S] (repeats at the edges are harmless)
        acc, moves = _cut_tables(tables, starts)
        acc[np.abs(np.arange(width) - starts[..., None]) > 1] = np.inf  # the loop must close
        start, offset = np.unravel_index(acc.reshape(len(tables), -1).argmin(axis=-1), acc.shape[1:])
        paths = _trace(moves, start, offset)
    return paths if cost.ndim == 3 else paths[0]


def _border_band(detail: torch.Tensor, shifted: torch.Tensor, band: int, margin: int, closed: bool) -> torch.Tensor:
    """The mask `[H, W]` (1 = take `shifted`) of a band around the left/right border of `detail` `[C, H, W]`,
    bounded by minimum-error cuts between the image and `shifted`, its copy shifted by half its width.

    The band holds the wrap-around edge with `margin` columns to spare on each side; each of its two cuts runs top
    to bottom through `band - margin` columns where the image and its copy differ least.
    """
    width = detail.shape[-1]
    error = ((detail - shifted) ** 2).sum(dim=0).numpy()  # [H, W]
    strips = np.stack([error[:, margin:band], error[:, width - band : width - margin]])
    right, left = min_error_path(strips, closed) + np.array([[margin], [width - band]])
    columns = torch.arange(width).view(1, -1)
    return ((columns < torch.from_numpy(right)[:, None]) | (columns > torch.from_numpy(left)[:, None])).float()


def _border_ramp(size: int, band: int) -> torch.Tensor:
    """`[size]` weights: 1 within `band` of the wrap-around edge, a raised cosine down to 0 at `2 * band`."""
    position = torch.arange(size, dtype=torch.float32) + 0.5
    distance = torch.minimum(position, size - position)  # to the wrap-around edge
    fall = ((distance - band) / band).clamp(0, 1)
    return 0.5 * (1 + torch.cos(math.pi * fall))


def _seamless_columns(
    light: torch.Tensor, detail: torch.Tensor, band: int, feather: float, closed: bool
) -> tuple[torch.Tensor, torch.Tensor]:
    """The light and detail `[C, H, W]` of an image with the band around its left/right border taken from its copy
    shifted by half its width (whose columns there are the image's centre, continuous): the detail along
    minimum-error cuts with a `feather` blend, the light over a smooth ramp from the band to twice its width."""
    margin = math.ceil(3 * feather) + 2  # the blend is over (below 0.2%) before the wrap-around edge
    half = detail.shape[-1] // 2
    shifted_light, shifted_detail = torch.roll(light, half, dims=-1), torch.roll(detail, half, dims=-1)
    mask = _border_band(detail, shifted_detail, band, margin, closed)
    if feather > 0:
        mask = gaussian_blur(mask, feather, periodic=True)
    ramp = _border_ramp(detail.shape[-1], band)
    return light + ramp * (shifted_light - light), detail + mask * (shifted_detail - detail)


def _light(image: torch.Tensor, scale: float) -> torch.Tensor:
    """The light of `[B, C, H, W]`: a Gaussian of `scale` times each side on the image's mirror extension (smooth up
    to the borders, whose jump it keeps), computed where it is at least 4 pixels wide and resized back (it is
    smooth, so nothing is lost; the detail is the image minus it, so the two still add up to the image)."""
    height, width = image.shape[-2:]
    factor = max(1, math.floor(scale * min(height, width) / _LIGHT_SIGMA_PIXELS))
    small = (math.ceil(height / factor), math.ceil(width / factor))
    light = gaussian_blur(resize(image, small), (scale * small[0], scale * small[1]), periodic=False)
    return resize(light, (height, width), resample="bicubic")


def _tileable_batch(batch: torch.Tensor, band: float, detail_scale: float, feather: float) -> torch.Tensor:
    """`make_tileable` on a checked `[B, C, H, W]` tensor; returns float32 on the CPU."""
    height, width = batch.shape[-2:]
    if min(height, width) < MAKE_TILEABLE_MIN_SIZE:
        raise ValueError(
            f"`image` must be at least {MAKE_TILEABLE_MIN_SIZE}x{MAKE_TILEABLE_MIN_SIZE} pixels to be made "
            f"tileable, got {width}x{height}."
        )
    work = batch.detach().to("cpu", torch.float32)
    lights = _light(work, detail_scale)
    # Each band holds the cuts' margin (see `_seamless_columns`) and at least two columns to cut through.
    bands = [max(math.ceil(3 * feather) + 4, round(band * size)) for size in (width, height)]
    results = []
    for light, detail in zip(lights, work - lights, strict=True):  # [C, H, W] each
        light, detail = _seamless_columns(light, detail, bands[0], feather, closed=False)
        light, detail = (
            part.transpose(-1, -2)
            for part in _seamless_columns(light.transpose(-1, -2), detail.transpose(-1, -2), bands[1], feather, True)
        )
        results.append(light + detail)
    return torch.stack(results).clamp(0, 1)


def make_tileable(
    image: ImageLike,
    band: float = DEFAULT_BAND,
    detail_scale: float = DEFAULT_DETAIL_SCALE,
    feather: float = DEFAULT_FEATHER,
) -> ImageLike:
    """Turns a photo that does not tile into a seamless texture of the same size, keeping its look and scale.

    No weights, nothing resampled: the strips along the borders are replaced by the image's centre, which is
    continuous across them, and joined to the rest so that the joins do not show. For each pair of opposite borders
    (left/right first, then top/bottom) the image is split into light (a Gaussian of `detail_scale` times the size,
    on the mirror extension) and detail, each blended with the copy shifted by half the size (the offset copy, whose
    strip across the border is the image's centre):

    - the detail along two minimum-error cuts through the strips within `band` of the border, where the image and
      its copy differ least (the boundary cut of image quilting, Efros & Freeman 2001, by dynamic programming),
      blended over `feather` pixels; the top/bottom cuts close around the image, so the left/right borders stay
      seamless;
    - the light over a smooth ramp, the copy's within `band` of the border and the image's own from twice that, so
      a light falloff or colour drift across the image does not step (low frequencies blended over a wide
      transition, detail over a narrow one: Burt & Adelson's multiresolution spline, 1983).

    The image beyond `2 * band` from every border is unchanged: by default its central half (for images of 56
    pixels and more; below, a band is at least 7 pixels).

    Args:
        image (`PIL.Image.Image` or `torch.Tensor`): One PIL image, or a `[C, H, W]` / `[B, C, H, W]` floating-point
            tensor with values in [0, 1], at least `MAKE_TILEABLE_MIN_SIZE` pixels on each side.
        band (`float`, defaults to 0.125): How far from each border the cuts may reach, as a fraction of that side
            (at most 0.25).
        detail_scale (`float`, defaults to 0.25): Standard deviation of the Gaussian that separates light from
            detail, as a fraction of each side.
        feather (`float`, defaults to 1.0): Standard deviation in pixels of the blend across each cut (0: hard).

    Returns:
        The same kind as `image`: a PIL RGB image, or a tensor of the input's shape, dtype and device, that tiles.
        The content along the borders repeats the image's centre.

    Raises:
        ValueError: An argument is invalid (the message names it).

    References:
        A. A. Efros and W. T. Freeman, "Image quilting for texture synthesis and transfer", SIGGRAPH 2001.
        P. J. Burt and E. H. Adelson, "A multiresolution spline with application to image mosaics", ACM
        Transactions on Graphics 2(4), 1983.
    """
    check_number("band", band, 0.0, 0.25, exclusive_minimum=True, expected="a fraction in (0, 0.25]")
    check_number("detail_scale", detail_scale, 0.0, 1.0, exclusive_minimum=True, expected="a fraction in (0, 1]")
    check_number("feather", feather, 0.0, 8.0, expected="a number of pixels in [0, 8]")
    if isinstance(image, PIL.Image.Image):
        batch = to_image_tensor(image, "image")
    elif isinstance(image, torch.Tensor) and image.ndim in (3, 4):
        batch = check_image_tensor("image", image[None] if image.ndim == 3 else image)
    else:
        shape = tuple(image.shape) if isinstance(image, torch.Tensor) else type(image).__name__
        raise ValueError(f"`image` must be a PIL image or a [C, H, W] / [B, C, H, W] tensor, got {shape}.")
    tiled = _tileable_batch(batch, band, detail_scale, feather)
    if isinstance(image, PIL.Image.Image):
        return to_pil_images(tiled)[0]
    tiled = tiled if image.ndim == 4 else tiled[0]
    return tiled.to(device=image.device, dtype=image.dtype)


# ------------------------------------------------------------------------------------------------ deciding


def check_tileable_setting(tileable: object) -> bool | str:
    """Checks a `tileable` setting (`"auto"`, `True` or `False`) and returns it."""
    if not isinstance(tileable, (bool, str)) or tileable not in TILEABLE_CHOICES:
        raise ValueError(f"`tileable` must be one of {TILEABLE_CHOICES}, got {tileable!r}.")
    return tileable


@dataclass
class TilingDecision:
    """How an estimate treats its input.

    Args:
        image: The image to estimate: the input, or the input made tileable.
        seam_score: The input's own `tileability` (before any change).
        input_tileable: Whether the input tiles: measured (`seam_score` below `threshold`) or as the caller said.
        made_tileable: Whether `make_tileable` was applied (to an input that does not tile).
        judged: `"measured"` or `"given"` (the caller said whether it tiles).
        threshold: The seam score from which a measured input counts as not tiling.
    """

    image: torch.Tensor
    seam_score: float
    input_tileable: bool
    made_tileable: bool
    judged: Literal["measured", "given"]
    threshold: float

    @property
    def tiles(self) -> bool:
        """Whether the image to estimate tiles: the input does, or it was made tileable."""
        return self.input_tileable or self.made_tileable

    def record(self) -> dict[str, object]:
        """What a material's metadata records of the decision (everything but the image)."""
        return {
            "input_seam_score": round(self.seam_score, 4),
            "input_tileable": self.input_tileable,
            "judged": self.judged,
            "threshold": self.threshold,
            "made_tileable": self.made_tileable,
        }


def decide_tiling(
    image: torch.Tensor,
    tileable: bool | str = "auto",
    make_tileable: bool = False,
    threshold: float = TILEABLE_THRESHOLD,
) -> TilingDecision:
    """Judges whether one input tiles and makes it tileable when asked.

    Args:
        image: The input, a `[1, C, H, W]` tensor in [0, 1] (at least 6x6 pixels to be measured).
        tileable: `"auto"` (measure it: it tiles when its `tileability` is below `threshold`), `True` (it tiles) or
            `False` (it does not); the input's seam score is measured and recorded in every case.
        make_tileable: Make an input that does not tile tileable (the `make_tileable` function, with its defaults)
            instead of leaving it so.
        threshold: The seam score from which a measured input counts as not tiling.
    """
    check_tileable_setting(tileable)
    if not isinstance(make_tileable, bool):
        raise ValueError(f"`make_tileable` must be a bool, got {make_tileable!r}.")
    threshold = _check_threshold(threshold)
    batch = _single_image(image)
    score = float(seam_score(batch)[0])
    input_tileable = score < threshold if tileable == "auto" else tileable
    judged = "measured" if tileable == "auto" else "given"
    if input_tileable or not make_tileable:
        return TilingDecision(image, score, input_tileable, False, judged, threshold)
    tiled = _tileable_batch(batch, DEFAULT_BAND, DEFAULT_DETAIL_SCALE, DEFAULT_FEATHER).to(image.device, image.dtype)
    return TilingDecision(tiled, score, False, True, judged, threshold)
