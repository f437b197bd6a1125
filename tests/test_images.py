"""Tests for chord_pipeline.io.images: loading, saving and their failure modes."""

from __future__ import annotations

import io
import os

import cv2
import numpy as np
import OpenEXR
import pytest
import torch
from PIL import Image, ImageFile, ImageOps

from chord_pipeline.io import images
from chord_pipeline.io.images import encode_image, load_image, probe_image, save_image, to_pil


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(1234)


def _write_png8(path, array: np.ndarray) -> None:
    Image.fromarray(array).save(path)


# ------------------------------------------------------------------------------------------------ exact reading


def test_8bit_png_reads_exactly(tmp_path, rng):
    array = rng.integers(0, 256, (20, 30, 3), dtype=np.uint8)
    _write_png8(tmp_path / "a.png", array)
    tensor = load_image(tmp_path / "a.png")
    assert tensor.shape == (1, 3, 20, 30) and tensor.dtype == torch.float32
    np.testing.assert_array_equal(np.round(tensor[0].permute(1, 2, 0).numpy() * 255), array)


def test_16bit_rgb_png_keeps_full_precision(tmp_path, rng):
    array = rng.integers(0, 65536, (16, 24, 3), dtype=np.uint16)
    cv2.imwrite(str(tmp_path / "a.png"), array[:, :, ::-1])  # OpenCV wants BGR
    tensor = load_image(tmp_path / "a.png")[0].permute(1, 2, 0).numpy()
    np.testing.assert_array_equal(np.round(tensor * 65535).astype(np.uint16), array)
    # Proof that this is more than 8-bit data (Pillow alone would have truncated it to multiples of 1/255).
    assert np.abs(tensor * 255 - np.round(tensor * 255)).max() > 0.1


def test_16bit_rgb_tiff_keeps_full_precision(tmp_path, rng):
    array = rng.integers(0, 65536, (16, 24, 3), dtype=np.uint16)
    cv2.imwrite(str(tmp_path / "a.tif"), array[:, :, ::-1])
    tensor = load_image(tmp_path / "a.tif")[0].permute(1, 2, 0).numpy()
    np.testing.assert_array_equal(np.round(tensor * 65535).astype(np.uint16), array)


def test_16bit_greyscale_png(tmp_path, rng):
    array = rng.integers(0, 65536, (16, 20), dtype=np.uint16)
    cv2.imwrite(str(tmp_path / "g.png"), array)
    grey = load_image(tmp_path / "g.png", channels=1)
    assert grey.shape == (1, 1, 16, 20)
    np.testing.assert_array_equal(np.round(grey[0, 0].numpy() * 65535).astype(np.uint16), array)
    rgb = load_image(tmp_path / "g.png")
    assert rgb.shape == (1, 3, 16, 20)
    assert torch.equal(rgb[:, 0], rgb[:, 1]) and torch.equal(rgb[:, 1], rgb[:, 2])
    assert torch.equal(rgb[:, :1], grey)


def test_16bit_rgba_png_drops_alpha(tmp_path, rng):
    array = rng.integers(0, 65536, (8, 8, 4), dtype=np.uint16)
    cv2.imwrite(str(tmp_path / "a.png"), array[:, :, [2, 1, 0, 3]])
    tensor = load_image(tmp_path / "a.png")[0].permute(1, 2, 0).numpy()
    np.testing.assert_array_equal(np.round(tensor * 65535).astype(np.uint16), array[:, :, :3])


def test_greyscale_is_repeated_to_rgb(tmp_path, rng):
    array = rng.integers(0, 256, (10, 12), dtype=np.uint8)
    _write_png8(tmp_path / "g.png", array)
    tensor = load_image(tmp_path / "g.png")
    assert tensor.shape == (1, 3, 10, 12)
    for c in range(3):
        np.testing.assert_array_equal(np.round(tensor[0, c].numpy() * 255), array)


def test_rgba_drops_alpha_without_compositing(tmp_path, rng):
    array = rng.integers(0, 256, (10, 12, 4), dtype=np.uint8)
    array[..., 3] = 0  # fully transparent: compositing would have turned everything black or white
    _write_png8(tmp_path / "a.png", array)
    tensor = load_image(tmp_path / "a.png")
    np.testing.assert_array_equal(np.round(tensor[0].permute(1, 2, 0).numpy() * 255), array[..., :3])


