"""The records the material generator returns: a generated texture with how it was made, and a texture with its
estimated material."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import PIL.Image

from ...materials import Material

__all__ = ["GeneratedTexture", "GenerationOutput"]


@dataclass
class GenerationOutput:
    """What `ChordMaterialGenerator.__call__` returns.

    Args:
        texture (`PIL.Image.Image`): The generated texture (tileable when generated with `seamless=True`).
        material (`Material`): Its estimated PBR material; `material.metadata` records how it was made.
        seed (`int`): The seed of the generation (drawn at random when none was given), enough to reproduce it.
        prompt (`str`): The full prompt given to SDXL (after the template).
        mode (`str`): One of `GENERATION_MODES`.
        negative_prompt (`str`, *optional*): The negative prompt given to SDXL.
    """

    texture: PIL.Image.Image
    material: Material
    seed: int
    prompt: str
    mode: str
    negative_prompt: str | None = None
    metadata: dict[str, Any] = field(default_factory=dict)


@dataclass
class GeneratedTexture:
    """What `ChordMaterialGenerator.generate_texture(..., return_dict=True)` returns: the texture and how it was made.

    Args:
        images: The texture as `output_type` asked: a list of one `PIL.Image.Image`, a `[1, 3, H, W]` tensor in
            [0, 1] or a `[1, H, W, 3]` array.
        seed (`int`): The seed of the generation (drawn at random when none was given).
        prompt (`str`): The full prompt given to SDXL (after the template).
        negative_prompt (`str`, *optional*): The negative prompt given to SDXL (`None`: none).
        mode (`str`): One of `GENERATION_MODES`.
        settings (`dict`): steps, guidance, height, width, seamless, and strength / ip_adapter_scale where used.
    """

    images: Any
    seed: int
    prompt: str
    negative_prompt: str | None
    mode: str
    settings: dict[str, Any]

    def record(self) -> dict[str, Any]:
        """How the texture was made, as recorded in a material's metadata: prompts, seed, mode and settings."""
        return {
            "prompt": self.prompt,
            "negative_prompt": self.negative_prompt,
            "seed": self.seed,
            "mode": self.mode,
            **self.settings,
        }

    def output(self, texture: PIL.Image.Image, material: Material, metadata: dict[str, Any]) -> GenerationOutput:
        """The `GenerationOutput` of this generation, for `texture` and its `material`."""
        return GenerationOutput(
            texture=texture,
            material=material,
            seed=self.seed,
            prompt=self.prompt,
            mode=self.mode,
            negative_prompt=self.negative_prompt,
            metadata=metadata,
        )
