from .pipeline_generation import GENERATION_MODES, ChordMaterialGenerator, GenerationOutput
from .prompts import DEFAULT_NEGATIVE_PROMPT, TEXTURE_PROMPT_TEMPLATE, build_prompt

__all__ = [
    "DEFAULT_NEGATIVE_PROMPT",
    "GENERATION_MODES",
    "TEXTURE_PROMPT_TEMPLATE",
    "ChordMaterialGenerator",
    "GenerationOutput",
    "build_prompt",
]
