"""Image handling for the Chord pipeline: inputs to tensors, resizing that respects tiling, padding, visualisation.

The processor gathers, as static helpers in the manner of diffusers' `MarigoldImageProcessor`, what the pipeline does
to images. The operations themselves live in `chord_pipeline.utils.image_ops` (shared with the rest of the package);
padding to a multiple of the networks' stride is the pipeline's own. Tileable textures need tileable resampling:
`resize(..., periodic=True)` is an antialiased bilinear (triangle filter) resize whose taps wrap around the borders, so
a resized tileable image still tiles. In the interior it equals
`torch.nn.functional.interpolate(mode="bilinear", antialias=True)`.
"""

from __future__ import annotations

import math

import numpy as np
import PIL.Image
import torch
import torch.nn.functional as F

from ...utils import image_ops
from ...utils.image_ops import ImageInput
from ...utils.validation import MIN_TEXTURE_SIDE

# The inputs `ChordPipeline` accepts (see `image_ops.to_image_tensor`).
PipelineImageInput = ImageInput


class ChordImageProcessor:
    """Static helpers in the manner of diffusers' `MarigoldImageProcessor`."""

    @staticmethod
    def to_tensor(image: PipelineImageInput) -> torch.Tensor:
        """PIL image(s), numpy array(s) `[H,W]`, `[H,W,C]`, `[B,H,W,C]` (uint8, uint16 or float in [0, 1]) or tensors
        `[C,H,W]`, `[B,C,H,W]` -> float32 `[B, 3, H, W]` in [0, 1]. Greyscale is repeated to RGB, alpha dropped.
        Sides shorter than `MIN_TEXTURE_SIDE` are refused."""
        return image_ops.to_image_tensor(image, "image", min_size=MIN_TEXTURE_SIDE)

    @staticmethod
    def processing_size(height: int, width: int, resolution: int, multiple: int) -> tuple[int, int]:
        """Size to process at: the longer edge at `resolution`, the aspect kept, both edges multiples of
        `multiple` (so tileable images are resized, never padded, and keep tiling)."""
        scale = resolution / max(height, width)
        return tuple(max(multiple, round(edge * scale / multiple) * multiple) for edge in (height, width))

    @staticmethod
    def native_size(height: int, width: int, multiple: int) -> tuple[int, int]:
        """The size nearest to `(height, width)` whose edges are multiples of `multiple`: where a tileable image is
        resampled to at native resolution (periodically, so it keeps its period)."""
        return tuple(max(multiple, round(edge / multiple) * multiple) for edge in (height, width))

    @staticmethod
    def resize(image: torch.Tensor, size: tuple[int, int], periodic: bool) -> torch.Tensor:
        """Antialiased bilinear resize of `[B, C, H, W]`; `periodic=True` wraps the filter taps around the borders."""
        return image_ops.resize(image, tuple(size), periodic=periodic, resample="bilinear")

    @staticmethod
    def pad_to_multiple(image: torch.Tensor, multiple: int, periodic: bool) -> tuple[torch.Tensor, tuple[int, int]]:
        """Pads the bottom and right edges to multiples of `multiple` (wrapping if `periodic`, else replicating);
        returns the padded image and the padding `(rows, cols)` for `unpad`."""
        height, width = image.shape[-2:]
        pad_rows, pad_cols = -height % multiple, -width % multiple
        if pad_rows or pad_cols:
            if periodic and (pad_rows > height or pad_cols > width):
                # Circular padding cannot exceed one period: repeat whole tiles first.
                image = image.repeat(
                    1, 1, math.ceil((height + pad_rows) / height), math.ceil((width + pad_cols) / width)
                )
                image = image[..., : height + pad_rows, : width + pad_cols]
            else:
                image = F.pad(image, (0, pad_cols, 0, pad_rows), mode="circular" if periodic else "replicate")
        return image, (pad_rows, pad_cols)

    @staticmethod
    def unpad(image: torch.Tensor, padding: tuple[int, int]) -> torch.Tensor:
        pad_rows, pad_cols = padding
        return image[..., : image.shape[-2] - pad_rows, : image.shape[-1] - pad_cols]

    @staticmethod
    def to_numpy(image: torch.Tensor) -> np.ndarray:
        """`[B, C, H, W]` -> `[B, H, W, C]` float32 numpy."""
        return image_ops.to_numpy(image)

    @staticmethod
    def to_pil(image: torch.Tensor) -> list[PIL.Image.Image]:
        """`[B, C, H, W]` in [0, 1] -> 8-bit PIL images (RGB or L)."""
        return image_ops.to_pil_images(image)
