"""Geometric augmentations of whole materials that keep the normal map consistent with the other maps.

Every function takes either a `Material` or a dict of maps (`{"basecolor": [C, H, W] or [B, C, H, W], ...}`, all
of the same spatial size) and applies the same operation to every map; it returns the same kind of object.

Moving the pixels of a normal map is not enough: each pixel stores a *vector* in the image's frame, so a rotated
or flipped map must have its vectors rotated or flipped as well, otherwise a bump that leant to the right before a
90-degree turn still leans right afterwards instead of leaning up. In the DirectX convention (R = x to the right,
G = y *down* the image, B = out of the surface) torch moves pixels as follows:

- `torch.rot90(map, k=1, dims=(-2, -1))` (counter-clockwise on screen) sends the pixel at (row r, col c) of an
  H x W map to (W - 1 - c, r), so a displacement (x, y) = (dc, dr) becomes (x', y') = (dr, -dc) = (y, -x): right
  becomes up. The stored vectors get the same map, R' = G and G' = -R (in encoded values, G' = 1 - R).
- A horizontal flip (along the columns) negates x, i.e. R; a vertical flip (along the rows) negates y, i.e. G.

Height, roughness, metalness, base colour and ambient occlusion are scalar (or colour) fields and only move.
`rot90_lights` and `flip_lights` apply the same transforms to the vectors of `Lights` (directions of directional
lights, positions of point lights: the plane is centred on the origin), so that rendering an augmented material
under the transformed lights gives the augmented rendering.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Literal, TypeVar

import torch

from ..materials import Material
from ..physics.render import Lights
from ..utils import image_ops
from ..utils.validation import check_int, check_int_pair

__all__ = [
    "flip",
    "flip_lights",
    "random_crop",
    "random_dihedral",
    "resize",
    "rot90",
    "rot90_lights",
]

MapsT = TypeVar("MapsT", Material, Mapping)
FlipDirection = Literal["horizontal", "vertical"]

# How a transform acts on the in-plane components (x right, y down) of a vector: for the new x and the new y, the
# index of the old component it is taken from (0 = x, 1 = y) and its sign.
_VectorMap = tuple[tuple[int, int], tuple[int, int]]
_ROT90: dict[int, _VectorMap] = {
    0: ((0, 1), (1, 1)),
    1: ((1, 1), (0, -1)),  # (x, y) -> (y, -x)
    2: ((0, -1), (1, -1)),  # (x, y) -> (-x, -y)
    3: ((1, -1), (0, 1)),  # (x, y) -> (-y, x)
}
_FLIP: dict[str, _VectorMap] = {
    "horizontal": ((0, -1), (1, 1)),
    "vertical": ((0, 1), (1, -1)),
}
_FLIP_DIMS = {"horizontal": -1, "vertical": -2}


# ------------------------------------------------------------------------------------------------------ helpers


def _maps_of(maps: object, name: str = "maps") -> tuple[dict[str, torch.Tensor], str]:
    """The tensors of a `Material` or a dict of maps, and the normal convention they are in."""
    if isinstance(maps, Material):
        return maps.maps, maps.normal_convention
    if not isinstance(maps, Mapping) or not maps:
        raise ValueError(f"`{name}` must be a Material or a non-empty dict of map tensors, got {type(maps).__name__}.")
    size = None
    for key, tensor in maps.items():
        if not isinstance(tensor, torch.Tensor) or tensor.ndim not in (3, 4):
            shape = tuple(tensor.shape) if isinstance(tensor, torch.Tensor) else type(tensor).__name__
            raise ValueError(f"`{name}[{key!r}]` must be a [C, H, W] or [B, C, H, W] tensor, got {shape}.")
        if size is None:
            size = tuple(tensor.shape[-2:])
        elif tuple(tensor.shape[-2:]) != size:
            raise ValueError(
                f"`{name}` maps must share one spatial size, got {size} and {tuple(tensor.shape[-2:])} for {key!r}."
            )
    if "normal" in maps and maps["normal"].shape[-3] != 3:
        raise ValueError(f"`{name}['normal']` must have 3 channels, got shape {tuple(maps['normal'].shape)}.")
    return dict(maps), "directx"


def _rebuild(original: MapsT, maps: dict[str, torch.Tensor], tileable: bool | None = None) -> MapsT:
    """Wraps transformed tensors back into the kind of object the caller passed."""
    if isinstance(original, Material):
        return dataclasses.replace(
            original,
            **maps,
            metadata=dict(original.metadata),
            tileable=original.tileable if tileable is None else tileable,
        )
    return maps  # type: ignore[return-value]


def _signed(channel: torch.Tensor, sign: int) -> torch.Tensor:
    # In the (v + 1) / 2 encoding, negating a component is 1 - value.
    return channel if sign > 0 else 1.0 - channel


def _transform_normal(normal: torch.Tensor, vector_map: _VectorMap, convention: str) -> torch.Tensor:
    """Applies `vector_map` to the in-plane components of an encoded normal map (already moved pixel-wise)."""
    # The stored G channel is +y (down) in DirectX and -y in OpenGL; R is +x in both.
    channel_sign = (1, 1 if convention == "directx" else -1)
    channels = (normal[..., 0:1, :, :], normal[..., 1:2, :, :])
    (src_x, sign_x), (src_y, sign_y) = vector_map
    new_r = _signed(channels[src_x], sign_x * channel_sign[src_x])
    new_g = _signed(channels[src_y], channel_sign[1] * sign_y * channel_sign[src_y])
    return torch.cat([new_r, new_g, normal[..., 2:3, :, :]], dim=-3)


def _transform_vectors(vectors: torch.Tensor, vector_map: _VectorMap) -> torch.Tensor:
    """Applies `vector_map` to `[..., 3]` vectors in the renderer's (row, col, z) frame."""
    components = (vectors[..., 1], vectors[..., 0])  # (x, y) = (col, row)
    (src_x, sign_x), (src_y, sign_y) = vector_map
    new_x, new_y = sign_x * components[src_x], sign_y * components[src_y]
    return torch.stack([new_y, new_x, vectors[..., 2]], dim=-1)


