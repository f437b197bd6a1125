"""Local edits of a material (`composite_materials`, `edit_material`) and the weight-free ControlNet controls."""

from __future__ import annotations

import numpy as np
import PIL.Image
import pytest
import torch

from chord_pipeline.materials import Material
from chord_pipeline.models.tiny_models import SIZE, tiny_sdxl, write_tiny_tokenizer
from chord_pipeline.physics.height import height_to_normal, normal_to_height
from chord_pipeline.pipelines.generation import ChordMaterialGenerator, GenerationOutput
from chord_pipeline.pipelines.generation.control import (
    CONTROL_KINDS,
    control_image,
    depth_from_height,
    edge_map,
    lineart,
)
from chord_pipeline.pipelines.generation.editing import composite_materials, edit_material, feather_mask
from chord_pipeline.utils.image_ops import gaussian_blur

FEATHER = 2.0


def _smooth(shape: tuple[int, ...], seed: int, sigma: float = 2.0) -> torch.Tensor:
    noise = torch.rand(*shape, generator=torch.Generator().manual_seed(seed))
    blurred = gaussian_blur(noise, sigma, periodic=True)
    low = blurred.amin(dim=(-2, -1), keepdim=True)
    return (blurred - low) / (blurred.amax(dim=(-2, -1), keepdim=True) - low)


def _material(seed: int, ao: bool = True) -> Material:
    """A tileable material whose height is integrated from its normal, as Chord's chain makes it."""
    normal = height_to_normal(_smooth((1, 1, SIZE, SIZE), seed) * 3.0)
    height = normal_to_height(normal, mode="periodic", sampling="centered")
    metal = (_smooth((1, 1, SIZE, SIZE), seed + 3) > 0.5).float()
    return Material(
        basecolor=_smooth((1, 3, SIZE, SIZE), seed + 1)[0],
        normal=normal[0],
        height=height[0],
        roughness=_smooth((1, 1, SIZE, SIZE), seed + 2)[0],
        metalness=metal[0],
        ambient_occlusion=_smooth((1, 1, SIZE, SIZE), seed + 4)[0] if ao else None,
        metadata={"prompt": f"material {seed}", "seed": seed},
        tileable=True,
    )


def _mask() -> torch.Tensor:
    mask = torch.zeros(SIZE, SIZE)
    mask[8:20, 10:22] = 1.0
    return mask


# --- composite_materials --------------------------------------------------------------------------------------------


def test_feather_mask_is_zero_far_from_the_mask_and_one_deep_inside():
    weight = feather_mask(_mask(), FEATHER)[0, 0]
    assert weight.shape == (SIZE, SIZE) and weight.min() == 0 and weight.max() == 1
    assert torch.all(weight[:, 0] == 0) and torch.all(weight[0] == 0)  # > 3.3 * feather away
    assert torch.all(weight[9:19, 11:21] == 1) and 0 < weight[7, 16] < 1 and 0 < weight[8, 10] < 1
    assert torch.equal(feather_mask(_mask(), 0.0)[0, 0], _mask())


@pytest.mark.parametrize("mask_form", ["tensor", "batched", "pil"])
def test_composite_keeps_every_map_outside_the_feathered_mask(mask_form):
    original, edited = _material(0), _material(10)
    mask = {
        "tensor": _mask(),
        "batched": _mask()[None],
        "pil": PIL.Image.fromarray((_mask().numpy() * 255).astype(np.uint8)),
    }[mask_form]
    result = composite_materials(original, edited, mask, feather=FEATHER)
    outside = feather_mask(_mask(), FEATHER)[0, 0] == 0
    inside = _mask().bool()
    assert outside.sum() > 100 and inside.sum() > 100
    for name, value in original.maps.items():
        new = result.maps[name]
        assert new.shape == value.shape
        assert torch.equal(new[:, outside], value[:, outside]), name
        assert not torch.equal(new[:, inside], value[:, inside]), name
    # Deep inside the mask the blend is the edited material itself (except height, re-integrated).
    core = feather_mask(_mask(), FEATHER)[0, 0] == 1
    for name in ("basecolor", "roughness", "metalness", "ambient_occlusion"):
        assert torch.equal(result.maps[name][:, core], edited.maps[name][:, core]), name
    vectors = result.normal * 2 - 1
    assert torch.allclose(vectors.norm(dim=0), torch.ones(SIZE, SIZE), atol=1e-3)
    assert set(result.metalness.unique().tolist()) <= {0.0, 1.0}
    assert 0 <= result.height.min() and result.height.max() <= 1
    assert result.tileable and result.normal_convention == original.normal_convention