def test_palette_image_is_converted(tmp_path, rng):
    array = rng.integers(0, 256, (10, 12, 3), dtype=np.uint8)
    img = Image.fromarray(array).convert("P", palette=Image.Palette.ADAPTIVE, colors=16)
    img.save(tmp_path / "p.png")
    expected = np.asarray(img.convert("RGB"))
    tensor = load_image(tmp_path / "p.png")
    np.testing.assert_array_equal(np.round(tensor[0].permute(1, 2, 0).numpy() * 255), expected)


def test_one_channel_from_colour_uses_luma_and_is_exact_for_grey_rgb(tmp_path, rng):
    grey = rng.integers(0, 256, (10, 12), dtype=np.uint8)
    _write_png8(tmp_path / "g.png", np.stack([grey] * 3, axis=-1))
    tensor = load_image(tmp_path / "g.png", channels=1)
    assert tensor.shape == (1, 1, 10, 12)
    np.testing.assert_allclose(tensor[0, 0].numpy() * 255, grey, atol=1e-3)

    colour = np.zeros((4, 4, 3), dtype=np.uint8)
    colour[..., 1] = 255  # pure green
    _write_png8(tmp_path / "c.png", colour)
    assert load_image(tmp_path / "c.png", channels=1).mean().item() == pytest.approx(0.7152, abs=1e-4)


def test_jpeg_reads(tmp_path, rng):
    array = rng.integers(0, 256, (16, 16, 3), dtype=np.uint8)
    Image.fromarray(array).save(tmp_path / "a.jpg", quality=95)
    expected = np.asarray(Image.open(tmp_path / "a.jpg").convert("RGB"))
    tensor = load_image(tmp_path / "a.jpg")
    np.testing.assert_array_equal(np.round(tensor[0].permute(1, 2, 0).numpy() * 255), expected)


@pytest.mark.parametrize("orientation", range(1, 9))
def test_exif_orientation_is_applied_like_pillow(tmp_path, rng, orientation):
    array = rng.integers(0, 256, (6, 10, 3), dtype=np.uint8)
    exif = Image.Exif()
    exif[0x0112] = orientation
    Image.fromarray(array).save(tmp_path / "o.png", exif=exif)
    expected = np.asarray(ImageOps.exif_transpose(Image.open(tmp_path / "o.png")).convert("RGB"))
    tensor = load_image(tmp_path / "o.png")
    np.testing.assert_array_equal(np.round(tensor[0].permute(1, 2, 0).numpy() * 255), expected)


def test_exr_reads_rgb_and_single_channel_and_clips(tmp_path, rng):
    rgb = rng.random((8, 9, 3), dtype=np.float32)
    rgb[0, 0] = [2.0, -1.0, np.inf]
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    OpenEXR.File(header, {"RGB": rgb}).write(str(tmp_path / "a.exr"))
    tensor = load_image(tmp_path / "a.exr")[0].permute(1, 2, 0).numpy()
    np.testing.assert_array_equal(tensor, np.clip(rgb, 0, 1))

    grey = rng.random((8, 9), dtype=np.float32)
    OpenEXR.File(header, {"Y": grey}).write(str(tmp_path / "y.exr"))
    np.testing.assert_array_equal(load_image(tmp_path / "y.exr", channels=1)[0, 0].numpy(), grey)


def test_array_pil_and_bytes_inputs(tmp_path, rng):
    array8 = rng.integers(0, 256, (5, 6, 3), dtype=np.uint8)
    assert torch.equal(load_image(array8), load_image(Image.fromarray(array8)))
    array16 = rng.integers(0, 65536, (5, 6), dtype=np.uint16)
    np.testing.assert_array_equal(np.round(load_image(array16, channels=1)[0, 0].numpy() * 65535), array16)
    floats = rng.random((5, 6, 4), dtype=np.float32)
    np.testing.assert_array_equal(load_image(floats)[0].permute(1, 2, 0).numpy(), floats[..., :3])
    _write_png8(tmp_path / "a.png", array8)
    assert torch.equal(load_image((tmp_path / "a.png").read_bytes()), load_image(tmp_path / "a.png"))
    assert torch.equal(load_image(str(tmp_path / "a.png")), load_image(tmp_path / "a.png"))


