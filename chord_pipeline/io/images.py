"""Reading and writing images as `[1, C, H, W]` float32 tensors in [0, 1].

`load_image` accepts a path, a `PIL.Image.Image` or a NumPy array and always hands back the same layout: 8-bit
files are read with Pillow, 16-bit PNG/TIFF with OpenCV (Pillow truncates 48-bit RGB to 8 bits per channel) and
OpenEXR files with the OpenEXR bindings. Broken input fails loudly with a `ValueError` naming the file: a truncated
PNG or JPEG is never returned half grey.

`save_image` writes PNG (8 or 16 bits), TIFF (8 or 16 bits), JPEG (8 bits) or EXR (half or float), chosen by the
file extension. Every write is atomic (`chord_pipeline.utils.files.atomic_write_bytes`): the encoded bytes go to a
temporary file in the destination directory, which is then renamed over the destination, so a crash never leaves a
half-written image behind.
"""

from __future__ import annotations

import contextlib
import io
import os
import warnings
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from PIL import Image, ImageFile, UnidentifiedImageError

from ..utils import image_ops
from ..utils.files import atomic_write_bytes
from ..utils.validation import check_image_tensor, check_int, size_problem

__all__ = ["IMAGE_EXTENSIONS", "ImageHeader", "encode_image", "load_image", "probe_image", "save_image", "to_pil"]

# Extensions `save_image` can write (and `load_image` can read; it reads anything Pillow can identify, too).
IMAGE_EXTENSIONS: tuple[str, ...] = (".png", ".exr", ".tif", ".tiff", ".jpg", ".jpeg")
# zlib level of every PNG written, 8-bit (Pillow) and 16-bit (OpenCV); 1 is OpenCV's default. Against Pillow's
# default 6 it trades a few percent more bytes for a much faster encode (README, Performance).
PNG_COMPRESSION_LEVEL = 1

_EXR_MAGIC = b"\x76\x2f\x31\x01"
_EXIF_ORIENTATION = 0x0112
# Pillow modes that carry more than 8 bits per channel. Pillow opens 48/64-bit RGB(A) PNG and TIFF as plain
# "RGB"/"RGBA" and silently drops the low byte on load, so the raw mode of the first tile is checked as well.
_HIGH_PRECISION_MODES = ("I", "F", "I;16", "I;16B", "I;16L", "I;16N")


def _orient(array: np.ndarray, orientation: int) -> np.ndarray:
    """Applies an EXIF orientation tag to an `[H, W, C]` array, as `PIL.ImageOps.exif_transpose` does."""
    if orientation == 2:
        return array[:, ::-1]
    if orientation == 3:
        return array[::-1, ::-1]
    if orientation == 4:
        return array[::-1]
    if orientation == 5:
        return array.transpose(1, 0, 2)
    if orientation == 6:
        return np.rot90(array, -1)
    if orientation == 7:
        return np.rot90(array, 2).transpose(1, 0, 2)
    if orientation == 8:
        return np.rot90(array, 1)
    return array


def _integer_to_float(array: np.ndarray, source: str) -> np.ndarray:
    """uint8/uint16 (or bool) array -> float32 in [0, 1]."""
    if array.dtype == np.bool_:
        return array.astype(np.float32)
    if array.dtype == np.uint8:
        return array.astype(np.float32) / 255.0
    if array.dtype == np.uint16:
        return array.astype(np.float32) / 65535.0
    raise ValueError(f"{source} has unsupported pixel type {array.dtype}; expected 8-bit, 16-bit or float data.")


def _float_image(array: np.ndarray, source: str) -> np.ndarray:
    """Float pixels from a file -> float32 clipped to [0, 1] (HDR values above 1 are clipped)."""
    array = array.astype(np.float32)
    if np.isnan(array).any():
        raise ValueError(f"{source} contains NaN pixel values.")
    # Infinities are legitimate in HDR files (a light source); clipping maps them to 0 or 1 like any other value.
    return np.clip(array, 0.0, 1.0)


def _as_hwc(array: np.ndarray) -> np.ndarray:
    return array[:, :, None] if array.ndim == 2 else array