def test_composite_height_is_level_with_the_original_around_the_edit():
    original = _material(0)
    result = composite_materials(original, _material(10), _mask(), feather=FEATHER)
    weight = feather_mask(_mask(), FEATHER)[0, 0]
    ring = (weight > 0) & (weight < 1)
    # The re-integrated height continues the original's level across the feather ring.
    step = (result.height[0][ring] - original.height[0][ring]).mean().abs()
    assert step < 0.1
    # Editing with the original itself leaves the height (re-integrated from the same normal) nearly unchanged.
    same = composite_materials(original, original, _mask(), feather=FEATHER)
    assert (same.height - original.height).abs().max() < 1e-4
    assert torch.allclose(same.basecolor, original.basecolor, atol=1e-6)


def test_composite_metadata_records_the_edit():
    original = _material(0)
    original.metadata["edits"] = [{"prompt": "earlier"}]
    result = composite_materials(original, _material(10), _mask(), feather=FEATHER)
    assert result.metadata["seed"] == 0 and result.metadata["prompt"] == "material 0"
    first, record = result.metadata["edits"]
    assert first == {"prompt": "earlier"} and original.metadata["edits"] == [first]
    assert record["prompt"] == "material 10" and record["seed"] == 10
    assert record["mask_area"] == pytest.approx(12 * 12 / SIZE**2) and record["mask_pixels"] == 144
    assert record["feather"] == FEATHER and record["mask_area"] < record["edited_area"] < 1


def test_composite_converts_the_edited_normal_convention_and_keeps_a_lone_occlusion():
    original = _material(0)
    edited = _material(10, ao=False)
    reference = composite_materials(original, edited, _mask(), feather=FEATHER)
    converted = composite_materials(original, edited.with_normal_convention("opengl"), _mask(), feather=FEATHER)
    assert torch.allclose(reference.normal, converted.normal, atol=1e-6)
    assert torch.equal(reference.ambient_occlusion, original.ambient_occlusion)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"mask": torch.zeros(SIZE, SIZE + 8)}, "mask"),
        ({"mask": torch.zeros(2, SIZE, SIZE)}, "mask"),
        ({"mask": "nope"}, "mask"),
        ({"mask": torch.full((SIZE, SIZE), 2.0)}, "mask"),
        ({"feather": -1.0}, "feather"),
        ({"edited": "nope"}, "edited"),
    ],
)
def test_composite_rejects_bad_inputs(kwargs, name):
    arguments = {"original": _material(0), "edited": _material(10), "mask": _mask(), **kwargs}
    with pytest.raises(ValueError, match=f"`{name}`"):
        composite_materials(**arguments)


# --- edit_material --------------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def generator(tmp_path_factory):
    return ChordMaterialGenerator(tiny_sdxl(write_tiny_tokenizer(tmp_path_factory.mktemp("tokenizer"))))


SMALL = {"height": SIZE, "width": SIZE, "num_inference_steps": 2}


def test_edit_material_keeps_the_material_outside_the_mask(generator):
    source = generator("oak planks", seed=0, **SMALL)
    result = edit_material(
        generator,
        source.material,
        source.texture,
        _mask(),
        "moss",
        feather=FEATHER,
        seed=1,
        num_inference_steps=2,
        estimator_kwargs={"processing_resolution": None},
    )
    assert isinstance(result, GenerationOutput) and result.mode == "inpaint" and result.seed == 1
    outside = feather_mask(_mask(), FEATHER)[0, 0] == 0
    inside = _mask().bool()
    material = result.material
    for name, value in source.material.maps.items():
        assert torch.equal(material.maps[name][:, outside], value[:, outside]), name
        # Metalness is binary and the classic roughness a per-region level: the classic estimate of a random
        # texture may be all 0 (metalness) or the dielectric level (roughness) before and after.
        if name not in ("metalness", "roughness"):
            assert not torch.equal(material.maps[name][:, inside], value[:, inside]), name
    assert set(material.metalness.unique().tolist()) <= {0.0, 1.0}
    texture = torch.from_numpy(np.array(result.texture)).permute(2, 0, 1)
    original = torch.from_numpy(np.array(source.texture)).permute(2, 0, 1)
    assert torch.equal(texture[:, outside], original[:, outside])
    assert not torch.equal(texture[:, inside], original[:, inside])
    record = material.metadata["edits"][-1]
    assert record["seed"] == 1 and "moss" in record["prompt"] and record["mask_pixels"] == 144
    assert material.metadata["seed"] == 0 and material.tileable


