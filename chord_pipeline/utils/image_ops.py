"""Image operations shared by the whole package: inputs to tensors, tensors to PIL, resizing that respects tiling,
luminance, a Gaussian blur that respects tiling and a small median filter.

Every image here is a float `[B, C, H, W]` tensor in [0, 1] unless a function says otherwise.

- `to_image_tensor` / `to_mask_tensor` turn PIL images, numpy arrays and tensors into that layout, with errors that
  name the caller's argument; `to_pil` / `to_pil_images` / `to_numpy` / `quantize` go back.
- `resize` and `resize_periodic`: antialiased resampling, bilinear (triangle filter) or bicubic (Keys' cubic,
  `a = -0.5`), the filters of `torch.nn.functional.interpolate(..., antialias=True)`. `resize_periodic` wraps the
  filter taps around the borders, so a resized tileable image still tiles; in the interior it equals `interpolate`.
- `luminance` with the named weight tables `REC709` and `REC601`.
- `gaussian_blur`: exact Gaussian smoothing in the Fourier domain, on the torus (`periodic`) or on the image's mirror
  extension.

The module sits at the bottom of the package: it imports nothing from `chord_pipeline` above `utils`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Literal

import numpy as np
import PIL.Image
import torch
import torch.nn.functional as F

from .validation import check_int, check_int_pair, check_number, size_problem

__all__ = [
    "REC601",
    "REC709",
    "RESAMPLE_FILTERS",
    "ImageInput",
    "ResampleFilter",
    "gaussian_blur",
    "luminance",
    "median_filter",
    "quantize",
    "resize",
    "resize_periodic",
    "to_image_tensor",
    "to_mask_tensor",
    "to_numpy",
    "to_pil",
    "to_pil_images",
]

ImageInput = PIL.Image.Image | np.ndarray | torch.Tensor | Sequence[PIL.Image.Image | np.ndarray | torch.Tensor]
ResampleFilter = Literal["bilinear", "bicubic"]
RESAMPLE_FILTERS: tuple[str, ...] = ("bilinear", "bicubic")

# ITU-R BT.709 luma weights (sRGB primaries); they sum to one, so a grey pixel (R = G = B) keeps its value.
REC709: tuple[float, float, float] = (0.2126, 0.7152, 0.0722)
# ITU-R BT.601 luma weights as torchvision's `rgb_to_grayscale` rounds them (0.2989, not 0.299).
REC601: tuple[float, float, float] = (0.2989, 0.587, 0.114)

_PIL_16BIT_MODES = ("I;16", "I;16B", "I;16L", "I")
# Keys' cubic convolution with a = -0.5, as PIL and torch's antialiased bicubic use it.
_CUBIC_A = -0.5


# ---------------------------------------------------------------------------------------------------- inputs


def to_image_tensor(image: ImageInput, name: str = "image", single: bool = False, min_size: int = 2) -> torch.Tensor:
    """PIL image(s), numpy array(s) or tensors -> float32 `[B, 3, H, W]` in [0, 1].

    Args:
        image: PIL images (8- or 16-bit), numpy arrays `[H, W]`, `[H, W, C]` or `[B, H, W, C]` (uint8, uint16 or
            float in [0, 1]), tensors `[C, H, W]` or `[B, C, H, W]` (uint8 or float in [0, 1]), with C in 1, 3 or 4,
            or a list of them of one size. Greyscale is repeated to RGB, alpha dropped.
        name: The caller's argument name, used in error messages.
        single: Require exactly one image (`B == 1`).
        min_size: The smallest height and width allowed, in pixels.

    Raises:
        ValueError: Naming `name`, for an unsupported type, dtype, layout, value range or a mixed-size list.
    """
    tensor = _to_image_tensor(image, name)
    if single and tensor.shape[0] != 1:
        raise ValueError(f"`{name}` must be a single image, got a batch of {tensor.shape[0]}.")
    problem = size_problem(tensor.shape[-1], tensor.shape[-2], min_size)
    if problem is not None:
        raise ValueError(f"`{name}` {problem}.")
    return tensor


def _to_image_tensor(image: object, name: str) -> torch.Tensor:
    if isinstance(image, (list, tuple)):
        if not image:
            raise ValueError(f"`{name}` is an empty list.")
        parts = [_to_image_tensor(item, name) for item in image]
        sizes = {tuple(part.shape[-2:]) for part in parts}
        if len(sizes) > 1:
            raise ValueError(f"`{name}` must hold images of one size to be batched, got sizes {sorted(sizes)}.")
        return torch.cat(parts)
    if isinstance(image, PIL.Image.Image):
        if image.mode in _PIL_16BIT_MODES:
            array = np.asarray(image, dtype=np.float32) / 65535.0
            return _to_image_tensor(np.clip(array, 0, 1), name)
        return _to_image_tensor(np.asarray(image.convert("RGB")), name)
    if isinstance(image, np.ndarray):
        return _to_image_tensor(_array_to_tensor(image, name), name)
    if isinstance(image, torch.Tensor):
        return _check_image(image, name)
    raise ValueError(
        f"`{name}` must be a PIL image, numpy array, torch tensor or a list of them, got {type(image).__name__}."
    )


def _array_to_tensor(image: np.ndarray, name: str) -> torch.Tensor:
    """Channels-last numpy image(s) -> float32 `[B, C, H, W]` (not yet range-checked)."""
    if image.dtype == np.uint8:
        array = image.astype(np.float32) / 255.0
    elif image.dtype == np.uint16:
        array = image.astype(np.float32) / 65535.0
    elif np.issubdtype(image.dtype, np.floating):
        array = image.astype(np.float32)
    else:
        raise ValueError(f"`{name}` arrays must be uint8, uint16 or float, got dtype {image.dtype}.")
    if array.ndim == 2:
        array = array[..., None]
    if array.ndim == 3:
        array = array[None]
    if array.ndim != 4 or array.shape[-1] not in (1, 3, 4):
        raise ValueError(f"`{name}` arrays must be [H,W], [H,W,C] or [B,H,W,C] with C in 1/3/4, got {image.shape}.")
    return torch.from_numpy(np.ascontiguousarray(array)).permute(0, 3, 1, 2)


def _check_image(image: torch.Tensor, name: str) -> torch.Tensor:
    """A uint8 or float `[C, H, W]` / `[B, C, H, W]` tensor -> checked float32 `[B, 3, H, W]` in [0, 1]."""
    tensor = image
    if tensor.dtype == torch.uint8:
        tensor = tensor.float() / 255.0
    elif not tensor.is_floating_point():
        raise ValueError(f"`{name}` tensors must be uint8 or floating point, got dtype {tensor.dtype}.")
    if tensor.ndim == 3:
        tensor = tensor[None]
    if tensor.ndim != 4 or tensor.shape[1] not in (1, 3, 4):
        raise ValueError(f"`{name}` tensors must be [C,H,W] or [B,C,H,W] with C in 1/3/4, got {tuple(image.shape)}.")
    tensor = tensor[:, :3] if tensor.shape[1] == 4 else tensor
    tensor = tensor.expand(-1, 3, -1, -1) if tensor.shape[1] == 1 else tensor
    tensor = tensor.float()
    if not torch.isfinite(tensor).all():
        raise ValueError(f"`{name}` contains NaN or infinite values.")
    low, high = tensor.min().item(), tensor.max().item()
    if low < 0.0 or high > 1.0:
        raise ValueError(f"`{name}` values must be in [0, 1], got [{low:.4g}, {high:.4g}].")
    return tensor.contiguous()


def to_mask_tensor(mask: PIL.Image.Image | np.ndarray | torch.Tensor, name: str = "mask") -> torch.Tensor:
    """A single-channel mask -> float32 `[1, 1, H, W]` CPU tensor in [0, 1].

    Args:
        mask: A PIL image (converted to "L"), a numpy array `[H, W]` or `[H, W, C]` (its first channel), or a tensor
            `[H, W]`, `[1, H, W]` or `[1, 1, H, W]`; uint8 is read as 0-255, anything else as values in [0, 1].
        name: The caller's argument name, used in error messages.
    """
    if isinstance(mask, PIL.Image.Image):
        tensor = torch.from_numpy(np.asarray(mask.convert("L"), dtype=np.float32) / 255.0)
    elif isinstance(mask, np.ndarray):
        array = mask.astype(np.float32) / 255.0 if mask.dtype == np.uint8 else mask.astype(np.float32)
        tensor = torch.from_numpy(np.ascontiguousarray(array))
        if tensor.ndim == 3:  # [H, W, C]
            tensor = tensor[..., 0]
    elif isinstance(mask, torch.Tensor):
        tensor = mask.float() / 255.0 if mask.dtype == torch.uint8 else mask.float()
        while tensor.ndim > 2 and tensor.shape[0] == 1:
            tensor = tensor[0]
    else:
        raise ValueError(f"`{name}` must be a PIL image, numpy array or torch tensor, got {type(mask).__name__}.")
    if tensor.ndim != 2:
        raise ValueError(f"`{name}` must be a single-channel [H, W] mask, got shape {tuple(mask.shape)}.")
    if tensor.numel() and (tensor.min() < 0 or tensor.max() > 1):
        raise ValueError(f"`{name}` values must lie in [0, 1] (or 0-255 for uint8).")
    return tensor[None, None].cpu()


# --------------------------------------------------------------------------------------------------- outputs


def to_numpy(images: torch.Tensor) -> np.ndarray:
    """`[B, C, H, W]` -> `[B, H, W, C]` float32 numpy (values unchanged)."""
    return images.detach().float().cpu().permute(0, 2, 3, 1).numpy()


def quantize(image: torch.Tensor, bit_depth: int = 8) -> np.ndarray:
    """`[..., C, H, W]` -> channels-last `[..., H, W, C]` uint8 (`bit_depth=8`) or uint16 (16) numpy.

    Values are clamped to [0, 1] and rounded to the nearest code (ties to even), so decoding a file and quantizing
    it again gives back its codes.
    """
    if bit_depth not in (8, 16):
        raise ValueError(f"`bit_depth` must be 8 or 16, got {bit_depth!r}.")
    scale, dtype = (255.0, np.uint8) if bit_depth == 8 else (65535.0, np.uint16)
    codes = torch.round(image.detach().float().cpu().clamp(0.0, 1.0) * scale).movedim(-3, -1).numpy()
    return np.ascontiguousarray(codes.astype(dtype))


def to_pil(image: torch.Tensor) -> PIL.Image.Image:
    """One `[C, H, W]` or `[1, C, H, W]` image (C = 1, 3 or 4) -> an 8-bit PIL image ("L", "RGB" or "RGBA").

    Values are clamped to [0, 1]; range checks, where wanted, are the caller's (see `chord_pipeline.io.to_pil`).
    """
    if not isinstance(image, torch.Tensor) or image.ndim not in (3, 4) or (image.ndim == 4 and image.shape[0] != 1):
        shape = tuple(image.shape) if isinstance(image, torch.Tensor) else type(image).__name__
        raise ValueError(f"`image` must be a [C, H, W] or [1, C, H, W] tensor, got {shape}.")
    return to_pil_images(image if image.ndim == 4 else image[None])[0]


def to_pil_images(images: torch.Tensor) -> list[PIL.Image.Image]:
    """`[B, C, H, W]` (C = 1, 3 or 4) -> `B` 8-bit PIL images ("L", "RGB" or "RGBA"), values clamped to [0, 1]."""
    if not isinstance(images, torch.Tensor) or images.ndim != 4 or images.shape[1] not in (1, 3, 4):
        shape = tuple(images.shape) if isinstance(images, torch.Tensor) else type(images).__name__
        raise ValueError(f"`images` must be a [B, C, H, W] tensor with C in 1/3/4, got {shape}.")
    # `fromarray` infers "L", "RGB" or "RGBA" from the shape of a uint8 array.
    return [PIL.Image.fromarray(item[..., 0] if item.shape[-1] == 1 else item) for item in quantize(images, 8)]


# -------------------------------------------------------------------------------------------------- resizing


def resize(
    image: torch.Tensor, size: tuple[int, int], periodic: bool = False, resample: ResampleFilter = "bilinear"
) -> torch.Tensor:
    """Antialiased resize of `[B, C, H, W]` to `size = (height, width)`; a no-op when the size already matches.

    Args:
        image: The images, floating point.
        size: `(height, width)` in pixels.
        periodic: Wrap the filter taps around the borders (`resize_periodic`: a tileable image stays tileable);
            otherwise `torch.nn.functional.interpolate` with `antialias=True` (edges clamped).
        resample: `"bilinear"` (triangle filter) or `"bicubic"` (Keys' cubic, `a = -0.5`; it overshoots, so clamp
            the result where values must stay in range).
    """
    if resample not in RESAMPLE_FILTERS:
        raise ValueError(f"`resample` must be one of {RESAMPLE_FILTERS}, got {resample!r}.")
    if periodic:
        return resize_periodic(image, size, resample)
    size = _check_size(size)
    if tuple(image.shape[-2:]) == size:
        return image
    return F.interpolate(image, size=size, mode=resample, align_corners=False, antialias=True)


def resize_periodic(image: torch.Tensor, size: tuple[int, int], resample: ResampleFilter = "bilinear") -> torch.Tensor:
    """Antialiased resize of `[..., H, W]` whose filter taps wrap around the borders, so tileable images stay
    tileable. In the interior it equals `interpolate(mode=resample, antialias=True, align_corners=False)`.

    Args:
        image: The images, floating point.
        size: `(height, width)` in pixels.
        resample: `"bilinear"` (triangle filter) or `"bicubic"` (Keys' cubic, `a = -0.5`; it overshoots).
    """
    if resample not in RESAMPLE_FILTERS:
        raise ValueError(f"`resample` must be one of {RESAMPLE_FILTERS}, got {resample!r}.")
    height, width = _check_size(size)
    if tuple(image.shape[-2:]) == (height, width):
        return image
    image = _resize_axis_periodic(image, height, -2, resample)
    return _resize_axis_periodic(image, width, -1, resample)


def _check_size(size: object) -> tuple[int, int]:
    return check_int_pair("size", size, 1, "a (height, width) pair of positive integers", single=False)


def _triangle(distance: torch.Tensor) -> torch.Tensor:
    return (1.0 - distance).clamp(min=0.0)


def _cubic(distance: torch.Tensor) -> torch.Tensor:
    a = _CUBIC_A
    near = ((a + 2.0) * distance - (a + 3.0)) * distance * distance + 1.0
    far = ((a * distance - 5.0 * a) * distance + 8.0 * a) * distance - 4.0 * a
    return torch.where(distance < 1.0, near, torch.where(distance < 2.0, far, torch.zeros_like(distance)))


# Each filter with its support (half-width) in output-pixel-scaled input pixels.
_FILTERS: dict[str, tuple[Callable[[torch.Tensor], torch.Tensor], float]] = {
    "bilinear": (_triangle, 1.0),
    "bicubic": (_cubic, 2.0),
}


def _resize_axis_periodic(image: torch.Tensor, out_size: int, dim: int, resample: str) -> torch.Tensor:
    """Resamples one axis with wrap-around taps (the weights of PIL's and torch's antialiased filters)."""
    in_size = image.shape[dim]
    if in_size == out_size:
        return image
    kernel, support = _FILTERS[resample]
    scale = in_size / out_size
    stretch = max(scale, 1.0)  # the filter widens with the downscale factor (antialiasing)
    reach = support * stretch  # in input pixels
    centers = (torch.arange(out_size, dtype=torch.float64) + 0.5) * scale  # in input pixel units
    first = torch.floor(centers - reach).long()
    taps = int(math.ceil(2 * reach)) + 2
    indices = first[:, None] + torch.arange(taps)[None, :]  # [out, taps]
    distance = (indices.double() + 0.5 - centers[:, None]).abs() / stretch
    weights = kernel(distance)
    weights = weights / weights.sum(dim=1, keepdim=True)
    indices = indices % in_size
    moved = image.movedim(dim, -1)  # [..., in]
    gathered = moved[..., indices.reshape(-1).to(image.device)].reshape(*moved.shape[:-1], out_size, taps)
    resized = (gathered * weights.to(image.device, image.dtype)).sum(dim=-1)
    return resized.movedim(-1, dim)


# -------------------------------------------------------------------------------------------------- filters


def median_filter(image: torch.Tensor, size: int) -> torch.Tensor:
    """The median of each pixel's `size` x `size` window (odd `size`, reflected borders) of `[B, 1, h, w]` images.

    For small images (the light search's 64 px): the windows are selected on the CPU with numpy's introselect,
    several times faster than `torch.median` over unfolded windows, with the same values (the middle element of an
    odd window is exact in any dtype).
    """
    size = check_int("size", size, minimum=1, expected="an odd positive integer")
    if size % 2 == 0:
        raise ValueError(f"`size` must be an odd positive integer, got {size}.")
    pad = size // 2
    work = image.detach().cpu()
    if work.dtype not in (torch.float32, torch.float64):
        work = work.float()  # (numpy has no bfloat16; half precision widens exactly)
    padded = np.pad(work.numpy(), [(0, 0)] * (work.ndim - 2) + [(pad, pad), (pad, pad)], mode="reflect")
    windows = np.lib.stride_tricks.sliding_window_view(padded, (size, size), axis=(-2, -1))  # [..., h, w, size, size]
    windows = windows.reshape(*work.shape, size * size)
    middle = size * size // 2
    median = np.partition(windows, middle, axis=-1)[..., middle]
    return torch.from_numpy(median).view(image.shape).to(image.device, image.dtype)


def luminance(rgb: torch.Tensor, weights: Sequence[float] = REC709) -> torch.Tensor:
    """Weighted sum of the three channels of `[..., 3, H, W]` -> `[..., 1, H, W]` (Rec. 709 luma by default; pass
    `REC601` for the older weights). Applied to whatever values it is given (gamma-encoded or linear)."""
    if not isinstance(rgb, torch.Tensor) or rgb.ndim < 3 or rgb.shape[-3] != 3:
        shape = tuple(rgb.shape) if isinstance(rgb, torch.Tensor) else type(rgb).__name__
        raise ValueError(f"`rgb` must be a [..., 3, H, W] tensor, got {shape}.")
    if len(weights) != 3:
        raise ValueError(f"`weights` must be three numbers (R, G, B), got {weights!r}.")
    table = torch.tensor(tuple(weights), dtype=rgb.dtype, device=rgb.device).view(3, 1, 1)
    return (rgb * table).sum(dim=-3, keepdim=True)


def gaussian_blur(image: torch.Tensor, sigma: float | tuple[float, float], periodic: bool = True) -> torch.Tensor:
    """Gaussian blur of `[..., H, W]` with standard deviation `sigma` pixels, exact on the torus (`periodic`) or on
    the image's mirror extension (no seams, no dark borders from zero padding).

    Computed in the Fourier domain: the transfer function of a Gaussian is `exp(-sigma^2 w^2 / 2)`, `w` the angular
    frequency. float16 / bfloat16 images are filtered in float32 and returned in their own dtype.

    Args:
        image: Floating-point `[..., H, W]` tensor.
        sigma: Standard deviation in pixels, one value or `(rows, cols)`; 0 leaves that axis alone (both 0: `image`
            itself is returned).
        periodic: Blur on the torus (tileable images stay tileable) instead of the mirror extension.
    """
    if not isinstance(image, torch.Tensor) or image.ndim < 2 or not image.is_floating_point():
        raise ValueError("`image` must be a floating-point torch.Tensor of shape [..., H, W].")
    expected = "a non-negative number or a (rows, cols) pair of them"
    pair = (sigma, sigma) if isinstance(sigma, (int, float)) else sigma
    if not isinstance(pair, (tuple, list)) or len(pair) != 2:
        raise ValueError(f"`sigma` must be {expected}, got {sigma!r}.")
    sigma_y, sigma_x = (check_number("sigma", s, 0.0, expected=expected) for s in pair)
    if sigma_y == 0 and sigma_x == 0:
        return image
    height, width = image.shape[-2:]
    if not periodic:
        mirrored = torch.cat([image, image.flip(-2)], dim=-2)
        mirrored = torch.cat([mirrored, mirrored.flip(-1)], dim=-1)
        return gaussian_blur(mirrored, (sigma_y, sigma_x), periodic=True)[..., :height, :width]
    real = image.float() if image.dtype in (torch.float16, torch.bfloat16) else image
    rows = torch.fft.fftfreq(height, device=image.device, dtype=real.dtype) * 2 * math.pi
    cols = torch.fft.rfftfreq(width, device=image.device, dtype=real.dtype) * 2 * math.pi
    if sigma_y == sigma_x:
        exponent = sigma_y**2 * (rows[:, None] ** 2 + cols[None, :] ** 2)
    else:
        exponent = sigma_y**2 * rows[:, None] ** 2 + sigma_x**2 * cols[None, :] ** 2
    blurred = torch.fft.irfft2(torch.fft.rfft2(real) * torch.exp(-0.5 * exponent), s=(height, width))
    return blurred.to(image.dtype)