def _pil_to_array(img: Image.Image, source: str) -> np.ndarray:
    """A loaded PIL image -> float32 `[H, W, C]` in [0, 1], C in 1 (grey), 2 (grey + alpha), 3 or 4 (RGBA)."""
    mode = img.mode
    if mode in _HIGH_PRECISION_MODES:
        array = np.asarray(img)
        if mode == "F":
            return _as_hwc(_float_image(array, source))
        if mode == "I":
            # 32-bit integer mode: Pillow uses it for 16-bit greyscale from some formats; larger values are data
            # (IDs, counts) we cannot map onto [0, 1] meaningfully.
            if array.min() < 0 or array.max() > 65535:
                raise ValueError(f"{source} holds 32-bit integer pixels outside the 16-bit range; not supported.")
            array = array.astype(np.uint16)
        return _as_hwc(_integer_to_float(array.astype(np.uint16), source))
    if mode in ("1", "L"):
        img = img.convert("L")
    elif mode in ("LA", "La"):
        img = img.convert("LA")
    elif mode in ("RGBA", "RGBa", "PA") or (mode == "P" and "transparency" in img.info):
        img = img.convert("RGBA")
    elif mode != "RGB":
        try:
            img = img.convert("RGB")
        except (ValueError, OSError) as err:
            raise ValueError(f"{source} has image mode {mode!r}, which cannot be converted to RGB: {err}") from err
    return _as_hwc(_integer_to_float(np.asarray(img), source))


def _numpy_to_array(array: np.ndarray) -> np.ndarray:
    """A user-supplied `[H, W]` or `[H, W, C]` array -> float32 `[H, W, C]` in [0, 1]."""
    if array.ndim not in (2, 3) or (array.ndim == 3 and array.shape[2] not in (1, 2, 3, 4)):
        raise ValueError(
            "`image` array must have shape [H, W] or [H, W, C] with C in 1-4 (channels last), "
            f"got shape {array.shape}."
        )
    if np.issubdtype(array.dtype, np.floating):
        array = array.astype(np.float32)
        if not np.isfinite(array).all():
            raise ValueError("`image` array contains NaN or infinite values.")
        if array.size and (array.min() < 0.0 or array.max() > 1.0):
            raise ValueError(
                "`image` float array must have values in [0, 1], "
                f"got values in [{array.min():.4g}, {array.max():.4g}]."
            )
        return _as_hwc(array)
    if array.dtype not in (np.uint8, np.uint16, np.bool_):
        raise ValueError(f"`image` array must be uint8, uint16, bool or floating point, got dtype {array.dtype}.")
    return _as_hwc(_integer_to_float(array, "`image` array"))


def _tile_rawmode(img: Image.Image) -> str:
    """The raw mode of an unloaded image's first tile ("RGB;16B" for a 48-bit PNG), or "" if unknown."""
    tile = getattr(img, "tile", None)
    if not tile:
        return ""
    args = getattr(tile[0], "args", None)
    if args is None and isinstance(tile[0], tuple) and len(tile[0]) > 3:
        args = tile[0][3]
    if isinstance(args, tuple) and args and isinstance(args[0], str):
        args = args[0]
    return args if isinstance(args, str) else ""


def _decode_opencv(data: bytes, source: str) -> np.ndarray:
    import cv2

    array = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_UNCHANGED)
    if array is None:
        raise ValueError(f"{source} could not be decoded (corrupt or unsupported high-bit-depth image).")
    array = _as_hwc(array)
    # OpenCV hands colour back as BGR(A).
    if array.shape[2] == 3:
        array = array[:, :, ::-1]
    elif array.shape[2] == 4:
        array = array[:, :, [2, 1, 0, 3]]
    if np.issubdtype(array.dtype, np.floating):
        return _float_image(array, source)
    return _integer_to_float(np.ascontiguousarray(array), source)


def _decode_exr(data: bytes, source: str) -> np.ndarray:
    import OpenEXR

    try:
        exr = OpenEXR.File(io.BytesIO(data), separate_channels=True)
        channels = {name: np.asarray(channel.pixels) for name, channel in exr.channels().items()}
    except (RuntimeError, ValueError, OSError, TypeError) as err:
        # A truncated EXR opens with zero readable parts and fails here, rather than returning a partial image.
        raise ValueError(f"{source} is not a readable OpenEXR file (truncated or corrupt): {err}") from err
    if all(name in channels for name in "RGB"):
        planes = [channels[name] for name in "RGB"]
    elif "Y" in channels:
        planes = [channels["Y"]]
    elif len(channels) == 1:
        planes = list(channels.values())
    else:
        raise ValueError(
            f"{source} has OpenEXR channels {sorted(channels)}; expected R, G, B, a Y channel or a single channel."
        )
    return _float_image(np.stack(planes, axis=-1), source)


def _decode_file(path: Path) -> np.ndarray:
    source = f"`image` file {str(path)!r}"
    if not path.exists():
        raise ValueError(f"{source} does not exist.")
    if not path.is_file():
        raise ValueError(f"{source} is not a file.")
    return _decode_bytes(path.read_bytes(), source)


