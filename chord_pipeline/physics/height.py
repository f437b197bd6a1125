"""Height maps from normal maps and back: least-squares integration that tiles without seams.

Frame. Normal maps are encoded in [0, 1] (`vector = 2 * encoded - 1`) in Chord's native DirectX (Y-down) frame: R
is the component along the image columns (pointing right, +col), G the component along the image rows pointing
*down* (+row) and B the component out of the surface (see `chord_pipeline.physics.normals`). OpenGL (Y-up) maps
differ only by the sign of G. A height field `h(row, col)` (larger = closer to the viewer) seen with strength `s`
has the surface normal `(-s * dh/dcol, -s * dh/drow, 1)` as (R, G, B), normalised: a bump's normals lean away from
its peak, so right of a peak R > 0.5 and below it G > 0.5 (DirectX).

Discretisation. Slopes live on a staggered grid: the slope stored at pixel `(r, c)` is the forward difference
`h[r, c + 1] - h[r, c]` along the columns and `h[r + 1, c] - h[r, c]` along the rows. `height_to_normal` writes
exactly these differences and `normal_to_height` inverts exactly these operators, so a round trip recovers the
height up to its mean and scale. For a normal map sampled at pixel centres (a network's output, an analytic
surface) the recovered height therefore sits half a pixel right of and below the true one; `sampling="centered"`
uses the same operators moved half a pixel back onto the pixel centres instead, at the price of an inexact round
trip.

Why periodic integration. Chord predicts tileable materials, so the height must tile too. Integrating in the
Fourier domain on the torus (Frankot and Chellappa 1988, with the discrete operators of Simchony et al. 1990)
gives a height that is periodic by construction: its wrap-around step is just another interior step. The reference
ComfyUI node instead windows the gradients before its Fourier solve, which distorts the height near the borders
and leaves it non-periodic, so it shows a seam when tiled. For maps that do not tile, `mode="mirror"` solves on
the even (mirror) extension of the image instead, which imposes zero-slope (Neumann) borders without windowing or
zero padding (equivalent to the cosine-transform solver of Simchony et al. 1990).
"""

from __future__ import annotations

import math
from typing import Literal

import torch

from ..utils.validation import check_bool, check_image_tensor, check_number
from .normals import NORMAL_CONVENTIONS, NormalConvention, decode_normal, encode_normal

IntegrationMode = Literal["periodic", "mirror"]
INTEGRATION_MODES: tuple[str, ...] = ("periodic", "mirror")
GradientSampling = Literal["staggered", "centered"]
GRADIENT_SAMPLINGS: tuple[str, ...] = ("staggered", "centered")

# Smallest out-of-surface component used when turning a normal into slopes: it caps the slope at 1 / 0.05 = 20
# height units per pixel (about 87 degrees), so grazing or back-facing pixels that a network may emit (B <= 0)
# cannot inject near-infinite gradients that the least-squares solve would smear over the whole map.
DEFAULT_MIN_NORMAL_Z = 0.05


def _check_choice(name: str, value: object, choices: tuple[str, ...]) -> None:
    if value not in choices:
        raise ValueError(f"`{name}` must be one of {choices}, got {value!r}.")


def _check_positive_finite(name: str, value: object) -> float:
    return check_number(name, value, 0.0, exclusive_minimum=True)


def _check_min_normal_z(value: object) -> float:
    return check_number("min_normal_z", value, 0.0, 1.0, exclusive_minimum=True, expected="a number in (0, 1]")


