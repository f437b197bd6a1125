"""The scene of Chord's reference renderer (reference sections 5.6 and 7): a plane seen from above.

The texture covers a `plane_size` x `plane_size` square at z = 0; a pixel (i, j) of an h x w map sits at
`((i + 0.5) / h - 0.5, (j + 0.5) / w - 0.5) * plane_size`, the *first* coordinate running down the rows and the
second along the columns; z points out of the surface towards the camera at `(0, 0, 10)`. Light directions and
positions, normals and view vectors are all given in this (row, col, z) frame.
"""

from __future__ import annotations

import torch

__all__ = ["CAMERA_POSITION", "PLANE_SIZE", "pixel_positions"]

PLANE_SIZE = 10.0
CAMERA_POSITION = (0.0, 0.0, 10.0)


def pixel_positions(
    height: int, width: int, plane_size: float = PLANE_SIZE, device=None, dtype=torch.float32
) -> torch.Tensor:
    """Pixel centres on the plane, `[H, W, 3]` in the (row, col, z) frame (reference sections 5.6 and 7)."""
    rows = ((torch.arange(height, device=device, dtype=dtype) + 0.5) / height - 0.5) * plane_size
    cols = ((torch.arange(width, device=device, dtype=dtype) + 0.5) / width - 0.5) * plane_size
    grid_rows, grid_cols = torch.meshgrid(rows, cols, indexing="ij")
    return torch.stack([grid_rows, grid_cols, torch.zeros_like(grid_rows)], dim=-1)
