"""A material on disk: a folder of image files plus a `material.json` sidecar, and folders of maps without one.

The sidecar records, per map, the file name, colour space and bit depth, and for the whole material the
normal-map convention, whether it tiles, its size and the user's metadata. Writing is atomic for the whole folder:
the maps are written to a hidden sibling folder (`chord_pipeline.utils.files.staged_folder`) that replaces the
destination only once everything has been written.

A folder without a sidecar (a download from a texture site, a dataset) is read by file names: `find_map_files`
matches each map's usual names (`albedo`, `normal_gl`, `Bricks_1K_Roughness`, ...).

An adjusted material (`chord_pipeline.materials.adjust`) also keeps the maps it was made from, unadjusted, in a
`source/` sub-folder (`SOURCE_FOLDER`) written by this same writer, so that its adjustments can be re-edited; the
folder's own maps, the ones every reader loads, are the adjusted ones. A material without a source is written
exactly as before. The source's sidecar records a digest of its images' values (`content_digest`), so that saving
the folder again over itself with the same source (each move of the app's adjust panel) copies the source's files
instead of encoding them again.

This module works on plain tensors; `chord_pipeline.materials.Material.save` and `Material.load` are its front end.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import shutil
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import torch

from ..io.images import load_image, save_image
from ..maps import MAP_CHANNELS, MAP_COLOR_SPACES, MAP_NAMES, MAP_PROPERTIES, REQUIRED_MAPS
from ..physics.color import linear_to_srgb, srgb_to_linear
from ..physics.normals import NORMAL_CONVENTIONS
from ..utils.files import atomic_write_bytes, staged_folder
from ..utils.validation import check_bool
from ..utils.version import __version__

__all__ = [
    "HEIGHT_MEANING",
    "MATERIAL_FILE_FORMATS",
    "SIDECAR_FORMAT",
    "SIDECAR_NAME",
    "SIDECAR_VERSION",
    "SOURCE_FOLDER",
    "MaterialFolderContent",
    "check_bit_depth",
    "content_digest",
    "find_map_files",
    "read_material_folder",
    "read_sidecar",
    "source_folder",
    "write_material_folder",
]

MATERIAL_FILE_FORMATS: tuple[str, ...] = ("png", "exr")
SIDECAR_NAME = "material.json"
SIDECAR_FORMAT = "chord_pipeline.material"
SIDECAR_VERSION = 1
# The sub-folder of an adjusted material that holds its unadjusted maps (a material folder itself).
SOURCE_FOLDER = "source"
HEIGHT_MEANING = (
    "relative surface height, unitless: 0 is the lowest and 1 the highest point of the material; multiply by "
    "`scale` (when known) for a displacement distance"
)

# File stems accepted by `Material.load` when there is no material.json, in order of preference. A stem matches if
# it is the alias itself or ends with "_<alias>" ("Bricks_1K_Roughness" matches "roughness"). The second item of a
# normal alias is the convention its name states (None: the `normal_convention` argument decides).
_ALIASES: dict[str, tuple[tuple[str, str | None], ...]] = {
    "basecolor": tuple((a, None) for a in ("basecolor", "base_color", "albedo", "diffuse", "color", "colour")),
    "normal": (
        ("normal", None),
        ("normal_dx", "directx"),
        ("normaldx", "directx"),
        ("normal_directx", "directx"),
        ("normal_gl", "opengl"),
        ("normalgl", "opengl"),
        ("normal_opengl", "opengl"),
    ),
    "height": tuple((a, None) for a in ("height", "displacement", "disp")),
    "roughness": tuple((a, None) for a in ("roughness", "rough")),
    "metalness": tuple((a, None) for a in ("metalness", "metallic", "metal")),
    "ambient_occlusion": tuple((a, None) for a in ("ambient_occlusion", "ambientocclusion", "ao", "occlusion")),
}
_FALLBACK_EXTENSIONS: tuple[str, ...] = (".png", ".tif", ".tiff", ".exr", ".jpg", ".jpeg")


@dataclasses.dataclass(frozen=True)
class MaterialFolderContent:
    """What a material folder holds, ready for the `Material` constructor.

    Args:
        maps: `[C, H, W]` float32 tensors by map name, in the colour spaces of `MAP_COLOR_SPACES`.
        normal_convention: The normal map's convention.
        metadata: The material's metadata.
        tileable: Whether the maps are meant to tile.
    """

    maps: dict[str, torch.Tensor]
    normal_convention: str
    metadata: dict[str, Any]
    tileable: bool


# ------------------------------------------------------------------------------------------------ importer


def _normalized_stem(path: Path) -> str:
    stem = path.stem.lower()
    for separator in ("-", " ", "."):
        stem = stem.replace(separator, "_")
    return stem


def find_map_files(directory: str | os.PathLike, names: Sequence[str] = MAP_NAMES) -> dict[str, list[Path]]:
    """Files named like each map in a folder without `material.json`, by the rules of `Material.load`.

    A file matches a map if its stem (lower-cased, with `-`, spaces and dots read as `_`) is one of the map's
    names (`basecolor`, `albedo`, `normal_gl`, `metallic`, ...) or ends with `_<name>` (`Bricks_1K_Roughness`). The
    first name in the order of preference that has matches wins; its matches come best first: exact names before
    prefixed ones, then lossless formats first (png, tif, exr, then jpg). Maps without a match are left out.
    """
    return {name: match.files for name, match in _match_map_files(Path(directory), names).items()}


@dataclasses.dataclass
class _MapMatch:
    files: list[Path]  # best first
    preference: list[tuple[bool, int]]  # (not an exact name, extension rank), per file
    convention: str | None  # the normal convention the matched name states


def _match_map_files(directory: Path, names: Sequence[str]) -> dict[str, _MapMatch]:
    candidates = [
        path
        for path in sorted(directory.iterdir())
        if path.is_file() and not path.name.startswith(".") and path.suffix.lower() in _FALLBACK_EXTENSIONS
    ]
    rank = {ext: i for i, ext in enumerate(_FALLBACK_EXTENSIONS)}
    found: dict[str, _MapMatch] = {}
    for name in names:
        for alias, convention in _ALIASES[name]:
            scored = sorted(
                ((_normalized_stem(p) != alias, rank[p.suffix.lower()]), p)
                for p in candidates
                if _normalized_stem(p) == alias or _normalized_stem(p).endswith(f"_{alias}")
            )
            if scored:
                found[name] = _MapMatch([p for _, p in scored], [key for key, _ in scored], convention)
                break
    return found


# ------------------------------------------------------------------------------------------------- writing


def check_bit_depth(name: str, value: object) -> int:
    """`value` if it is a PNG bit depth a material file takes (8 or 16; a bool is not); else a `ValueError` naming
    `name`. Shared by `write_material_folder` and the engine exports."""
    if value not in (8, 16) or isinstance(value, bool):
        raise ValueError(f"`{name}` must be 8 or 16, got {value!r}.")
    return value  # type: ignore[return-value]


def _sidecar(
    maps: Mapping[str, torch.Tensor],
    normal_convention: str,
    tileable: bool,
    metadata: dict[str, Any],
    formats: Sequence[str],
    height_bit_depth: int,
    normal_bit_depth: int,
) -> tuple[dict[str, Any], list[tuple[str, str, str, int]]]:
    """The material.json content, and the files to write as (map name, file name, format, bit depth)."""
    png_depths = {name: spec.png_bit_depth for name, spec in MAP_PROPERTIES.items()}
    png_depths.update(height=height_bit_depth, normal=normal_bit_depth)
    files = []
    maps_entry: dict[str, Any] = {}
    for name in maps:
        entry: dict[str, Any] = {"channels": MAP_CHANNELS[name], "files": {}}
        if name == "normal":
            entry["encoding"] = "(n + 1) / 2"
            entry["normal_convention"] = normal_convention
        for fmt in formats:
            bit_depth = png_depths[name] if fmt == "png" else 32
            # EXR is linear by convention, so the base colour is stored linearised there.
            color_space = MAP_COLOR_SPACES[name]
            if fmt == "exr" and color_space == "srgb":
                color_space = "linear"
            file_name = f"{name}.{fmt}"
            entry["files"][fmt] = {"file": file_name, "bit_depth": bit_depth, "color_space": color_space}
            files.append((name, file_name, fmt, bit_depth))
        entry["color_space"] = MAP_COLOR_SPACES[name]
        maps_entry[name] = entry
    height, width = maps["basecolor"].shape[-2:]
    sidecar = {
        "format": SIDECAR_FORMAT,
        "format_version": SIDECAR_VERSION,
        "library_version": __version__,
        "size": {"width": width, "height": height},
        "tileable": tileable,
        "normal_convention": normal_convention,
        "height_map": {"range": [0.0, 1.0], "meaning": HEIGHT_MEANING, "scale": metadata.get("height_scale")},
        "formats": list(formats),
        "maps": maps_entry,
        "metadata": metadata,
    }
    return sidecar, files


def write_material_folder(
    directory: str | os.PathLike,
    maps: Mapping[str, torch.Tensor],
    normal_convention: str,
    tileable: bool,
    metadata: dict[str, Any],
    formats: Sequence[str] = ("png",),
    height_bit_depth: int = 16,
    normal_bit_depth: int = 16,
    overwrite: bool = False,
    source: MaterialFolderContent | None = None,
    source_images: Mapping[str, torch.Tensor] | None = None,
) -> Path:
    """Writes a material folder atomically; the implementation of `Material.save` (which documents the files).

    Args:
        directory: The material folder to create. Missing parent folders are created.
        maps: A valid material's `[C, H, W]` maps by name (`Material.maps`), in `MAP_NAMES` order.
        normal_convention: The normal map's convention, recorded in the sidecar.
        tileable: Whether the maps tile, recorded in the sidecar.
        metadata: JSON-serialisable metadata, recorded in the sidecar (`"height_scale"` also as the height's scale).
        formats: File formats to write, from `("png", "exr")`; the first is what `Material.load` reads.
        height_bit_depth: 8 or 16 bits for `height.png`.
        normal_bit_depth: 8 or 16 bits for `normal.png`.
        overwrite: Replace an existing material folder (one that holds a `material.json`, or an empty one).
        source: The unadjusted material that `maps` were made from (an adjusted material's source), written as a
            material folder of its own into `SOURCE_FOLDER` inside the folder, in the same formats and bit depths and
            with its own metadata; `None` (default) writes no sub-folder, the folder exactly as without this option.
        source_images: Further images the source needs, written into `SOURCE_FOLDER` as 8-bit PNGs by file name
            (`{"metal_mask.png": mask}`: `[C, H, W]` tensors in [0, 1] of the material's size); only with `source`.

    Returns:
        The material folder as a `Path`.

    Raises:
        FileExistsError: If `directory` exists and `overwrite` is False.
    """
    if not isinstance(directory, (str, os.PathLike)):
        raise ValueError(f"`directory` must be a str or os.PathLike, got {type(directory).__name__}.")
    if isinstance(formats, str) or not isinstance(formats, Sequence) or not formats:
        raise ValueError(f"`formats` must be a non-empty sequence from {MATERIAL_FILE_FORMATS}, got {formats!r}.")
    if any(fmt not in MATERIAL_FILE_FORMATS for fmt in formats) or len(set(formats)) != len(formats):
        raise ValueError(f"`formats` must hold distinct values from {MATERIAL_FILE_FORMATS}, got {formats!r}.")
    check_bit_depth("height_bit_depth", height_bit_depth)
    check_bit_depth("normal_bit_depth", normal_bit_depth)
    check_bool("overwrite", overwrite)
    source_images = _check_source_images(source, source_images, maps)

    directory = Path(directory)
    if directory.name in ("", ".", ".."):
        raise ValueError(f"`directory` must name a folder, got {str(directory)!r}.")
    if directory.exists() or directory.is_symlink():
        if not directory.is_dir() or directory.is_symlink():
            raise ValueError(f"`directory` {str(directory)!r} exists and is not a folder.")
        if not overwrite:
            raise FileExistsError(f"`directory` {str(directory)!r} already exists; pass `overwrite=True`.")
        # A safety net against `save("~/Documents", overwrite=True)`: only replace what looks like ours.
        if not (directory / SIDECAR_NAME).is_file() and any(directory.iterdir()):
            raise ValueError(
                f"`directory` {str(directory)!r} is not empty and has no {SIDECAR_NAME}; refusing to replace a "
                "folder that is not a saved material."
            )

    depths = (tuple(formats), height_bit_depth, normal_bit_depth)
    planned = _planned_folder(maps, normal_convention, tileable, metadata, *depths, name="metadata")
    if source is not None:
        planned_source = _planned_folder(
            source.maps,
            source.normal_convention,
            source.tileable,
            source.metadata,
            *depths,
            name="source.metadata",
            digest=content_digest({**source.maps, **source_images}),
        )

    with staged_folder(directory) as staging:
        if source is not None:
            (staging / SOURCE_FOLDER).mkdir()
            names = [file_name for _, file_name, *_ in planned_source[1]] + list(source_images)
            if not _copy_unchanged(directory / SOURCE_FOLDER, staging / SOURCE_FOLDER, planned_source[0], names):
                _write_planned(staging / SOURCE_FOLDER, source.maps, *planned_source, source_images)
        _write_planned(staging, maps, *planned)
    return directory


def content_digest(images: Mapping[str, torch.Tensor]) -> str:
    """A digest of images' values: their names, shapes and float32 values, in order (`"sha256:<hex>"`). Equal
    digests mean equal tensors, and so equal files when written the same way."""
    digest = hashlib.sha256()
    for name, tensor in images.items():
        array = tensor.detach().to(device="cpu", dtype=torch.float32).contiguous().numpy()
        digest.update(f"{name}{tuple(array.shape)};".encode())
        digest.update(memoryview(array).cast("B"))
    return f"sha256:{digest.hexdigest()}"


def _copy_unchanged(old: Path, new: Path, sidecar_bytes: bytes, file_names: Sequence[str]) -> bool:
    """Copies the files of the material folder `old` into the empty folder `new` when `old` was written with the
    same material.json (the same digest of the same values, the same files) and holds every one of `file_names`;
    returns whether it did (else `new` is left empty, to be written)."""
    try:
        same = (old / SIDECAR_NAME).read_bytes() == sidecar_bytes
        if not same or not all((old / name).is_file() for name in file_names):
            return False
        for name in file_names:
            shutil.copyfile(old / name, new / name)
    except OSError:
        for name in file_names:
            (new / name).unlink(missing_ok=True)
        return False
    atomic_write_bytes(new / SIDECAR_NAME, sidecar_bytes)
    return True


def _planned_folder(
    maps: Mapping[str, torch.Tensor],
    normal_convention: str,
    tileable: bool,
    metadata: dict[str, Any],
    formats: tuple[str, ...],
    height_bit_depth: int,
    normal_bit_depth: int,
    name: str,
    digest: str | None = None,
) -> tuple[bytes, list[tuple[str, str, str, int]]]:
    """The encoded material.json of a folder (with the `content_digest` of its images when given) and its files to
    write; a `ValueError` naming `name` when the metadata is not JSON-serialisable."""
    sidecar, files = _sidecar(maps, normal_convention, tileable, metadata, formats, height_bit_depth, normal_bit_depth)
    if digest is not None:
        sidecar["content_digest"] = digest
    try:
        sidecar_bytes = json.dumps(sidecar, indent=2, ensure_ascii=False, allow_nan=False).encode("utf-8")
    except (TypeError, ValueError) as err:
        raise ValueError(f"`{name}` must be JSON-serialisable: {err}") from err
    return sidecar_bytes, files


def _write_planned(
    folder: Path,
    maps: Mapping[str, torch.Tensor],
    sidecar_bytes: bytes,
    files: list[tuple[str, str, str, int]],
    images: Mapping[str, torch.Tensor] | None = None,
) -> None:
    """Writes the map files, further `images` as 8-bit PNGs by file name, then the material.json, of a planned
    folder into the existing `folder`."""
    for name, file_name, fmt, bit_depth in files:
        tensor = maps[name]
        if fmt == "exr" and MAP_COLOR_SPACES[name] == "srgb":
            tensor = srgb_to_linear(tensor)
        save_image(folder / file_name, tensor, bit_depth=bit_depth)
    for file_name, image in (images or {}).items():
        save_image(folder / file_name, image, bit_depth=8)
    atomic_write_bytes(folder / SIDECAR_NAME, sidecar_bytes)


def _check_source_images(
    source: MaterialFolderContent | None,
    source_images: Mapping[str, torch.Tensor] | None,
    maps: Mapping[str, torch.Tensor],
) -> dict[str, torch.Tensor]:
    """`source_images` as a dict, checked against `source` and the material's size."""
    if source is not None and not isinstance(source, MaterialFolderContent):
        raise ValueError(f"`source` must be None or a MaterialFolderContent, got {type(source).__name__}.")
    if not source_images:
        return {}
    if source is None:
        raise ValueError("`source_images` needs a `source` to be written beside.")
    if not isinstance(source_images, Mapping):
        raise ValueError(f"`source_images` must map file names to tensors, got {type(source_images).__name__}.")
    size = tuple(maps["basecolor"].shape[-2:])
    taken = {f"{name}.{fmt}" for name in MAP_NAMES for fmt in MATERIAL_FILE_FORMATS} | {SIDECAR_NAME}
    for file_name, image in source_images.items():
        if (
            not isinstance(file_name, str)
            or Path(file_name).name != file_name
            or not file_name.endswith(".png")
            or file_name in taken
        ):
            raise ValueError(f"`source_images` has an invalid or reserved file name {file_name!r}.")
        if not isinstance(image, torch.Tensor) or image.ndim != 3 or tuple(image.shape[-2:]) != size:
            shape = tuple(image.shape) if isinstance(image, torch.Tensor) else type(image).__name__
            raise ValueError(
                f"`source_images[{file_name!r}]` must be a [C, {size[0]}, {size[1]}] tensor, got {shape}."
            )
    return dict(source_images)


# ------------------------------------------------------------------------------------------------- reading


def _convert_color_space(tensor: torch.Tensor, source: str, target: str) -> torch.Tensor:
    if source == "linear" and target == "srgb":
        return linear_to_srgb(tensor)
    if source == "srgb" and target == "linear":
        return srgb_to_linear(tensor).clamp(0.0, 1.0)
    return tensor


def read_material_folder(
    directory: str | os.PathLike,
    file_format: str | None = None,
    normal_convention: str = "directx",
    defaults: Mapping[str, float] | None = None,
) -> MaterialFolderContent:
    """Reads a material folder, with or without a `material.json`; the implementation of `Material.load`.

    Args:
        directory: The material folder.
        file_format: Which saved format to read (`"png"` or `"exr"`); defaults to the first one saved.
        normal_convention: Convention of a normal map whose name does not state it (folders without
            material.json only).
        defaults: Constant values in [0, 1] for maps missing from a folder without material.json.

    Returns:
        The maps, conventions and metadata, for `Material(**content.maps, ...)`.
    """
    if not isinstance(directory, (str, os.PathLike)):
        raise ValueError(f"`directory` must be a str or os.PathLike, got {type(directory).__name__}.")
    directory = Path(directory)
    if not directory.is_dir():
        raise ValueError(f"`directory` {str(directory)!r} is not an existing folder.")
    if file_format is not None and file_format not in MATERIAL_FILE_FORMATS:
        raise ValueError(f"`file_format` must be None or one of {MATERIAL_FILE_FORMATS}, got {file_format!r}.")
    if normal_convention not in NORMAL_CONVENTIONS:
        raise ValueError(f"`normal_convention` must be one of {NORMAL_CONVENTIONS}, got {normal_convention!r}.")
    defaults = dict(defaults or {})
    for name, value in defaults.items():
        if name not in MAP_NAMES or not isinstance(value, (int, float)) or not 0.0 <= value <= 1.0:
            raise ValueError(
                f"`defaults` must map names from {MAP_NAMES} to numbers in [0, 1], got {name!r}: {value!r}."
            )
    if (directory / SIDECAR_NAME).is_file():
        return _read_with_sidecar(directory, file_format)
    return _read_by_names(directory, normal_convention, defaults)


def source_folder(directory: str | os.PathLike) -> Path | None:
    """The `SOURCE_FOLDER` of a material folder (its unadjusted maps, a material folder itself) if it has one, else
    `None`."""
    source = Path(directory) / SOURCE_FOLDER
    return source if (source / SIDECAR_NAME).is_file() and not source.is_symlink() else None


def read_sidecar(directory: str | os.PathLike) -> dict[str, Any]:
    """The parsed `material.json` of a material folder, without reading any map.

    Raises:
        ValueError: If the folder has no readable material.json of this library's format, or one of a newer version.
    """
    if not isinstance(directory, (str, os.PathLike)):
        raise ValueError(f"`directory` must be a str or os.PathLike, got {type(directory).__name__}.")
    directory = Path(directory)
    if not (directory / SIDECAR_NAME).is_file():
        raise ValueError(f"`directory` {str(directory)!r} has no {SIDECAR_NAME}.")
    sidecar = _load_sidecar(directory)
    try:
        if not isinstance(sidecar, dict) or sidecar.get("format") != SIDECAR_FORMAT:
            found = sidecar.get("format") if isinstance(sidecar, dict) else type(sidecar).__name__
            raise ValueError(f'its "format" is {found!r}, expected {SIDECAR_FORMAT!r}')
        if int(sidecar.get("format_version", 0)) > SIDECAR_VERSION:
            raise ValueError(
                f"format_version {sidecar['format_version']} is newer than this library reads ({SIDECAR_VERSION})"
            )
    except (TypeError, ValueError) as err:
        raise ValueError(f"`directory` {str(directory)!r}: {SIDECAR_NAME} is invalid: {err}") from err
    return sidecar


def _load_sidecar(directory: Path) -> Any:
    try:
        return json.loads((directory / SIDECAR_NAME).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise ValueError(f"`directory` {str(directory)!r} has an unreadable {SIDECAR_NAME}: {err}") from err


def _read_with_sidecar(directory: Path, file_format: str | None) -> MaterialFolderContent:
    sidecar = _load_sidecar(directory)
    # Parse everything first, so a malformed sidecar is reported as such and an unreadable image as itself.
    try:
        if sidecar.get("format") != SIDECAR_FORMAT:
            raise ValueError(f'its "format" is {sidecar.get("format")!r}, expected {SIDECAR_FORMAT!r}')
        if int(sidecar.get("format_version", 0)) > SIDECAR_VERSION:
            raise ValueError(
                f"format_version {sidecar['format_version']} is newer than this library reads ({SIDECAR_VERSION})"
            )
        fmt = file_format or sidecar["formats"][0]
        if fmt not in sidecar["formats"]:
            raise ValueError(f"`file_format` {fmt!r} was not saved (saved: {sidecar['formats']})")
        entries = {}
        for name, entry in sidecar["maps"].items():
            if name not in MAP_NAMES:
                continue  # a map kind from a newer version: not representable here
            file_name, color_space = entry["files"][fmt]["file"], entry["files"][fmt]["color_space"]
            # The sidecar is data from disk: never let it point outside the material folder.
            if not isinstance(file_name, str) or Path(file_name).name != file_name or file_name in ("", ".", ".."):
                raise ValueError(f"map {name!r} has an invalid file name {file_name!r}")
            entries[name] = (file_name, color_space)
        expected = (int(sidecar["size"]["height"]), int(sidecar["size"]["width"]))
        normal_convention = sidecar["normal_convention"]
        tileable = bool(sidecar.get("tileable", False))
        metadata = sidecar.get("metadata") or {}
    except (AttributeError, KeyError, TypeError, IndexError, ValueError) as err:
        raise ValueError(f"`directory` {str(directory)!r}: {SIDECAR_NAME} is invalid: {err}") from err

    maps = {}
    for name, (file_name, color_space) in entries.items():
        tensor = load_image(directory / file_name, channels=MAP_CHANNELS[name], min_size=1)[0]
        if tuple(tensor.shape[-2:]) != expected:
            raise ValueError(
                f"`directory` {str(directory)!r}: {file_name} is {tuple(tensor.shape[-2:])} pixels, but "
                f"{SIDECAR_NAME} records {expected}."
            )
        maps[name] = _convert_color_space(tensor, color_space, MAP_COLOR_SPACES[name])
    return MaterialFolderContent(maps, normal_convention, metadata, tileable)


def _read_by_names(directory: Path, normal_convention: str, defaults: dict[str, float]) -> MaterialFolderContent:
    found: dict[str, tuple[Path, str | None]] = {}
    for name, match in _match_map_files(directory, MAP_NAMES).items():
        # An exact name beats a prefixed one, then the extension order decides (lossless formats first).
        tied = [p for p, key in zip(match.files, match.preference, strict=True) if key == match.preference[0]]
        if len(tied) > 1:
            raise ValueError(
                f"`directory` {str(directory)!r} has several candidate {name} maps: "
                f"{[p.name for p in tied]}; keep one, or add a {SIDECAR_NAME}."
            )
        found[name] = (match.files[0], match.convention)

    maps: dict[str, torch.Tensor] = {}
    for name, (path, _) in found.items():
        tensor = load_image(path, channels=MAP_CHANNELS[name], min_size=1)[0]
        if path.suffix.lower() == ".exr":
            tensor = _convert_color_space(tensor, "linear", MAP_COLOR_SPACES[name])
        maps[name] = tensor
    missing = [name for name in REQUIRED_MAPS if name not in maps and name not in defaults]
    if missing:
        raise ValueError(
            f"`directory` {str(directory)!r} has no {SIDECAR_NAME} and no file for the maps {missing} "
            f"(found: {[p.name for p, _ in found.values()]}); pass `defaults` for maps that are absent."
        )
    if not maps:
        raise ValueError(f"`directory` {str(directory)!r} holds no map file to take the material's size from.")
    size = next(iter(maps.values())).shape[-2:]
    for name, value in defaults.items():
        if name not in maps:
            maps[name] = torch.full((MAP_CHANNELS[name], *size), float(value))
    if "normal" in found and found["normal"][1] is not None:
        normal_convention = found["normal"][1]
    metadata = {"loaded_from": {name: path.name for name, (path, _) in found.items()}}
    return MaterialFolderContent(maps, normal_convention, metadata, tileable=False)
