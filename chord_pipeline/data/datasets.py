"""Training datasets: (rendered image, ground-truth maps) pairs from procedural materials or folders of materials.

Both datasets return the same item, a dict of

- `image`: `[3, H, W]` float32, the rendered training input (sRGB in [0, 1], see `render_training_image`);
- `basecolor` `[3, H, W]`, `normal` `[3, H, W]` (DirectX), `height`, `roughness`, `metalness` `[1, H, W]`:
  float32 ground truth in [0, 1];
- `light_direction`: `[3]` float32, the light vector the image was rendered under, in the renderer's
  (row, col, z) frame and exactly as rendered (not unit length: Chord's lights have an elevation component of
  `sqrt(0.5)` with a unit azimuth part), so `render(..., Lights.directional(v, normalize=False))` reproduces
  `image`;
- `caption` and `family`: strings.

PyTorch's `default_collate` stacks the tensors and turns the strings into lists, so no custom collate function is
needed.

Items are deterministic: item `i` draws everything (material, crop, rotation, light) from a generator seeded by
`(seed, i)` alone (`item_generator`), so it does not depend on the order items are read in, on the number of
`DataLoader` workers, or on the global random state.
"""

from __future__ import annotations

import json
import logging
import math
import os
import warnings
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ..io.images import probe_image
from ..materials import MAP_NAMES, REQUIRED_MAPS, SIDECAR_NAME, Material, find_map_files
from ..physics.normals import NORMAL_CONVENTIONS
from ..procedural import FAMILIES, generate_material, sample_params
from ..utils.validation import check_bool, check_int, check_int_pair, check_number
from .augment import random_crop, random_dihedral, resize
from .rendering import render_training_image

__all__ = ["TARGET_MAPS", "MaterialFolderDataset", "ProceduralMaterialDataset", "is_material_folder", "item_generator"]

logger = logging.getLogger(__name__)

TARGET_MAPS: tuple[str, ...] = ("basecolor", "normal", "height", "roughness", "metalness")
CAPTION_FILE = "caption.txt"
_MAX_SEED = 2**63 - 1


def item_generator(seed: int, index: int) -> torch.Generator:
    """A `torch.Generator` determined by `(seed, index)` alone.

    NumPy's `SeedSequence` hashes the pair, so neighbouring indices (or seeds) give unrelated streams, unlike
    `manual_seed(seed + index)`, where dataset `seed=1` item 0 would be dataset `seed=0` item 1.

    Args:
        seed: The dataset's seed, a non-negative integer.
        index: The item's index, a non-negative integer.

    Returns:
        A freshly seeded CPU generator.
    """
    for name, value in (("seed", seed), ("index", index)):
        check_int(name, value, 0, expected="a non-negative integer")
    state = np.random.SeedSequence([seed, index]).generate_state(1, dtype=np.uint64)[0]
    return torch.Generator().manual_seed(int(state) & _MAX_SEED)


def _check_crop_size(name: str, value: object, minimum: int = 1) -> tuple[int, int]:
    return check_int_pair(name, value, minimum, f"an integer >= {minimum} or a (height, width) pair of them")


def _normalize_index(index: object, length: int) -> int:
    if not isinstance(index, (int, np.integer)) or isinstance(index, bool):
        raise ValueError(f"`index` must be an integer, got {index!r}.")
    index = int(index)
    if not -length <= index < length:
        # IndexError, not ValueError: `for item in dataset` relies on it to stop.
        raise IndexError(f"`index` {index} is out of range for a dataset of {length} items.")
    return index % length


def _cover_size(height: int, width: int, size: tuple[int, int]) -> tuple[int, int]:
    """The smallest aspect-preserving size that is at least `size` along both axes."""
    factor = max(size[0] / height, size[1] / width)
    return max(size[0], math.ceil(height * factor - 1e-6)), max(size[1], math.ceil(width * factor - 1e-6))


def _make_item(maps: dict[str, torch.Tensor], generator: torch.Generator, caption: str, family: str) -> dict[str, Any]:
    """Renders the training image of (already cropped and augmented) maps and assembles a dataset item."""
    rendered = render_training_image(maps, generator=generator)
    item: dict[str, Any] = {"image": rendered.image[0].contiguous()}
    item.update({name: maps[name].contiguous() for name in TARGET_MAPS})
    item["light_direction"] = rendered.light_directions[0].contiguous()
    item["caption"] = caption
    item["family"] = family
    return item


