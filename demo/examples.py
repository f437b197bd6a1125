"""Example inputs from the procedural library, rendered once into the app's example folder (no download)."""

from __future__ import annotations

from pathlib import Path

from chord_pipeline.data.rendering import render_training_image
from chord_pipeline.io.images import save_image
from chord_pipeline.physics.render import Lights
from chord_pipeline.procedural import generate_material

# (family, seed): a spread of dielectrics and metals.
EXAMPLE_MATERIALS = (("bricks", 1), ("wood_planks", 2), ("cobblestones", 3), ("metal_plates", 4), ("tiles", 5))
EXAMPLE_PROMPTS = (
    "old red brick wall",
    "walnut parquet floor",
    "mossy cobblestones",
    "rusty blue painted steel plates",
    "hexagonal teal ceramic tiles",
    "hammered copper sheet",
)


def example_textures(folder: Path, size: int = 512) -> list[Path]:
    """Renders the example materials under Chord's light into `folder` (kept between runs) and returns the paths."""
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for family, seed in EXAMPLE_MATERIALS:
        path = folder / f"{family}_{seed}_{size}.png"
        if not path.is_file():
            material = generate_material(family, size, seed=seed)
            save_image(path, render_training_image(material, Lights.directional())[0][0])
        paths.append(path)
    return paths