def test_edit_material_validates(generator):
    source = _material(0)
    texture = torch.rand(1, 3, SIZE, SIZE)
    with pytest.raises(ValueError, match="`mask`"):
        edit_material(generator, source, texture, torch.ones(16, 16), "moss", **SMALL)
    with pytest.raises(ValueError, match="`texture`"):
        edit_material(generator, source, texture[..., :16], _mask(), "moss", **SMALL)
    with pytest.raises(ValueError, match="`height`"):
        edit_material(generator, source, texture, _mask(), "moss", height=64)
    with pytest.raises(ValueError, match="`material`"):
        edit_material(generator, "nope", texture, _mask(), "moss")


# --- Controls -------------------------------------------------------------------------------------------------------


def _square(size: int = SIZE) -> torch.Tensor:
    image = torch.full((1, 3, size, size), 0.2)
    image[..., 8:24, 8:24] = 0.9
    return image


def test_edge_map_finds_the_edges_of_a_square():
    edges = edge_map(_square())
    assert edges.shape == (1, 3, SIZE, SIZE) and edges.dtype == torch.float32
    assert set(edges.unique().tolist()) <= {0.0, 1.0}
    assert torch.equal(edges[:, 0], edges[:, 1]) and torch.equal(edges[:, 0], edges[:, 2])
    e = edges[0, 0]
    assert e[8, 16] == 1 and e[16, 8] == 1 and e[23, 16] == 1 and e[16, 23] == 1  # on the border
    assert e[16, 16] == 0 and e[2, 2] == 0  # centre and far outside
    assert edge_map(torch.full((1, 3, SIZE, SIZE), 0.5)).sum() == 0  # flat: no edges
    with pytest.raises(ValueError, match="`low`"):
        edge_map(_square(), low=0.5, high=0.2)


def test_lineart_draws_lines_on_the_square():
    white = lineart(_square())
    dark = lineart(_square(), white_lines=False)
    assert white.shape == dark.shape == (1, 3, SIZE, SIZE)
    assert 0 <= white.min() and white.max() <= 1
    assert torch.allclose(white, 1 - dark)
    # The dark side of the square's edge is drawn; flat areas are not.
    assert white[0, 0, 16, 6] > 0.5 and white[0, 0, 16, 16] < 0.05 and white[0, 0, 0, 0] < 0.05


def test_depth_from_height_normalises():
    height = torch.linspace(0.2, 0.6, SIZE).view(1, 1, 1, SIZE).expand(2, 1, SIZE, SIZE)
    depth = depth_from_height(height)
    assert depth.shape == (2, 3, SIZE, SIZE)
    assert depth.min() == 0 and depth.max() == 1 and depth[0, 0, 0, -1] == 1
    assert torch.allclose(depth_from_height(height, invert=True), 1 - depth)
    assert torch.all(depth_from_height(torch.zeros(SIZE, SIZE)) == 0.5)
    assert depth_from_height(_material(0)).shape == (1, 3, SIZE, SIZE)
    pil = PIL.Image.fromarray((height[0, 0].numpy() * 255).astype(np.uint8), mode="L")
    assert depth_from_height(pil).shape == (1, 3, SIZE, SIZE)


@pytest.mark.parametrize("kind", CONTROL_KINDS)
def test_controls_commute_with_circular_shifts(kind):
    image = _smooth((1, 3, SIZE, SIZE), 5, sigma=1.5)
    source = image[:, :1] if kind == "depth" else image
    rolled = torch.roll(source, (5, 11), dims=(-2, -1))
    control = control_image(kind, source)
    assert control.shape == (1, 3, SIZE, SIZE) and 0 <= control.min() and control.max() <= 1
    assert (control_image(kind, rolled) - torch.roll(control, (5, 11), dims=(-2, -1))).abs().max() < 1e-5


@pytest.mark.parametrize("kind", CONTROL_KINDS)
def test_control_image_resizes_and_accepts_pil(kind):
    pil = PIL.Image.fromarray((_square()[0].permute(1, 2, 0).numpy() * 255).astype(np.uint8))
    assert control_image(kind, pil, size=16).shape == (1, 3, 16, 16)
    assert control_image(kind, _square(), size=(24, 40)).shape == (1, 3, 24, 40)


@pytest.mark.parametrize(
    ("args", "name"),
    [
        (("canny", _square()), "kind"),
        (("edges", _square(), 0), "size"),
        (("edges", _square(), (16,)), "size"),
        (("edges", "nope"), "image_or_height"),
    ],
)
def test_control_image_rejects_bad_inputs(args, name):
    with pytest.raises(ValueError, match=f"`{name}`"):
        control_image(*args)
