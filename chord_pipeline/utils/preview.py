"""Looking at tileability: a tiled preview and a seam score for any map."""

from __future__ import annotations

import torch

from .validation import check_image_tensor

__all__ = ["seam_score", "tile_preview"]


def tile_preview(image: torch.Tensor, repeats: int = 3) -> torch.Tensor:
    """Tiles a map `[B, C, H, W]` `repeats` x `repeats` times: seams show up as lines in the result."""
    check_image_tensor("image", image, value_range=None)
    if not isinstance(repeats, int) or repeats < 1:
        raise ValueError(f"`repeats` must be a positive integer, got {repeats!r}.")
    return image.repeat(1, 1, repeats, repeats)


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
