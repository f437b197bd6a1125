"""Argument checks shared by the public API: each raises a `ValueError` that names the argument."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import torch

# The smallest side of a texture that the estimators, the command line and the app accept, in pixels: the networks'
# total stride at the published size, and below it no map (a normal, a seam score) means anything.
MIN_TEXTURE_SIDE = 8


def size_problem(width: int, height: int, minimum: int = MIN_TEXTURE_SIDE) -> str | None:
    """What is wrong with an image of `width` x `height` pixels whose sides must be at least `minimum`, worded for
    people (`"is 1x1 pixels; it must be at least 8 px on each side"`, to follow the image's name), or `None`."""
    if min(width, height) < minimum:
        return f"is {width}x{height} pixels; it must be at least {minimum} px on each side"
    return None


def check_bool(name: str, value: object) -> bool:
    """`value` itself if it is a bool (not merely truthy); else a `ValueError` naming `name`."""
    if not isinstance(value, bool):
        raise ValueError(f"`{name}` must be a bool, got {value!r}.")
    return value


def check_int(
    name: str,
    value: object,
    minimum: int | None = None,
    maximum: int | None = None,
    expected: str | None = None,
) -> int:
    """`value` as an int if it is one (a bool is not) within `[minimum, maximum]` (inclusive; `None`: unbounded).

    `expected` words what is allowed for the message (default: from the bounds), which names `name`.
    """
    if (
        isinstance(value, bool)
        or not isinstance(value, int)
        or (minimum is not None and value < minimum)
        or (maximum is not None and value > maximum)
    ):
        raise ValueError(f"`{name}` must be {expected or _describe('an integer', minimum, maximum)}, got {value!r}.")
    return int(value)


def check_int_pair(
    name: str, value: object, minimum: int = 1, expected: str | None = None, single: bool = True
) -> tuple[int, int]:
    """`value`, a pair of ints (a tuple or list, e.g. `(height, width)`) each at least `minimum`, or with `single` one
    int used for both, as a tuple of ints; else a `ValueError` naming `name`, worded by `expected` (default: from the
    bounds). NumPy integers count as ints (sizes often come from array shapes)."""
    if expected is None:
        pair = f"a pair of integers >= {minimum}"
        expected = f"an integer >= {minimum} or {pair}" if single else pair
    if single and _is_int(value):
        value = (value, value)
    if not isinstance(value, (tuple, list)) or len(value) != 2 or not all(_is_int(v) and v >= minimum for v in value):
        raise ValueError(f"`{name}` must be {expected}, got {value!r}.")
    return int(value[0]), int(value[1])


def _is_int(value: object) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))


def check_number(
    name: str,
    value: object,
    minimum: float | None = None,
    maximum: float | None = None,
    *,
    exclusive_minimum: bool = False,
    exclusive_maximum: bool = False,
    expected: str | None = None,
) -> float:
    """`value` as a float if it is a finite real number (a bool is not) within the bounds (`None`: unbounded).

    NaN and infinity always fail. `expected` words what is allowed for the message (default: from the bounds).
    """
    ok = not isinstance(value, bool) and isinstance(value, (int, float)) and math.isfinite(value)
    if ok and minimum is not None:
        ok = value > minimum if exclusive_minimum else value >= minimum
    if ok and maximum is not None:
        ok = value < maximum if exclusive_maximum else value <= maximum
    if not ok:
        words = expected or _describe("a finite number", minimum, maximum, exclusive_minimum, exclusive_maximum)
        raise ValueError(f"`{name}` must be {words}, got {value!r}.")
    return float(value)


def _describe(
    kind: str,
    minimum: float | None,
    maximum: float | None,
    exclusive_minimum: bool = False,
    exclusive_maximum: bool = False,
) -> str:
    if minimum is not None and maximum is not None:
        left, right = "(" if exclusive_minimum else "[", ")" if exclusive_maximum else "]"
        return f"{kind} in {left}{minimum:g}, {maximum:g}{right}"
    if minimum is not None:
        return f"{kind} {'>' if exclusive_minimum else '>='} {minimum:g}"
    if maximum is not None:
        return f"{kind} {'<' if exclusive_maximum else '<='} {maximum:g}"
    return kind


def check_image_tensor(
    name: str,
    value: object,
    channels: int | Sequence[int] | None = None,
    value_range: tuple[float, float] | None = (0.0, 1.0),
    min_size: int = 1,
) -> torch.Tensor:
    """Checks that `value` is a floating-point `[B, C, H, W]` tensor and returns it.

    Args:
        name: The argument's name, used in the error message.
        value: What the caller passed.
        channels: Allowed channel counts (`None`: any).
        value_range: Inclusive range every finite value must lie in (`None`: no range check). NaN and inf always
            fail.
        min_size: Smallest allowed height and width.
    """
    if not isinstance(value, torch.Tensor):
        raise ValueError(f"`{name}` must be a torch.Tensor of shape [B, C, H, W], got {type(value).__name__}.")
    if value.ndim != 4:
        raise ValueError(f"`{name}` must have shape [B, C, H, W], got shape {tuple(value.shape)}.")
    if not value.is_floating_point():
        raise ValueError(f"`{name}` must be a floating-point tensor, got dtype {value.dtype}.")
    if channels is not None:
        allowed = (channels,) if isinstance(channels, int) else tuple(channels)
        if value.shape[1] not in allowed:
            expected = " or ".join(str(c) for c in allowed)
            raise ValueError(f"`{name}` must have {expected} channels, got shape {tuple(value.shape)}.")
    if value.shape[0] < 1 or value.shape[2] < min_size or value.shape[3] < min_size:
        raise ValueError(
            f"`{name}` must have a batch of at least 1 and height and width of at least {min_size}, "
            f"got shape {tuple(value.shape)}."
        )
    if not torch.isfinite(value).all():
        raise ValueError(f"`{name}` contains NaN or infinite values.")
    if value_range is not None:
        lo, hi = value_range
        vmin, vmax = value.min().item(), value.max().item()
        if vmin < lo or vmax > hi:
            raise ValueError(f"`{name}` must have values in [{lo}, {hi}], got values in [{vmin:.4g}, {vmax:.4g}].")
    return value


def check_same_size(**tensors: torch.Tensor) -> None:
    """Checks that `[B, C, H, W]` tensors agree on batch size, height and width."""
    items = list(tensors.items())
    first_name, first = items[0]
    for name, value in items[1:]:
        if value.shape[0] != first.shape[0] or value.shape[-2:] != first.shape[-2:]:
            raise ValueError(
                f"`{name}` must have the batch size and spatial size of `{first_name}` "
                f"({first.shape[0]}, {tuple(first.shape[-2:])}), got shape {tuple(value.shape)}."
            )


def check_light_direction(light_direction: object, batch_size: int) -> torch.Tensor:
    """Checks a light vector `[3]` (shared) or `[batch_size, 3]` (per image) and returns it as `[batch_size, 3]`."""
    if not isinstance(light_direction, torch.Tensor):
        raise ValueError(
            f"`light_direction` must be a torch.Tensor of shape [3] or [{batch_size}, 3], "
            f"got {type(light_direction).__name__}."
        )
    if light_direction.ndim == 1:
        light_direction = light_direction[None].expand(batch_size, -1)
    if light_direction.shape != (batch_size, 3) or not torch.isfinite(light_direction).all():
        raise ValueError(
            f"`light_direction` must be finite with shape [3] or [{batch_size}, 3] (one per image), "
            f"got {tuple(light_direction.shape)}."
        )
    return light_direction
