"""The images a material estimator is trained and evaluated on, rendered from ground-truth maps.

Training input (paper section 4.2): the material rendered with Chord v1's renderer (`mode="reference"`: the light
vector used as given, plus the constant ambient term) under one directional light from a uniformly random azimuth
at the elevation the estimator assumes (`random_training_light`), clipped to [0, 1] and sRGB encoded, as the
texture images a generator produces are.

Evaluation images (paper section 5.3): the same renderer under the four directional lights at the image corners
(`corner_lights`).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import NamedTuple

import torch

from ..maps import MAP_CHANNELS
from ..materials import Material
from ..physics.color import linear_to_srgb
from ..physics.lighting import Lights, corner_lights, random_training_light
from ..physics.normals import convert_normal_convention
from ..physics.render import RenderMode, render
from ..utils.validation import check_image_tensor, check_same_size

__all__ = ["RENDERED_MAPS", "TrainingImage", "render_evaluation_images", "render_training_image"]

# The maps the renderer reads; the others (height, ambient occlusion) do not change a rendering.
RENDERED_MAPS: tuple[str, ...] = ("basecolor", "normal", "roughness", "metalness")


class TrainingImage(NamedTuple):
    """A rendered training input and the light it was rendered under.

    A named tuple, so `image, lights = render_training_image(...)` works as well as attribute access.

    Args:
        image: `[B, 3, H, W]` sRGB in [0, 1].
        lights: The light of each image: `Lights` with per-image vectors `[B, 1, 3]` in the renderer's
            (row, col, z) frame, exactly as rendered (Chord's lights are not unit length; see `chord_light`).
    """

    image: torch.Tensor
    lights: Lights

    @property
    def light_directions(self) -> torch.Tensor:
        """`[B, 3]`: the light vector of each image (towards the light), as given to the renderer."""
        return self.lights.vectors[:, 0]


def _renderable_maps(maps_or_material: object, name: str = "maps_or_material") -> tuple[dict[str, torch.Tensor], bool]:
    """The renderer's maps as `[B, C, H, W]` tensors (DirectX normals), and whether the input was batched."""
    if isinstance(maps_or_material, Material):
        normal = maps_or_material.normal[None]
        if maps_or_material.normal_convention != "directx":
            normal = convert_normal_convention(normal, maps_or_material.normal_convention, "directx")
        maps = {key: getattr(maps_or_material, key)[None] for key in RENDERED_MAPS}
        maps["normal"] = normal
        return maps, False
    if not isinstance(maps_or_material, Mapping):
        raise ValueError(f"`{name}` must be a Material or a dict of maps, got {type(maps_or_material).__name__}.")
    missing = [key for key in RENDERED_MAPS if key not in maps_or_material]
    if missing:
        raise ValueError(f"`{name}` is missing the maps {missing} that the renderer needs.")
    tensors = {key: maps_or_material[key] for key in RENDERED_MAPS}
    dims = {tensor.ndim if isinstance(tensor, torch.Tensor) else None for tensor in tensors.values()}
    if dims not in ({3}, {4}):
        raise ValueError(f"`{name}` maps must all be [C, H, W] tensors or all [B, C, H, W] tensors.")
    batched = dims == {4}
    if not batched:
        tensors = {key: tensor[None] for key, tensor in tensors.items()}
    for key, tensor in tensors.items():
        check_image_tensor(f"{name}[{key!r}]", tensor, channels=MAP_CHANNELS[key])
    check_same_size(**tensors)
    return tensors, batched


def _per_image_lights(lights: Lights, batch: int) -> Lights:
    """`lights` with vectors and intensities expanded to `[batch, L, 3]`."""
    vectors = lights.vectors if lights.vectors.ndim == 3 else lights.vectors[None]
    intensity = lights.intensity if lights.intensity.ndim == 3 else lights.intensity[None]
    if vectors.shape[0] not in (1, batch):
        raise ValueError(f"`light` holds {vectors.shape[0]} per-image light sets for a batch of {batch}.")
    return Lights(
        vectors.expand(batch, -1, -1).clone(), intensity.expand(batch, -1, -1).clone(), lights.is_point.clone()
    )


def render_training_image(
    maps_or_material: Material | Mapping[str, torch.Tensor],
    light: Lights | None = None,
    generator: torch.Generator | None = None,
) -> TrainingImage:
    """Renders the training input of a material: one directional light, reference renderer, clipped, sRGB.

    Args:
        maps_or_material: A `Material` (any normal convention), or a dict with `basecolor`, `normal` (DirectX),
            `roughness` and `metalness`, all `[C, H, W]` or all `[B, C, H, W]`; other entries are ignored.
        light: The light: a single light (`Lights` with `L = 1`), shared by the batch or per image. If None, each
            image gets its own `random_training_light(generator)`.
        generator: Source of randomness for the random lights (the global one if None); unused when `light` is
            given.

    Returns:
        A `TrainingImage` named tuple `(image, lights)`: `image` is `[B, 3, H, W]` sRGB in [0, 1] (`B = 1` for a
        `Material` or unbatched maps) and `lights` the light of each image, with `[B, 1, 3]` vectors.
    """
    maps, _ = _renderable_maps(maps_or_material)
    batch = maps["basecolor"].shape[0]
    if light is None:
        if generator is not None and not isinstance(generator, torch.Generator):
            raise ValueError(f"`generator` must be a torch.Generator or None, got {type(generator).__name__}.")
        drawn = [random_training_light(generator) for _ in range(batch)]
        lights = Lights(
            torch.stack([item.vectors for item in drawn]),
            torch.stack([item.intensity for item in drawn]),
            drawn[0].is_point.clone(),
        )
    else:
        if not isinstance(light, Lights):
            raise ValueError(f"`light` must be a `Lights` or None, got {type(light).__name__}.")
        if light.num_lights != 1:
            raise ValueError(f"`light` must hold exactly one light, got {light.num_lights}.")
        lights = _per_image_lights(light, batch)
    radiance = render(maps["basecolor"], maps["normal"], maps["roughness"], maps["metalness"], lights, "reference")
    # linear_to_srgb clips to [0, 1] first: highlights saturate, as in an 8-bit image.
    return TrainingImage(linear_to_srgb(radiance[:, 0]), lights)


def render_evaluation_images(
    maps_or_material: Material | Mapping[str, torch.Tensor], mode: RenderMode = "reference"
) -> torch.Tensor:
    """Renders a material under the paper's four evaluation lights (directional, from the image corners).

    Args:
        maps_or_material: A `Material`, or a dict of maps as for `render_training_image`.
        mode: Renderer mode; `"reference"` (the default) is the renderer of Chord's training images.

    Returns:
        sRGB renders in [0, 1], one per corner light (azimuths 45, 135, 225, 315 degrees): `[4, 3, H, W]` for a
        `Material` or unbatched maps, `[B, 4, 3, H, W]` for batched maps.
    """
    maps, batched = _renderable_maps(maps_or_material)
    radiance = render(maps["basecolor"], maps["normal"], maps["roughness"], maps["metalness"], corner_lights(), mode)
    images = linear_to_srgb(radiance)
    return images if batched else images[0]
