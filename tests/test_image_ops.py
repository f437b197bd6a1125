"""utils.image_ops: the periodic resize, tensor <-> PIL, luminance tables, the Fourier blur and the median filter."""

from __future__ import annotations

import numpy as np
import PIL.Image
import pytest
import torch
import torch.nn.functional as F

from chord_pipeline.utils.image_ops import (
    REC601,
    REC709,
    gaussian_blur,
    luminance,
    median_filter,
    quantize,
    resize,
    resize_periodic,
    to_image_tensor,
    to_mask_tensor,
    to_pil,
    to_pil_images,
)


@pytest.mark.parametrize("resample", ["bilinear", "bicubic"])
@pytest.mark.parametrize(("size", "target"), [((24, 32), (36, 20)), ((50, 40), (16, 13)), ((9, 12), (40, 48))])
def test_resize_periodic_is_interpolate_on_the_tiled_image(resample, size, target):
    # On a 3 x 3 tiling the middle tile's taps never reach a border, so interpolate there is the periodic resize.
    image = torch.rand(2, 3, *size, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    height, width = target
    tiled = F.interpolate(
        image.repeat(1, 1, 3, 3), size=(3 * height, 3 * width), mode=resample, align_corners=False, antialias=True
    )
    expected = tiled[..., height : 2 * height, width : 2 * width]
    torch.testing.assert_close(resize_periodic(image, target, resample), expected, atol=1e-12, rtol=0)
    torch.testing.assert_close(resize(image, target, periodic=True, resample=resample), expected, atol=1e-12, rtol=0)


def test_resize_non_periodic_is_interpolate_and_same_size_is_a_no_op():
    image = torch.rand(1, 1, 20, 30)
    expected = F.interpolate(image, size=(7, 11), mode="bicubic", align_corners=False, antialias=True)
    assert torch.equal(resize(image, (7, 11), resample="bicubic"), expected)
    assert resize(image, (20, 30)) is image and resize_periodic(image, (20, 30)) is image
    with pytest.raises(ValueError, match="`resample`"):
        resize(image, (7, 11), resample="nearest")
    with pytest.raises(ValueError, match="`size`"):
        resize_periodic(image, (0, 11))


def test_resize_periodic_commutes_with_whole_pixel_shifts():
    image = torch.rand(1, 3, 32, 48)
    shifted = resize_periodic(image.roll((8, 12), dims=(-2, -1)), (16, 24), "bicubic")
    torch.testing.assert_close(shifted, resize_periodic(image, (16, 24), "bicubic").roll((4, 6), dims=(-2, -1)))


def test_luminance_tables():
    rgb = torch.rand(2, 3, 4, 5)
    for weights in (REC709, REC601):
        expected = sum(w * rgb[:, i : i + 1] for i, w in enumerate(weights))
        torch.testing.assert_close(luminance(rgb, weights), expected)
    assert REC709 == (0.2126, 0.7152, 0.0722) and REC601 == (0.2989, 0.587, 0.114)
    grey = torch.rand(1, 6, 7).expand(3, -1, -1)  # R = G = B
    torch.testing.assert_close(luminance(grey), grey[:1])
    with pytest.raises(ValueError, match="`rgb`"):
        luminance(torch.rand(1, 1, 4, 4))


def test_tensor_to_pil_and_back():
    codes = torch.arange(256, dtype=torch.float32).view(1, 16, 16) / 255.0
    image = to_pil(codes.expand(3, -1, -1))
    assert image.mode == "RGB" and image.size == (16, 16)
    assert torch.equal(to_image_tensor(image), codes.expand(3, -1, -1)[None])
    assert [item.mode for item in to_pil_images(torch.rand(2, 1, 4, 4))] == ["L", "L"]
    assert to_pil(torch.rand(1, 4, 4, 4)).mode == "RGBA"
    assert quantize(torch.full((1, 2, 2), 2.0), 16).max() == 65535  # clamped, not wrapped
    with pytest.raises(ValueError, match="`image`"):
        to_pil(torch.rand(2, 3, 4, 4))


def test_input_coercion_names_the_argument():
    assert to_image_tensor(np.zeros((4, 5), dtype=np.uint8)).shape == (1, 3, 4, 5)
    with pytest.raises(ValueError, match="`reference_image` values must be in"):
        to_image_tensor(torch.full((3, 4, 4), 2.0), "reference_image")
    with pytest.raises(ValueError, match="`init_image` must be a single image"):
        to_image_tensor(torch.rand(2, 3, 4, 4), "init_image", single=True)
    mask = to_mask_tensor(PIL.Image.new("L", (6, 4), 255))
    assert mask.shape == (1, 1, 4, 6) and bool((mask == 1).all())
    with pytest.raises(ValueError, match="`mask`"):
        to_mask_tensor(torch.rand(2, 4, 4))


def test_gaussian_blur_is_exact_and_anisotropic():
    image = torch.zeros(1, 1, 64, 64, dtype=torch.float64)
    image[..., 32, 32] = 1.0
    blurred = gaussian_blur(image, (2.0, 4.0))
    rows = torch.arange(64, dtype=torch.float64) - 32
    variance_rows = (blurred[0, 0].sum(dim=1) * rows**2).sum()
    variance_cols = (blurred[0, 0].sum(dim=0) * rows**2).sum()
    assert variance_rows.item() == pytest.approx(4.0, rel=1e-6)
    assert variance_cols.item() == pytest.approx(16.0, rel=1e-6)
    assert gaussian_blur(image, 0.0) is image
    with pytest.raises(ValueError, match="`sigma`"):
        gaussian_blur(image, -1.0)


def test_the_procedural_blur_is_the_image_blur():
    from chord_pipeline.procedural.noise import blur

    assert blur is gaussian_blur


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32, torch.bfloat16])
def test_median_filter_is_the_median_of_each_reflected_window(dtype):
    image = torch.rand(2, 1, 9, 13, generator=torch.Generator().manual_seed(3)).to(dtype)
    size, pad = 5, 2
    padded = np.pad(image.double().numpy(), ((0, 0), (0, 0), (pad, pad), (pad, pad)), mode="reflect")
    expected = np.empty(image.shape)
    for b in range(2):
        for row in range(9):
            for col in range(13):
                expected[b, 0, row, col] = np.median(padded[b, 0, row : row + size, col : col + size])
    filtered = median_filter(image, size)
    assert filtered.dtype == dtype and filtered.shape == image.shape
    assert torch.equal(filtered.double(), torch.from_numpy(expected))  # a selection: exact in every dtype


def test_median_filter_names_a_bad_size():
    with pytest.raises(ValueError, match="`size` must be an odd positive integer, got 4"):
        median_filter(torch.rand(1, 1, 8, 8), 4)
