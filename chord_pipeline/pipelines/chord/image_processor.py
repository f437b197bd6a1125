"""Image handling for the Chord pipeline: inputs to tensors, resizing that respects tiling, padding, visualisation.

Tileable textures need tileable resampling: `resize(..., periodic=True)` is an antialiased bilinear (triangle
filter) resize whose taps wrap around the borders, so a resized tileable image still tiles. In the interior it
equals `torch.nn.functional.interpolate(mode="bilinear", antialias=True)`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import PIL.Image
import torch
import torch.nn.functional as F

PipelineImageInput = (
    PIL.Image.Image | np.ndarray | torch.Tensor | Sequence[PIL.Image.Image | np.ndarray | torch.Tensor]
)


class ChordImageProcessor:
    """Static helpers in the manner of diffusers' `MarigoldImageProcessor`."""

    @staticmethod
    def to_tensor(image: PipelineImageInput) -> torch.Tensor:
        """PIL image(s), numpy array(s) `[H,W]`, `[H,W,C]`, `[B,H,W,C]` (uint8, uint16 or float in [0, 1]) or tensors
        `[C,H,W]`, `[B,C,H,W]` -> float32 `[B, 3, H, W]` in [0, 1]. Greyscale is repeated to RGB, alpha dropped."""
        if isinstance(image, (list, tuple)):
            if not image:
                raise ValueError("`image` is an empty list.")
            parts = [ChordImageProcessor.to_tensor(item) for item in image]
            sizes = {tuple(part.shape[-2:]) for part in parts}
            if len(sizes) > 1:
                raise ValueError(f"`image` must hold images of one size to be batched, got sizes {sorted(sizes)}.")
            return torch.cat(parts)
        if isinstance(image, PIL.Image.Image):
            if image.mode in ("I;16", "I;16B", "I;16L", "I"):
                array = np.asarray(image, dtype=np.float32) / (65535.0 if image.mode != "I" else 65535.0)
                return ChordImageProcessor.to_tensor(np.clip(array, 0, 1))
            return ChordImageProcessor.to_tensor(np.asarray(image.convert("RGB")))
        if isinstance(image, np.ndarray):
            if image.dtype == np.uint8:
                array = image.astype(np.float32) / 255.0
            elif image.dtype == np.uint16:
                array = image.astype(np.float32) / 65535.0
            elif np.issubdtype(image.dtype, np.floating):
                array = image.astype(np.float32)
            else:
                raise ValueError(f"`image` arrays must be uint8, uint16 or float, got dtype {image.dtype}.")
            if array.ndim == 2:
                array = array[..., None]
            if array.ndim == 3:
                array = array[None]
            if array.ndim != 4 or array.shape[-1] not in (1, 3, 4):
                raise ValueError(
                    f"`image` arrays must be [H,W], [H,W,C] or [B,H,W,C] with C in 1/3/4, got {image.shape}."
                )
            return ChordImageProcessor.to_tensor(torch.from_numpy(np.ascontiguousarray(array)).permute(0, 3, 1, 2))
        if isinstance(image, torch.Tensor):
            tensor = image
            if tensor.dtype == torch.uint8:
                tensor = tensor.float() / 255.0
            elif not tensor.is_floating_point():
                raise ValueError(f"`image` tensors must be uint8 or floating point, got dtype {tensor.dtype}.")
            if tensor.ndim == 3:
                tensor = tensor[None]
            if tensor.ndim != 4 or tensor.shape[1] not in (1, 3, 4):
                raise ValueError(
                    f"`image` tensors must be [C,H,W] or [B,C,H,W] with C in 1/3/4, got {tuple(image.shape)}."
                )
            tensor = tensor[:, :3] if tensor.shape[1] == 4 else tensor
            tensor = tensor.expand(-1, 3, -1, -1) if tensor.shape[1] == 1 else tensor
            tensor = tensor.float()
            if not torch.isfinite(tensor).all():
                raise ValueError("`image` contains NaN or infinite values.")
            low, high = tensor.min().item(), tensor.max().item()
            if low < 0.0 or high > 1.0:
                raise ValueError(f"`image` values must be in [0, 1], got [{low:.4g}, {high:.4g}].")
            if min(tensor.shape[-2:]) < 2:
                raise ValueError(f"`image` must be at least 2x2 pixels, got {tuple(tensor.shape[-2:])}.")
            return tensor.contiguous()
        raise ValueError(
            f"`image` must be a PIL image, numpy array, torch tensor or a list of them, got {type(image).__name__}."
        )

    @staticmethod
    def processing_size(height: int, width: int, resolution: int, multiple: int) -> tuple[int, int]:
        """Size to process at: the longer edge at `resolution`, the aspect kept, both edges multiples of
        `multiple` (so tileable images are resized, never padded, and keep tiling)."""
        scale = resolution / max(height, width)
        return tuple(max(multiple, round(edge * scale / multiple) * multiple) for edge in (height, width))

    @staticmethod
    def resize(image: torch.Tensor, size: tuple[int, int], periodic: bool) -> torch.Tensor:
        """Antialiased bilinear resize of `[B, C, H, W]`; `periodic=True` wraps the filter taps around the borders."""
        if tuple(image.shape[-2:]) == tuple(size):
            return image
        if not periodic:
            return F.interpolate(image, size=size, mode="bilinear", align_corners=False, antialias=True)
        image = _resize_axis_periodic(image, size[0], dim=-2)
        return _resize_axis_periodic(image, size[1], dim=-1)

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
        return image.detach().float().cpu().permute(0, 2, 3, 1).numpy()

    @staticmethod
    def to_pil(image: torch.Tensor) -> list[PIL.Image.Image]:
        """`[B, C, H, W]` in [0, 1] -> 8-bit PIL images (RGB or L)."""
        array = (ChordImageProcessor.to_numpy(image.clamp(0, 1)) * 255.0).round().astype(np.uint8)
        return [PIL.Image.fromarray(item[..., 0] if item.shape[-1] == 1 else item) for item in array]


def _resize_axis_periodic(image: torch.Tensor, out_size: int, dim: int) -> torch.Tensor:
    """Triangle-filter resampling of one axis with wrap-around taps (PIL/torch antialiased bilinear weights)."""
    in_size = image.shape[dim]
    if in_size == out_size:
        return image
    scale = in_size / out_size
    support = max(scale, 1.0)  # the filter widens with the downscale factor (antialiasing)
    centers = (torch.arange(out_size, dtype=torch.float64) + 0.5) * scale  # in input pixel units
    first = torch.floor(centers - support).long()
    taps = int(math.ceil(2 * support)) + 2
    indices = first[:, None] + torch.arange(taps)[None, :]  # [out, taps]
    distance = (indices.double() + 0.5 - centers[:, None]).abs() / support
    weights = (1.0 - distance).clamp(min=0.0)
    weights = weights / weights.sum(dim=1, keepdim=True)
    indices = indices % in_size
    moved = image.movedim(dim, -1)  # [..., in]
    gathered = moved[..., indices.reshape(-1).to(image.device)].reshape(*moved.shape[:-1], out_size, taps)
    resized = (gathered * weights.to(image.device, image.dtype)).sum(dim=-1)
    return resized.movedim(-1, dim)