# ----------------------------------------------------------------------------------------------- broken inputs


def test_pillow_truncated_images_default_is_off():
    # `load_image` relies on Pillow refusing truncated data by default.
    assert ImageFile.LOAD_TRUNCATED_IMAGES is False


def test_missing_file(tmp_path):
    with pytest.raises(ValueError, match=r"`image`.*missing\.png.*does not exist"):
        load_image(tmp_path / "missing.png")


def test_directory_is_not_a_file(tmp_path):
    with pytest.raises(ValueError, match="`image`.*is not a file"):
        load_image(tmp_path)


def test_non_image_file(tmp_path):
    path = tmp_path / "notes.png"
    path.write_text("this is not an image\n" * 20)
    with pytest.raises(ValueError, match=r"`image`.*notes\.png.*not an image"):
        load_image(path)


def test_empty_file(tmp_path):
    (tmp_path / "empty.png").write_bytes(b"")
    with pytest.raises(ValueError, match="empty"):
        load_image(tmp_path / "empty.png")


@pytest.mark.parametrize("bit_depth", [8, 16])
def test_half_a_png_raises(tmp_path, rng, bit_depth):
    array = rng.integers(0, 256, (48, 48, 3), dtype=np.uint8)
    data = encode_image(torch.from_numpy(array).permute(2, 0, 1) / 255.0, "png", bit_depth)
    path = tmp_path / "half.png"
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match=r"half\.png.*truncated or corrupt"):
        load_image(path)


def test_png_missing_only_its_last_chunk_raises(tmp_path, rng):
    # Pillow's `load` accepts this file (all pixel data is there); a silently accepted truncation could be worse.
    array = rng.integers(0, 256, (32, 32, 3), dtype=np.uint8)
    buffer = io.BytesIO()
    Image.fromarray(array).save(buffer, format="PNG")
    path = tmp_path / "noend.png"
    path.write_bytes(buffer.getvalue()[:-12])
    with pytest.raises(ValueError, match="truncated or corrupt"):
        load_image(path)


