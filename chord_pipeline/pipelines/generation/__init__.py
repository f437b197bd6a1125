from .control import CONTROL_KINDS, control_image, depth_from_height, edge_map, lineart
from .editing import composite_materials, edit_material, feather_mask
from .outputs import GeneratedTexture, GenerationOutput
from .pipeline_generation import GENERATION_MODES, ChordMaterialGenerator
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
