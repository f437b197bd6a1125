"""Exporting a material with the file names, packing and normal convention a given engine or tool expects.

Each profile is one entry of `EXPORT_PROFILES`: the normal-map convention, whether a `.glb` is written too, and the
list of (file suffix, texture) pairs, where a texture is one of the builders in `TEXTURE_BUILDERS`. Files are
named `<name>_<suffix>.png`.

- `"gltf"`: OpenGL normal, `occlusionRoughnessMetallic` packed as glTF reads it (R = AO, G = roughness,
  B = metalness), height, and a `.glb` with everything embedded.
- `"unreal"`: DirectX normal, `ORM` packed texture (R = AO, G = roughness, B = metalness), height. Import the ORM,
  normal and height textures with sRGB off.
- `"unity"`: OpenGL normal, `MetallicSmoothness` (RGB = metalness, A = smoothness = 1 - roughness, the URP/HDRP
  Lit "Metallic Map"), a separate `Occlusion` map when the material has one, height.
- `"blender"`: OpenGL normal, separate roughness, metallic, AO and height maps (set all but the base colour to
  "Non-Color"), and a `.glb`.
"""

from __future__ import annotations

import os
import re
import tempfile
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch

from ..io.images import save_image
from ..utils.files import atomic_file
from .container import Material
from .gltf import export_glb

__all__ = ["EXPORT_PROFILES", "TEXTURE_BUILDERS", "export_material", "zip_material"]


def _metallic_smoothness(material: Material) -> torch.Tensor:
    # Unity's smoothness is one minus perceptual roughness (the same perceptual roughness glTF and Chord use).
    metal = material.metalness
    return torch.cat([metal, metal, metal, 1.0 - material.roughness], dim=0)


# Texture builders: material (already in the profile's normal convention) -> [C, H, W] tensor, or None when the
# material lacks the map (the file is then skipped).
TEXTURE_BUILDERS: dict[str, Callable[[Material], torch.Tensor | None]] = {
    "basecolor": lambda m: m.basecolor,
    "normal": lambda m: m.normal,
    "height": lambda m: m.height,
    "roughness": lambda m: m.roughness,
    "metalness": lambda m: m.metalness,
    "ambient_occlusion": lambda m: m.ambient_occlusion,
    "orm": lambda m: m.orm(),
    "metallic_smoothness": _metallic_smoothness,
}

EXPORT_PROFILES: dict[str, dict[str, Any]] = {
    "gltf": {
        "normal_convention": "opengl",
        "glb": True,
        "textures": (
            ("baseColor", "basecolor"),
            ("normal", "normal"),
            ("occlusionRoughnessMetallic", "orm"),
            ("height", "height"),
        ),
    },
    "unreal": {
        "normal_convention": "directx",
        "glb": False,
        "textures": (("BaseColor", "basecolor"), ("Normal", "normal"), ("ORM", "orm"), ("Height", "height")),
    },
    "unity": {
        "normal_convention": "opengl",
        "glb": False,
        "textures": (
            ("BaseMap", "basecolor"),
            ("Normal", "normal"),
            ("MetallicSmoothness", "metallic_smoothness"),
            ("Occlusion", "ambient_occlusion"),
            ("Height", "height"),
        ),
    },
    "blender": {
        "normal_convention": "opengl",
        "glb": True,
        "textures": (
            ("BaseColor", "basecolor"),
            ("Normal", "normal"),
            ("Roughness", "roughness"),
            ("Metallic", "metalness"),
            ("AO", "ambient_occlusion"),
            ("Height", "height"),
        ),
    },
}

_NAME_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9._ -]*")


def _check_arguments(
    material: object, profile: object, bit_depth: object, height_bit_depth: object, name: object
) -> str:
    """Validates the arguments shared by `export_material` and `zip_material`; returns the file-name stem."""
    if not isinstance(material, Material):
        raise ValueError(f"`material` must be a chord_pipeline Material, got {type(material).__name__}.")
    if profile not in EXPORT_PROFILES:
        raise ValueError(f"`profile` must be one of {tuple(EXPORT_PROFILES)}, got {profile!r}.")
    for arg, value in (("bit_depth", bit_depth), ("height_bit_depth", height_bit_depth)):
        if value not in (8, 16) or isinstance(value, bool):
            raise ValueError(f"`{arg}` must be 8 or 16, got {value!r}.")
    if name is None:
        name = str(material.metadata.get("name", "material"))
        # A name taken from metadata is made safe rather than rejected: the caller did not type it.
        name = re.sub(r"[^A-Za-z0-9._ -]+", "_", name).strip(" .") or "material"
    if not isinstance(name, str) or not _NAME_PATTERN.fullmatch(name):
        raise ValueError(
            "`name` must be a file-name stem of letters, digits, '.', '_', '-' or spaces, starting with a letter or "
            f"digit, got {name!r}."
        )
    return name