def _check_k(k: object) -> int:
    return check_int("k", k, expected="an integer number of quarter turns") % 4


def _check_direction(direction: object) -> str:
    if direction not in _FLIP:
        raise ValueError(f"`direction` must be one of {tuple(_FLIP)}, got {direction!r}.")
    return direction  # type: ignore[return-value]


def _check_generator(generator: object) -> torch.Generator | None:
    if generator is not None and not isinstance(generator, torch.Generator):
        raise ValueError(f"`generator` must be a torch.Generator or None, got {type(generator).__name__}.")
    return generator


def _check_size(size: object, name: str = "size") -> tuple[int, int]:
    return check_int_pair(name, size, 1, "a positive integer or a (height, width) pair of them")


def _check_lights(lights: object) -> Lights:
    if not isinstance(lights, Lights):
        raise ValueError(f"`lights` must be a `Lights`, got {type(lights).__name__}.")
    return lights


# ----------------------------------------------------------------------------------------------- transforms


def rot90(maps: MapsT, k: int = 1) -> MapsT:
    """Rotates every map by `k` quarter turns counter-clockwise (as `torch.rot90(x, k, dims=(-2, -1))`).

    The normal map's vectors are rotated with its pixels (see the module docstring), in the material's normal
    convention (DirectX for a dict of maps).

    Args:
        maps: A `Material`, or a dict of `[C, H, W]` / `[B, C, H, W]` tensors whose `"normal"` entry, if any, is an
            encoded DirectX normal map.
        k: Number of quarter turns; negative values turn clockwise. An H x W map becomes W x H for odd `k`.

    Returns:
        The same kind of object as `maps`, rotated.
    """
    k = _check_k(k)
    tensors, convention = _maps_of(maps)
    out = {name: torch.rot90(tensor, k, dims=(-2, -1)) for name, tensor in tensors.items()}
    if "normal" in out:
        out["normal"] = _transform_normal(out["normal"], _ROT90[k], convention)
    return _rebuild(maps, out)


