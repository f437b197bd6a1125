"""Training data for material estimation: rendered inputs, consistent geometric augmentations, and datasets.

- `rendering`: the training input (`render_training_image`: one random directional light, Chord's reference
  renderer, sRGB) and the four corner-light evaluation images (`render_evaluation_images`).
- `augment`: rotations, mirror images, crops and resizing applied to whole materials, with the normal map's
  vectors transformed along with its pixels, and the matching transforms of `Lights`.
- `datasets`: `ProceduralMaterialDataset` (procedural materials generated on the fly) and
  `MaterialFolderDataset` (MatSynth-style folders of maps), both deterministic per `(seed, index)`.
"""

from .augment import flip, flip_lights, random_crop, random_dihedral, resize, rot90, rot90_lights
from .datasets import TARGET_MAPS, MaterialFolderDataset, ProceduralMaterialDataset, is_material_folder, item_generator
from .rendering import RENDERED_MAPS, TrainingImage, render_evaluation_images, render_training_image

__all__ = [
    "RENDERED_MAPS",
    "TARGET_MAPS",
    "MaterialFolderDataset",
    "ProceduralMaterialDataset",
    "TrainingImage",
    "flip",
    "flip_lights",
    "is_material_folder",
    "item_generator",
    "random_crop",
    "random_dihedral",
    "render_evaluation_images",
    "render_training_image",
    "resize",
    "rot90",
    "rot90_lights",
]
