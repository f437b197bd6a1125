"""The captioned texture library of the generation stage's fine-tune (paper sections 4.1 and 5.1).

The paper fine-tunes SDXL on "~1,000 high-quality texture rendering images rendered by R with descriptive
captions": materials rendered top-down under Chord's light (the directional light from the top-left that the
estimator assumes and the generation prompt asks for, `chord_light()`), with the reference renderer.

- `render_texture_library` renders such a library into a folder in the image-folder layout (one PNG per material and
  a `metadata.jsonl` of `{"file_name", "text", ...}` lines), from procedural materials (their captions come with
  them) or from a folder of materials (captions from each folder's `caption.txt`, else its material.json metadata,
  else the folder's name; see `MaterialFolderDataset`).
- `TextureCaptionDataset` reads such a folder for training: random wrap-around crops (the textures tile) and random
  transposes, the one mirror image that keeps a top-left light at the top-left.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from PIL import Image

from ..data.datasets import item_generator
from ..data.rendering import render_training_image
from ..physics.lighting import CHORD_LIGHT_AZIMUTH, chord_light
from ..utils.image_ops import resize_periodic, to_pil
from ..utils.validation import check_int

__all__ = ["CHORD_LIGHT_AZIMUTH", "LIBRARY_METADATA", "TextureCaptionDataset", "render_texture_library"]

LIBRARY_METADATA = "metadata.jsonl"


def _check_positive(name: str, value: object) -> int:
    return check_int(name, value, 1, expected="a positive integer")


def render_texture_library(
    source: str | os.PathLike,
    output_dir: str | os.PathLike,
    resolution: int = 1024,
    num_materials: int = 1000,
    seed: int = 0,
    families: Sequence[str] | None = None,
    material_scale: float | None = None,
) -> Path:
    """Renders materials under Chord's light into an image folder with captions.

    Args:
        source: `"procedural"` or a folder of material folders (the MatSynth layout; see `MaterialFolderDataset`).
        output_dir: Where the images and `metadata.jsonl` go (created; an existing library there is replaced).
        resolution: Size of the square renderings. Folder materials are resized to cover it and centre-cropped.
        num_materials: How many procedural materials (folders: at most this many materials, in sorted order).
        seed: Seed of the procedural materials.
        families: Procedural families (default: all).
        material_scale: Resize factor for folder materials before the crop (e.g. 0.25 for 4K maps at 1K).

    Returns:
        The folder. Each `metadata.jsonl` line holds `file_name`, `text` (the caption), `family` and `source`.
    """
    from ..data import MaterialFolderDataset, ProceduralMaterialDataset

    resolution = _check_positive("resolution", resolution)
    num_materials = _check_positive("num_materials", num_materials)
    if str(source) == "procedural":
        dataset = ProceduralMaterialDataset(
            num_materials, size=resolution, seed=seed, families=families, augment=False
        )
    elif Path(source).is_dir():
        dataset = MaterialFolderDataset(source, size=resolution, seed=seed, augment=False, scale=material_scale)
    else:
        raise ValueError(f"`source` must be 'procedural' or an existing folder of materials, got {str(source)!r}.")
    folder = Path(output_dir)
    folder.mkdir(parents=True, exist_ok=True)
    light = chord_light()
    lines = []
    for index in range(min(num_materials, len(dataset))):
        item = dataset[index]
        maps = {name: item[name][None] for name in ("basecolor", "normal", "roughness", "metalness")}
        image = render_training_image(maps, light=light).image[0]  # [3,H,W] sRGB
        name = f"{index:05d}.png"
        to_pil(image).save(folder / name)
        lines.append({"file_name": name, "text": item["caption"], "family": item["family"], "source": str(source)})
    (folder / LIBRARY_METADATA).write_text("".join(json.dumps(line) + "\n" for line in lines), encoding="utf-8")
    return folder


class TextureCaptionDataset(torch.utils.data.Dataset):
    r"""Captioned texture images from an image folder with a `metadata.jsonl` (`file_name`, `text` per line).

    Args:
        folder: The library (`render_texture_library` writes one).
        resolution: Square training size; images are resized to cover it (antialiased bilinear, wrapping around
            the borders: the textures tile), then cropped at a random position with wrap-around.
        seed: Item `i` depends on `(seed, i)` only (crop position, transpose).
        random_transpose: Transpose (mirror across the main diagonal) half of the items; unlike flips and
            rotations, it keeps the top-left light of the renderings at the top-left.

    Items: `{"pixel_values": [3, resolution, resolution] float32 in [0, 1], "caption": str}`.
    """

    def __init__(
        self,
        folder: str | os.PathLike,
        resolution: int = 1024,
        seed: int = 0,
        random_transpose: bool = True,
    ) -> None:
        self.folder = Path(folder)
        metadata = self.folder / LIBRARY_METADATA
        if not metadata.is_file():
            raise ValueError(f"`folder` {str(self.folder)!r} has no {LIBRARY_METADATA} (file_name and text per line).")
        self.entries: list[dict[str, Any]] = []
        for number, line in enumerate(metadata.read_text(encoding="utf-8").splitlines(), start=1):
            if not line.strip():
                continue
            try:
                entry = json.loads(line)
            except ValueError as error:
                raise ValueError(f"{metadata} line {number} is not JSON: {error}") from error
            if not isinstance(entry, dict) or not isinstance(entry.get("file_name"), str):
                raise ValueError(f"{metadata} line {number} lacks a `file_name`.")
            if not isinstance(entry.get("text"), str):
                raise ValueError(f"{metadata} line {number} lacks a `text` caption.")
            if not (self.folder / entry["file_name"]).is_file():
                raise ValueError(f"{metadata} line {number}: {entry['file_name']!r} does not exist.")
            self.entries.append(entry)
        if not self.entries:
            raise ValueError(f"`folder` {str(self.folder)!r} lists no images in {LIBRARY_METADATA}.")
        self.resolution = _check_positive("resolution", resolution)
        self.seed = seed
        self.random_transpose = random_transpose

    def __len__(self) -> int:
        return len(self.entries)

    def __getitem__(self, index: int) -> dict[str, Any]:
        if not 0 <= index < len(self.entries):
            raise IndexError(f"`index` {index} is out of range for {len(self.entries)} images.")
        entry = self.entries[index]
        generator = item_generator(self.seed, index)
        with Image.open(self.folder / entry["file_name"]) as handle:
            image = torch.from_numpy(np.asarray(handle.convert("RGB"), dtype=np.float32) / 255.0).permute(2, 0, 1)
        size = self.resolution
        height, width = image.shape[-2:]
        if (height, width) != (size, size):
            scale = size / min(height, width)
            target = (max(size, round(height * scale)), max(size, round(width * scale)))
            image = resize_periodic(image, target).clamp(0.0, 1.0)
        top = int(torch.randint(image.shape[-2], (), generator=generator))
        left = int(torch.randint(image.shape[-1], (), generator=generator))
        image = torch.roll(image, shifts=(-top, -left), dims=(-2, -1))[:, :size, :size]
        if self.random_transpose and bool(torch.randint(2, (), generator=generator)):
            image = image.transpose(-2, -1)
        return {"pixel_values": image.contiguous(), "caption": entry["text"]}