def _plan(material: Material, profile: str, name: str) -> list[tuple[str, str | None]]:
    """File names to write, each with its texture builder (None for the glb)."""
    spec = EXPORT_PROFILES[profile]
    files: list[tuple[str, str | None]] = [
        (f"{name}_{suffix}.png", builder)
        for suffix, builder in spec["textures"]
        if not (builder == "ambient_occlusion" and material.ambient_occlusion is None)
    ]
    if spec["glb"]:
        files.append((f"{name}.glb", None))
    return files


def export_material(
    material: Material,
    directory: str | os.PathLike,
    profile: str = "gltf",
    bit_depth: int = 8,
    height_bit_depth: int = 16,
    name: str | None = None,
    overwrite: bool = False,
) -> list[Path]:
    """Writes a material's maps named, packed and in the normal convention that `profile` expects.

    See the module docstring and `EXPORT_PROFILES` for what each profile writes. Every file is written atomically;
    nothing is written if a target exists and `overwrite` is False.

    Args:
        material: The material to export.
        directory: Destination folder (created if missing).
        profile: `"gltf"`, `"unreal"`, `"unity"` or `"blender"`.
        bit_depth: 8 or 16 bits per channel for every PNG except the height map.
        height_bit_depth: 8 or 16 bits for the height map.
        name: File-name stem (`<name>_BaseColor.png`, ...). Defaults to `material.metadata["name"]`, else
            `"material"`.
        overwrite: Replace existing files of the same names.

    Returns:
        The written files, in writing order.

    Raises:
        FileExistsError: If a file to write exists and `overwrite` is False.
    """
    name = _check_arguments(material, profile, bit_depth, height_bit_depth, name)
    if not isinstance(directory, (str, os.PathLike)):
        raise ValueError(f"`directory` must be a str or os.PathLike, got {type(directory).__name__}.")
    if not isinstance(overwrite, bool):
        raise ValueError(f"`overwrite` must be a bool, got {overwrite!r}.")
    directory = Path(directory)
    if directory.exists() and not directory.is_dir():
        raise ValueError(f"`directory` {str(directory)!r} exists and is not a folder.")

    plan = _plan(material, profile, name)
    existing = [file for file, _ in plan if (directory / file).exists()]
    if existing and not overwrite:
        raise FileExistsError(f"`directory` {str(directory)!r} already has {existing}; pass `overwrite=True`.")
    directory.mkdir(parents=True, exist_ok=True)

    converted = material.with_normal_convention(EXPORT_PROFILES[profile]["normal_convention"])
    written = []
    for file, builder in plan:
        target = directory / file
        if builder is None:
            # The glb converts to OpenGL itself, whatever the convention it is handed.
            export_glb(material, target)
        else:
            depth = height_bit_depth if builder == "height" else bit_depth
            save_image(target, TEXTURE_BUILDERS[builder](converted), bit_depth=depth)
        written.append(target)
    return written


def zip_material(
    material: Material,
    path: str | os.PathLike,
    profile: str = "gltf",
    bit_depth: int = 8,
    height_bit_depth: int = 16,
    name: str | None = None,
    overwrite: bool = False,
) -> Path:
    """Exports a material with `export_material` into a zip archive, written atomically.

    The files sit at the root of the archive. The archive is assembled under a temporary name in the destination
    folder and renamed into place once complete.

    Args:
        material: The material to export.
        path: Destination `.zip` file (missing parent folders are created).
        profile: `"gltf"`, `"unreal"`, `"unity"` or `"blender"`.
        bit_depth: 8 or 16 bits per channel for every PNG except the height map.
        height_bit_depth: 8 or 16 bits for the height map.
        name: File-name stem inside the archive; see `export_material`.
        overwrite: Replace an existing archive.

    Returns:
        The archive's path.

    Raises:
        FileExistsError: If `path` exists and `overwrite` is False.
    """
    name = _check_arguments(material, profile, bit_depth, height_bit_depth, name)
    if not isinstance(path, (str, os.PathLike)) or Path(path).suffix.lower() != ".zip":
        raise ValueError(f"`path` must be a str or os.PathLike ending in .zip, got {path!r}.")
    if not isinstance(overwrite, bool):
        raise ValueError(f"`overwrite` must be a bool, got {overwrite!r}.")
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"`path` {str(path)!r} is a folder, expected a .zip file path.")
    if path.exists() and not overwrite:
        raise FileExistsError(f"`path` {str(path)!r} already exists; pass `overwrite=True`.")

    with tempfile.TemporaryDirectory(prefix="chord_export_") as staging:
        files = export_material(material, staging, profile, bit_depth, height_bit_depth, name)
        # PNG and glb payloads are already compressed; deflating them again costs time for no gain.
        with atomic_file(path) as file, zipfile.ZipFile(file, "w", compression=zipfile.ZIP_STORED) as archive:
            for file_path in files:
                archive.write(file_path, arcname=file_path.name)
    return path
