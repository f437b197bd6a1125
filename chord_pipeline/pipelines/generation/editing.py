"""Local editing of a generated material: repaint a masked region of its texture, re-estimate, and composite.

`edit_material` inpaints the masked region of the texture a material came from (the stock SDXL inpainting pipeline
of a `ChordMaterialGenerator`), estimates the material of the new texture with the generator's estimator, and
merges the two materials with `composite_materials`, which leaves everything away from the mask untouched.

The edit region is the *feathered* mask `feather_mask(mask, feather)`: the binary mask (`mask > 0.5`) blurred by a
Gaussian of standard deviation `feather` pixels (periodic for tileable materials, mirrored otherwise), doubled and
clamped to [0, 1] (so the weight is 1 inside the mask up to its straight edges and the transition lies outside it,
where the repainted texture is still close to the original), with weights below `WEIGHT_EPSILON` set to exactly 0
and above `1 - WEIGHT_EPSILON` to exactly 1. Wherever that weight is 0 (for a Gaussian feather: every pixel farther
than about `3.3 * feather` pixels from the mask; with `feather=0`: every pixel outside the binary mask), every map
of the result is a bit-identical copy of the original.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Any

import torch
import torch.nn.functional as F

from ...materials import Material
from ...physics.height import normal_to_height
from ...utils.image_ops import gaussian_blur, to_image_tensor, to_mask_tensor, to_pil
from ...utils.validation import check_number
from .outputs import GenerationOutput

if TYPE_CHECKING:
    from .pipeline_generation import ChordMaterialGenerator

__all__ = ["WEIGHT_EPSILON", "composite_materials", "edit_material", "feather_mask"]

# Feathered weights below this become exactly 0 (the pixel is copied from the original), above 1 - it exactly 1.
WEIGHT_EPSILON = 1e-3
# Blended normals shorter than this (nearly opposite normals) fall back to the edited material's normal.
_MIN_NORMAL_LENGTH = 1e-6


def _check_feather(feather: object) -> float:
    return check_number("feather", feather, 0.0, expected="a non-negative finite number of pixels")


def _binary_mask(mask: object, size: tuple[int, int]) -> torch.Tensor:
    """PIL / numpy / tensor mask `[H, W]` or `[1, H, W]` in [0, 1] -> float32 `{0, 1}` `[1, 1, H, W]`."""
    tensor = to_mask_tensor(mask)  # [1, 1, H, W], errors name `mask`
    if tuple(tensor.shape[-2:]) != tuple(size):
        raise ValueError(
            f"`mask` must have the material's size {tuple(size)} (as (height, width)), got {tuple(tensor.shape[-2:])}."
        )
    return (tensor > 0.5).float()


def feather_mask(mask: object, feather: float = 4.0, periodic: bool = True, size: tuple[int, int] | None = None):
    """The blending weight of an edit: `[1, 1, H, W]` float32 in [0, 1].

    Args:
        mask: `[H, W]` or `[1, H, W]` tensor / numpy array, or a PIL image, in [0, 1] (uint8: 0-255); binarised at
            0.5 (white = edited).
        feather: Standard deviation in pixels of the Gaussian that softens the mask's edge (0: the binary mask).
        periodic: Blur on the torus (tileable materials) or on the mirror extension.
        size: The expected `(height, width)`; a mask of another size raises a `ValueError` naming `mask`.

    Returns:
        `min(1, 2 * blur(binary mask))` with weights `< WEIGHT_EPSILON` set to exactly 0 and `> 1 - WEIGHT_EPSILON` to
        exactly 1: where it is 0, `composite_materials` copies the original.
    """
    feather = _check_feather(feather)
    binary = _binary_mask(mask, size) if size is not None else (to_mask_tensor(mask) > 0.5).float()
    if feather == 0:
        return binary
    weight = (2 * gaussian_blur(binary.double(), feather, periodic=periodic)).clamp(0, 1)
    weight = torch.where(weight < WEIGHT_EPSILON, torch.zeros_like(weight), weight)
    weight = torch.where(weight > 1 - WEIGHT_EPSILON, torch.ones_like(weight), weight)
    return weight.float()


def _blend(original: torch.Tensor, edited: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
    """`(1 - w) * original + w * edited` where `w > 0`; the original's values, copied, where `w == 0`."""
    blend = (1 - weight) * original + weight * edited
    return torch.where(weight == 0, original, blend)


