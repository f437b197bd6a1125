"""Materials from SDXL textures (`ChordMaterialGenerator`), control signals, edits and prompts.

`pipeline_generation` imports diffusers' SDXL pipelines and transformers (seconds), so its names are imported on
first access; the rest does not, so that `chord_pipeline.loading` and the classic estimator's paths never import them.
"""

from .control import CONTROL_KINDS, control_image, depth_from_height, edge_map, lineart
from .editing import composite_materials, edit_material, feather_mask
from .outputs import GeneratedTexture, GenerationOutput
from .prompts import DEFAULT_NEGATIVE_PROMPT, TEXTURE_PROMPT_TEMPLATE, build_prompt

__all__ = [
    "CONTROL_KINDS",
    "DEFAULT_NEGATIVE_PROMPT",
    "GENERATION_MODES",
    "TEXTURE_PROMPT_TEMPLATE",
    "ChordMaterialGenerator",
    "GeneratedTexture",
    "GenerationOutput",
    "build_prompt",
    "composite_materials",
    "control_image",
    "depth_from_height",
    "edge_map",
    "edit_material",
    "feather_mask",
    "lineart",
]


def __getattr__(name: str):
    if name in ("GENERATION_MODES", "ChordMaterialGenerator"):
        from . import pipeline_generation

        return getattr(pipeline_generation, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
