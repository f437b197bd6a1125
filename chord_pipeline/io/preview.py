"""Looking at tileability: a tiled preview and a seam score for any map."""

from __future__ import annotations

import torch

from ..utils.validation import check_image_tensor


def tile_preview(image: torch.Tensor, repeats: int = 3) -> torch.Tensor:
    """Tiles a map `[B, C, H, W]` `repeats` x `repeats` times: seams show up as lines in the result."""
    check_image_tensor("image", image, value_range=None)
    if not isinstance(repeats, int) or repeats < 1:
        raise ValueError(f"`repeats` must be a positive integer, got {repeats!r}.")
    return image.repeat(1, 1, repeats, repeats)


def seam_score(image: torch.Tensor) -> torch.Tensor:
    """Wrap-around discontinuity relative to interior gradients, per image `[B]`.

    The mean absolute step across the wrap-around edges (last row to first row, last column to first column)
    divided by the mean absolute step between interior neighbours. A map that tiles seamlessly scores about 1 (its
    seam looks like any other step); a visible seam scores well above 1.
    """
    check_image_tensor("image", image, value_range=None, min_size=3)
    interior = torch.cat(
        [
            (image[..., 1:, :] - image[..., :-1, :]).abs().flatten(1),
            (image[..., :, 1:] - image[..., :, :-1]).abs().flatten(1),
        ],
        dim=1,
    ).mean(dim=1)
    seam = torch.cat(
        [
            (image[..., :1, :] - image[..., -1:, :]).abs().flatten(1),
            (image[..., :, :1] - image[..., :, -1:]).abs().flatten(1),
        ],
        dim=1,
    ).mean(dim=1)
    return seam / interior.clamp(min=1e-8)
