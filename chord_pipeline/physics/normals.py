"""Normal-map encodings and conventions.

A normal map stores a unit vector per pixel as `encoded = (vector + 1) / 2`. Chord's reference frame (reference
section 7) puts the column-axis component (pointing right) in R, the row-axis component (pointing *down* the
image) in G and the out-of-surface component in B: this is the DirectX (Y-down, "green down") convention used by
Unreal Engine and Substance's DirectX preset. OpenGL (Y-up, "green up": glTF, Blender, Unity) differs only by the
sign of G.

The slopes a normal describes (`normal_slopes`: `p = dh/dcol = -n_R / n_B`, `q = dh/drow = -n_G / n_B`), the normal
of given slopes (`slopes_to_normal`) and scaling them (`scale_normal_slopes`, how a normal's strength changes).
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


def _check_convention(normal_convention: object) -> None:
    if normal_convention not in NORMAL_CONVENTIONS:
        raise ValueError(f"`normal_convention` must be one of {NORMAL_CONVENTIONS}, got {normal_convention!r}.")


def normal_slopes(
    normal: torch.Tensor, normal_convention: str = "directx", min_normal_z: float = 1e-6
) -> tuple[torch.Tensor, torch.Tensor]:
    """The surface slopes an encoded normal map `[..., 3, H, W]` describes, `(p, q)`, each `[..., 1, H, W]`.

    With `n` the decoded unit vector (`2 * encoded - 1`, normalised) in the DirectX (Y-down) frame, which is the
    library's (`chord_pipeline.physics.height`): `p = dh/dcol = -n_R / n_B` and `q = dh/drow = -n_G / n_B`; the green
    of an OpenGL map is negated first. `n_B` is clamped to at least `min_normal_z` (pixels facing away from the
    viewer have no finite slope).
    """
    _check_convention(normal_convention)
    n_r, n_g, n_b = _unit_components(normal * 2.0 - 1.0)
    if normal_convention == "opengl":
        n_g = -n_g
    n_b = n_b.clamp(min=min_normal_z)
    return -n_r / n_b, -n_g / n_b


def slopes_to_normal(p: torch.Tensor, q: torch.Tensor, normal_convention: str = "directx") -> torch.Tensor:
    """The encoded normal map `[..., 3, H, W]` of slopes `p = dh/dcol`, `q = dh/drow` (`[..., 1, H, W]` each): the
    unit vector along `(-p, -q, 1)` in the DirectX frame (green negated for `"opengl"`), encoded as `(n + 1) / 2`.
    The inverse of `normal_slopes` for pixels facing the viewer."""
    _check_convention(normal_convention)
    n_g = q if normal_convention == "opengl" else -q
    return _encode_components(-p, n_g, torch.ones_like(p))


def scale_normal_slopes(normal: torch.Tensor, factor: float | torch.Tensor) -> torch.Tensor:
    """An encoded normal map `[..., 3, H, W]` whose slopes are `factor` times those of `normal`, at unit length.

    `factor` is a number or a `[..., 1, H, W]` tensor (one factor per pixel), at least 0. The decoded vector's R and
    G are multiplied by `factor` and the vector is renormalised, which multiplies `-n_R / n_B` and `-n_G / n_B` by
    exactly `factor` in either convention without dividing by `n_B` (grazing pixels stay finite); factor 0 gives
    the flat normal where the pixel faces the viewer.
    """
    vectors = normal * 2.0 - 1.0  # its length does not matter: the result is normalised
    return _encode_components(
        vectors[..., 0:1, :, :] * factor, vectors[..., 1:2, :, :] * factor, vectors[..., 2:3, :, :]
    )


def _unit_components(vectors: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The three components of vectors `[..., 3, H, W]` normalised to unit length (zero vectors stay zero), each
    `[..., 1, H, W]`. Written per component: a norm over the channel dimension is many times slower on the CPU."""
    x, y, z = vectors[..., 0:1, :, :], vectors[..., 1:2, :, :], vectors[..., 2:3, :, :]
    inverse = torch.rsqrt((x * x + y * y + z * z).clamp(min=1e-24))
    return x * inverse, y * inverse, z * inverse


def _encode_components(x: torch.Tensor, y: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
    """The encoded normal map `(n + 1) / 2`, `[..., 3, H, W]`, of the vectors with components `x`, `y`, `z`
    (`[..., 1, H, W]` each), normalised."""
    half_inverse = 0.5 * torch.rsqrt((x * x + y * y + z * z).clamp(min=1e-24))
    return (torch.cat([x, y, z], dim=-3) * half_inverse + 0.5).clamp(0.0, 1.0)