@contextlib.contextmanager
def _pillow_errors(source: str) -> Iterator[None]:
    """Pillow's ways of failing on a file, as one `ValueError` that names `source` and says what is wrong."""
    try:
        yield
    except UnidentifiedImageError as err:
        raise ValueError(f"{source} is not an image (unrecognised format, or the file is corrupt).") from err
    except Image.DecompressionBombError as err:
        raise ValueError(
            f"{source} is too large for Pillow's safety limit (PIL.Image.MAX_IMAGE_PIXELS): {err}"
        ) from err
    except (OSError, SyntaxError, EOFError, IndexError) as err:
        raise ValueError(f"{source} is truncated or corrupt: {err}") from err


def _decode_bytes(data: bytes, source: str) -> np.ndarray:
    """An encoded image file's content -> float32 `[H, W, C]` in [0, 1]."""
    if not data:
        raise ValueError(f"{source} is empty.")
    if data[:4] == _EXR_MAGIC:
        return _decode_exr(data, source)
    if ImageFile.LOAD_TRUNCATED_IMAGES:
        # Someone switched Pillow's global escape hatch on: a truncated JPEG would now load padded with grey.
        warnings.warn(
            "PIL.ImageFile.LOAD_TRUNCATED_IMAGES is True: truncated JPEG files cannot be detected.", stacklevel=3
        )
    with _pillow_errors(source):
        with Image.open(io.BytesIO(data)) as img:
            fmt = img.format
            high_precision = img.mode in _HIGH_PRECISION_MODES or any(
                depth in _tile_rawmode(img) for depth in (";16", ";32")
            )
            if fmt == "PNG":
                # `load` decodes a PNG whose last chunks are missing without complaint; `verify` walks every chunk
                # and checks its CRC, so any truncation is caught. It must come first and spends the image object.
                img.verify()
        with Image.open(io.BytesIO(data)) as img:
            orientation = img.getexif().get(_EXIF_ORIENTATION, 1)
            if high_precision and fmt in ("PNG", "TIFF"):
                array = _decode_opencv(data, source)
            else:
                img.load()
                array = _pil_to_array(img, source)
    return _orient(array, orientation)


@dataclass(frozen=True)
class ImageHeader:
    """What an image file's header says: its format (`"PNG"`, `"JPEG"`, `"EXR"`, ...) and size in pixels."""

    format: str
    width: int
    height: int


def probe_image(path: str | os.PathLike, verify: bool = False) -> ImageHeader:
    """Reads an image file's header only (no pixels are decoded): the one check of "is this an image, and how
    large" for folders of materials, uploads and inputs.

    Args:
        path: The file.
        verify: Also walk the file's structure as Pillow's `verify` does (every PNG chunk and its CRC), which
            catches truncation without decoding; EXR files are checked by their header.

    Raises:
        ValueError: The file is missing, empty or not an image this package can read; the message names the file.
    """
    path = Path(path)
    source = f"`image` file {str(path)!r}"
    if not path.is_file():
        raise ValueError(f"{source} does not exist or is not a file.")
    with open(path, "rb") as handle:
        magic = handle.read(4)
    if not magic:
        raise ValueError(f"{source} is empty.")
    if magic == _EXR_MAGIC:
        import OpenEXR

        try:
            with OpenEXR.File(str(path), header_only=True) as exr:
                (left, top), (right, bottom) = exr.header()["dataWindow"]
        except Exception as err:  # OpenEXR raises its own errors for any unreadable header
            raise ValueError(f"{source} is not a readable OpenEXR file: {err}") from err
        return ImageHeader("EXR", int(right - left + 1), int(bottom - top + 1))
    with _pillow_errors(source), Image.open(path) as img:
        header = ImageHeader(img.format or "unknown", *img.size)
        if verify:
            img.verify()
    return header


