"""The `Material` container: a set of PBR maps as tensors, their conventions, and the conversions between them.

Saving and loading are methods (`Material.save`, `Material.load`) whose file format lives in
`chord_pipeline.materials.folder`; exporting for engines lives in `chord_pipeline.materials.export` and `.gltf`.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import torch
import torch.nn.functional as F

from ..maps import MAP_CHANNELS, MAP_NAMES, REQUIRED_MAPS
from ..materials.preview import seam_score, tile_preview
from ..physics.color import linear_to_srgb, srgb_to_linear
from ..physics.normals import NORMAL_CONVENTIONS, convert_normal_convention, encode_normal
from ..utils.validation import check_image_tensor, check_int, check_same_size
from .folder import MaterialFolderContent, read_material_folder, write_material_folder

__all__ = ["Material"]


@dataclasses.dataclass(eq=False)
class Material:
    r"""A PBR material as float32 `[C, H, W]` tensors in [0, 1], all of the same size.

    Args:
        basecolor: `[3, H, W]` base colour (albedo), sRGB encoded.
        normal: `[3, H, W]` tangent-space normal map, encoded as `(n + 1) / 2`, in `normal_convention`.
        height: `[1, H, W]` relative height (0 lowest, 1 highest).
        roughness: `[1, H, W]` perceptual roughness (glTF convention: the GGX alpha is its square).
        metalness: `[1, H, W]` metalness.
        ambient_occlusion: Optional `[1, H, W]` ambient occlusion (1 = unoccluded).
        normal_convention: `"directx"` (Y-down, green down; the library's native convention) or `"opengl"`.
        metadata: Free-form JSON-serialisable information (source image, model, settings, seed, ...). The key
            `"height_scale"`, if present, is recorded as the physical scale of the height map when saving.
        tileable: Whether the maps are meant to tile seamlessly.

    Tensors of another floating dtype are converted to float32; tensors are otherwise kept as given (device
    included).
    """

    basecolor: torch.Tensor
    normal: torch.Tensor
    height: torch.Tensor
    roughness: torch.Tensor
    metalness: torch.Tensor
    ambient_occlusion: torch.Tensor | None = None
    normal_convention: str = "directx"
    metadata: dict[str, Any] = dataclasses.field(default_factory=dict)
    tileable: bool = False

    def __post_init__(self) -> None:
        for name in MAP_NAMES:
            value = getattr(self, name)
            if value is None and name not in REQUIRED_MAPS:
                continue
            channels = MAP_CHANNELS[name]
            if not isinstance(value, torch.Tensor) or value.ndim != 3 or value.shape[0] != channels:
                shape = tuple(value.shape) if isinstance(value, torch.Tensor) else type(value).__name__
                raise ValueError(f"`{name}` must be a torch.Tensor of shape [{channels}, H, W], got {shape}.")
            check_image_tensor(name, value.unsqueeze(0), channels=channels)
            if value.dtype != torch.float32:
                setattr(self, name, value.to(torch.float32))
        check_same_size(**{name: tensor.unsqueeze(0) for name, tensor in self.maps.items()})
        if self.normal_convention not in NORMAL_CONVENTIONS:
            raise ValueError(
                f"`normal_convention` must be one of {NORMAL_CONVENTIONS}, got {self.normal_convention!r}."
            )
        if not isinstance(self.metadata, dict):
            raise ValueError(f"`metadata` must be a dict, got {type(self.metadata).__name__}.")
        if not isinstance(self.tileable, bool):
            raise ValueError(f"`tileable` must be a bool, got {self.tileable!r}.")

    def __repr__(self) -> str:
        height, width = self.size
        maps = ", ".join(self.maps)
        return (
            f"Material(size={width}x{height}, maps=[{maps}], normal_convention={self.normal_convention!r}, "
            f"tileable={self.tileable}, metadata_keys={sorted(self.metadata)})"
        )

    @property
    def maps(self) -> dict[str, torch.Tensor]:
        """The maps that are present, by name, in `MAP_NAMES` order."""
        return {name: getattr(self, name) for name in MAP_NAMES if getattr(self, name) is not None}

    @property
    def size(self) -> tuple[int, int]:
        """`(height, width)` in pixels."""
        return tuple(self.basecolor.shape[-2:])  # type: ignore[return-value]

    # ------------------------------------------------------------------------------------------------ conversions

    def with_normal_convention(self, convention: str) -> Material:
        """Returns a copy whose normal map is in `convention` (`"directx"` or `"opengl"`).

        Args:
            convention: The target convention; the green channel is flipped when it differs from the current one.

        Returns:
            A new `Material` (the maps are shared with this one, except the normal map).
        """
        if convention not in NORMAL_CONVENTIONS:
            raise ValueError(f"`convention` must be one of {NORMAL_CONVENTIONS}, got {convention!r}.")
        normal = convert_normal_convention(self.normal.unsqueeze(0), self.normal_convention, convention)[0]
        return dataclasses.replace(self, normal=normal, normal_convention=convention, metadata=dict(self.metadata))

    def orm(self) -> torch.Tensor:
        """Packs occlusion, roughness and metalness into one `[3, H, W]` texture (the glTF / Unreal "ORM" layout).

        Returns:
            R = ambient occlusion (1 where the material has none), G = roughness, B = metalness.
        """
        occlusion = self.ambient_occlusion if self.ambient_occlusion is not None else torch.ones_like(self.roughness)
        return torch.cat([occlusion, self.roughness, self.metalness], dim=0)

    def downscaled(self, max_side: int) -> Material:
        """A plain `Material` with the maps area-averaged down so that the longer side is at most `max_side` pixels
        (the same aspect ratio), for previews; this material itself when it is that small already.

        The base colour is averaged in linear light, the normal as vectors and renormalised (in this material's
        convention), the other maps as values. No pixel is read across the border, so a tiling material keeps
        tiling. (An adjusted material's unadjusted source is not carried over.)

        Args:
            max_side: Largest side of the result in pixels, at least 1.

        Returns:
            A `Material` of `(floor(H * s), floor(W * s))` pixels (each at least 1), `s = max_side / max(H, W)`,
            with this material's convention, metadata (a copy) and tiling flag.
        """
        check_int("max_side", max_side, 1)
        height, width = self.size
        scale = max_side / max(height, width)
        if scale >= 1.0:
            return self
        size = (max(1, int(height * scale)), max(1, int(width * scale)))

        def down(image: torch.Tensor) -> torch.Tensor:
            return F.interpolate(image[None], size=size, mode="area")[0]

        maps = {name: down(tensor) for name, tensor in self.maps.items() if name not in ("basecolor", "normal")}
        maps["basecolor"] = linear_to_srgb(down(srgb_to_linear(self.basecolor)))
        maps["normal"] = encode_normal(down(self.normal * 2.0 - 1.0)[None])[0]
        return Material(
            **maps, normal_convention=self.normal_convention, metadata=dict(self.metadata), tileable=self.tileable
        )

    def to_batch(self) -> dict[str, torch.Tensor]:
        """The present maps as batched tensors, the layout the pipeline works in.

        Returns:
            A dict from map name to a `[1, C, H, W]` view of that map.
        """
        return {name: tensor.unsqueeze(0) for name, tensor in self.maps.items()}

    @classmethod
    def from_batch(
        cls,
        maps: Mapping[str, torch.Tensor],
        index: int = 0,
        normal_convention: str = "directx",
        metadata: dict[str, Any] | None = None,
        tileable: bool = False,
    ) -> Material:
        """Builds a material from one item of batched `[B, C, H, W]` maps.

        Args:
            maps: Tensors keyed by map name (`MAP_NAMES`); `ambient_occlusion` is optional.
            index: Which batch item to take.
            normal_convention: Convention of `maps["normal"]`.
            metadata: Free-form metadata for the material.
            tileable: Whether the maps tile.

        Returns:
            A `Material`.
        """
        if not isinstance(maps, Mapping):
            raise ValueError(f"`maps` must be a mapping from map name to tensor, got {type(maps).__name__}.")
        unknown = sorted(set(maps) - set(MAP_NAMES))
        if unknown:
            raise ValueError(f"`maps` has unknown map names {unknown}; expected names from {MAP_NAMES}.")
        missing = [name for name in REQUIRED_MAPS if maps.get(name) is None]
        if missing:
            raise ValueError(f"`maps` is missing the required maps {missing}.")
        selected = {}
        for name, tensor in maps.items():
            if tensor is None:
                continue
            check_image_tensor(name, tensor, channels=MAP_CHANNELS[name])
            batch = tensor.shape[0]
            check_int("index", index, -batch, batch - 1, expected=f"an integer in [-{batch}, {batch}) for `{name}`")
            selected[name] = tensor[index]
        return cls(
            **selected,
            normal_convention=normal_convention,
            metadata=dict(metadata) if metadata is not None else {},
            tileable=tileable,
        )

    # ------------------------------------------------------------------------------------------------- inspection

    def _map(self, map_name: str) -> torch.Tensor:
        available = (*self.maps, "orm")
        if map_name not in available:
            raise ValueError(f"`map_name` must be one of {available}, got {map_name!r}.")
        return self.orm() if map_name == "orm" else getattr(self, map_name)

    def tiled_preview(self, map_name: str, repeats: int = 3) -> torch.Tensor:
        """Tiles one map `repeats` x `repeats` times, so that seams show up as lines.

        Args:
            map_name: A present map's name, or `"orm"` for the packed texture.
            repeats: Tiles along each axis.

        Returns:
            A `[C, repeats * H, repeats * W]` tensor.
        """
        return tile_preview(self._map(map_name).unsqueeze(0), repeats)[0]

    def seam_scores(self) -> dict[str, float]:
        """Wrap-around seam score of every present map (see `chord_pipeline.materials.preview.seam_score`).

        Returns:
            A dict from map name to its score: about 1 where the map tiles seamlessly, well above 1 where the seam
            shows. Maps need to be at least 3x3 pixels.
        """
        return {name: float(seam_score(tensor.unsqueeze(0))[0]) for name, tensor in self.maps.items()}

    # ------------------------------------------------------------------------------------------------- on disk

    def save(
        self,
        directory: str | os.PathLike,
        formats: Sequence[str] = ("png",),
        height_bit_depth: int = 16,
        normal_bit_depth: int = 16,
        overwrite: bool = False,
    ) -> Path:
        """Saves the material as a folder of maps plus `material.json`, atomically.

        Writes `basecolor.png`, `normal.png`, `height.png`, `roughness.png`, `metalness.png` (and
        `ambient_occlusion.png` when present): 8-bit except height and normal (16-bit by default). With `"exr"` in
        `formats`, float32 EXR copies are written next to them (the base colour linearised, as EXR expects).

        Everything is first written to a hidden sibling folder, which is renamed to `directory` at the end. With
        `overwrite=True` the old folder is moved aside, the new one moved in, and only then is the old one deleted
        (it is moved back if the rename fails), so an error never leaves a half-written material nor loses the old
        one. Only a folder that holds a `material.json` (or an empty one) is replaced.

        Args:
            directory: The material folder to create. Missing parent folders are created.
            formats: File formats to write, from `("png", "exr")`; the first is what `Material.load` reads.
            height_bit_depth: 8 or 16 bits for `height.png`.
            normal_bit_depth: 8 or 16 bits for `normal.png`.
            overwrite: Replace an existing material folder.

        Returns:
            The material folder as a `Path`.

        Raises:
            FileExistsError: If `directory` exists and `overwrite` is False.
        """
        source, source_images = self._saved_source()
        return write_material_folder(
            directory,
            self.maps,
            normal_convention=self.normal_convention,
            tileable=self.tileable,
            metadata=self.metadata,
            formats=formats,
            height_bit_depth=height_bit_depth,
            normal_bit_depth=normal_bit_depth,
            overwrite=overwrite,
            source=source,
            source_images=source_images,
        )

    def _saved_source(self) -> tuple[MaterialFolderContent | None, dict[str, torch.Tensor] | None]:
        """What `save` keeps in the folder's `source/` besides the maps (`write_material_folder`'s `source` and
        `source_images`): nothing for a material that was not adjusted (`materials.adjust.AdjustedMaterial`)."""
        return None, None

    @classmethod
    def load(
        cls,
        directory: str | os.PathLike,
        file_format: str | None = None,
        normal_convention: str = "directx",
        defaults: Mapping[str, float] | None = None,
    ) -> Material:
        """Loads a material folder written by `Material.save`, or a folder of maps with conventional names.

        With a `material.json`, the files, colour spaces and conventions it lists are used. Without one, files are
        found by name: `basecolor`/`base_color`/`albedo`/`diffuse`/`color`, `normal` (`normal_dx`/`normal_gl`
        and similar name their convention, which is kept as the material's), `height`/`displacement`,
        `roughness`/`rough`, `metalness`/`metallic`/`metal`, `ambient_occlusion`/`ao`/`occlusion`, optionally with
        a prefix (`Bricks_1K_Roughness.png`), as png, tif, exr or jpg. EXR base colours are taken as linear.

        Args:
            directory: The material folder.
            file_format: Which saved format to read (`"png"` or `"exr"`); defaults to the first one saved.
            normal_convention: Convention of a normal map whose name does not state it (folders without
                material.json only).
            defaults: Constant values in [0, 1] for maps missing from a folder without material.json, e.g.
                `{"metalness": 0.0}`.

        Returns:
            The `Material`.
        """
        content = read_material_folder(directory, file_format, normal_convention, defaults)
        return cls(
            **content.maps,
            normal_convention=content.normal_convention,
            metadata=content.metadata,
            tileable=content.tileable,
        )
