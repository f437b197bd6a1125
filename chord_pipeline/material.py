"""The `Material` container: a set of PBR maps, their conventions, and saving/loading them as a folder.

A saved material is a folder of image files plus a `material.json` sidecar that records, per map, the file name,
colour space and bit depth, and for the whole material the normal-map convention, whether it tiles, its size and
the user's metadata. Saving is atomic for the whole folder: the maps are written to a hidden sibling folder that is
renamed into place only once everything has been written.
"""

from __future__ import annotations

import dataclasses
import importlib
import json
import os
import secrets
import shutil
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import torch

from .io.images import atomic_write_bytes, load_image, save_image
from .io.preview import seam_score, tile_preview
from .physics.color import linear_to_srgb, srgb_to_linear
from .physics.normals import NORMAL_CONVENTIONS, convert_normal_convention
from .utils.validation import check_image_tensor, check_same_size

__all__ = ["MAP_NAMES", "MATERIAL_FILE_FORMATS", "SIDECAR_NAME", "Material", "find_map_files", "publish_folder"]

MAP_NAMES: tuple[str, ...] = ("basecolor", "normal", "height", "roughness", "metalness", "ambient_occlusion")
REQUIRED_MAPS: tuple[str, ...] = MAP_NAMES[:5]
MATERIAL_FILE_FORMATS: tuple[str, ...] = ("png", "exr")
SIDECAR_NAME = "material.json"
SIDECAR_FORMAT = "chord_pipeline.material"
SIDECAR_VERSION = 1

MAP_CHANNELS: dict[str, int] = {
    "basecolor": 3,
    "normal": 3,
    "height": 1,
    "roughness": 1,
    "metalness": 1,
    "ambient_occlusion": 1,
}
# How the values of each map are to be interpreted by a renderer: only the base colour is a colour (sRGB
# encoded); roughness, metalness and occlusion are linear scalars, and normal and height are data ("Non-Color" in
# Blender's terms).
MAP_COLOR_SPACES: dict[str, str] = {
    "basecolor": "srgb",
    "normal": "non-color",
    "height": "non-color",
    "roughness": "linear",
    "metalness": "linear",
    "ambient_occlusion": "linear",
}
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


def _library_version() -> str:
    # Imported lazily: the package's __init__ may import this module, so the attribute may not exist yet at import.
    return getattr(importlib.import_module("chord_pipeline"), "__version__", "unknown")


def _check_bit_depth(name: str, value: object) -> int:
    if value not in (8, 16) or isinstance(value, bool):
        raise ValueError(f"`{name}` must be 8 or 16, got {value!r}.")
    return value  # type: ignore[return-value]


def _convert_color_space(tensor: torch.Tensor, source: str, target: str) -> torch.Tensor:
    if source == "linear" and target == "srgb":
        return linear_to_srgb(tensor)
    if source == "srgb" and target == "linear":
        return srgb_to_linear(tensor).clamp(0.0, 1.0)
    return tensor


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


