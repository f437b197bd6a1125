"""chord_pipeline: Chord (chain of rendering decomposition) PBR material estimation, diffusers-style.

The physics of the chain (renderer, approximate irradiance, light search, roughness/metalness grid search, height
integration) and materials on disk are importable from here.
"""

from .io.images import load_image, save_image
from .materials import MAP_NAMES, Material, export_glb, export_material, load_glb, zip_material
from .materials.preview import seam_score, tile_preview
from .physics.color import linear_to_srgb, srgb_to_linear
from .physics.grid_search import METALNESS_CANDIDATES, ROUGHNESS_CANDIDATES, search_roughness_metalness
from .physics.height import height_to_normal, normal_to_height
from .physics.irradiance import approximate_irradiance
from .physics.lighting import estimate_light_direction
from .physics.normals import convert_normal_convention, decode_normal, encode_normal, renormalize_normal
from .physics.render import Lights, relight, render
from .utils.version import __version__ as __version__

# The diffusion parts import diffusers (slow); they load on first access. diffusers' `from_pretrained` also finds
# the classes here by name when it reads a saved pipeline's model_index.json.
_LAZY = {
    "ChordPipeline": ".pipelines.chord",
    "ChordPipelineOutput": ".pipelines.chord",
    "ChordImageProcessor": ".pipelines.chord",
    "LegoUNet2DConditionModel": ".models.lego_unet",
    "make_seamless": ".models.seamless",
    "seamless_scope": ".models.seamless",
    "make_tileable": ".materials.tiling",
    "tileability": ".materials.tiling",
    "is_tileable": ".materials.tiling",
    "ClassicChordEstimator": ".pipelines.classic",
    "MaterialEstimator": ".pipelines.chord",
    "ChordMaterialGenerator": ".pipelines.generation",
    "load_estimator": ".loading",
    "load_generator": ".loading",
    "generate_material": ".procedural",
    "evaluate": ".evaluation",
}


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name], __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "ClassicChordEstimator",
    "ChordMaterialGenerator",
    "MaterialEstimator",
    "load_estimator",
    "load_generator",
    "generate_material",
    "evaluate",
    "ChordImageProcessor",
    "ChordPipeline",
    "ChordPipelineOutput",
    "LegoUNet2DConditionModel",
    "make_seamless",
    "seamless_scope",
    "make_tileable",
    "tileability",
    "is_tileable",
    "MAP_NAMES",
    "METALNESS_CANDIDATES",
    "ROUGHNESS_CANDIDATES",
    "Lights",
    "Material",
    "approximate_irradiance",
    "convert_normal_convention",
    "decode_normal",
    "encode_normal",
    "estimate_light_direction",
    "export_glb",
    "export_material",
    "height_to_normal",
    "linear_to_srgb",
    "load_glb",
    "load_image",
    "normal_to_height",
    "relight",
    "render",
    "renormalize_normal",
    "save_image",
    "search_roughness_metalness",
    "seam_score",
    "srgb_to_linear",
    "tile_preview",
    "zip_material",
]
