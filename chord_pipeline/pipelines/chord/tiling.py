"""Tiles of an image at native resolution for the chain: where they start, and how their maps are blended.

`ChordPipeline(..., tiled=True)` runs the chain on overlapping windows of the processing resolution (wrapping
around the borders for a tileable input) and blends their maps with `blend_window` weights.
"""

import math

import torch

__all__ = ["blend_window", "tile_offsets"]


def tile_offsets(size: int, tile: int, overlap: float, multiple: int, periodic: bool) -> list[int]:
    """Tile starts along one axis: evenly spread, overlapping by about `overlap`, on multiples of `multiple`."""
    if tile >= size:
        return [0]
    step = max(multiple, int(tile * (1.0 - overlap)) // multiple * multiple)
    if periodic:
        count = math.ceil(size / step)
        return sorted({(round(index * size / count) // multiple * multiple) % size for index in range(count)})
    count = math.ceil((size - tile) / step) + 1
    return sorted({round(index * (size - tile) / (count - 1)) // multiple * multiple for index in range(count)})


def blend_window(height: int, width: int) -> torch.Tensor:
    """Smooth separable weights that fall towards a tile's edges (never to zero, so every pixel is covered)."""

    def ramp(size: int) -> torch.Tensor:
        position = (torch.arange(size, dtype=torch.float32) + 0.5) / size
        return 0.02 + torch.sin(math.pi * position) ** 2

    return ramp(height)[:, None] * ramp(width)[None, :]