@dataclasses.dataclass(eq=False)
class Material:
    r"""A PBR material as float32 `[C, H, W]` tensors in [0, 1], all of the same size.

    Args:
        basecolor: `[3, H, W]` base colour (albedo), sRGB encoded.
        normal: `[3, H, W]` tangent-space normal map, encoded as `(n + 1) / 2`, in `normal_convention`.
        height: `[1, H, W]` relative height (0 lowest, 1 highest).
        roughness: `[1, H, W]` perceptual roughness (glTF convention: the GGX alpha is its square).
        metalness: `[1, H, W]` metalness.
        ambient_occlusion: Optional `[1, H, W]` ambient occlusion (1 = unoccluded).
        normal_convention: `"directx"` (Y-down, green down; the library's native convention) or `"opengl"`.
        metadata: Free-form JSON-serialisable information (source image, model, settings, seed, ...). The key
            `"height_scale"`, if present, is recorded as the physical scale of the height map when saving.
        tileable: Whether the maps are meant to tile seamlessly.

    Tensors of another floating dtype are converted to float32; tensors are otherwise kept as given (device
    included).
    """

    basecolor: torch.Tensor
    normal: torch.Tensor
    height: torch.Tensor
    roughness: torch.Tensor
    metalness: torch.Tensor
    ambient_occlusion: torch.Tensor | None = None
    normal_convention: str = "directx"
    metadata: dict[str, Any] = dataclasses.field(default_factory=dict)
    tileable: bool = False

    def __post_init__(self) -> None:
        for name in MAP_NAMES:
            value = getattr(self, name)
            if value is None and name not in REQUIRED_MAPS:
                continue
            channels = MAP_CHANNELS[name]
            if not isinstance(value, torch.Tensor) or value.ndim != 3 or value.shape[0] != channels:
                shape = tuple(value.shape) if isinstance(value, torch.Tensor) else type(value).__name__
                raise ValueError(f"`{name}` must be a torch.Tensor of shape [{channels}, H, W], got {shape}.")
            check_image_tensor(name, value.unsqueeze(0), channels=channels)
            if value.dtype != torch.float32:
                setattr(self, name, value.to(torch.float32))
        check_same_size(**{name: tensor.unsqueeze(0) for name, tensor in self.maps.items()})
        if self.normal_convention not in NORMAL_CONVENTIONS:
            raise ValueError(
                f"`normal_convention` must be one of {NORMAL_CONVENTIONS}, got {self.normal_convention!r}."
            )
        if not isinstance(self.metadata, dict):
            raise ValueError(f"`metadata` must be a dict, got {type(self.metadata).__name__}.")
        if not isinstance(self.tileable, bool):
            raise ValueError(f"`tileable` must be a bool, got {self.tileable!r}.")

    def __repr__(self) -> str:
        height, width = self.size
        maps = ", ".join(self.maps)
        return (
            f"Material(size={width}x{height}, maps=[{maps}], normal_convention={self.normal_convention!r}, "
            f"tileable={self.tileable}, metadata_keys={sorted(self.metadata)})"
        )

    @property
    def maps(self) -> dict[str, torch.Tensor]:
        """The maps that are present, by name, in `MAP_NAMES` order."""
        return {name: getattr(self, name) for name in MAP_NAMES if getattr(self, name) is not None}

    @property
    def size(self) -> tuple[int, int]:
        """`(height, width)` in pixels."""
        return tuple(self.basecolor.shape[-2:])  # type: ignore[return-value]

    # ------------------------------------------------------------------------------------------------ conversions

    def with_normal_convention(self, convention: str) -> Material:
        """Returns a copy whose normal map is in `convention` (`"directx"` or `"opengl"`).

        Args:
            convention: The target convention; the green channel is flipped when it differs from the current one.

        Returns:
            A new `Material` (the maps are shared with this one, except the normal map).
        """
        if convention not in NORMAL_CONVENTIONS:
            raise ValueError(f"`convention` must be one of {NORMAL_CONVENTIONS}, got {convention!r}.")
        normal = convert_normal_convention(self.normal.unsqueeze(0), self.normal_convention, convention)[0]
        return dataclasses.replace(self, normal=normal, normal_convention=convention, metadata=dict(self.metadata))

    def orm(self) -> torch.Tensor:
        """Packs occlusion, roughness and metalness into one `[3, H, W]` texture (the glTF / Unreal "ORM" layout).

        Returns:
            R = ambient occlusion (1 where the material has none), G = roughness, B = metalness.
        """
        occlusion = self.ambient_occlusion if self.ambient_occlusion is not None else torch.ones_like(self.roughness)
        return torch.cat([occlusion, self.roughness, self.metalness], dim=0)

    def to_batch(self) -> dict[str, torch.Tensor]:
        """The present maps as batched tensors, the layout the pipeline works in.

        Returns:
            A dict from map name to a `[1, C, H, W]` view of that map.
        """
        return {name: tensor.unsqueeze(0) for name, tensor in self.maps.items()}

    @classmethod
    def from_batch(
        cls,
        maps: Mapping[str, torch.Tensor],
        index: int = 0,
        normal_convention: str = "directx",
        metadata: dict[str, Any] | None = None,
        tileable: bool = False,
    ) -> Material:
        """Builds a material from one item of batched `[B, C, H, W]` maps.

        Args:
            maps: Tensors keyed by map name (`MAP_NAMES`); `ambient_occlusion` is optional.
            index: Which batch item to take.
            normal_convention: Convention of `maps["normal"]`.
            metadata: Free-form metadata for the material.
            tileable: Whether the maps tile.

        Returns:
            A `Material`.
        """
        if not isinstance(maps, Mapping):
            raise ValueError(f"`maps` must be a mapping from map name to tensor, got {type(maps).__name__}.")
        unknown = sorted(set(maps) - set(MAP_NAMES))
        if unknown:
            raise ValueError(f"`maps` has unknown map names {unknown}; expected names from {MAP_NAMES}.")
        missing = [name for name in REQUIRED_MAPS if maps.get(name) is None]
        if missing:
            raise ValueError(f"`maps` is missing the required maps {missing}.")
        selected = {}
        for name, tensor in maps.items():
            if tensor is None:
                continue
            check_image_tensor(name, tensor, channels=MAP_CHANNELS[name])
            batch = tensor.shape[0]
            if not isinstance(index, int) or isinstance(index, bool) or not -batch <= index < batch:
                raise ValueError(f"`index` must be an integer in [-{batch}, {batch}) for `{name}`, got {index!r}.")
            selected[name] = tensor[index]
        return cls(
            **selected,
            normal_convention=normal_convention,
            metadata=dict(metadata) if metadata is not None else {},
            tileable=tileable,
        )

    # ------------------------------------------------------------------------------------------------- inspection

    def _map(self, map_name: str) -> torch.Tensor:
        available = (*self.maps, "orm")
        if map_name not in available:
            raise ValueError(f"`map_name` must be one of {available}, got {map_name!r}.")
        return self.orm() if map_name == "orm" else getattr(self, map_name)

    def tiled_preview(self, map_name: str, repeats: int = 3) -> torch.Tensor:
        """Tiles one map `repeats` x `repeats` times, so that seams show up as lines.

        Args:
            map_name: A present map's name, or `"orm"` for the packed texture.
            repeats: Tiles along each axis.

        Returns:
            A `[C, repeats * H, repeats * W]` tensor.
        """
        return tile_preview(self._map(map_name).unsqueeze(0), repeats)[0]

    def seam_scores(self) -> dict[str, float]:
        """Wrap-around seam score of every present map (see `chord_pipeline.io.preview.seam_score`).

        Returns:
            A dict from map name to its score: about 1 where the map tiles seamlessly, well above 1 where the seam
            shows. Maps need to be at least 3x3 pixels.
        """
        return {name: float(seam_score(tensor.unsqueeze(0))[0]) for name, tensor in self.maps.items()}

    # ---------------------------------------------------------------------------------------------------- saving

    def _sidecar(
        self, formats: Sequence[str], height_bit_depth: int, normal_bit_depth: int
    ) -> tuple[dict[str, Any], list[tuple[str, str, str, int]]]:
        """The material.json content, and the files to write as (map name, file name, format, bit depth)."""
        png_depths = {name: 8 for name in MAP_NAMES}
        png_depths.update(height=height_bit_depth, normal=normal_bit_depth)
        files = []
        maps_entry: dict[str, Any] = {}
        for name in self.maps:
            entry: dict[str, Any] = {"channels": MAP_CHANNELS[name], "files": {}}
            if name == "normal":
                entry["encoding"] = "(n + 1) / 2"
                entry["normal_convention"] = self.normal_convention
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
        height, width = self.size
        sidecar = {
            "format": SIDECAR_FORMAT,
            "format_version": SIDECAR_VERSION,
            "library_version": _library_version(),
            "size": {"width": width, "height": height},
            "tileable": self.tileable,
            "normal_convention": self.normal_convention,
            "height_map": {"range": [0.0, 1.0], "meaning": HEIGHT_MEANING, "scale": self.metadata.get("height_scale")},
            "formats": list(formats),
            "maps": maps_entry,
            "metadata": self.metadata,
        }
        return sidecar, files

    def save(
        self,
        directory: str | os.PathLike,
        formats: Sequence[str] = ("png",),
        height_bit_depth: int = 16,
        normal_bit_depth: int = 16,
        overwrite: bool = False,
    ) -> Path:
        """Saves the material as a folder of maps plus `material.json`, atomically.

        Writes `basecolor.png`, `normal.png`, `height.png`, `roughness.png`, `metalness.png` (and
        `ambient_occlusion.png` when present): 8-bit except height and normal (16-bit by default). With `"exr"` in
        `formats`, float32 EXR copies are written next to them (the base colour linearised, as EXR expects).

        Everything is first written to a hidden sibling folder, which is renamed to `directory` at the end. With
        `overwrite=True` the old folder is moved aside, the new one moved in, and only then is the old one deleted
        (it is moved back if the rename fails), so an error never leaves a half-written material nor loses the old
        one. Only a folder that holds a `material.json` (or an empty one) is replaced.

        Args:
            directory: The material folder to create. Missing parent folders are created.
            formats: File formats to write, from `("png", "exr")`; the first is what `Material.load` reads.
            height_bit_depth: 8 or 16 bits for `height.png`.
            normal_bit_depth: 8 or 16 bits for `normal.png`.
            overwrite: Replace an existing material folder.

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
        _check_bit_depth("height_bit_depth", height_bit_depth)
        _check_bit_depth("normal_bit_depth", normal_bit_depth)
        if not isinstance(overwrite, bool):
            raise ValueError(f"`overwrite` must be a bool, got {overwrite!r}.")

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

        sidecar, files = self._sidecar(tuple(formats), height_bit_depth, normal_bit_depth)
        try:
            sidecar_bytes = json.dumps(sidecar, indent=2, ensure_ascii=False, allow_nan=False).encode("utf-8")
        except (TypeError, ValueError) as err:
            raise ValueError(f"`metadata` must be JSON-serialisable: {err}") from err

        parent = directory.parent
        parent.mkdir(parents=True, exist_ok=True)
        staging = parent / f".{directory.name}.tmp-{secrets.token_hex(6)}"
        staging.mkdir()
        try:
            for name, file_name, fmt, bit_depth in files:
                tensor = self.maps[name]
                if fmt == "exr" and MAP_COLOR_SPACES[name] == "srgb":
                    tensor = srgb_to_linear(tensor)
                save_image(staging / file_name, tensor, bit_depth=bit_depth)
            atomic_write_bytes(staging / SIDECAR_NAME, sidecar_bytes)
            publish_folder(staging, directory)
        except BaseException:
            shutil.rmtree(staging, ignore_errors=True)
            raise
        return directory

    # --------------------------------------------------------------------------------------------------- loading

    @classmethod
    def load(
        cls,
        directory: str | os.PathLike,
        file_format: str | None = None,
        normal_convention: str = "directx",
        defaults: Mapping[str, float] | None = None,
    ) -> Material:
        """Loads a material folder written by `Material.save`, or a folder of maps with conventional names.

        With a `material.json`, the files, colour spaces and conventions it lists are used. Without one, files are
        found by name: `basecolor`/`base_color`/`albedo`/`diffuse`/`color`, `normal` (`normal_dx`/`normal_gl`
        and similar name their convention, which is kept as the material's), `height`/`displacement`,
        `roughness`/`rough`, `metalness`/`metallic`/`metal`, `ambient_occlusion`/`ao`/`occlusion`, optionally with
        a prefix (`Bricks_1K_Roughness.png`), as png, tif, exr or jpg. EXR base colours are taken as linear.

        Args:
            directory: The material folder.
            file_format: Which saved format to read (`"png"` or `"exr"`); defaults to the first one saved.
            normal_convention: Convention of a normal map whose name does not state it (folders without
                material.json only).
            defaults: Constant values in [0, 1] for maps missing from a folder without material.json, e.g.
                `{"metalness": 0.0}`.

        Returns:
            The `Material`.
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
            return cls._load_with_sidecar(directory, file_format)
        return cls._load_by_names(directory, normal_convention, defaults)

    @classmethod
    def _load_with_sidecar(cls, directory: Path, file_format: str | None) -> Material:
        sidecar_path = directory / SIDECAR_NAME
        try:
            sidecar = json.loads(sidecar_path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
            raise ValueError(f"`directory` {str(directory)!r} has an unreadable {SIDECAR_NAME}: {err}") from err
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
        return cls(**maps, normal_convention=normal_convention, metadata=metadata, tileable=tileable)

    @classmethod
    def _load_by_names(cls, directory: Path, normal_convention: str, defaults: dict[str, float]) -> Material:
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
        return cls(**maps, normal_convention=normal_convention, metadata=metadata)


def publish_folder(staging: Path, destination: Path) -> None:
    """Renames the fully written `staging` folder to `destination`, swapping out an existing one."""
    if not destination.exists():
        # On POSIX this fails if someone created a non-empty `destination` meanwhile, rather than merging.
        os.rename(staging, destination)
        return
    backup = destination.with_name(f".{destination.name}.old-{secrets.token_hex(6)}")
    os.rename(destination, backup)
    try:
        os.rename(staging, destination)
    except BaseException:
        os.rename(backup, destination)
        raise
    shutil.rmtree(backup, ignore_errors=True)