def flip(maps: MapsT, direction: FlipDirection = "horizontal") -> MapsT:
    """Mirrors every map; a horizontal flip (left-right) negates the normals' x, a vertical one their y.

    Args:
        maps: A `Material` or a dict of map tensors (see `rot90`).
        direction: `"horizontal"` (reverse the columns) or `"vertical"` (reverse the rows).

    Returns:
        The same kind of object as `maps`, mirrored.
    """
    direction = _check_direction(direction)
    tensors, convention = _maps_of(maps)
    out = {name: torch.flip(tensor, dims=(_FLIP_DIMS[direction],)) for name, tensor in tensors.items()}
    if "normal" in out:
        out["normal"] = _transform_normal(out["normal"], _FLIP[direction], convention)
    return _rebuild(maps, out)


def random_dihedral(maps: MapsT, generator: torch.Generator | None = None, keep_shape: bool = True) -> MapsT:
    """One of the 8 rotations and mirror images of the square, uniformly at random (`rot90`, then maybe `flip`).

    Args:
        maps: A `Material` or a dict of map tensors (see `rot90`).
        generator: Source of randomness (the global one if None).
        keep_shape: For non-square maps, draw only from the transforms that keep the shape (half turns and
            mirror images), so that the items of a dataset can be stacked into one batch. Square maps always use
            all 8.

    Returns:
        The transformed maps.
    """
    generator = _check_generator(generator)
    if not isinstance(keep_shape, bool):
        raise ValueError(f"`keep_shape` must be a bool, got {keep_shape!r}.")
    tensors, _ = _maps_of(maps)
    height, width = next(iter(tensors.values())).shape[-2:]
    if keep_shape and height != width:
        k = 2 * int(torch.randint(2, (), generator=generator))
    else:
        k = int(torch.randint(4, (), generator=generator))
    mirror = bool(torch.randint(2, (), generator=generator))
    maps = rot90(maps, k)
    return flip(maps, "horizontal") if mirror else maps


def random_crop(
    maps: MapsT,
    size: int | tuple[int, int],
    generator: torch.Generator | None = None,
    wrap: bool = False,
    center: bool = False,
) -> MapsT:
    """Crops the same random window out of every map.

    Args:
        maps: A `Material` or a dict of map tensors (see `rot90`).
        size: `(height, width)` of the crop, or one integer for a square one; at most the maps' size.
        generator: Source of randomness for the window's position (the global one if None).
        wrap: For tileable materials: the window may start anywhere and wrap around the edges (the maps are
            rolled with `torch.roll`), so every pixel is equally likely to be covered, including those near the
            edges that ordinary crops rarely include. The crop itself is not tileable (unless it is the whole map,
            when it is a cyclic shift).
        center: Take the central window instead of a random one (`generator` and `wrap` are then unused).

    Returns:
        The same kind of object as `maps`, cropped. A cropped `Material` keeps `tileable` only if the crop covers
        the whole map.
    """
    crop_h, crop_w = _check_size(size)
    generator = _check_generator(generator)
    if not isinstance(wrap, bool):
        raise ValueError(f"`wrap` must be a bool, got {wrap!r}.")
    if not isinstance(center, bool):
        raise ValueError(f"`center` must be a bool, got {center!r}.")
    tensors, _ = _maps_of(maps)
    height, width = next(iter(tensors.values())).shape[-2:]
    if crop_h > height or crop_w > width:
        raise ValueError(f"`size` {(crop_h, crop_w)} is larger than the maps ({height}, {width}); resize them first.")
    if center:
        top, left = (height - crop_h) // 2, (width - crop_w) // 2
    elif wrap:
        top = int(torch.randint(height, (), generator=generator))
        left = int(torch.randint(width, (), generator=generator))
    else:
        top = int(torch.randint(height - crop_h + 1, (), generator=generator))
        left = int(torch.randint(width - crop_w + 1, (), generator=generator))
    out = {}
    for name, tensor in tensors.items():
        if wrap and not center and (top + crop_h > height or left + crop_w > width):
            tensor = torch.roll(tensor, shifts=(-top, -left), dims=(-2, -1))
            out[name] = tensor[..., :crop_h, :crop_w]
        else:
            out[name] = tensor[..., top : top + crop_h, left : left + crop_w]
    full = (crop_h, crop_w) == (height, width)
    return _rebuild(maps, out, tileable=isinstance(maps, Material) and maps.tileable and full)