def test_truncated_jpeg_raises(tmp_path, rng):
    array = rng.integers(0, 256, (64, 64, 3), dtype=np.uint8)
    buffer = io.BytesIO()
    Image.fromarray(array).save(buffer, format="JPEG", quality=90)
    path = tmp_path / "half.jpg"
    path.write_bytes(buffer.getvalue()[: len(buffer.getvalue()) // 2])
    with pytest.raises(ValueError, match=r"half\.jpg.*truncated or corrupt"):
        load_image(path)


def test_truncated_exr_raises(tmp_path, rng):
    data = encode_image(torch.rand(3, 32, 32), "exr")
    path = tmp_path / "half.exr"
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match=r"half\.exr.*OpenEXR"):
        load_image(path)


def test_one_pixel_image_fails_clearly(tmp_path):
    _write_png8(tmp_path / "dot.png", np.zeros((1, 1, 3), dtype=np.uint8))
    with pytest.raises(ValueError, match=r"dot\.png.*1x1 pixels; it must be at least 2 px on each side\.$"):
        load_image(tmp_path / "dot.png")
    assert load_image(tmp_path / "dot.png", min_size=1).shape == (1, 3, 1, 1)
    _write_png8(tmp_path / "small.png", np.zeros((4, 8, 3), dtype=np.uint8))
    with pytest.raises(ValueError, match="8x4 pixels"):
        load_image(tmp_path / "small.png", min_size=5)


@pytest.mark.parametrize(
    ("kwargs", "argument"),
    [
        ({"image": 3}, "`image`"),
        ({"image": np.zeros((4, 4, 5), dtype=np.uint8)}, "`image`"),
        ({"image": np.zeros((4, 4), dtype=np.int32)}, "`image`"),
        ({"image": np.full((4, 4), 1.5, dtype=np.float32)}, "`image`"),
        ({"image": np.full((4, 4), np.nan, dtype=np.float32)}, "`image`"),
        ({"image": np.zeros((4, 4), dtype=np.uint8), "channels": 2}, "`channels`"),
        ({"image": np.zeros((4, 4), dtype=np.uint8), "min_size": 0}, "`min_size`"),
    ],
)
def test_load_image_errors_name_the_argument(kwargs, argument):
    with pytest.raises(ValueError, match=argument):
        load_image(**kwargs)


# ------------------------------------------------------------------------------------------------------ saving


@pytest.mark.parametrize("channels", [1, 3, 4])
@pytest.mark.parametrize("bit_depth", [8, 16])
def test_png_save_load_is_exact(tmp_path, channels, bit_depth):
    levels = 2**bit_depth - 1
    codes = torch.randint(0, levels + 1, (channels, 12, 17), generator=torch.Generator().manual_seed(channels))
    tensor = codes.float() / levels
    path = save_image(tmp_path / "x.png", tensor, bit_depth=bit_depth)
    raw = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    assert raw.dtype == (np.uint8 if bit_depth == 8 else np.uint16)
    if channels == 4:
        # 4-channel files come back as RGB through load_image; check alpha on the raw file.
        np.testing.assert_array_equal(raw[..., 3], codes[3].numpy())
        tensor = tensor[:3]
    loaded = load_image(path, channels=1 if channels == 1 else 3)[0]
    assert torch.equal(loaded, tensor)


def test_save_rounds_to_nearest_code(tmp_path):
    tensor = torch.rand(3, 9, 11, generator=torch.Generator().manual_seed(0))
    for bit_depth, levels in ((8, 255), (16, 65535)):
        loaded = load_image(save_image(tmp_path / f"r{bit_depth}.png", tensor, bit_depth=bit_depth))[0]
        assert (loaded - tensor).abs().max().item() <= 0.5 / levels + 1e-7


@pytest.mark.parametrize(("bit_depth", "atol"), [(32, 0.0), (16, 1e-3)])
def test_exr_save_load(tmp_path, bit_depth, atol):
    tensor = torch.rand(3, 10, 13, generator=torch.Generator().manual_seed(0))
    path = save_image(tmp_path / "x.exr", tensor, bit_depth=bit_depth)
    pixels = OpenEXR.File(str(path)).channels()["RGB"].pixels
    assert pixels.dtype == (np.float32 if bit_depth == 32 else np.float16)
    torch.testing.assert_close(load_image(path)[0], tensor, atol=atol, rtol=0)
    grey = tensor[:1]
    loaded = load_image(save_image(tmp_path / "g.exr", grey, bit_depth), channels=1)[0]
    torch.testing.assert_close(loaded, grey, atol=atol, rtol=0)


def test_tiff_and_jpeg_save(tmp_path):
    tensor = torch.randint(0, 65536, (3, 8, 8), generator=torch.Generator().manual_seed(0)).float() / 65535
    assert torch.equal(load_image(save_image(tmp_path / "x.tif", tensor, bit_depth=16))[0], tensor)
    # JPEG is lossy (and subsamples chroma), so compare a smooth picture loosely.
    ramp = torch.linspace(0, 1, 16).view(1, 1, 16).expand(3, 16, 16).contiguous()
    loaded = load_image(save_image(tmp_path / "x.jpg", ramp))[0]
    assert (loaded - ramp).abs().max() < 0.03


def test_save_accepts_batched_tensor_and_creates_parents(tmp_path):
    tensor = torch.rand(1, 3, 6, 7)
    path = save_image(tmp_path / "deep" / "er" / "x.png", tensor)
    assert path.is_file() and load_image(path).shape == (1, 3, 6, 7)


@pytest.mark.parametrize(
    ("args", "kwargs", "argument"),
    [
        (("x.bmp", torch.rand(3, 4, 4)), {}, "`path`"),
        ((5, torch.rand(3, 4, 4)), {}, "`path`"),
        (("x.png", torch.rand(3, 4, 4)), {"bit_depth": 12}, "`bit_depth`"),
        (("x.exr", torch.rand(3, 4, 4)), {"bit_depth": 8}, "`bit_depth`"),
        (("x.jpg", torch.rand(3, 4, 4)), {"bit_depth": 16}, "`bit_depth`"),
        (("x.jpg", torch.rand(4, 4, 4)), {}, "`tensor`"),
        (("x.png", torch.rand(2, 4, 4)), {}, "`tensor`"),
        (("x.png", torch.rand(2, 3, 4, 4)), {}, "`tensor`"),
        (("x.png", torch.rand(3, 4, 4) + 1.0), {}, "`tensor`"),
        (("x.png", np.zeros((4, 4, 3))), {}, "`tensor`"),
    ],
)
def test_save_image_errors_name_the_argument(tmp_path, args, kwargs, argument):
    path, tensor = args
    path = tmp_path / path if isinstance(path, str) else path
    with pytest.raises(ValueError, match=argument):
        save_image(path, tensor, **kwargs)
    assert not any(tmp_path.iterdir())


def test_exr_allows_values_outside_unit_range(tmp_path):
    tensor = torch.full((1, 4, 4), 3.5)
    raw = OpenEXR.File(str(save_image(tmp_path / "hdr.exr", tensor))).channels()["Y"].pixels
    assert np.all(raw == 3.5)


def test_save_is_atomic_when_the_final_rename_fails(tmp_path, monkeypatch):
    path = tmp_path / "x.png"
    old = torch.zeros(3, 5, 5)
    save_image(path, old)
    old_bytes = path.read_bytes()

    def failing_replace(src, dst):
        raise OSError("disk on fire")

    monkeypatch.setattr(images.os, "replace", failing_replace)
    with pytest.raises(OSError, match="disk on fire"):
        save_image(path, torch.ones(3, 5, 5))
    assert path.read_bytes() == old_bytes
    assert os.listdir(tmp_path) == ["x.png"]  # no temporary file left behind


def test_save_leaves_no_temporary_file(tmp_path):
    save_image(tmp_path / "x.png", torch.rand(3, 4, 4))
    save_image(tmp_path / "x.png", torch.rand(3, 4, 4))  # replacing works too
    assert os.listdir(tmp_path) == ["x.png"]


def test_to_pil_modes():
    assert to_pil(torch.rand(1, 4, 5)).mode == "L"
    assert to_pil(torch.rand(1, 3, 4, 5)).mode == "RGB"
    image = to_pil(torch.rand(4, 4, 5))
    assert image.mode == "RGBA" and image.size == (5, 4)
    tensor = torch.randint(0, 256, (3, 4, 5)).float() / 255
    assert torch.equal(load_image(to_pil(tensor))[0], tensor)
    with pytest.raises(ValueError, match="`tensor`"):
        to_pil(torch.rand(3, 4, 5) * 2)


# --- The header probe ------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("suffix, fmt", [(".png", "PNG"), (".jpg", "JPEG"), (".exr", "EXR"), (".tif", "TIFF")])
def test_probe_reads_format_and_size_from_the_header(tmp_path, suffix, fmt):
    path = save_image(tmp_path / f"map{suffix}", torch.rand(3, 20, 30))
    header = probe_image(path, verify=True)
    assert (header.format, header.width, header.height) == (fmt, 30, 20)


def test_probe_names_the_file_that_is_not_an_image(tmp_path):
    text = tmp_path / "notes.png"
    text.write_text("not an image")
    empty = tmp_path / "empty.png"
    empty.write_bytes(b"")
    fake_exr = tmp_path / "fake.exr"
    fake_exr.write_bytes(b"\x76\x2f\x31\x01" + b"\x00" * 16)
    truncated = tmp_path / "truncated.png"
    truncated.write_bytes(save_image(tmp_path / "whole.png", torch.rand(3, 64, 64)).read_bytes()[:-40])
    for path in (text, empty, fake_exr, tmp_path / "missing.png"):
        with pytest.raises(ValueError, match=path.name):
            probe_image(path)
    assert probe_image(truncated).width == 64  # the header alone is intact
    with pytest.raises(ValueError, match="truncated"):
        probe_image(truncated, verify=True)
