"""Normal-map integration against analytic surfaces on the torus (Simchony et al. 1990 discrete Poisson solve)."""

from __future__ import annotations

import math

import pytest
import torch

from chord_pipeline.materials.preview import seam_score
from chord_pipeline.physics.height import (
    height_to_normal,
    integrate_gradients_periodic,
    normal_to_gradients,
    normal_to_height,
)
from chord_pipeline.physics.normals import encode_normal

SIZES = [(64, 64), (48, 80), (37, 51)]
# (row frequency, column frequency, phase, amplitude): integer frequencies make every term periodic on the torus.
MIXED_SINES = [(1, 2, 0.3, 3.0), (2, 1, 1.1, 2.0), (1, -3, 2.0, 1.0)]
# A diagonal wave whose steepest slope crosses the borders: a non-periodic integrator cannot hide a seam there.
STEEP_BORDER_SINES = [(1, 1, 0.0, 4.0), (2, -1, 0.7, 1.5)]

# Each surface builder returns (height, dh/drow, dh/dcol), each [H, W] float64, from the analytic expressions.
Surface = tuple[torch.Tensor, torch.Tensor, torch.Tensor]


def _grid(height: int, width: int) -> tuple[torch.Tensor, torch.Tensor]:
    rows = torch.arange(height, dtype=torch.float64).view(-1, 1)
    cols = torch.arange(width, dtype=torch.float64).view(1, -1)
    return rows, cols


def sines(height: int, width: int, terms: list[tuple[int, int, float, float]] = MIXED_SINES) -> Surface:
    rows, cols = _grid(height, width)
    h = torch.zeros(height, width, dtype=torch.float64)
    dh_drow, dh_dcol = torch.zeros_like(h), torch.zeros_like(h)
    for f_row, f_col, phase, amplitude in terms:
        w_row, w_col = 2 * math.pi * f_row / height, 2 * math.pi * f_col / width
        angle = w_row * rows + w_col * cols + phase
        h = h + amplitude * torch.sin(angle)
        dh_drow = dh_drow + amplitude * w_row * torch.cos(angle)
        dh_dcol = dh_dcol + amplitude * w_col * torch.cos(angle)
    return h, dh_drow, dh_dcol


def wrapped_bump(height: int, width: int, center: tuple[float, float] | None = None, sigma: float = 6.0) -> Surface:
    """A Gaussian bump summed over its 3 x 3 periodic images, so it is smooth across the wrap-around."""
    rows, cols = _grid(height, width)
    row0, col0 = center if center is not None else (height / 3, width / 2)
    h = torch.zeros(height, width, dtype=torch.float64)
    dh_drow, dh_dcol = torch.zeros_like(h), torch.zeros_like(h)
    for k_row in (-1, 0, 1):
        for k_col in (-1, 0, 1):
            d_row, d_col = rows - row0 + k_row * height, cols - col0 + k_col * width
            g = 10.0 * torch.exp(-(d_row**2 + d_col**2) / (2 * sigma**2))
            h, dh_drow, dh_dcol = h + g, dh_drow - g * d_row / sigma**2, dh_dcol - g * d_col / sigma**2
    return h, dh_drow, dh_dcol


def analytic_normal(surface: Surface, convention: str = "directx", dtype: torch.dtype = torch.float64) -> torch.Tensor:
    """Encoded normal `[1, 3, H, W]` from the analytic derivatives: (-dh/dcol, -dh/drow, 1), G flipped for OpenGL."""
    _, dh_drow, dh_dcol = surface
    n_g = -dh_drow if convention == "directx" else dh_drow
    return encode_normal(torch.stack([-dh_dcol, n_g, torch.ones_like(dh_dcol)])[None]).to(dtype)


def pearson(a: torch.Tensor, b: torch.Tensor) -> float:
    a = a.detach().double().flatten() - a.detach().double().mean()
    b = b.detach().double().flatten() - b.detach().double().mean()
    return float((a * b).sum() / (a.norm() * b.norm()))


def windowed_zero_padded_integrator(normal: torch.Tensor) -> torch.Tensor:
    """A deliberately non-periodic integrator: Hann-windowed slopes, zero-padded to [2H, 2W], solved and cropped."""
    p, q = normal_to_gradients(normal)
    height, width = p.shape[-2:]
    window = torch.outer(
        torch.hann_window(height, periodic=False, dtype=p.dtype),
        torch.hann_window(width, periodic=False, dtype=p.dtype),
    )
    padding = (0, width, 0, height)
    p = torch.nn.functional.pad(p * window, padding)
    q = torch.nn.functional.pad(q * window, padding)
    return integrate_gradients_periodic(p, q)[..., :height, :width]


SURFACES = {"sines": sines, "bump": wrapped_bump}


