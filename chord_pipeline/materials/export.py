"""Exporting a material with the file names, packing and normal convention a given engine or tool expects.

Each profile is an `ExportProfile` of `EXPORT_PROFILES`: the engine it is for, the normal-map convention, whether a
`.glb` is written too, the (file suffix, texture) pairs, where a texture is one of the builders in
`TEXTURE_BUILDERS` (its channels and colour space in `chord_pipeline.materials.manifest.TEXTURE_LAYOUTS`), and the
steps to import the files. Files are named `<name>_<suffix>.png`.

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
and `README.txt` (`chord_pipeline.materials.manifest.export_readme`: the same for a person, with the import steps of
the profile's engine).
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
from ..physics.normals import NORMAL_CONVENTIONS
from ..utils.files import atomic_file
from ..utils.validation import check_bool
from .container import Material
from .folder import SIDECAR_NAME, check_bit_depth
from .gltf import export_glb
from .manifest import README_NAME, ExportFile, build_manifest, export_readme

__all__ = [
    "EXPORT_PROFILES",
    "TEXTURE_BUILDERS",
    "ExportProfile",
    "export_manifest",
    "export_material",
    "zip_material",
]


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
class ExportProfile:
    """What one engine or tool expects of an exported material.

    Args:
        name: The profile's name, the `profile` argument of `export_material` (`"gltf"`, `"unreal"`, ...).
        engine: The engine or tool it is for, in words.
        textures: The PNGs in writing order, as (file suffix, texture builder) pairs: `<name>_<suffix>.png` holds
            `TEXTURE_BUILDERS[texture]` of the material. An `"ambient_occlusion"` texture is skipped for a material
            without one; every profile has a `"height"` texture.
        import_steps: How to import the files, one step each, with `{name}` for the file-name stem.
        normal_convention: The convention of the exported normal map (`"opengl"` or `"directx"`).
        glb: Whether a `<name>.glb` (every texture embedded) is written after the PNGs.
    """

    name: str
    engine: str
    textures: tuple[tuple[str, str], ...]
    import_steps: tuple[str, ...]
    normal_convention: str
    glb: bool

    def __post_init__(self) -> None:
        """Checks a profile where it is defined: a known normal convention, known texture builders, a height map."""
        unknown = [texture for _, texture in self.textures if texture not in TEXTURE_BUILDERS]
        if self.normal_convention not in NORMAL_CONVENTIONS or unknown or "height" not in dict(self.textures).values():
            raise ValueError(
                f"Export profile {self.name!r} needs a normal convention from {NORMAL_CONVENTIONS}, textures from "
                f"{tuple(TEXTURE_BUILDERS)} and a height texture; got {self.normal_convention!r} and {self.textures}."
            )


# By name; each entry is `ExportProfile(name, engine, ...)`.
EXPORT_PROFILES: dict[str, ExportProfile] = {
    profile.name: profile
    for profile in (
        ExportProfile(
            "gltf",
            "glTF 2.0 viewers and engines (three.js, Babylon.js, Godot, Blender, ...)",
            textures=(
                ("baseColor", "basecolor"),
                ("normal", "normal"),
                ("occlusionRoughnessMetallic", "orm"),
                ("height", "height"),
            ),
            import_steps=(
                "Open or import {name}.glb: the material comes ready, every texture embedded.",
                "To build it from the PNGs instead: {name}_baseColor.png is the baseColorTexture (sRGB); "
                "{name}_occlusionRoughnessMetallic.png is both the occlusionTexture (R) and the "
                "metallicRoughnessTexture (G = roughness, B = metalness), the layout glTF reads as it is; "
                "{name}_normal.png is the normalTexture (OpenGL, glTF's own convention). Every texture but the base "
                "colour is linear.",
                "The height map is not part of core glTF: use {name}_height.png for displacement or parallax where "
                "your engine offers it.",
            ),
            normal_convention="opengl",
            glb=True,
        ),
        ExportProfile(
            "unreal",
            "Unreal Engine",
            textures=(("BaseColor", "basecolor"), ("Normal", "normal"), ("ORM", "orm"), ("Height", "height")),
            import_steps=(
                "Drag the PNGs into the Content Browser.",
                "{name}_BaseColor: keep sRGB on.",
                "{name}_Normal: Unreal imports it as a normal map (Compression Settings: Normalmap, sRGB off). It is "
                "in the DirectX convention, Unreal's own: leave Flip Green Channel off.",
                "{name}_ORM and {name}_Height: untick sRGB and set Compression Settings to Masks (no sRGB).",
                "In the material graph: BaseColor into Base Color; ORM's R into Ambient Occlusion, G into Roughness, "
                "B into Metallic; Normal into Normal; Height (optional) into a Parallax Occlusion Mapping node or "
                "displacement.",
            ),
            normal_convention="directx",
            glb=False,
        ),
        ExportProfile(
            "unity",
            "Unity (URP Lit shader)",
            textures=(
                ("BaseMap", "basecolor"),
                ("Normal", "normal"),
                ("MetallicSmoothness", "metallic_smoothness"),
                ("Occlusion", "ambient_occlusion"),
                ("Height", "height"),
            ),
            import_steps=(
                "Copy the PNGs into the project's Assets folder.",
                "{name}_Normal: set Texture Type to Normal map. It is in the OpenGL convention, Unity's own.",
                "{name}_MetallicSmoothness, {name}_Occlusion (when present) and {name}_Height: untick sRGB (Color "
                "Texture). {name}_BaseMap keeps sRGB on.",
                "In a Lit material: Base Map = BaseMap; Metallic Map = MetallicSmoothness with Smoothness Source "
                "'Metallic Alpha' (the Smoothness slider scales it: 1 keeps it as exported); Normal Map = Normal; "
                "Occlusion Map = Occlusion; Height Map = Height.",
            ),
            normal_convention="opengl",
            glb=False,
        ),
        ExportProfile(
            "blender",
            "Blender",
            textures=(
                ("BaseColor", "basecolor"),
                ("Normal", "normal"),
                ("Roughness", "roughness"),
                ("Metallic", "metalness"),
                ("AO", "ambient_occlusion"),
                ("Height", "height"),
            ),
            import_steps=(
                "Quickest: File > Import > glTF 2.0 and pick {name}.glb; the material comes ready.",
                "By hand, in the Shader Editor, one Image Texture node per PNG into a Principled BSDF: "
                "{name}_BaseColor with Color Space sRGB into Base Color.",
                "{name}_Roughness into Roughness and {name}_Metallic into Metallic, both with Color Space Non-Color.",
                "{name}_Normal (Non-Color) into a Normal Map node (Tangent Space; the OpenGL convention is Blender's "
                "own), its output into Normal.",
                "{name}_AO (Non-Color, when present): multiply it into the base colour if you want baked occlusion; "
                "Cycles and Eevee shade their own.",
                "{name}_Height (Non-Color) into a Displacement node (Midlevel 0, Scale: the relief depth you want), "
                "into the Material Output's Displacement.",
            ),
            normal_convention="opengl",
            glb=True,
        ),
    )
}

_NAME_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9._ -]*")


def _check_arguments(
    material: object, profile: object, bit_depth: object, height_bit_depth: object, name: object
) -> str:
    """Validates the arguments shared by `export_material`, `export_manifest` and `zip_material`; returns the
    file-name stem."""
    if not isinstance(material, Material):
        raise ValueError(f"`material` must be a chord_pipeline Material, got {type(material).__name__}.")
    if profile not in EXPORT_PROFILES:
        raise ValueError(f"`profile` must be one of {tuple(EXPORT_PROFILES)}, got {profile!r}.")
    check_bit_depth("bit_depth", bit_depth)
    check_bit_depth("height_bit_depth", height_bit_depth)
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


def _plan(
    material: Material, profile: ExportProfile, name: str, bit_depth: int, height_bit_depth: int
) -> list[ExportFile]:
    """The files an export writes, in writing order: the profile's textures (the height map at `height_bit_depth`,
    the others at `bit_depth`; ambient occlusion only when the material has it), then the glb if the profile has
    one."""
    files = [
        ExportFile(f"{name}_{suffix}.png", texture, height_bit_depth if texture == "height" else bit_depth)
        for suffix, texture in profile.textures
        if not (texture == "ambient_occlusion" and material.ambient_occlusion is None)
    ]
    if profile.glb:
        files.append(ExportFile(f"{name}.glb", None, None))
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
    check_bool("overwrite", overwrite)
    directory = Path(directory)
    if directory.exists() and not directory.is_dir():
        raise ValueError(f"`directory` {str(directory)!r} exists and is not a folder.")

    spec = EXPORT_PROFILES[profile]
    plan = _plan(material, spec, name, bit_depth, height_bit_depth)
    existing = [entry.file for entry in plan if (directory / entry.file).exists()]
    if existing and not overwrite:
        raise FileExistsError(f"`directory` {str(directory)!r} already has {existing}; pass `overwrite=True`.")
    directory.mkdir(parents=True, exist_ok=True)

    converted = material.with_normal_convention(spec.normal_convention)
    written = []
    for entry in plan:
        target = directory / entry.file
        if entry.texture is None:
            # The glb converts to OpenGL itself, whatever the convention it is handed.
            export_glb(material, target)
        else:
            save_image(target, TEXTURE_BUILDERS[entry.texture](converted), bit_depth=entry.bit_depth)
        written.append(target)
    return written


def _manifest(material: Material, profile: str, bit_depth: int, height_bit_depth: int, name: str) -> dict[str, Any]:
    """The manifest of checked arguments."""
    spec = EXPORT_PROFILES[profile]
    return build_manifest(
        material,
        _plan(material, spec, name, bit_depth, height_bit_depth),
        name,
        profile,
        spec.engine,
        spec.normal_convention,
        spec.import_steps,
    )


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
        `metadata`. `chord_pipeline.materials.manifest.export_readme` words it for a person.
    """
    name = _check_arguments(material, profile, bit_depth, height_bit_depth, name)
    return _manifest(material, profile, bit_depth, height_bit_depth, name)