class ProceduralMaterialDataset(torch.utils.data.Dataset):
    r"""An endless supply of procedural materials (`chord_pipeline.procedural`) with their rendered inputs.

    Item `i` picks a family from `families` and the family's parameters (`sample_params`), generates the material
    at `render_size`, crops a `size` window out of it (wrapping around the edges: the materials tile), applies a
    random rotation / mirror image (`augment`), and renders it under a random training light.

    Args:
        length: Number of items.
        size: Output `(height, width)`, or one integer for square crops; at least 16.
        seed: Dataset seed; item `i` depends on `(seed, i)` only.
        families: The families to draw from (default: all of `FAMILIES`), uniformly.
        augment: Random rotation by multiples of 90 degrees, mirror images and crop positions. Without it the
            maps are the material as generated, centre-cropped; the light stays random.
        render_size: Size the material is generated at before cropping (default: `size`, so that the crop is a
            random cyclic shift of the whole material when `augment` is on). Larger values show less of the
            material's pattern per crop (a closer view).

    Items are the dicts described in the module docstring.
    """

    def __init__(
        self,
        length: int,
        size: int | tuple[int, int] = 512,
        seed: int = 0,
        families: Sequence[str] | None = None,
        augment: bool = True,
        render_size: int | tuple[int, int] | None = None,
    ) -> None:
        self.length = check_int("length", length, 1)
        self.size = _check_crop_size("size", size, minimum=16)
        self.seed = check_int("seed", seed, 0, _MAX_SEED, expected="an integer in [0, 2**63 - 1]")
        if families is None:
            families = tuple(FAMILIES)
        if isinstance(families, str) or not isinstance(families, Iterable):
            raise ValueError(f"`families` must be a sequence of names from {tuple(FAMILIES)}, got {families!r}.")
        families = tuple(families)
        unknown = [family for family in families if not isinstance(family, str) or family not in FAMILIES]
        if not families or unknown:
            raise ValueError(
                f"`families` must be a non-empty sequence of names from {tuple(FAMILIES)}, got {families!r}"
                + (f" (unknown: {unknown!r})." if unknown else ".")
            )
        self.families = families
        self.augment = check_bool("augment", augment)
        self.render_size = self.size if render_size is None else _check_crop_size("render_size", render_size, 16)
        if self.render_size[0] < self.size[0] or self.render_size[1] < self.size[1]:
            raise ValueError(f"`render_size` {self.render_size} must be at least `size` {self.size}.")

    def __len__(self) -> int:
        return self.length

    def __repr__(self) -> str:
        return (
            f"ProceduralMaterialDataset(length={self.length}, size={self.size}, seed={self.seed}, "
            f"families={len(self.families)}, augment={self.augment}, render_size={self.render_size})"
        )

    def material(self, index: int) -> Material:
        """The full-size procedural material behind item `index` (before cropping and augmentation)."""
        return self._material(item_generator(self.seed, _normalize_index(index, self.length)))

    def _material(self, generator: torch.Generator) -> Material:
        family = self.families[int(torch.randint(len(self.families), (), generator=generator))]
        params = sample_params(family, generator)
        material_seed = int(torch.randint(2**62, (), generator=generator))
        return generate_material(family, self.render_size, material_seed, **params)

    def __getitem__(self, index: int) -> dict[str, Any]:
        index = _normalize_index(index, self.length)
        generator = item_generator(self.seed, index)
        material = self._material(generator)
        maps = {name: getattr(material, name) for name in TARGET_MAPS}
        maps = random_crop(maps, self.size, generator, wrap=True, center=not self.augment)
        if self.augment:
            maps = random_dihedral(maps, generator)
        return _make_item(maps, generator, material.metadata["caption"], material.metadata["family"])


# ------------------------------------------------------------------------------------------- material folders


def is_material_folder(folder: str | os.PathLike) -> bool:
    """Whether `folder` looks like a material: it has a material.json or a base-colour file `Material.load` finds.

    Args:
        folder: A path.

    Returns:
        True for a folder that holds a `material.json` or a file named like a base colour map.
    """
    folder = Path(folder)
    if not folder.is_dir():
        return False
    return (folder / SIDECAR_NAME).is_file() or bool(find_map_files(folder, ["basecolor"]))


def _header_problem(path: Path) -> str | None:
    """Why `path` is not a readable image (judged from its header only: `probe_image`), or None."""
    try:
        probe_image(path)
    except ValueError as err:
        return f"{path.name} is not a readable image ({err})"
    return None


