"""Weight-free structure controls for a ControlNet: edges, line art and depth from images or height maps.

Everything is plain torch. With `periodic=True` (the default) every filter wraps around the image borders (circular
padding, Fourier-domain Gaussian blurs, per-image normalisations), so each preprocessor commutes with circular
shifts: the control of a tileable texture tiles, and `control(roll(x)) == roll(control(x))` up to float rounding.
With `periodic=False` the borders are replicated or mirrored instead.

All outputs are float32 `[B, 3, H, W]` in [0, 1], the layout `ChordMaterialGenerator(control_image=...)` takes.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import torch
import torch.nn.functional as F

from ...materials import Material
from ...utils.image_ops import gaussian_blur, luminance, resize, to_image_tensor
from ...utils.validation import check_int_pair, check_number

__all__ = [
    "CONTROL_KINDS",
    "CONTROL_SIGNALS",
    "ControlSignal",
    "control_image",
    "depth_from_height",
    "edge_map",
    "lineart",
]

# Hysteresis stops after this many growth steps at the latest (each step grows edges by one pixel).
_MAX_HYSTERESIS_STEPS = 4096


def _image(name: str, image: Any) -> torch.Tensor:
    """PIL / numpy / tensor image(s) -> float32 `[B, 3, H, W]` in [0, 1], errors naming the argument."""
    if isinstance(image, Material):
        image = image.basecolor
    return to_image_tensor(image, name)


def _pad(image: torch.Tensor, amount: int, periodic: bool) -> torch.Tensor:
    return F.pad(image, (amount,) * 4, mode="circular" if periodic else "replicate")


def _check_threshold(name: str, value: object) -> float:
    return check_number(name, value, 0.0, 1.0, expected="a number in [0, 1]")


def _check_non_negative(name: str, value: object) -> float:
    return check_number(name, value, 0.0, expected="a non-negative finite number")


def _to_rgb(single: torch.Tensor) -> torch.Tensor:
    return single.clamp(0, 1).expand(-1, 3, -1, -1).contiguous().float()


def sobel_magnitude(gray: torch.Tensor, periodic: bool = True) -> torch.Tensor:
    """Sobel gradient magnitude of `[B, 1, H, W]` (circular or replicated borders), same shape."""
    kernel_x = torch.tensor([[-1.0, 0.0, 1.0], [-2.0, 0.0, 2.0], [-1.0, 0.0, 1.0]], dtype=gray.dtype)
    kernels = torch.stack([kernel_x, kernel_x.t()]).unsqueeze(1).to(gray.device)  # [2, 1, 3, 3]
    gradients = F.conv2d(_pad(gray, 1, periodic), kernels)  # [B, 2, H, W]
    return gradients.pow(2).sum(dim=1, keepdim=True).sqrt()


def edge_map(
    image: Any, low: float = 0.1, high: float = 0.25, sigma: float = 1.0, periodic: bool = True
) -> torch.Tensor:
    r"""A binary edge map (white edges on black), Canny-like without non-maximum suppression.

    The luminance is smoothed by a Gaussian of `sigma` pixels, its Sobel magnitude divided by the image's largest
    magnitude, and the result thresholded with hysteresis: pixels at least `high` are edges, and pixels at least
    `low` become edges when connected (8-neighbourhood, through such pixels) to one. A flat image has no edges.

    Args:
        image: PIL image(s), `[H, W, C]` / `[B, H, W, C]` arrays or `[3, H, W]` / `[B, 3, H, W]` tensors in [0, 1]
            (a `Material`: its basecolor).
        low, high (`float`): Hysteresis thresholds, fractions of the image's strongest gradient, `low <= high`.
        sigma (`float`): Pre-smoothing in pixels (0: none).
        periodic (`bool`): Wrap around the borders (tileable inputs give tileable edges).

    Returns:
        `torch.Tensor`: `[B, 3, H, W]` float32 in {0, 1}.
    """
    low, high = _check_threshold("low", low), _check_threshold("high", high)
    if low > high:
        raise ValueError(f"`low` must not exceed `high`, got low={low} and high={high}.")
    sigma = _check_non_negative("sigma", sigma)
    gray = luminance(_image("image", image)).double()
    gray = gaussian_blur(gray, sigma, periodic=periodic)
    magnitude = sobel_magnitude(gray, periodic)
    peak = magnitude.amax(dim=(-2, -1), keepdim=True)
    relative = torch.where(peak > 1e-8, magnitude / peak.clamp(min=1e-8), torch.zeros_like(magnitude))
    weak = relative >= low
    edges = (relative >= high) & (peak > 1e-8)
    for _ in range(_MAX_HYSTERESIS_STEPS):
        grown = weak & (F.max_pool2d(_pad(edges.float(), 1, periodic), 3, stride=1) > 0)
        if torch.equal(grown, edges):
            break
        edges = grown
    return _to_rgb(edges.float())


def lineart(
    image: Any,
    sigma: float = 1.0,
    k: float = 1.6,
    sharpness: float = 40.0,
    threshold: float = 0.005,
    white_lines: bool = True,
    periodic: bool = True,
) -> torch.Tensor:
    r"""A soft line drawing from a difference of Gaussians (an XDoG-style filter).

    Line strength is where the luminance is darker than its wider surround: `d = G_{k sigma} * L - G_sigma * L`
    (positive along dark lines and on the dark side of edges); the line value is
    `tanh(sharpness * max(d - threshold, 0))`, in [0, 1).

    Args:
        image: As `edge_map`.
        sigma (`float`): Scale of the lines in pixels (> 0); `k` (> 1) the surround's scale relative to it.
        sharpness (`float`): Gain of the soft threshold (higher: crisper, more binary lines).
        threshold (`float`): Differences below this are no line (suppresses noise and flat texture).
        white_lines (`bool`, defaults to `True`): White lines on black, the convention of ControlNet line-art
            models (their annotators invert the drawing); `False` gives a drawing, dark lines on white.
        periodic (`bool`): Wrap around the borders.

    Returns:
        `torch.Tensor`: `[B, 3, H, W]` float32 in [0, 1].
    """
    sigma = _check_non_negative("sigma", sigma)
    if sigma == 0:
        raise ValueError("`sigma` must be positive for line art.")
    k = check_number("k", k, 1.0, exclusive_minimum=True, expected="a finite number above 1")
    sharpness = _check_non_negative("sharpness", sharpness)
    threshold = _check_non_negative("threshold", threshold)
    if not isinstance(white_lines, bool):
        raise ValueError(f"`white_lines` must be a bool, got {white_lines!r}.")
    gray = luminance(_image("image", image)).double()
    difference = gaussian_blur(gray, k * sigma, periodic) - gaussian_blur(gray, sigma, periodic)
    lines = torch.tanh(sharpness * (difference - threshold).clamp(min=0))
    return _to_rgb(lines if white_lines else 1 - lines)


def depth_from_height(height: Any, invert: bool = False) -> torch.Tensor:
    r"""A depth-like control from a height map: the height rescaled to [0, 1] per image, as grey RGB.

    Depth ControlNets take near as bright; the height's highest point is nearest the viewer of a top-down texture,
    so by default high = white (`invert=True`: high = black). A flat height gives mid grey (0.5).

    Args:
        height: `[H, W]`, `[1, H, W]`, `[B, 1, H, W]` tensor (`[B, 3, H, W]`: its luminance), an image (its
            luminance), or a `Material` (its height).
        invert (`bool`): Swap near and far.

    Returns:
        `torch.Tensor`: `[B, 3, H, W]` float32 in [0, 1].
    """
    if isinstance(height, Material):
        height = height.height
    if not isinstance(invert, bool):
        raise ValueError(f"`invert` must be a bool, got {invert!r}.")
    if isinstance(height, torch.Tensor) and height.ndim in (2, 3, 4) and height.is_floating_point():
        tensor = height.float()
        while tensor.ndim < 4:
            tensor = tensor.unsqueeze(0)
        if tensor.shape[1] == 3:  # an RGB image of a height map: its grey value
            tensor = luminance(tensor)
        if tensor.shape[1] != 1:
            raise ValueError(f"`height` must have one or three channels, got shape {tuple(height.shape)}.")
        if not torch.isfinite(tensor).all():
            raise ValueError("`height` must be finite.")
    else:
        tensor = luminance(_image("height", height))  # greyscale is repeated to RGB, so this is the grey value
    low = tensor.amin(dim=(-2, -1), keepdim=True)
    span = tensor.amax(dim=(-2, -1), keepdim=True) - low
    depth = torch.where(span > 1e-12, (tensor - low) / span.clamp(min=1e-12), torch.full_like(tensor, 0.5))
    return _to_rgb(1 - depth if invert else depth)


def _check_size(size: Any) -> tuple[int, int] | None:
    if size is None:
        return None
    if isinstance(size, int) and not isinstance(size, bool):
        size = (size, size)
    return check_int_pair("size", size, 1, "a positive int or (height, width)")


def control_image(kind: str, image_or_height: Any, size: Any = None, periodic: bool = True, **kwargs: Any):
    r"""A ControlNet condition of the given kind, at `size`.

    Args:
        kind (`str`): `"edges"` (`edge_map`), `"lineart"` (`lineart`) or `"depth"` (`depth_from_height`).
        image_or_height: The image (edges, line art) or height map (depth); a `Material` gives its basecolor or
            its height.
        size (`int` or `(height, width)`, *optional*): Output size; the input is first resized to it (periodically
            when `periodic`, so a tileable input stays tileable), then filtered. `None` keeps the input's size.
        periodic (`bool`): Wrap-around filtering (edges and line art).
        kwargs: Further arguments of the chosen preprocessor.

    Returns:
        `torch.Tensor`: `[B, 3, H, W]` float32 in [0, 1].
    """
    if kind not in CONTROL_SIGNALS:
        raise ValueError(f"`kind` must be one of {CONTROL_KINDS}, got {kind!r}.")
    signal = CONTROL_SIGNALS[kind]
    target = _check_size(size)
    if signal.input_channels == 1:  # a height map: made at its own size, then resampled
        control = signal.preprocessor(image_or_height, **kwargs)
        if target is not None and tuple(control.shape[-2:]) != target:
            # Rescaling after normalising keeps [0, 1]; resampling a height map is smooth anyway.
            control = _resample(control[:, :1], target, periodic).expand(-1, 3, -1, -1).contiguous()
        return control
    image = _image("image_or_height", image_or_height)
    if target is not None:
        image = _resample(image, target, periodic)
    return signal.preprocessor(image, periodic=periodic, **kwargs)


def _resample(tensor: torch.Tensor, size: tuple[int, int], periodic: bool) -> torch.Tensor:
    return resize(tensor, size, periodic=periodic, resample="bicubic").clamp(0, 1)


@dataclass(frozen=True)
class ControlSignal:
    """A kind of ControlNet condition: how to make it without weights, and what to follow it with.

    Args:
        kind (`str`): Its name (`"edges"`, ...).
        preprocessor (`Callable`): `preprocessor(input, **kwargs)` -> `[B, 3, H, W]` in [0, 1].
        input_channels (`int`): What the preprocessor reads: 3 (an image) or 1 (a height map).
        default_controlnet (`str`): Hub id of the SDXL ControlNet trained on this condition.
        description (`str`): One line for help texts: what the condition is made from.
    """

    kind: str
    preprocessor: Callable[..., torch.Tensor]
    input_channels: int
    default_controlnet: str
    description: str


# The control signals: a new one is one entry here (and its preprocessor above).
CONTROL_SIGNALS: dict[str, ControlSignal] = {
    signal.kind: signal
    for signal in (
        ControlSignal(
            "edges", edge_map, 3, "diffusers/controlnet-canny-sdxl-1.0", "edges of the upload (Canny-like, periodic)"
        ),
        ControlSignal(
            "lineart",
            lineart,
            3,
            "xinsir/controlnet-scribble-sdxl-1.0",
            "line art drawn from the upload (or upload a drawing, dark lines on white; the control map shows it as "
            "the ControlNet reads it, white lines on black)",
        ),
        ControlSignal(
            "depth",
            depth_from_height,
            1,
            "diffusers/controlnet-depth-sdxl-1.0",
            "the upload read as a height map (white = high)",
        ),
    )
}
CONTROL_KINDS: tuple[str, ...] = tuple(CONTROL_SIGNALS)