def resize(maps: MapsT, size: int | tuple[int, int], periodic: bool = True) -> MapsT:
    """Resizes every map bilinearly (antialiased when shrinking); normal vectors are re-normalised afterwards.

    Averaging encoded normals shortens the vectors they stand for, so the normal map is decoded, interpolated as
    vectors, re-normalised and encoded again. With `periodic` (materials that tile) the filter wraps around the
    borders, so the resized material still tiles; otherwise edges are clamped.

    Args:
        maps: A `Material` or a dict of map tensors (see `rot90`).
        size: `(height, width)` in pixels, or one integer for a square result.
        periodic: Wrap around the borders (see `chord_pipeline.utils.image_ops.resize_periodic`).

    Returns:
        The same kind of object as `maps`, resized, values kept in [0, 1].
    """
    out_h, out_w = _check_size(size)
    tensors, _ = _maps_of(maps)
    height, width = next(iter(tensors.values())).shape[-2:]
    if (out_h, out_w) == (height, width):
        return _rebuild(maps, dict(tensors))

    def interpolate(tensor: torch.Tensor) -> torch.Tensor:
        batched = tensor if tensor.ndim == 4 else tensor[None]
        result = image_ops.resize(batched.float(), (out_h, out_w), periodic=periodic)
        return result if tensor.ndim == 4 else result[0]

    out = {}
    for name, tensor in tensors.items():
        if name == "normal":
            vectors = interpolate(tensor * 2.0 - 1.0)
            vectors = torch.nn.functional.normalize(vectors, dim=-3)
            out[name] = (vectors * 0.5 + 0.5).clamp(0.0, 1.0)
        else:
            out[name] = interpolate(tensor).clamp(0.0, 1.0)
    return _rebuild(maps, out)


# --------------------------------------------------------------------------------------------------- lights


def rot90_lights(lights: Lights, k: int = 1) -> Lights:
    """The lights that match materials rotated with `rot90(maps, k)`.

    Args:
        lights: Directional and/or point lights (positions rotate about the plane's centre, the origin).
        k: Number of counter-clockwise quarter turns, as for `rot90`.

    Returns:
        New `Lights` with rotated vectors and the same intensities.
    """
    lights, k = _check_lights(lights), _check_k(k)
    vectors = _transform_vectors(lights.vectors, _ROT90[k])
    return Lights(vectors, lights.intensity.clone(), lights.is_point.clone())


def flip_lights(lights: Lights, direction: FlipDirection = "horizontal") -> Lights:
    """The lights that match materials mirrored with `flip(maps, direction)`.

    Args:
        lights: Directional and/or point lights.
        direction: `"horizontal"` or `"vertical"`, as for `flip`.

    Returns:
        New `Lights` with mirrored vectors and the same intensities.
    """
    lights, direction = _check_lights(lights), _check_direction(direction)
    vectors = _transform_vectors(lights.vectors, _FLIP[direction])
    return Lights(vectors, lights.intensity.clone(), lights.is_point.clone())
