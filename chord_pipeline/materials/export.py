"""Exporting a material with the file names, packing and normal convention a given engine or tool expects.

Each profile is one entry of `EXPORT_PROFILES`: the engine it is for, the normal-map convention, whether a `.glb` is
written too, the list of (file suffix, texture) pairs, where a texture is one of the builders in
`TEXTURE_BUILDERS` (its channels and colour space in `TEXTURE_LAYOUTS`), and the steps to import the files. Files
are named `<name>_<suffix>.png`.

- `"gltf"`: OpenGL normal, `occlusionRoughnessMetallic` packed as glTF reads it (R = AO, G = roughness,
  B = metalness), height, and a `.glb` with everything embedded.
- `"unreal"`: DirectX normal, `ORM` packed texture (R = AO, G = roughness, B = metalness), height. Import the ORM,
  normal and height textures with sRGB off.
- `"unity"`: OpenGL normal, `MetallicSmoothness` (RGB = metalness, A = smoothness = 1 - roughness, the URP/HDRP
  Lit "Metallic Map"), a separate `Occlusion` map when the material has one, height.
- `"blender"`: OpenGL normal, separate roughness, metallic, AO and height maps (set all but the base colour to
  "Non-Color"), and a `.glb`.

A zip (`zip_material`) also holds `material.json` (`export_manifest`: the files with their channels, colour spaces
and bit depths, the normal convention, what the height means, whether the maps tile, and the material's metadata)
and `README.txt` (`export_readme`: the same for a person, with the import steps of the profile's engine).
"""

from __future__ import annotations

import json
import os
import re
import tempfile
import zipfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from ..io.images import save_image
from ..maps import MAP_COLOR_SPACES, MAP_PROPERTIES
from ..utils.files import atomic_file
from ..utils.version import __version__
from .container import Material
from .folder import HEIGHT_MEANING, SIDECAR_NAME
from .gltf import export_glb

__all__ = [
    "EXPORT_PROFILES",
    "MANIFEST_FORMAT",
    "MANIFEST_VERSION",
    "README_NAME",
    "TEXTURE_BUILDERS",
    "TEXTURE_LAYOUTS",
    "TextureLayout",
    "export_manifest",
    "export_material",
    "export_readme",
    "zip_material",
]

MANIFEST_FORMAT = "chord_pipeline.export"
MANIFEST_VERSION = 1
README_NAME = "README.txt"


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


@dataclass(frozen=True)
class TextureLayout:
    """What the file of one texture builder holds.

    Args:
        channels: File channel(s) -> what they hold (`"RGB"` for a colour or a vector, `"L"` for a grey map, or
            one entry per channel of a packed texture).
        color_space: How an engine must read it: `"srgb"` (the base colour only) or `"linear"` / `"non-color"`
            (data: sRGB off, Blender's "Non-Color").
    """

    channels: dict[str, str]
    color_space: str


def _single(map_name: str, description: str) -> TextureLayout:
    return TextureLayout(
        {"RGB" if MAP_PROPERTIES[map_name].channels == 3 else "L": description}, MAP_COLOR_SPACES[map_name]
    )


TEXTURE_LAYOUTS: dict[str, TextureLayout] = {
    "basecolor": _single("basecolor", "base colour (albedo; a metal's reflectance colour where metallic)"),
    "normal": _single("normal", "tangent-space normal, encoded (n + 1) / 2"),
    "height": _single("height", "relative height, 0 lowest to 1 highest"),
    "roughness": _single("roughness", "perceptual roughness (GGX alpha = roughness^2)"),
    "metalness": _single("metalness", "metalness (1 = metal)"),
    "ambient_occlusion": _single("ambient_occlusion", "ambient occlusion (1 = unoccluded)"),
    "orm": TextureLayout(
        {
            "R": "ambient occlusion (1 = unoccluded; all 1 when the material has none)",
            "G": "roughness",
            "B": "metalness",
        },
        "linear",
    ),
    "metallic_smoothness": TextureLayout(
        {"R": "metalness", "G": "metalness", "B": "metalness", "A": "smoothness = 1 - roughness"}, "linear"
    ),
}