def load_image(
    image: str | os.PathLike | bytes | Image.Image | np.ndarray, channels: int = 3, min_size: int = 2
) -> torch.Tensor:
    """Loads an image as a `[1, C, H, W]` float32 tensor in [0, 1].

    Greyscale input is repeated to RGB when `channels=3`; colour input is reduced to Rec. 709 luma when
    `channels=1` (exact for maps stored as grey RGB). An alpha channel is dropped, not composited: for material maps
    it carries no colour information. 16-bit PNG and TIFF keep their full precision, EXR and float TIFF values are
    clipped to [0, 1], and the EXIF orientation tag is applied.

    Args:
        image: A path to an image file (PNG, JPEG, TIFF, EXR or anything else Pillow reads), the bytes of such a
            file, a `PIL.Image.Image`, or a NumPy array of shape `[H, W]` or `[H, W, C]` (channels last; uint8,
            uint16, bool, or float in [0, 1]).
        channels: 3 for colour maps, 1 for scalar maps (height, roughness, ...).
        min_size: Smallest allowed height and width, in pixels.

    Returns:
        A `[1, channels, H, W]` float32 CPU tensor with values in [0, 1].

    Raises:
        ValueError: If the file is missing, is not an image, is truncated or corrupt, or is smaller than `min_size`.
    """
    if channels not in (1, 3) or isinstance(channels, bool):
        raise ValueError(f"`channels` must be 1 or 3, got {channels!r}.")
    check_int("min_size", min_size, 1, expected="a positive integer")
    if isinstance(image, (str, os.PathLike)):
        source = f"`image` file {os.fspath(image)!r}"
        array = _decode_file(Path(image))
    elif isinstance(image, (bytes, bytearray, memoryview)):
        source = "`image` (encoded bytes)"
        array = _decode_bytes(bytes(image), source)
    elif isinstance(image, Image.Image):
        source = "`image` (PIL image)"
        try:
            image.load()
        except (OSError, SyntaxError, EOFError) as err:
            raise ValueError(f"{source} is truncated or corrupt: {err}") from err
        array = _pil_to_array(image, source)
    elif isinstance(image, np.ndarray):
        source = "`image` array"
        array = _numpy_to_array(image)
    else:
        raise ValueError(
            f"`image` must be a path, encoded bytes, a PIL.Image.Image or a numpy.ndarray, got {type(image).__name__}."
        )

    height, width = array.shape[:2]
    problem = size_problem(width, height, min_size)
    if problem is not None:
        raise ValueError(f"{source} {problem}.")
    if array.shape[2] in (2, 4):
        array = array[:, :, :-1]
    if channels == 3 and array.shape[2] == 1:
        array = np.repeat(array, 3, axis=2)
    tensor = torch.from_numpy(np.ascontiguousarray(array.transpose(2, 0, 1), dtype=np.float32)).unsqueeze(0)
    if channels == 1 and tensor.shape[1] == 3:
        # Rec. 709 luma; the weights sum to one, so an RGB file holding a grey map (R = G = B) comes back unchanged.
        tensor = image_ops.luminance(tensor)
    return tensor


def _as_chw(name: str, tensor: object, value_range: tuple[float, float] | None) -> torch.Tensor:
    """`[C, H, W]` or `[1, C, H, W]` tensor with C in 1, 3, 4 -> validated `[C, H, W]` float32 CPU tensor."""
    if isinstance(tensor, torch.Tensor) and tensor.ndim == 3:
        tensor = tensor.unsqueeze(0)
    if isinstance(tensor, torch.Tensor) and tensor.ndim == 4 and tensor.shape[0] != 1:
        raise ValueError(f"`{name}` must have shape [C, H, W] or [1, C, H, W], got shape {tuple(tensor.shape)}.")
    check_image_tensor(name, tensor, channels=(1, 3, 4), value_range=value_range)
    return tensor[0].detach().to(device="cpu", dtype=torch.float32)


def _encode_opencv(array: np.ndarray, extension: str) -> bytes:
    import cv2

    if array.shape[2] == 3:
        array = array[:, :, ::-1]
    elif array.shape[2] == 4:
        array = array[:, :, [2, 1, 0, 3]]
    params = [cv2.IMWRITE_PNG_COMPRESSION, PNG_COMPRESSION_LEVEL] if extension == ".png" else []
    ok, buffer = cv2.imencode(extension, np.ascontiguousarray(array if array.shape[2] > 1 else array[:, :, 0]), params)
    if not ok:
        raise RuntimeError(f"OpenCV failed to encode a {array.shape} {array.dtype} image as {extension}.")
    return buffer.tobytes()


def _encode_exr(chw: torch.Tensor, bit_depth: int) -> bytes:
    import OpenEXR

    array = chw.permute(1, 2, 0).numpy().astype(np.float16 if bit_depth == 16 else np.float32)
    name = {1: "Y", 3: "RGB", 4: "RGBA"}[array.shape[2]]
    pixels = np.ascontiguousarray(array[:, :, 0] if name == "Y" else array)
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    buffer = io.BytesIO()
    OpenEXR.File(header, {name: pixels}).write(buffer)
    return buffer.getvalue()


