"""Writing results: a material folder with its exports (and any extra files), all or nothing, and the checks and
one-line failure reasons the commands that write them share."""

from __future__ import annotations

import re
from collections.abc import Callable, Sequence
from pathlib import Path

import torch

from ..materials import SIDECAR_NAME, Material, export_glb, export_material
from ..materials.export import write_export_manifest
from ..utils.files import staged_folder

__all__ = ["destination_problem", "export_name", "failure_reason", "is_material_folder", "write_material"]


def export_name(name: str) -> str:
    """A file-name stem `export_material` accepts (letters, digits, '.', '_', '-', spaces; starting alphanumeric)."""
    safe = re.sub(r"[^A-Za-z0-9._ -]+", "_", name).strip(" .-_")
    return safe or "material"


def is_material_folder(path: Path) -> bool:
    """Whether `path` is a folder a command may replace: a material folder (it has a sidecar) or an empty one."""
    return path.is_dir() and not path.is_symlink() and ((path / SIDECAR_NAME).is_file() or not any(path.iterdir()))


def destination_problem(destination: Path, overwrite: bool) -> tuple[str, str] | None:
    """Why `destination` must not be written, as `("skip" | "refuse", message)`, or `None` when it may be."""
    if not (destination.exists() or destination.is_symlink()):
        return None
    if not overwrite:
        return "skip", f"{str(destination)!r} exists (pass --overwrite to replace it)"
    if not is_material_folder(destination):
        return "refuse", f"{str(destination)!r} exists and is not a material folder; not replaced"
    return None


def write_material(
    material: Material,
    destination: Path,
    name: str,
    formats: Sequence[str],
    exports: Sequence[str],
    extra: Callable[[Path], None] | None = None,
) -> None:
    """Saves the material folder with its exports, all or nothing: everything is written to a hidden staging folder
    beside `destination`, which then replaces it (the old folder is kept if anything fails).

    Args:
        formats: Map file formats of the folder (`png`, `exr`).
        exports: Engine profiles written into `<destination>/<profile>/`, and `glb` as `<destination>/<name>.glb`.
        extra: Writes further files into the staging folder (e.g. the generated texture).
    """
    with staged_folder(destination) as staging:
        material.save(staging, formats=tuple(formats), overwrite=True)  # the empty staging folder
        if extra is not None:
            extra(staging)
        for profile in exports:
            if profile == "glb":
                export_glb(material, staging / f"{name}.glb")
            else:
                export_material(material, staging / profile, profile=profile, name=export_name(name))
                # What the app's zips hold beside the textures: what each file is, and the engine's import steps.
                write_export_manifest(material, staging / profile, profile=profile, name=export_name(name))


def failure_reason(error: BaseException) -> str:
    """One line for a failed image or generation: what went wrong, and for memory what to try."""
    if isinstance(error, torch.cuda.OutOfMemoryError):
        return "out of GPU memory; try --tiled, a lower --resolution, or --device cpu"
    if isinstance(error, (ValueError, OSError)):
        return str(error) or type(error).__name__
    return f"unexpected {type(error).__name__}: {error}"