@pytest.mark.parametrize("size", SIZES, ids=lambda s: f"{s[0]}x{s[1]}")
@pytest.mark.parametrize("name", sorted(SURFACES))
def test_periodic_height_matches_analytic_surface(name: str, size: tuple[int, int]) -> None:
    surface = SURFACES[name](*size)
    normal = analytic_normal(surface)
    height = normal_to_height(normal)
    assert height.shape == (1, 1, *size)
    assert height.min() == 0.0 and height.max() == 1.0
    assert pearson(height, surface[0]) >= 0.99
    # Centred slopes remove the half-pixel shift of the staggered default, so they match almost exactly.
    assert pearson(normal_to_height(normal, sampling="centered"), surface[0]) >= 0.9999


@pytest.mark.parametrize("size", SIZES, ids=lambda s: f"{s[0]}x{s[1]}")
@pytest.mark.parametrize("name", sorted(SURFACES))
def test_periodic_height_has_no_seam(name: str, size: tuple[int, int]) -> None:
    surface = SURFACES[name](*size)
    height = normal_to_height(analytic_normal(surface))
    # The wrap-around step is no larger than the interior steps beside it.
    assert float(seam_score(height)) <= 1.5


@pytest.mark.parametrize("size", SIZES, ids=lambda s: f"{s[0]}x{s[1]}")
def test_seam_check_catches_a_non_periodic_integrator(size: tuple[int, int]) -> None:
    surface = sines(*size, terms=STEEP_BORDER_SINES)
    normal = analytic_normal(surface)
    ours = float(seam_score(normal_to_height(normal)))
    windowed = float(seam_score(windowed_zero_padded_integrator(normal)))
    # The true surface's own wrap-around step is steep here (about 1.25 to 1.5), so compare against it.
    assert ours <= 1.05 * float(seam_score(surface[0][None, None])) + 0.05
    assert windowed > 4.0 * ours


@pytest.mark.parametrize("size", SIZES, ids=lambda s: f"{s[0]}x{s[1]}")
def test_round_trip_recovers_height(size: tuple[int, int]) -> None:
    torch.manual_seed(0)
    smooth = sines(*size)[0]
    noise = torch.rand(*size, dtype=torch.float64)
    heights = torch.stack([smooth, noise])[:, None]
    recovered = normal_to_height(height_to_normal(heights), normalize=False)
    for index in range(2):
        assert pearson(recovered[index], heights[index]) > 0.9999
    # Raw heights are zero-mean, in pixel units of the strength the normal was made with.
    strength = 0.3
    raw = normal_to_height(height_to_normal(heights, strength=strength), normalize=False, strength=strength)
    expected = heights - heights.mean(dim=(-2, -1), keepdim=True)
    torch.testing.assert_close(raw, expected, atol=1e-9, rtol=0.0)


def test_round_trip_without_wrap_uses_mirror_mode() -> None:
    rows, cols = _grid(40, 56)
    ramp = 0.2 * cols + 0.1 * rows + 3.0 * torch.exp(-((rows - 12) ** 2 + (cols - 40) ** 2) / 50.0)
    normal = height_to_normal(ramp[None, None], wrap=False)
    recovered = normal_to_height(normal, mode="mirror", normalize=False)
    torch.testing.assert_close(recovered[0, 0], ramp - ramp.mean(), atol=1e-9, rtol=0.0)


@pytest.mark.parametrize("size", SIZES, ids=lambda s: f"{s[0]}x{s[1]}")
def test_mirror_mode_handles_non_periodic_surface(size: tuple[int, int]) -> None:
    rows, cols = _grid(*size)
    slope_row, slope_col = 0.15, 0.25
    bump_h, bump_drow, bump_dcol = wrapped_bump(*size, center=(size[0] * 0.6, size[1] * 0.3), sigma=5.0)
    surface = (slope_row * rows + slope_col * cols + bump_h, slope_row + bump_drow, slope_col + bump_dcol)
    normal = analytic_normal(surface)
    mirror = pearson(normal_to_height(normal, mode="mirror"), surface[0])
    periodic = pearson(normal_to_height(normal, mode="periodic"), surface[0])
    assert mirror >= 0.99
    # A torus cannot hold an overall tilt: the periodic solve loses the ramp.
    assert periodic < mirror - 0.2