def encode_image(tensor: torch.Tensor, file_format: str = "png", bit_depth: int | None = None) -> bytes:
    """Encodes a `[C, H, W]` or `[1, C, H, W]` tensor (C = 1, 3 or 4) as the bytes of an image file.

    Args:
        tensor: Values in [0, 1] (any finite value for EXR), with 1 (grey), 3 (RGB) or 4 (RGBA) channels.
        file_format: `"png"` (8 or 16 bits), `"tif"`/`"tiff"` (8 or 16 bits), `"jpg"`/`"jpeg"` (8 bits, quality 95,
            no alpha) or `"exr"` (16 = half or 32 = float; values are stored as they are, not limited to [0, 1]).
        bit_depth: Bits per channel. Defaults to 8, or 32 for EXR. Values are rounded to the nearest code, so
            `load_image` then `encode_image` at the file's bit depth is lossless.

    Returns:
        The encoded file content.
    """
    extension = f".{file_format.lower().lstrip('.')}" if isinstance(file_format, str) else None
    if extension not in IMAGE_EXTENSIONS:
        formats = tuple(ext[1:] for ext in IMAGE_EXTENSIONS)
        raise ValueError(f"`file_format` must be one of {formats}, got {file_format!r}.")
    allowed = {".exr": (16, 32), ".jpg": (8,), ".jpeg": (8,)}.get(extension, (8, 16))
    if bit_depth is None:
        bit_depth = 32 if extension == ".exr" else 8
    if bit_depth not in allowed or isinstance(bit_depth, bool):
        raise ValueError(f"`bit_depth` must be one of {allowed} for {extension[1:]} files, got {bit_depth!r}.")
    chw = _as_chw("tensor", tensor, value_range=None if extension == ".exr" else (0.0, 1.0))

    if extension == ".exr":
        return _encode_exr(chw, bit_depth)
    if extension in (".jpg", ".jpeg"):
        if chw.shape[0] == 4:
            raise ValueError(f"`tensor` has 4 channels but JPEG has no alpha; got shape {tuple(chw.shape)}.")
        buffer = io.BytesIO()
        to_pil(chw).save(buffer, format="JPEG", quality=95)
        return buffer.getvalue()
    if extension == ".png" and bit_depth == 8:
        buffer = io.BytesIO()
        to_pil(chw).save(buffer, format="PNG", compress_level=PNG_COMPRESSION_LEVEL)
        return buffer.getvalue()
    # Pillow cannot write 48/64-bit RGB(A) PNG or 16-bit colour TIFF; OpenCV can, and writes 8-bit TIFF too.
    return _encode_opencv(image_ops.quantize(chw, bit_depth), extension)


def save_image(path: str | os.PathLike, tensor: torch.Tensor, bit_depth: int | None = None) -> Path:
    """Writes a `[C, H, W]` or `[1, C, H, W]` tensor (C = 1, 3 or 4) to an image file, atomically.

    The format follows the extension: `.png` (8 or 16 bits), `.tif`/`.tiff` (8 or 16 bits), `.jpg`/`.jpeg`
    (8 bits, quality 95, no alpha) or `.exr` (16 = half or 32 = float; values are written as they are, so they are
    not limited to [0, 1]). Values are rounded to the nearest code, so `load_image` then `save_image` is lossless.
    The file is written to a temporary name in the same folder and renamed into place; missing parent folders are
    created.

    Args:
        path: Destination file; its extension picks the format.
        tensor: Values in [0, 1] (any finite value for EXR), with 1 (grey), 3 (RGB) or 4 (RGBA) channels.
        bit_depth: Bits per channel. Defaults to 8, or 32 for EXR.

    Returns:
        The written path as a `Path`.
    """
    if not isinstance(path, (str, os.PathLike)):
        raise ValueError(f"`path` must be a str or os.PathLike, got {type(path).__name__}.")
    path = Path(path)
    if path.suffix.lower() not in IMAGE_EXTENSIONS:
        raise ValueError(f"`path` must end with one of {IMAGE_EXTENSIONS}, got {str(path)!r}.")
    return atomic_write_bytes(path, encode_image(tensor, path.suffix, bit_depth))


def to_pil(tensor: torch.Tensor) -> Image.Image:
    """Converts a `[C, H, W]` or `[1, C, H, W]` tensor in [0, 1] to an 8-bit PIL image for display.

    Args:
        tensor: 1 (mode "L"), 3 ("RGB") or 4 ("RGBA") channels, values in [0, 1].

    Returns:
        A `PIL.Image.Image`.
    """
    return image_ops.to_pil(_as_chw("tensor", tensor, value_range=(0.0, 1.0)))