def write_export_manifest(
    material: Material,
    directory: str | os.PathLike,
    profile: str = "gltf",
    bit_depth: int = 8,
    height_bit_depth: int = 16,
    name: str | None = None,
) -> list[Path]:
    """Writes the `material.json` and `README.txt` that explain an `export_material` folder (what `zip_material`
    puts in its archive), atomically, beside the exported files. Same arguments as `export_material`; returns the
    two files."""
    name = _check_arguments(material, profile, bit_depth, height_bit_depth, name)
    manifest = _manifest(material, profile, bit_depth, height_bit_depth, name)
    text = _manifest_text(manifest)
    directory = Path(directory)
    written = []
    for file_name, content in ((SIDECAR_NAME, text), (README_NAME, export_readme(manifest))):
        with atomic_file(directory / file_name) as file:
            file.write(content.encode("utf-8"))
        written.append(directory / file_name)
    return written


def _manifest_text(manifest: dict[str, Any]) -> str:
    try:
        return json.dumps(manifest, indent=2, ensure_ascii=False, allow_nan=False)
    except (TypeError, ValueError) as err:
        raise ValueError(f"`material.metadata` must be JSON-serialisable: {err}") from err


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
    check_bool("overwrite", overwrite)
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"`path` {str(path)!r} is a folder, expected a .zip file path.")
    if path.exists() and not overwrite:
        raise FileExistsError(f"`path` {str(path)!r} already exists; pass `overwrite=True`.")
    manifest = _manifest(material, profile, bit_depth, height_bit_depth, name)
    manifest_text = _manifest_text(manifest)

    with tempfile.TemporaryDirectory(prefix="chord_export_") as staging:
        files = export_material(material, staging, profile, bit_depth, height_bit_depth, name)
        # PNG and glb payloads are already compressed; deflating them again costs time for no gain.
        with atomic_file(path) as file, zipfile.ZipFile(file, "w", compression=zipfile.ZIP_STORED) as archive:
            for file_path in files:
                archive.write(file_path, arcname=file_path.name)
            archive.writestr(SIDECAR_NAME, manifest_text, compress_type=zipfile.ZIP_DEFLATED)
            archive.writestr(README_NAME, export_readme(manifest), compress_type=zipfile.ZIP_DEFLATED)
    return path