def test_bump_normals_point_away_from_peak() -> None:
    size, peak = (33, 33), (16, 16)
    surface = wrapped_bump(*size, center=peak, sigma=4.0)
    for convention in ("directx", "opengl"):
        analytic = analytic_normal(surface, convention=convention)
        discrete = height_to_normal(surface[0][None, None], normal_convention=convention)
        for normal in (analytic, discrete):
            right = normal[0, :, peak[0], peak[1] + 4]
            below = normal[0, :, peak[0] + 4, peak[1]]
            assert right[0] > 0.5  # R leans right of the peak...
            if convention == "directx":
                assert below[1] > 0.5  # ...and G down below it, in the Y-down frame...
            else:
                assert below[1] < 0.5  # ...which is G < 0.5 in the Y-up frame.
        # Integrating with the matching convention finds the peak where it is.
        height = normal_to_height(analytic, normal_convention=convention)
        assert pearson(height, surface[0]) >= 0.99
        argmax = int(height.flatten().argmax())
        assert abs(argmax // size[1] - peak[0]) <= 1 and abs(argmax % size[1] - peak[1]) <= 1


@pytest.mark.parametrize("mode", ["periodic", "mirror"])
def test_batch_equals_singles(mode: str) -> None:
    first, second = analytic_normal(sines(24, 30)), analytic_normal(wrapped_bump(24, 30))
    batched = normal_to_height(torch.cat([first, second]), mode=mode)
    torch.testing.assert_close(batched[:1], normal_to_height(first, mode=mode))
    torch.testing.assert_close(batched[1:], normal_to_height(second, mode=mode))


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_dtypes(dtype: torch.dtype) -> None:
    normal = analytic_normal(sines(20, 27), dtype=dtype)
    for mode in ("periodic", "mirror"):
        assert normal_to_height(normal, mode=mode).dtype == dtype
    assert height_to_normal(torch.rand(1, 1, 5, 6, dtype=dtype)).dtype == dtype


def test_smallest_size_and_flat_map() -> None:
    assert normal_to_height(torch.rand(1, 3, 2, 2), mode="mirror").shape == (1, 1, 2, 2)
    flat = torch.tensor([0.5, 0.5, 1.0]).view(1, 3, 1, 1).expand(1, 3, 5, 7)
    assert torch.equal(normal_to_height(flat), torch.zeros(1, 1, 5, 7))


def test_gradients_flow() -> None:
    # Shrunk into (0, 1) so that gradcheck's finite-difference steps stay in the valid encoded range.
    normal = (0.05 + 0.9 * analytic_normal(wrapped_bump(6, 7, sigma=2.0))).requires_grad_(True)
    for mode in ("periodic", "mirror"):
        assert torch.autograd.gradcheck(lambda n, m=mode: normal_to_height(n, mode=m, normalize=False), (normal,))
    height = torch.rand(1, 1, 9, 11, dtype=torch.float64, requires_grad=True)
    normal_to_height(height_to_normal(height, strength=2.0)).square().sum().backward()
    assert height.grad is not None and torch.isfinite(height.grad).all() and height.grad.abs().sum() > 0


@pytest.mark.parametrize(
    ("call", "argument"),
    [
        (lambda: normal_to_height(torch.rand(1, 1, 8, 8)), "normal"),
        (lambda: normal_to_height(torch.rand(3, 8, 8)), "normal"),
        (lambda: normal_to_height(torch.rand(1, 3, 1, 8)), "normal"),
        (lambda: normal_to_height([[0.5]]), "normal"),
        (lambda: normal_to_height(torch.full((1, 3, 4, 4), float("nan"))), "normal"),
        (lambda: normal_to_height(torch.rand(1, 3, 4, 4) + 1.0), "normal"),
        (lambda: normal_to_height(torch.rand(1, 3, 4, 4), mode="zero_pad"), "mode"),
        (lambda: normal_to_height(torch.rand(1, 3, 4, 4), normal_convention="vulkan"), "normal_convention"),
        (lambda: normal_to_height(torch.rand(1, 3, 4, 4), normalize="yes"), "normalize"),
        (lambda: normal_to_height(torch.rand(1, 3, 4, 4), strength=0.0), "strength"),
        (lambda: normal_to_height(torch.rand(1, 3, 4, 4), min_normal_z=0.0), "min_normal_z"),
        (lambda: normal_to_height(torch.rand(1, 3, 4, 4), sampling="dual"), "sampling"),
        (lambda: height_to_normal(torch.rand(1, 3, 4, 4)), "height"),
        (lambda: height_to_normal(torch.tensor([[[[float("nan"), 0.0], [0.0, 0.0]]]])), "height"),
        (lambda: height_to_normal(torch.rand(1, 1, 4, 4), strength=float("inf")), "strength"),
        (lambda: height_to_normal(torch.rand(1, 1, 4, 4), normal_convention="y-up"), "normal_convention"),
        (lambda: height_to_normal(torch.rand(1, 1, 4, 4), wrap=None), "wrap"),
        (lambda: integrate_gradients_periodic(torch.rand(1, 1, 4, 4), torch.rand(1, 1, 4, 5)), "q"),
    ],
)
def test_bad_inputs_raise(call, argument: str) -> None:
    with pytest.raises(ValueError, match=f"`{argument}`"):
        call()