EXPORT_PROFILES: dict[str, dict[str, Any]] = {
    "gltf": {
        "engine": "glTF 2.0 viewers and engines (three.js, Babylon.js, Godot, Blender, ...)",
        "normal_convention": "opengl",
        "glb": True,
        "textures": (
            ("baseColor", "basecolor"),
            ("normal", "normal"),
            ("occlusionRoughnessMetallic", "orm"),
            ("height", "height"),
        ),
        "import_steps": (
            "Open or import {name}.glb: the material comes ready, every texture embedded.",
            "To build it from the PNGs instead: {name}_baseColor.png is the baseColorTexture (sRGB); "
            "{name}_occlusionRoughnessMetallic.png is both the occlusionTexture (R) and the metallicRoughnessTexture "
            "(G = roughness, B = metalness), the layout glTF reads as it is; {name}_normal.png is the normalTexture "
            "(OpenGL, glTF's own convention). Every texture but the base colour is linear.",
            "The height map is not part of core glTF: use {name}_height.png for displacement or parallax where your "
            "engine offers it.",
        ),
    },
    "unreal": {
        "engine": "Unreal Engine",
        "normal_convention": "directx",
        "glb": False,
        "textures": (("BaseColor", "basecolor"), ("Normal", "normal"), ("ORM", "orm"), ("Height", "height")),
        "import_steps": (
            "Drag the PNGs into the Content Browser.",
            "{name}_BaseColor: keep sRGB on.",
            "{name}_Normal: Unreal imports it as a normal map (Compression Settings: Normalmap, sRGB off). It is in "
            "the DirectX convention, Unreal's own: leave Flip Green Channel off.",
            "{name}_ORM and {name}_Height: untick sRGB and set Compression Settings to Masks (no sRGB).",
            "In the material graph: BaseColor into Base Color; ORM's R into Ambient Occlusion, G into Roughness, B "
            "into Metallic; Normal into Normal; Height (optional) into a Parallax Occlusion Mapping node or "
            "displacement.",
        ),
    },
    "unity": {
        "engine": "Unity (URP Lit shader)",
        "normal_convention": "opengl",
        "glb": False,
        "textures": (
            ("BaseMap", "basecolor"),
            ("Normal", "normal"),
            ("MetallicSmoothness", "metallic_smoothness"),
            ("Occlusion", "ambient_occlusion"),
            ("Height", "height"),
        ),
        "import_steps": (
            "Copy the PNGs into the project's Assets folder.",
            "{name}_Normal: set Texture Type to Normal map. It is in the OpenGL convention, Unity's own.",
            "{name}_MetallicSmoothness, {name}_Occlusion (when present) and {name}_Height: untick sRGB (Color "
            "Texture). {name}_BaseMap keeps sRGB on.",
            "In a Lit material: Base Map = BaseMap; Metallic Map = MetallicSmoothness with Smoothness Source "
            "'Metallic Alpha' (the Smoothness slider scales it: 1 keeps it as exported); Normal Map = Normal; "
            "Occlusion Map = Occlusion; Height Map = Height.",
        ),
    },
    "blender": {
        "engine": "Blender",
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
        "import_steps": (
            "Quickest: File > Import > glTF 2.0 and pick {name}.glb; the material comes ready.",
            "By hand, in the Shader Editor, one Image Texture node per PNG into a Principled BSDF: {name}_BaseColor "
            "with Color Space sRGB into Base Color.",
            "{name}_Roughness into Roughness and {name}_Metallic into Metallic, both with Color Space Non-Color.",
            "{name}_Normal (Non-Color) into a Normal Map node (Tangent Space; the OpenGL convention is Blender's "
            "own), its output into Normal.",
            "{name}_AO (Non-Color, when present): multiply it into the base colour if you want baked occlusion; "
            "Cycles and Eevee shade their own.",
            "{name}_Height (Non-Color) into a Displacement node (Midlevel 0, Scale: the relief depth you want), into "
            "the Material Output's Displacement.",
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


def _bit_depth(builder: str, bit_depth: int, height_bit_depth: int) -> int:
    return height_bit_depth if builder == "height" else bit_depth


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
            depth = _bit_depth(builder, bit_depth, height_bit_depth)
            save_image(target, TEXTURE_BUILDERS[builder](converted), bit_depth=depth)
        written.append(target)
    return written


# ------------------------------------------------------------------------------------------ manifest and readme

_CONVENTION_WORDS = {"opengl": "OpenGL (Y+, green up)", "directx": "DirectX (Y-, green down)"}


def _height_source(metadata: dict[str, Any]) -> str:
    """Where a material's height map comes from, as far as its metadata tells."""
    if metadata.get("normal_from_height"):
        return "the material's own height field; its normal map was computed from it"
    if "loaded_from" in metadata:
        return "read as it was from the files the material was loaded from"
    return (
        "integrated from the normal map (the estimators predict the normal, not the height): the relief the normal "
        "shows, up to an unknown depth scale, not a measured depth"
    )


def _normal_relief(metadata: dict[str, Any], width: int) -> dict[str, float] | None:
    """The relief depth its normal map was made with, when the metadata records it (`normal_strength`)."""
    strength = metadata.get("normal_strength")
    if isinstance(strength, bool) or not isinstance(strength, (int, float)) or not strength > 0:
        return None
    return {"pixels": float(strength), "fraction_of_width": float(strength) / width}


def _manifest(material: Material, profile: str, bit_depth: int, height_bit_depth: int, name: str) -> dict[str, Any]:
    spec = EXPORT_PROFILES[profile]
    convention = spec["normal_convention"]
    files: list[dict[str, Any]] = []
    for file, builder in _plan(material, profile, name):
        if builder is None:
            files.append(
                {
                    "file": file,
                    "content": "glTF 2.0 binary: a plane with every texture embedded (OpenGL normal, as glTF has it)",
                }
            )
            continue
        layout = TEXTURE_LAYOUTS[builder]
        entry: dict[str, Any] = {
            "file": file,
            "texture": builder,
            "channels": dict(layout.channels),
            "color_space": layout.color_space,
            "srgb": layout.color_space == "srgb",
            "bit_depth": _bit_depth(builder, bit_depth, height_bit_depth),
        }
        if builder == "normal":
            entry["normal_convention"] = convention
        files.append(entry)
    height_file = next(entry["file"] for entry in files if entry.get("texture") == "height")
    files.append({"file": SIDECAR_NAME, "content": "this description, machine-readable"})
    files.append({"file": README_NAME, "content": "this description, for a person, with the import steps"})
    height, width = material.size
    metadata = material.metadata
    return {
        "format": MANIFEST_FORMAT,
        "format_version": MANIFEST_VERSION,
        "library_version": __version__,
        "name": name,
        "profile": profile,
        "engine": spec["engine"],
        "size": {"width": width, "height": height},
        "tileable": material.tileable,
        "normal_convention": convention,
        "height_map": {
            "file": height_file,
            "range": [0.0, 1.0],
            "meaning": HEIGHT_MEANING,
            "scale": metadata.get("height_scale"),
            "source": _height_source(metadata),
            "normal_relief": _normal_relief(metadata, width),
        },
        "files": files,
        "import_steps": [step.format(name=name) for step in spec["import_steps"]],
        "metadata": metadata,
    }


def export_manifest(
    material: Material, profile: str = "gltf", bit_depth: int = 8, height_bit_depth: int = 16, name: str | None = None
) -> dict[str, Any]:
    """What an export holds and how to read it: the content of the `material.json` of `zip_material`.

    Args:
        material: The material to export.
        profile: `"gltf"`, `"unreal"`, `"unity"` or `"blender"`.
        bit_depth: 8 or 16 bits per channel for every PNG except the height map.
        height_bit_depth: 8 or 16 bits for the height map.
        name: File-name stem; see `export_material`.

    Returns:
        A JSON-ready dict (when the material's metadata is): `format` (`MANIFEST_FORMAT`), `format_version`,
        `library_version`, `name`, `profile`, `engine`, `size`, `tileable`, `normal_convention` (of the exported
        normal map), `height_map` (its file, range, meaning, physical `scale` when known, `source`: computed
        with the normal or integrated from it, and `normal_relief`: the relief depth the normal map was made with,
        when known), `files` (every file of the archive in order, each texture with its `channels` layout,
        `color_space`, `srgb` flag and `bit_depth`), `import_steps` for the profile's engine, and the material's
        `metadata`.
    """
    name = _check_arguments(material, profile, bit_depth, height_bit_depth, name)
    return _manifest(material, profile, bit_depth, height_bit_depth, name)


def _file_line(entry: dict[str, Any], convention: str) -> str:
    if "texture" not in entry:
        return f"- {entry['file']}: {entry['content']}."
    channels = entry["channels"]
    content = (
        next(iter(channels.values())) if len(channels) == 1 else ", ".join(f"{c} = {v}" for c, v in channels.items())
    )
    if entry["texture"] == "normal":
        content += f", {_CONVENTION_WORDS[convention]} convention"
    space = "sRGB" if entry["srgb"] else "Linear (sRGB off; 'Non-Color' in Blender)"
    return f"- {entry['file']}: {content}. {space}, {entry['bit_depth']}-bit."


def export_readme(manifest: dict[str, Any]) -> str:
    """The `README.txt` of an export: `manifest` (from `export_manifest`) in prose, for an artist.

    Args:
        manifest: What `export_manifest` returned.

    Returns:
        Plain text: the material and its size, whether it tiles, each file with its channels, colour space and bit
        depth, what the height means, and the steps to import the files into the profile's engine.
    """
    if not isinstance(manifest, dict) or manifest.get("format") != MANIFEST_FORMAT:
        raise ValueError(f"`manifest` must be a dict returned by `export_manifest`, got {type(manifest).__name__}.")
    size, convention, height = manifest["size"], manifest["normal_convention"], manifest["height_map"]
    tiling = (
        "The maps tile seamlessly: repeat them across a surface as often as you like."
        if manifest["tileable"]
        else "The maps are not made to tile: repeated, they show seams at the borders."
    )
    if height["scale"] is not None:
        depth = f"Its physical scale is {height['scale']}: multiply the height by it for a displacement distance."
    elif height["normal_relief"] is not None:
        relief = height["normal_relief"]
        depth = (
            f"The normal map was made for a relief {relief['pixels']:.3g} pixels deep at this size "
            f"({100 * relief['fraction_of_width']:.3g} % of the texture's width): use that as the displacement or "
            "parallax depth so that both agree."
        )
    else:
        depth = "Its physical depth is not known: choose the displacement or parallax depth by eye (start small)."
    lines = [
        f"Material '{manifest['name']}', exported by chord_pipeline {manifest['library_version']} for "
        f"{manifest['engine']} (export profile '{manifest['profile']}').",
        f"{size['width']} x {size['height']} pixels. {tiling}",
        f"The normal map uses the {_CONVENTION_WORDS[convention]} convention.",
        "",
        "Files",
        *(_file_line(entry, convention) for entry in manifest["files"]),
        "",
        "Height",
        f"{height['file']} is relative and unitless: 0 is the lowest and 1 the highest point of this material. It is "
        f"{height['source']}. {depth}",
        "",
        f"How to import into {manifest['engine']}",
        *(f"{number}. {step}" for number, step in enumerate(manifest["import_steps"], start=1)),
        "",
    ]
    return "\n".join(lines)


def zip_material(
    material: Material,
    path: str | os.PathLike,
    profile: str = "gltf",
    bit_depth: int = 8,
    height_bit_depth: int = 16,
    name: str | None = None,
    overwrite: bool = False,
) -> Path:
    """Exports a material with `export_material` into a zip archive that explains itself, written atomically.

    The files sit at the root of the archive, followed by `material.json` (`export_manifest`: every file's channels,
    colour space and bit depth, the normal convention, the height's meaning, whether the maps tile, the
    material's metadata) and `README.txt` (`export_readme`: the same in prose, with the engine's import steps).
    The archive is assembled under a temporary name in the destination folder and renamed into place once
    complete.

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
    manifest = _manifest(material, profile, bit_depth, height_bit_depth, name)
    try:
        manifest_text = json.dumps(manifest, indent=2, ensure_ascii=False, allow_nan=False)
    except (TypeError, ValueError) as err:
        raise ValueError(f"`material.metadata` must be JSON-serialisable: {err}") from err

    with tempfile.TemporaryDirectory(prefix="chord_export_") as staging:
        files = export_material(material, staging, profile, bit_depth, height_bit_depth, name)
        # PNG and glb payloads are already compressed; deflating them again costs time for no gain.
        with atomic_file(path) as file, zipfile.ZipFile(file, "w", compression=zipfile.ZIP_STORED) as archive:
            for file_path in files:
                archive.write(file_path, arcname=file_path.name)
            archive.writestr(SIDECAR_NAME, manifest_text, compress_type=zipfile.ZIP_DEFLATED)
            archive.writestr(README_NAME, export_readme(manifest), compress_type=zipfile.ZIP_DEFLATED)
    return path
