"""Normal-map encodings and conventions.

A normal map stores a unit vector per pixel as `encoded = (vector + 1) / 2`. Chord's reference frame (reference
section 7) puts the column-axis component (pointing right) in R, the row-axis component (pointing *down* the
image) in G and the out-of-surface component in B: this is the DirectX (Y-down, "green down") convention used by
Unreal Engine and Substance's DirectX preset. OpenGL (Y-up, "green up": glTF, Blender, Unity) differs only by the
sign of G.
"""

from __future__ import annotations

from typing import Literal

import torch

from ..utils.validation import check_image_tensor

NormalConvention = Literal["directx", "opengl"]
NORMAL_CONVENTIONS: tuple[str, ...] = ("directx", "opengl")


def decode_normal(normal: torch.Tensor, eps: float = 1e-12) -> torch.Tensor:
    """Encoded normal map in [0, 1] `[B, 3, H, W]` -> unit vectors in [-1, 1] (zero vectors stay zero)."""
    return torch.nn.functional.normalize(normal * 2.0 - 1.0, dim=1, eps=eps)


def encode_normal(vectors: torch.Tensor) -> torch.Tensor:
    """Normal vectors `[B, 3, H, W]` (normalised here) -> encoded map in [0, 1]."""
    return (torch.nn.functional.normalize(vectors, dim=1) * 0.5 + 0.5).clamp(0.0, 1.0)


def renormalize_normal(normal: torch.Tensor) -> torch.Tensor:
    """Re-encodes a decoded network output so every pixel is unit length (reference section 8)."""
    check_image_tensor("normal", normal, channels=3)
    return decode_normal(normal) / 2.0 + 0.5


def convert_normal_convention(
    normal: torch.Tensor, source: NormalConvention = "directx", target: NormalConvention = "opengl"
) -> torch.Tensor:
    """Converts an encoded normal map `[B, 3, H, W]` between the DirectX (Y-down) and OpenGL (Y-up) conventions."""
    for name, value in (("source", source), ("target", target)):
        if value not in NORMAL_CONVENTIONS:
            raise ValueError(f"`{name}` must be one of {NORMAL_CONVENTIONS}, got {value!r}.")
    check_image_tensor("normal", normal, channels=3)
    if source == target:
        return normal.clone()
    return torch.cat([normal[:, :1], 1.0 - normal[:, 1:2], normal[:, 2:]], dim=1)
