"""The names `chord_pipeline.material` has always offered, now defined in `chord_pipeline.materials` (the
container, its folder format) and `chord_pipeline.utils.files` (`publish_folder`). New code imports from there."""

from __future__ import annotations

from .materials import (
    HEIGHT_MEANING,
    MAP_CHANNELS,
    MAP_COLOR_SPACES,
    MAP_NAMES,
    MATERIAL_FILE_FORMATS,
    REQUIRED_MAPS,
    SIDECAR_FORMAT,
    SIDECAR_NAME,
    SIDECAR_VERSION,
    Material,
    find_map_files,
)
from .utils.files import publish_folder

__all__ = [
    "HEIGHT_MEANING",
    "MAP_CHANNELS",
    "MAP_COLOR_SPACES",
    "MAP_NAMES",
    "MATERIAL_FILE_FORMATS",
    "REQUIRED_MAPS",
    "SIDECAR_FORMAT",
    "SIDECAR_NAME",
    "SIDECAR_VERSION",
    "Material",
    "find_map_files",
    "publish_folder",
]
