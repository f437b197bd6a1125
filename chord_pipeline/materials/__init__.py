"""Materials: the `Material` container, its folder format on disk, and exports for engines and glTF viewers.

- `container`: the `Material` dataclass and its tensor conversions.
- `folder`: the material folder (`material.json` sidecar, atomic save, load, the file-name importer).
- `export`: engine profiles (`ExportProfile`s in `EXPORT_PROFILES`), `export_material` and `zip_material`.
- `manifest`: the `material.json` and `README.txt` of a zipped export (`export_readme`).
- `gltf`: `export_glb` and `load_glb`.
- `adjust`: an artist's corrections of the maps (`adjust_material`, `MaterialAdjustments`, `SURFACE_PRESETS`),
  recorded in `material.json` with the unadjusted maps kept in `source/` (`reapply_adjustments`).
- `preview`, `tiling`: seam scores and tiled previews; making an image tileable.

The maps a material holds (names, channels, colour spaces) are `chord_pipeline.maps`'s table.

This layer sits above the file codecs of `chord_pipeline.io` and below the pipelines.
"""

from ..maps import MAP_CHANNELS, MAP_COLOR_SPACES, MAP_NAMES, REQUIRED_MAPS
from .adjust import SURFACE_PRESETS, MaterialAdjustments, adjust_material, preset_for_prompt, reapply_adjustments
from .container import Material
from .export import EXPORT_PROFILES, TEXTURE_BUILDERS, export_material, zip_material
from .folder import (
    HEIGHT_MEANING,
    MATERIAL_FILE_FORMATS,
    SIDECAR_FORMAT,
    SIDECAR_NAME,
    SIDECAR_VERSION,
    MaterialFolderContent,
    find_map_files,
    read_material_folder,
    write_material_folder,
)
from .gltf import export_glb, load_glb

__all__ = [
    "EXPORT_PROFILES",
    "HEIGHT_MEANING",
    "MAP_CHANNELS",
    "MAP_COLOR_SPACES",
    "MAP_NAMES",
    "MATERIAL_FILE_FORMATS",
    "REQUIRED_MAPS",
    "SURFACE_PRESETS",
    "SIDECAR_FORMAT",
    "SIDECAR_NAME",
    "SIDECAR_VERSION",
    "TEXTURE_BUILDERS",
    "Material",
    "MaterialAdjustments",
    "MaterialFolderContent",
    "adjust_material",
    "export_glb",
    "export_material",
    "find_map_files",
    "load_glb",
    "preset_for_prompt",
    "read_material_folder",
    "reapply_adjustments",
    "write_material_folder",
    "zip_material",
]
