"""File codecs: images read and written as `[1, C, H, W]` float32 tensors (`chord_pipeline.io.images`).

The material exports (`export_material`, `zip_material`, `export_glb`, `load_glb`, `EXPORT_PROFILES`) moved to
`chord_pipeline.materials`, and the tiling previews (`seam_score`, `tile_preview`) to `chord_pipeline.utils.preview`;
their old names here still work and warn.
"""

from __future__ import annotations

import importlib
import warnings

from .images import IMAGE_EXTENSIONS, encode_image, load_image, save_image, to_pil

__all__ = ["IMAGE_EXTENSIONS", "encode_image", "load_image", "save_image", "to_pil"]

# Names this package used to export: the module of this package that still provides each, and its new home.
_MOVED: dict[str, tuple[str, str]] = {
    "EXPORT_PROFILES": ("export", "chord_pipeline.materials"),
    "TEXTURE_BUILDERS": ("export", "chord_pipeline.materials"),
    "export_material": ("export", "chord_pipeline.materials"),
    "zip_material": ("export", "chord_pipeline.materials"),
    "export_glb": ("gltf", "chord_pipeline.materials"),
    "load_glb": ("gltf", "chord_pipeline.materials"),
    "seam_score": ("preview", "chord_pipeline.utils.preview"),
    "tile_preview": ("preview", "chord_pipeline.utils.preview"),
    "atomic_write_bytes": ("images", "chord_pipeline.utils.files"),
}


def __getattr__(name: str):
    if name in _MOVED:
        module, home = _MOVED[name]
        warnings.warn(
            f"`chord_pipeline.io.{name}` is deprecated; import it from `{home}`.", DeprecationWarning, stacklevel=2
        )
        return getattr(importlib.import_module(f".{module}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