class MaterialFolderDataset(torch.utils.data.Dataset):
    r"""Materials on disk, one folder each (the MatSynth layout), with their rendered training inputs.

    `root` is searched recursively for material folders: folders holding a `material.json` (`Material.save`) or
    a base-colour file named as `Material.load` accepts it (`basecolor.png`, `Bricks_Color.jpg`, ...); a
    material folder is not searched further, hidden folders are skipped, and `root` may itself be one material.

    Loading policy: the folder index is built up front from file names (and, with `verify_headers`, image
    headers), without decoding pixels; a folder with a required map missing or an unreadable file is left out of
    the index, logged, and listed in `skipped` with the reason, and one warning summarises them. A material that
    still fails to load in `__getitem__` (corrupt pixel data, several candidate files for one map, ...) is logged,
    warned about once, added to `skipped`, and never tried again by this process (each `DataLoader` worker keeps
    its own record); the item is then taken from the next loadable material (index + 1, wrapping around), with
    the augmentation and light of the requested index, so an epoch never stops on one bad material. Only when no
    material loads at all is a `RuntimeError` raised.

    Each item: the material is loaded (maps missing from a folder without material.json take the constants in
    `defaults`), scaled by `scale` if given, resized up (keeping its aspect ratio) if it is smaller than `size`,
    cropped to `size` at a random position, randomly rotated / mirrored (`augment`) and rendered under a random
    training light.

    Args:
        root: The dataset folder.
        size: Output `(height, width)`, or one integer for square crops.
        seed: Dataset seed; item `i` depends on `(seed, i)` (and on which materials load) only.
        augment: Random rotations by multiples of 90 degrees, mirror images and crop positions; without it, the
            centre crop of the material as stored (the light stays random).
        scale: Resize factor applied to every material before cropping (e.g. 0.25 to use 4K materials at 1K), or
            None to keep their resolution.
        wrap: Wrap-around crops (see `random_crop`), for datasets of tileable materials such as MatSynth.
        defaults: Constant values for maps a folder lacks (default `{"metalness": 0.0}`: dielectric).
        normal_convention: Convention of normal maps whose file name does not state it (`"directx"` or
            `"opengl"`; check the source's convention); items always hold DirectX normals.
        verify_headers: Check up front that every map file's header parses (cheap: pixels are not decoded).

    Attributes:
        folders: The indexed material folders, in sorted order.
        skipped: `(folder, reason)` for every folder left out, at indexing time or later.

    Items are the dicts described in the module docstring. `caption` comes from a `caption.txt` in the folder,
    else from the `caption` entry of its material.json metadata, else it is the folder's name; `family` is the
    metadata's `family` entry, else the name of the folder above the material (its category in MatSynth's
    `<category>/<material>` layout), or `""` for materials directly in `root`.
    """

    def __init__(
        self,
        root: str | os.PathLike,
        size: int | tuple[int, int] = 512,
        seed: int = 0,
        augment: bool = True,
        scale: float | None = None,
        wrap: bool = False,
        defaults: Mapping[str, float] | None = None,
        normal_convention: str = "directx",
        verify_headers: bool = True,
    ) -> None:
        if not isinstance(root, (str, os.PathLike)):
            raise ValueError(f"`root` must be a str or os.PathLike, got {type(root).__name__}.")
        self.root = Path(root)
        if not self.root.is_dir():
            raise ValueError(f"`root` {str(self.root)!r} is not an existing folder.")
        self.size = _check_crop_size("size", size)
        self.seed = check_int("seed", seed, 0)
        self.augment = check_bool("augment", augment)
        if scale is not None:
            scale = check_number("scale", scale, 0.0, exclusive_minimum=True, expected="a positive number or None")
        self.scale = scale
        self.wrap = check_bool("wrap", wrap)
        self.defaults = {"metalness": 0.0} if defaults is None else dict(defaults)
        for name, value in self.defaults.items():
            if name not in MAP_NAMES or not isinstance(value, (int, float)) or not 0.0 <= value <= 1.0:
                raise ValueError(
                    f"`defaults` must map names from {MAP_NAMES} to numbers in [0, 1], got {name!r}: {value!r}."
                )
        if normal_convention not in NORMAL_CONVENTIONS:
            raise ValueError(f"`normal_convention` must be one of {NORMAL_CONVENTIONS}, got {normal_convention!r}.")
        self.normal_convention = normal_convention
        self.verify_headers = check_bool("verify_headers", verify_headers)

        self.skipped: list[tuple[Path, str]] = []
        self.folders: list[Path] = []
        candidates = self._discover()
        for folder in candidates:
            problem = self._index_problem(folder)
            if problem is None:
                self.folders.append(folder)
            else:
                logger.warning("Skipping material folder %s: %s", folder, problem)
                self.skipped.append((folder, problem))
        if self.skipped:
            warnings.warn(
                f"MaterialFolderDataset skipped {len(self.skipped)} of {len(candidates)} material folders under "
                f"{str(self.root)!r} (see `.skipped`): " + "; ".join(f"{f.name}: {r}" for f, r in self.skipped[:3]),
                stacklevel=2,
            )
        if not self.folders:
            raise ValueError(f"`root` {str(self.root)!r} holds no usable material folder.")
        self._failed: set[int] = set()

    # ---------------------------------------------------------------------------------------------- indexing

    def _discover(self) -> list[Path]:
        if is_material_folder(self.root):
            return [self.root]
        found = []
        for current, dirnames, _ in os.walk(self.root):
            # Sorted, for an order that does not depend on the file system; hidden folders hold staging copies
            # (`Material.save`) or tool state, never materials.
            dirnames[:] = sorted(name for name in dirnames if not name.startswith("."))
            kept = []
            for name in dirnames:
                path = Path(current) / name
                if is_material_folder(path):
                    found.append(path)
                else:
                    kept.append(name)
            dirnames[:] = kept
        return sorted(found)

    def _index_problem(self, folder: Path) -> str | None:
        """Why `folder` cannot be indexed (a missing or unreadable map file), or None."""
        if (folder / SIDECAR_NAME).is_file():
            try:
                sidecar = json.loads((folder / SIDECAR_NAME).read_text(encoding="utf-8"))
                fmt = sidecar["formats"][0]
                files = [folder / entry["files"][fmt]["file"] for entry in sidecar["maps"].values()]
            except (OSError, UnicodeDecodeError, ValueError, KeyError, IndexError, TypeError) as err:
                return f"unreadable {SIDECAR_NAME} ({type(err).__name__}: {err})"
        else:
            found = find_map_files(folder, MAP_NAMES)
            missing = [name for name in REQUIRED_MAPS if name not in found and name not in self.defaults]
            if missing:
                return f"no file for the maps {missing}"
            files = [path for paths in found.values() for path in paths]
        absent = [path.name for path in files if not path.is_file()]
        if absent:
            return f"missing files {absent}"
        if self.verify_headers:
            for path in files:
                problem = _header_problem(path)
                if problem is not None:
                    return problem
        return None

    # ----------------------------------------------------------------------------------------------- loading

    def __len__(self) -> int:
        return len(self.folders)

    def __repr__(self) -> str:
        return (
            f"MaterialFolderDataset(root={str(self.root)!r}, materials={len(self.folders)}, "
            f"skipped={len(self.skipped)}, size={self.size}, augment={self.augment}, scale={self.scale})"
        )

    def load_material(self, index: int) -> Material:
        """Loads material `index` as stored (DirectX normals), without resizing, cropping or augmentation."""
        folder = self.folders[_normalize_index(index, len(self.folders))]
        material = Material.load(folder, normal_convention=self.normal_convention, defaults=self.defaults)
        return material.with_normal_convention("directx")

    def _caption_and_family(self, index: int, material: Material) -> tuple[str, str]:
        folder = self.folders[index]
        caption = None
        caption_path = folder / CAPTION_FILE
        if caption_path.is_file():
            try:
                caption = caption_path.read_text(encoding="utf-8").strip() or None
            except (OSError, UnicodeDecodeError) as err:
                logger.warning("Ignoring unreadable %s: %s", caption_path, err)
        if caption is None and isinstance(material.metadata.get("caption"), str):
            caption = material.metadata["caption"]
        family = material.metadata.get("family")
        if not isinstance(family, str):
            relative = folder.relative_to(self.root)
            family = relative.parent.name if len(relative.parts) > 1 else ""
        return caption if caption is not None else folder.name, family

    def __getitem__(self, index: int) -> dict[str, Any]:
        index = _normalize_index(index, len(self.folders))
        generator = item_generator(self.seed, index)
        for attempt in range(len(self.folders)):
            candidate = (index + attempt) % len(self.folders)
            if candidate in self._failed:
                continue
            try:
                material = self.load_material(candidate)
            except (ValueError, OSError) as err:
                self._failed.add(candidate)
                reason = f"failed to load ({err})"
                self.skipped.append((self.folders[candidate], reason))
                logger.warning("Skipping material folder %s: %s", self.folders[candidate], reason)
                warnings.warn(
                    f"MaterialFolderDataset: skipping {str(self.folders[candidate])!r}, which {reason}; item "
                    f"{index} is taken from the next loadable material.",
                    stacklevel=2,
                )
                continue
            caption, family = self._caption_and_family(candidate, material)
            return _make_item(self._prepare(material, generator), generator, caption, family)
        raise RuntimeError(f"No material under {str(self.root)!r} could be loaded (see `.skipped`).")

    def _prepare(self, material: Material, generator: torch.Generator) -> dict[str, torch.Tensor]:
        """Scales, resizes up if needed, crops and augments the target maps of a loaded material."""
        maps = {name: getattr(material, name) for name in TARGET_MAPS}
        height, width = material.size
        if self.scale is not None:
            height, width = max(1, round(height * self.scale)), max(1, round(width * self.scale))
        if height < self.size[0] or width < self.size[1]:
            height, width = _cover_size(height, width, self.size)
        maps = resize(maps, (height, width), periodic=material.tileable)
        maps = random_crop(maps, self.size, generator, wrap=self.wrap, center=not self.augment)
        if self.augment:
            maps = random_dihedral(maps, generator)
        return maps
