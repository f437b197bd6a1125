"""Input and output: images, tiling previews, glTF binaries and engine-specific exports."""

from .export import EXPORT_PROFILES, TEXTURE_BUILDERS, export_material, zip_material
from .gltf import export_glb, load_glb
from .images import IMAGE_EXTENSIONS, atomic_write_bytes, encode_image, load_image, save_image, to_pil
from .preview import seam_score, tile_preview

__all__ = [
    "EXPORT_PROFILES",
    "IMAGE_EXTENSIONS",
    "TEXTURE_BUILDERS",
    "atomic_write_bytes",
    "encode_image",
    "export_glb",
    "export_material",
    "load_glb",
    "load_image",
    "save_image",
    "seam_score",
    "tile_preview",
    "to_pil",
    "zip_material",
]
