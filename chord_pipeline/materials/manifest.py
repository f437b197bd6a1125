"""What an engine export holds, described for a program (`material.json`) and for a person (`README.txt`).

`build_manifest` turns the file list of an export (`ExportFile`s, planned by `chord_pipeline.materials.export`)
into the manifest: every file with its channel layout (`TEXTURE_LAYOUTS`), colour space and bit depth, the normal
convention, what the height means and where it came from, whether the maps tile, the import steps of the engine and
the material's metadata. `export_readme` words a manifest as prose for an artist. Both only build content; writing
the files is `chord_pipeline.materials.export.zip_material`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from ..maps import MAP_COLOR_SPACES, MAP_PROPERTIES
from ..utils.validation import check_number
from ..utils.version import __version__
from .container import Material
from .folder import HEIGHT_MEANING, SIDECAR_NAME

__all__ = [
    "MANIFEST_FORMAT",
    "MANIFEST_VERSION",
    "README_NAME",
    "TEXTURE_LAYOUTS",
    "ExportFile",
    "TextureLayout",
    "build_manifest",
    "export_readme",
]

MANIFEST_FORMAT = "chord_pipeline.export"
MANIFEST_VERSION = 1
README_NAME = "README.txt"

_CONVENTION_WORDS = {"opengl": "OpenGL (Y+, green up)", "directx": "DirectX (Y-, green down)"}
_GLB_CONTENT = "glTF 2.0 binary: a plane with every texture embedded (OpenGL normal, as glTF has it)"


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
    """The layout of a file that holds one map as it is."""
    return TextureLayout(
        {"RGB" if MAP_PROPERTIES[map_name].channels == 3 else "L": description}, MAP_COLOR_SPACES[map_name]
    )


# By texture builder (the keys of `chord_pipeline.materials.export.TEXTURE_BUILDERS`).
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


@dataclass(frozen=True)
class ExportFile:
    """One file an export writes.

    Args:
        file: Its name (`<name>_<suffix>.png`, or `<name>.glb`).
        texture: The texture builder of a PNG (a key of `TEXTURE_LAYOUTS`); `None` for the `.glb`.
        bit_depth: Bits per channel of a PNG; `None` for the `.glb`.
    """

    file: str
    texture: str | None
    bit_depth: int | None


# ---------------------------------------------------------------------------------------------------- manifest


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
    """The relief depth its normal map was made with, when the metadata records it (`normal_strength`, a finite
    number > 0); `None` otherwise."""
    try:
        strength = check_number("normal_strength", metadata.get("normal_strength"), 0.0, exclusive_minimum=True)
    except ValueError:
        return None  # absent, or not a relief depth: nothing to tell
    return {"pixels": strength, "fraction_of_width": strength / width}


def _file_entry(entry: ExportFile, normal_convention: str) -> dict[str, Any]:
    """The manifest entry of one exported file: the glb's content, or a texture's layout and bit depth."""
    if entry.texture is None:
        return {"file": entry.file, "content": _GLB_CONTENT}
    layout = TEXTURE_LAYOUTS[entry.texture]
    described: dict[str, Any] = {
        "file": entry.file,
        "texture": entry.texture,
        "channels": dict(layout.channels),
        "color_space": layout.color_space,
        "srgb": layout.color_space == "srgb",
        "bit_depth": entry.bit_depth,
    }
    if entry.texture == "normal":
        described["normal_convention"] = normal_convention
    return described


def build_manifest(
    material: Material,
    files: Sequence[ExportFile],
    name: str,
    profile: str,
    engine: str,
    normal_convention: str,
    import_steps: Sequence[str],
) -> dict[str, Any]:
    """The manifest (`material.json`) of an export; `export_manifest` documents its keys.

    Args:
        material: The exported material.
        files: What the export writes, in writing order; one of them must be a `"height"` texture.
        name: The file-name stem.
        profile: The export profile's name.
        engine: The engine or tool the profile is for, in words.
        normal_convention: The convention of the exported normal map.
        import_steps: The steps to import the files, each with `{name}` for the stem.

    Returns:
        A JSON-ready dict when the material's metadata is; the archive's `material.json` and `README.txt` are listed
        after `files`.
    """
    entries = [_file_entry(entry, normal_convention) for entry in files]
    height_file = next(entry["file"] for entry in entries if entry.get("texture") == "height")
    entries.append({"file": SIDECAR_NAME, "content": "this description, machine-readable"})
    entries.append({"file": README_NAME, "content": "this description, for a person, with the import steps"})
    height, width = material.size
    metadata = material.metadata
    return {
        "format": MANIFEST_FORMAT,
        "format_version": MANIFEST_VERSION,
        "library_version": __version__,
        "name": name,
        "profile": profile,
        "engine": engine,
        "size": {"width": width, "height": height},
        "tileable": material.tileable,
        "normal_convention": normal_convention,
        "height_map": {
            "file": height_file,
            "range": [0.0, 1.0],
            "meaning": HEIGHT_MEANING,
            "scale": metadata.get("height_scale"),
            "source": _height_source(metadata),
            "normal_relief": _normal_relief(metadata, width),
        },
        "files": entries,
        "import_steps": [step.format(name=name) for step in import_steps],
        "metadata": metadata,
    }


# ------------------------------------------------------------------------------------------------------ readme


def _file_line(entry: dict[str, Any], convention: str) -> str:
    """One file of the manifest as a bullet: what it holds, its colour space and bit depth."""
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


def _depth_sentence(height: dict[str, Any]) -> str:
    """How deep the relief is: its physical scale, the normal map's relief, or unknown."""
    if height["scale"] is not None:
        return f"Its physical scale is {height['scale']}: multiply the height by it for a displacement distance."
    if height["normal_relief"] is not None:
        relief = height["normal_relief"]
        return (
            f"The normal map was made for a relief {relief['pixels']:.3g} pixels deep at this size "
            f"({100 * relief['fraction_of_width']:.3g} % of the texture's width): use that as the displacement or "
            "parallax depth so that both agree."
        )
    return "Its physical depth is not known: choose the displacement or parallax depth by eye (start small)."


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
        f"{height['source']}. {_depth_sentence(height)}",
        "",
        f"How to import into {manifest['engine']}",
        *(f"{number}. {step}" for number, step in enumerate(manifest["import_steps"], start=1)),
        "",
    ]
    return "\n".join(lines)