def _blend_normal(original: torch.Tensor, edited: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
    """Blends encoded normals `[3, H, W]` as vectors and renormalises (original copied where the weight is 0)."""
    a, b = original * 2 - 1, edited * 2 - 1
    vector = (1 - weight) * a + weight * b
    length = vector.norm(dim=0, keepdim=True)
    unit = torch.where(length > _MIN_NORMAL_LENGTH, vector / length.clamp(min=_MIN_NORMAL_LENGTH), b)
    blend = ((unit + 1) / 2).clamp(0, 1)
    return torch.where(weight == 0, original, blend)


def _composite_height(
    original: Material, blended_normal: torch.Tensor, weight: torch.Tensor, periodic: bool
) -> torch.Tensor:
    """The height of the blended normal, in the original height's units and level, blended in by `weight`.

    1. Integrate both the original and the blended normal (`normal_to_height`, raw zero-mean heights, centred
       sampling, periodic or mirrored as the material);
    2. scale the new raw height by `std(original height) / std(original raw height)`: for a height that was
       integrated from its own normal (as Chord's chain does) this is exactly its normalisation;
    3. offset it so that its mean over the feather ring (`0 < weight < 1`; when there is none, the untouched
       pixels `weight == 0`) equals the original height's mean there;
    4. blend it with the original by `weight`, clamp to [0, 1], and copy the original where the weight is 0.
    """
    mode = "periodic" if periodic else "mirror"
    reference = original.height.double()  # [1, H, W]
    normals = torch.stack([original.normal, blended_normal]).double()  # [2, 3, H, W]
    raw = normal_to_height(
        normals, mode=mode, normal_convention=original.normal_convention, normalize=False, sampling="centered"
    )[:, 0]  # [2, H, W]
    raw_original, raw_new = raw[0:1], raw[1:2]
    spread = raw_original.std()
    if spread > 1e-12:
        scale = reference.std() / spread
    else:  # a flat original normal: no reference scale, use the new height's own [0, 1] normalisation
        span = raw_new.amax() - raw_new.amin()
        scale = 1 / span if span > 1e-12 else torch.zeros((), dtype=raw.dtype)
    new = raw_new * scale
    w = weight.double()  # [1, H, W]
    ring = (w > 0) & (w < 1)
    if not ring.any():
        ring = w == 0
    if ring.any():
        new = new + (reference[ring].mean() - new[ring].mean())
    else:  # the edit covers everything: keep the original's mean level
        new = new + (reference.mean() - new.mean())
    blend = ((1 - w) * reference + w * new).clamp(0, 1).float()
    return torch.where(weight == 0, original.height, blend)


def composite_materials(
    original: Material,
    edited: Material,
    mask: Any,
    feather: float = 4.0,
    edit_metadata: dict[str, Any] | None = None,
) -> Material:
    r"""Merges `edited` into `original` inside a mask; every map away from it stays bit-identical to `original`.

    Args:
        original (`Material`): The material being edited.
        edited (`Material`): A material of the same size (e.g. estimated from the repainted texture); its normal is
            converted to the original's convention first.
        mask: `[H, W]` or `[1, H, W]` tensor / numpy array, or a PIL image, in [0, 1] (white = edited), of the
            material's size; binarised at 0.5.
        feather (`float`, defaults to 4.0): Softness of the transition, in pixels (see `feather_mask`).
        edit_metadata (`dict`, *optional*): Extra entries for this edit's record (defaults: `prompt` and `seed`
            read from `edited.metadata`).

    Returns:
        `Material`: with weight `w = feather_mask(mask, feather, periodic=original.tileable)`:

        - where `w == 0`, every map (height and occlusion included) is copied bit for bit from `original`;
        - elsewhere basecolor, roughness and occlusion are `(1 - w) * original + w * edited`; the normal is the
          same blend of the decoded vectors, renormalised; metalness is the blend thresholded at 0.5 (binary);
          the height is re-integrated from the blended normal and matched to the original (see
          `_composite_height`: scaled to its units, offset to its mean on the feather ring, blended by `w`);
        - occlusion: blended when both have it, the original's kept when only the original has it.

        Metadata: the original's, with an entry appended to its `edits` list: `prompt`, `seed`, `mask_area`
        (fraction of pixels in the binary mask), `mask_pixels`, `feather`, `edited_area` (fraction with `w > 0`).
    """
    if not isinstance(original, Material):
        raise ValueError(f"`original` must be a Material, got {type(original).__name__}.")
    if not isinstance(edited, Material):
        raise ValueError(f"`edited` must be a Material, got {type(edited).__name__}.")
    if edited.size != original.size:
        raise ValueError(f"`edited` must have the original's size {original.size}, got {edited.size}.")
    if edit_metadata is not None and not isinstance(edit_metadata, dict):
        raise ValueError(f"`edit_metadata` must be a dict or None, got {type(edit_metadata).__name__}.")
    feather = _check_feather(feather)
    binary = _binary_mask(mask, original.size)
    weight = feather_mask(binary[0, 0], feather, periodic=original.tileable)[0]  # [1, H, W]
    device = original.basecolor.device
    weight = weight.to(device)
    edited = edited.with_normal_convention(original.normal_convention)
    other = {name: tensor.to(device) for name, tensor in edited.maps.items()}

    normal = _blend_normal(original.normal, other["normal"], weight)
    metalness_blend = (_blend(original.metalness, other["metalness"], weight) > 0.5).float()
    occlusion = original.ambient_occlusion
    if occlusion is not None and "ambient_occlusion" in other:
        occlusion = _blend(occlusion, other["ambient_occlusion"], weight)
    record = {
        "prompt": edited.metadata.get("prompt"),
        "seed": edited.metadata.get("seed"),
        "mask_area": float(binary.mean()),
        "mask_pixels": int(binary.sum()),
        "feather": feather,
        "edited_area": float((weight > 0).float().mean()),
        **(edit_metadata or {}),
    }
    metadata = dict(original.metadata)
    metadata["edits"] = [*original.metadata.get("edits", []), record]
    return dataclasses.replace(
        original,
        basecolor=_blend(original.basecolor, other["basecolor"], weight),
        normal=normal,
        height=_composite_height(original, normal, weight, original.tileable),
        roughness=_blend(original.roughness, other["roughness"], weight),
        metalness=torch.where(weight == 0, original.metalness, metalness_blend),
        ambient_occlusion=occlusion,
        metadata=metadata,
    )


def edit_material(
    generator: ChordMaterialGenerator,
    material: Material,
    texture: Any,
    mask: Any,
    prompt: str,
    feather: float = 4.0,
    estimator_kwargs: dict[str, Any] | None = None,
    **generate_kwargs: Any,
) -> GenerationOutput:
    r"""Repaints the masked region of a material's texture and merges the re-estimated material in.

    1. `generator`'s inpainting (the stock SDXL inpainting pipeline, seamless by default) repaints `texture` where
       `mask` is white, with `prompt` (put into the generator's template unless `template=None` is given);
    2. the new texture is composited onto `texture` with the feathered mask (so it is the original texture away
       from the edit), and `generator.estimator` estimates the material of that whole texture;
    3. `composite_materials(material, estimate, mask, feather)` merges it in: away from the feathered mask every
       map is bit-identical to `material`.

    Args:
        generator (`ChordMaterialGenerator`): Supplies the inpainting pipeline and the estimator.
        material (`Material`): The material to edit.
        texture: The texture `material` was estimated from (PIL image, `[1, 3, H, W]` / `[3, H, W]` tensor or
            array), of the material's size.
        mask: White (1) where to repaint; `[H, W]` / `[1, H, W]` or a PIL image of the material's size.
        prompt (`str`): What to paint there.
        feather (`float`, defaults to 4.0): Softness of the transition in pixels (see `feather_mask`).
        estimator_kwargs (`dict`, *optional*): Extra arguments of the estimator's call.
        generate_kwargs: Further arguments of `generate_texture` (`seed`, `num_inference_steps`, `strength`,
            `seamless`, `negative_prompt`, `latents`, ...); `height` and `width` default to the texture's size
            and must equal it.

    Returns:
        `GenerationOutput`: `texture` the composited texture, `material` the composited material (its metadata
        records the edit under `edits`), `seed`, `prompt`, `mode="inpaint"`, `negative_prompt`.
    """
    if not callable(getattr(generator, "generate_texture", None)) or not hasattr(generator, "estimator"):
        raise ValueError(f"`generator` must be a ChordMaterialGenerator, got {type(generator).__name__}.")
    if not isinstance(material, Material):
        raise ValueError(f"`material` must be a Material, got {type(material).__name__}.")
    for name in ("init_image", "mask_image", "reference_image", "control_image", "output_type"):
        if name in generate_kwargs:
            raise ValueError(f"`{name}` is not an argument of `edit_material`.")
    if estimator_kwargs is not None and not isinstance(estimator_kwargs, dict):
        raise ValueError(f"`estimator_kwargs` must be a dict, got {type(estimator_kwargs).__name__}.")
    feather = _check_feather(feather)
    image = to_image_tensor(texture, "texture", single=True)  # [1, 3, H, W]
    if tuple(image.shape[-2:]) != material.size:
        raise ValueError(
            f"`texture` must have the material's size {material.size}, got {tuple(image.shape[-2:])} (height, width)."
        )
    binary = _binary_mask(mask, material.size)
    height, width = material.size
    for name, expected in (("height", height), ("width", width)):
        given = generate_kwargs.setdefault(name, expected)
        if given != expected:
            raise ValueError(f"`{name}` must equal the material's {name} {expected} for an edit, got {given!r}.")

    generation = generator.generate_texture(
        prompt, init_image=image, mask=binary[0, 0], output_type="pt", return_dict=True, **generate_kwargs
    )
    repainted = generation.images.float().cpu().clamp(0, 1)  # [1, 3, H, W]
    if tuple(repainted.shape[-2:]) != material.size:  # pragma: no cover - the stock pipeline keeps the size
        repainted = F.interpolate(repainted, size=material.size, mode="bicubic", align_corners=False).clamp(0, 1)
    weight = feather_mask(binary[0, 0], feather, periodic=material.tileable)
    composite_texture = _blend(image, repainted, weight)

    estimation = generator.estimator(composite_texture, output_type="pt", **(estimator_kwargs or {}))
    estimate = estimation.to_materials(tileable=material.tileable, metadata=generation.record())[0]
    composite = composite_materials(
        material,
        estimate,
        binary[0, 0],
        feather=feather,
        edit_metadata={"negative_prompt": generation.negative_prompt, **generation.settings},
    )
    return generation.output(to_pil(composite_texture[0]), composite, composite.metadata)
