"""Looking at tileability: a tiled preview and a seam score for any map, the same score at the inner borders of a
tiled image, and a relit tiled preview of a material that shows seams only where the maps have them."""

from __future__ import annotations

import torch

from ..physics.color import linear_to_srgb
from ..physics.lighting import Lights
from ..physics.normals import convert_normal_convention
from ..physics.render import RenderMode, render
from ..utils.validation import check_image_tensor, check_int

__all__ = ["inner_seam_score", "relit_tiling", "seam_score", "tile_preview"]


def _check_repeats(repeats: object) -> int:
    return check_int("repeats", repeats, 1, expected="a positive integer")


def tile_preview(image: torch.Tensor, repeats: int = 3) -> torch.Tensor:
    """Tiles a map `[B, C, H, W]` `repeats` x `repeats` times: seams show up as lines in the result."""
    check_image_tensor("image", image, value_range=None)
    return image.repeat(1, 1, _check_repeats(repeats), repeats)


def seam_score(image: torch.Tensor, neighbours: int = 2) -> torch.Tensor:
    """Wrap-around discontinuity relative to the interior steps beside it, per image `[B]`.

    The mean absolute step across the wrap-around edges (last row to first row, last column to first column)
    divided by the mean absolute step between the `neighbours` pairs of interior lines on each side of those
    edges. Comparing with the steps right beside the seam, not the image's average, keeps structure that happens
    to lie on the border (a mortar groove, a plank edge) from reading as a seam. A map that tiles scores about 1
    (its wrap-around step looks like the steps next to it); a visible seam scores well above 1.
    """
    check_image_tensor("image", image, value_range=None, min_size=2 * neighbours + 2)
    if not isinstance(neighbours, int) or neighbours < 1:
        raise ValueError(f"`neighbours` must be a positive integer, got {neighbours!r}.")
    seam, beside = [], []
    for lines in (image, image.transpose(-1, -2)):  # rows, then columns
        seam.append((lines[..., :1, :] - lines[..., -1:, :]).abs().flatten(1))
        head = lines[..., : neighbours + 1, :]
        tail = lines[..., -(neighbours + 1) :, :]
        beside.append((head[..., 1:, :] - head[..., :-1, :]).abs().flatten(1))
        beside.append((tail[..., 1:, :] - tail[..., :-1, :]).abs().flatten(1))
    seam_step = torch.cat(seam, dim=1).mean(dim=1)
    interior_step = torch.cat(beside, dim=1).mean(dim=1)
    return seam_step / interior_step.clamp(min=1e-8)


def inner_seam_score(image: torch.Tensor, repeats: int = 3, neighbours: int = 2) -> torch.Tensor:
    """`seam_score` at the inner tile borders of a tiled image `[B, C, H, W]`, the worst border per image `[B]`.

    The image is read as `repeats` x `repeats` tiles of `H / repeats` x `W / repeats` pixels (a `tile_preview` or a
    `relit_tiling`); for each inner border line `k` (`k = 1 .. repeats - 1`), the step across the rows and the
    columns where tile `k` starts is compared with the steps beside them, exactly as `seam_score` compares the
    wrap-around step. About 1 where the tiled image is continuous across its tile borders, well above 1 where a
    border shows. Measured on the preview a user sees, it tells whether the preview shows a seam.
    """
    check_image_tensor("image", image, value_range=None)
    repeats = _check_repeats(repeats)
    if repeats < 2:
        raise ValueError(f"`repeats` must be at least 2 for a tiled image to have inner borders, got {repeats}.")
    height, width = image.shape[-2:]
    if height % repeats or width % repeats:
        raise ValueError(f"`image` must be {repeats} whole tiles along each side, got {height}x{width} pixels.")
    tile_h, tile_w = height // repeats, width // repeats
    # Rolled so that inner border k becomes the wrap-around edge that `seam_score` measures.
    scores = [seam_score(image.roll((-k * tile_h, -k * tile_w), dims=(-2, -1)), neighbours) for k in range(1, repeats)]
    return torch.stack(scores).amax(dim=0)


def relit_tiling(
    material,
    lights: Lights | None = None,
    repeats: int = 3,
    max_side: int = 768,
    mode: RenderMode = "physical",
) -> torch.Tensor:
    """Renders a material tiled `repeats` x `repeats` times as one surface under one light: `[L, 3, H', W']` sRGB.

    `tile_preview(relight(material))` repeats a picture, and with it the light's falloff and highlight across each
    tile (the renderer has a perspective camera and point lights), so a bright tile edge meets a dark one at every
    border: a seam on a material whose maps tile exactly. Here the maps are tiled first and the tiled material is
    rendered once, so light and view vary continuously over the tiles and a border shows only where the maps
    themselves have a seam (`inner_seam_score` measures it on the result).

    Each map is first area-averaged down to a tile of at most `max_side // repeats` pixels on its longer side
    (`Material.downscaled`: the base colour averaged in linear light, the normal as vectors), then repeated; the whole
    image spans the renderer's plane (`chord_pipeline.physics.geometry`), so each tile covers `1 / repeats` of it.

    Args:
        material: A `chord_pipeline.Material` (any normal convention).
        lights: The lights (default: Chord's light, `CHORD_LIGHT`, normalised), as for `relight`.
        repeats: Tiles along each axis.
        max_side: Largest side of the result in pixels, at least `repeats`.
        mode: Renderer mode, `"physical"` by default; `"reference"` adds Chord v1's ambient term.

    Returns:
        `[L, 3, repeats * h, repeats * w]` sRGB in [0, 1] (one image per light), `(h, w)` the tile's size: the
        material's size, or smaller with the same aspect ratio so that the longer side is at most `max_side`.
    """
    if not all(hasattr(material, name) for name in ("basecolor", "normal", "roughness", "metalness")):
        raise ValueError(f"`material` must be a chord_pipeline Material, got {type(material).__name__}.")
    repeats = _check_repeats(repeats)
    check_int("max_side", max_side, repeats, expected=f"an integer of at least `repeats` ({repeats})")
    lights = Lights.directional() if lights is None else lights
    tile = material.downscaled(max_side // repeats)
    maps = {
        "basecolor": tile.basecolor,
        "normal": convert_normal_convention(tile.normal[None], tile.normal_convention, "directx")[0],
        "roughness": tile.roughness,
        "metalness": tile.metalness,
    }
    tiled = {name: tensor.repeat(1, repeats, repeats)[None] for name, tensor in maps.items()}  # [1,C,rh,rw]
    radiance = render(**tiled, lights=lights, mode=mode)  # [1,L,3,rh,rw]
    return linear_to_srgb(radiance[0])