def normal_to_gradients(
    normal: torch.Tensor,
    normal_convention: NormalConvention = "directx",
    min_normal_z: float = DEFAULT_MIN_NORMAL_Z,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Slopes of the surface that an encoded normal map describes.

    Args:
        normal: Encoded normal map `[B, 3, H, W]` in [0, 1].
        normal_convention: `"directx"` (G points down the image, Chord's native frame) or `"opengl"` (G points up).
        min_normal_z: The out-of-surface component is clamped to at least this before dividing, which caps the
            slope at `1 / min_normal_z` height units per pixel.

    Returns:
        `(p, q)`, each `[B, 1, H, W]`: `p = dh/dcol = -n_R / n_B` and `q = dh/drow = -n_G / n_B` (DirectX `n_G`), in
        height units per pixel for a normal made with strength 1.
    """
    check_image_tensor("normal", normal, channels=3, min_size=1)
    _check_choice("normal_convention", normal_convention, NORMAL_CONVENTIONS)
    min_normal_z = _check_min_normal_z(min_normal_z)
    return _slopes(normal, normal_convention, min_normal_z)


def _slopes(
    normal: torch.Tensor, normal_convention: NormalConvention, min_normal_z: float
) -> tuple[torch.Tensor, torch.Tensor]:
    vectors = decode_normal(normal)
    n_r, n_g, n_b = vectors[:, 0:1], vectors[:, 1:2], vectors[:, 2:3]
    if normal_convention == "opengl":
        n_g = -n_g
    n_b = n_b.clamp(min=min_normal_z)
    return -n_r / n_b, -n_g / n_b


def _mirror_extend_gradients(
    p: torch.Tensor, q: torch.Tensor, sampling: GradientSampling
) -> tuple[torch.Tensor, torch.Tensor]:
    """Gradients of the even (half-sample symmetric) extension of `h` to `[2H, 2W]`.

    Mirroring `h` about the edge between pixel `W - 1` and `W` (and about `-1/2`) keeps it even, so the column slope
    `p` is odd along the columns and even along the rows (and `q` the other way round). Centred slopes mirror as they
    are. Staggered slopes that cross a mirror axis, column `W - 1` and `2W - 1` of `p`, are exactly zero: the input's
    last column of `p` (and last row of `q`) is the slope towards a pixel outside the image, so it is dropped.
    """
    if sampling == "centered":
        p_odd = torch.cat([p, -p.flip(-1)], dim=-1)
        q_odd = torch.cat([q, -q.flip(-2)], dim=-2)
    else:
        zero_col = torch.zeros_like(p[..., :1])
        p_odd = torch.cat([p[..., :-1], zero_col, -p[..., :-1].flip(-1), zero_col], dim=-1)
        zero_row = torch.zeros_like(q[..., :1, :])
        q_odd = torch.cat([q[..., :-1, :], zero_row, -q[..., :-1, :].flip(-2), zero_row], dim=-2)
    return torch.cat([p_odd, p_odd.flip(-2)], dim=-2), torch.cat([q_odd, q_odd.flip(-1)], dim=-1)


def _difference_symbol(omega: torch.Tensor, sampling: GradientSampling) -> torch.Tensor:
    """Fourier symbol of the difference operator at angular frequencies `omega` (radians per pixel)."""
    if sampling == "staggered":
        # The forward difference h[n + 1] - h[n] multiplies the spectrum by e^{i w} - 1.
        return torch.polar(torch.ones_like(omega), omega) - 1.0
    # The same difference shifted back by half a pixel, 2i sin(w / 2), is centred on the pixel. A centred slope
    # cannot see the Nyquist (checkerboard) mode, whose samples all have zero slope, so its symbol is 0 there.
    symbol = 2.0 * torch.sin(omega / 2.0)
    symbol = torch.where(omega.abs() >= math.pi, torch.zeros_like(symbol), symbol)
    return torch.complex(torch.zeros_like(symbol), symbol)


def integrate_gradients_periodic(
    p: torch.Tensor, q: torch.Tensor, sampling: GradientSampling = "staggered"
) -> torch.Tensor:
    """Least-squares height from slopes on the torus (Simchony et al. 1990).

    Minimises `sum (D_col h - p)^2 + (D_row h - q)^2` with indices taken modulo the size, where `D` is the forward
    difference `h[n + 1] - h[n]` (`sampling="staggered"`) or that difference moved half a pixel back onto the pixel
    (`"centered"`). In the Fourier domain `D` is multiplication by a symbol `d`, so the normal equations
    `D^T D h = D^T g` diagonalise to `H = (conj(d_col) P + conj(d_row) Q) / (|d_col|^2 + |d_row|^2)`: the discrete
    counterpart of Frankot and Chellappa (1988), and for staggered slopes an exact inverse of the discrete gradient.
    The mean (DC) is set to 0.

    Args:
        p: Slope along the columns `[B, 1, H, W]` (height units per pixel).
        q: Slope along the rows `[B, 1, H, W]`.
        sampling: `"staggered"`: `p[r, c]` is the slope from pixel `c` to `c + 1` (as `height_to_normal` writes
            it). `"centered"`: the slope at the pixel centre (as an analytic or predicted normal map is sampled).

    Returns:
        Zero-mean height `[B, 1, H, W]` in pixel units, exactly periodic.
    """
    check_image_tensor("p", p, channels=1, value_range=None, min_size=2)
    check_image_tensor("q", q, channels=1, value_range=None, min_size=2)
    if p.shape != q.shape or p.dtype != q.dtype or p.device != q.device:
        raise ValueError(
            f"`q` must match `p` in shape, dtype and device, got {tuple(q.shape)}, {q.dtype}, {q.device} for `q` "
            f"and {tuple(p.shape)}, {p.dtype}, {p.device} for `p`."
        )
    _check_choice("sampling", sampling, GRADIENT_SAMPLINGS)
    height, width = p.shape[-2:]
    # rfft2 keeps only the non-negative column frequencies; irfft2 with `s` restores odd widths correctly.
    w_row = 2.0 * math.pi * torch.fft.fftfreq(height, dtype=p.dtype, device=p.device).view(-1, 1)
    w_col = 2.0 * math.pi * torch.fft.rfftfreq(width, dtype=p.dtype, device=p.device).view(1, -1)
    d_col, d_row = _difference_symbol(w_col, sampling), _difference_symbol(w_row, sampling)
    # |d|^2 = 4 sin^2(w / 2) for both samplings, written this way to stay exact near w = 0. Keeping it at the
    # Nyquist bin for centred slopes (where d = 0) leaves that mode at zero instead of dividing by zero.
    denominator = 4.0 * (torch.sin(w_col / 2.0) ** 2 + torch.sin(w_row / 2.0) ** 2)
    is_dc = denominator == 0
    # Only the DC bin has a zero denominator; replacing it (rather than dividing and masking) keeps autograd finite.
    denominator = torch.where(is_dc, torch.ones_like(denominator), denominator)
    numerator = d_col.conj() * torch.fft.rfft2(p) + d_row.conj() * torch.fft.rfft2(q)
    spectrum = torch.where(is_dc, torch.zeros_like(numerator), numerator / denominator)
    return torch.fft.irfft2(spectrum, s=(height, width))


def normal_to_height(
    normal: torch.Tensor,
    mode: IntegrationMode = "periodic",
    normal_convention: NormalConvention = "directx",
    normalize: bool = True,
    strength: float = 1.0,
    min_normal_z: float = DEFAULT_MIN_NORMAL_Z,
    sampling: GradientSampling = "staggered",
) -> torch.Tensor:
    """Integrates an encoded normal map into a height map (least-squares Poisson solve).

    The normal gives the slopes `p = dh/dcol = -n_R / n_B` and `q = dh/drow = -n_G / n_B` (DirectX), read as forward
    differences by default; the height minimising the squared slope error is found with the discrete Fourier solver
    of Simchony et al. (1990) (the discrete form of Frankot and Chellappa 1988). With the default `sampling` this is
    the exact inverse of `height_to_normal`.

    Args:
        normal: Encoded normal map `[B, 3, H, W]` in [0, 1], `H, W >= 2`, float32 or float64, any device.
        mode: `"periodic"` solves on the torus: the height tiles exactly, which suits Chord's tileable materials.
            `"mirror"` solves on the `[2H, 2W]` mirror extension of the slopes and crops, giving zero-slope borders
            without windowing or zero padding: use it for maps that do not tile (a periodic solve drops any overall
            tilt and bends the height to close the wrap-around).
        normal_convention: `"directx"` (G points down the image, Chord's native frame) or `"opengl"` (G points up).
        normalize: If `True`, each image's height is rescaled to [0, 1] (a flat map gives 0). If `False`, the raw
            zero-mean height is returned in pixel units: one pixel step is one unit of length, for a normal made with
            `strength` (see `height_to_normal`).
        strength: The strength the normal map was made with (height units per pixel); the raw height is divided by
            it. Irrelevant when `normalize=True`.
        min_normal_z: The normal's B component is clamped to at least this before dividing, which caps slopes at
            `1 / min_normal_z` per pixel (about 87 degrees for the default 0.05) so that grazing or back-facing
            pixels cannot blow up the solve.
        sampling: `"staggered"` (default) reads each pixel's slope as the forward difference to its right and lower
            neighbour, which `height_to_normal` writes, so the round trip is exact; for normals sampled at pixel
            centres the height then sits half a pixel right of and below them. `"centered"` reads the slope at the
            pixel centre, which is more accurate for analytic or predicted normal maps (no half-pixel shift) but
            not an exact inverse of `height_to_normal`.

    Returns:
        Height map `[B, 1, H, W]` in the dtype and on the device of `normal`.
    """
    check_image_tensor("normal", normal, channels=3, min_size=2)
    _check_choice("mode", mode, INTEGRATION_MODES)
    _check_choice("normal_convention", normal_convention, NORMAL_CONVENTIONS)
    check_bool("normalize", normalize)
    strength = _check_positive_finite("strength", strength)
    _check_choice("sampling", sampling, GRADIENT_SAMPLINGS)
    min_normal_z = _check_min_normal_z(min_normal_z)
    p, q = _slopes(normal, normal_convention, min_normal_z)
    if mode == "periodic":
        height = integrate_gradients_periodic(p, q, sampling=sampling)
    else:
        rows, cols = normal.shape[-2:]
        # The mirror extension's four copies have equal means, so the crop keeps the zero mean of the solve.
        height = integrate_gradients_periodic(*_mirror_extend_gradients(p, q, sampling), sampling=sampling)
        height = height[..., :rows, :cols]
    if not normalize:
        return height / strength
    return normalize_height(height)


def normalize_height(height: torch.Tensor) -> torch.Tensor:
    """Rescales each image of a height map `[B, 1, H, W]` to [0, 1] (0 lowest, 1 highest; a flat map gives 0): what
    `normal_to_height(..., normalize=True)` returns, from the raw height of `normalize=False` and strength 1."""
    low = height.amin(dim=(-2, -1), keepdim=True)
    span = height.amax(dim=(-2, -1), keepdim=True) - low
    return (height - low) / span.clamp(min=torch.finfo(height.dtype).tiny)


def height_to_normal(
    height: torch.Tensor,
    strength: float = 1.0,
    normal_convention: NormalConvention = "directx",
    wrap: bool = True,
) -> torch.Tensor:
    """Encoded normal map of a height map, from forward differences (the operators `normal_to_height` inverts).

    The normal of the surface `z = strength * h(row, col)` is `(-strength * dh/dcol, -strength * dh/drow, 1)`,
    normalised, with `dh/dcol = h[r, c+1] - h[r, c]` and `dh/drow = h[r+1, c] - h[r, c]` (the staggered grid of
    Simchony et al. 1990).

    Args:
        height: Height map `[B, 1, H, W]` (any finite range; larger = closer to the viewer), `H, W >= 2`.
        strength: Height units per pixel: a height step of 1 between neighbouring pixels is a rise of `strength`
            pixel widths. For a height map in [0, 1] it is the depth of the full range, in pixels.
        normal_convention: `"directx"` (G points down the image, Chord's native frame) or `"opengl"` (G points up).
        wrap: If `True`, differences wrap around the borders (`torch.roll`), right for tileable maps and inverted
            exactly by `normal_to_height(mode="periodic")`. If `False`, the border is replicated, so the last column
            and row have zero slope, which is what `normal_to_height(mode="mirror")` assumes.

    Returns:
        Encoded normal map `[B, 3, H, W]` in [0, 1].
    """
    check_image_tensor("height", height, channels=1, value_range=None, min_size=2)
    strength = _check_positive_finite("strength", strength)
    _check_choice("normal_convention", normal_convention, NORMAL_CONVENTIONS)
    check_bool("wrap", wrap)
    if wrap:
        dh_dcol = torch.roll(height, shifts=-1, dims=-1) - height
        dh_drow = torch.roll(height, shifts=-1, dims=-2) - height
    else:
        dh_dcol = torch.cat([height[..., 1:] - height[..., :-1], torch.zeros_like(height[..., :1])], dim=-1)
        dh_drow = torch.cat([height[..., 1:, :] - height[..., :-1, :], torch.zeros_like(height[..., :1, :])], dim=-2)
    n_g = -strength * dh_drow
    if normal_convention == "opengl":
        n_g = -n_g
    vectors = torch.cat([-strength * dh_dcol, n_g, torch.ones_like(height)], dim=1)
    return encode_normal(vectors)
