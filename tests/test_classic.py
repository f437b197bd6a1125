"""The classic (no weights) estimator: same call shape as ChordPipeline, and better than the trivial estimate on
a held-out procedural test set."""

from __future__ import annotations

import pytest
import torch

from chord_pipeline import Material, render
from chord_pipeline.evaluation import aggregate, chord_light, evaluate
from chord_pipeline.physics.color import linear_to_srgb
from chord_pipeline.pipelines.chord import ChordPipelineOutput
from chord_pipeline.pipelines.classic import ClassicChordEstimator
from chord_pipeline.procedural import FAMILIES, generate_material

MAPS = ("basecolor", "normal", "roughness", "metalness", "height")
# Held out: training seeds start at 0; these are far from them.
TEST_SEED = 2000
SIZE = 96


def _render(material: Material, azimuth: float = 135.0, view: str = "perspective") -> torch.Tensor:
    """The reference renderer's image; `view="orthographic"` keeps a periodic material's image periodic (the
    perspective camera's highlight moves across the image, so that image does not tile)."""
    radiance = render(
        material.basecolor[None],
        material.normal[None],
        material.roughness[None],
        material.metalness[None],
        chord_light(azimuth),
        view=view,
    )
    return linear_to_srgb(radiance[:, 0])


def _trivial(image: torch.Tensor) -> dict[str, torch.Tensor]:
    return {
        "basecolor": image,
        "normal": torch.tensor([0.5, 0.5, 1.0]).view(1, 3, 1, 1).expand_as(image),
        "roughness": torch.full_like(image[:, :1], 0.5),
        "metalness": torch.zeros_like(image[:, :1]),
        "height": torch.full_like(image[:, :1], 0.5),
    }


@pytest.fixture(scope="module")
def test_set() -> list[tuple[Material, torch.Tensor]]:
    materials = [generate_material(family, SIZE, seed=TEST_SEED) for family in sorted(FAMILIES)]
    return [(material, _render(material)) for material in materials]


def test_beats_the_trivial_estimate_on_the_procedural_test_set(test_set) -> None:
    estimator = ClassicChordEstimator()
    classic, trivial = [], []
    for material, image in test_set:
        output = estimator(image, output_type="pt")
        classic.append(evaluate({name: getattr(output, name) for name in MAPS}, material, lpips=False))
        trivial.append(evaluate(_trivial(image), material, lpips=False))
    classic, trivial = aggregate(classic), aggregate(trivial)
    report = {key: (round(classic[key], 2), round(trivial[key], 2)) for key in classic if key.endswith("psnr")}
    for key in ("basecolor/psnr", "normal/psnr", "relit/psnr"):
        assert classic[key] > trivial[key] + 0.5, report


def test_same_call_shape_and_output_as_the_pipeline(test_set) -> None:
    material, image = test_set[0]
    estimator = ClassicChordEstimator()
    pt = estimator(image, output_type="pt")
    assert isinstance(pt, ChordPipelineOutput)
    assert pt.basecolor.shape == (1, 3, SIZE, SIZE) and pt.height.shape == (1, 1, SIZE, SIZE)
    assert ((pt.normal * 2 - 1).norm(dim=1) - 1).abs().max() < 1e-4
    assert set(pt.metalness.unique().tolist()) <= {0.0, 1.0}
    np_out = estimator(image, output_type="np")
    assert np_out.basecolor.shape == (1, SIZE, SIZE, 3)
    assert len(estimator(image, output_type="pil").basecolor) == 1
    assert estimator(image, return_dict=False)[0].shape == (1, SIZE, SIZE, 3)
    assert pt.to_materials()[0].size == (SIZE, SIZE)
    # The light: Chord's top-left convention by default, the caller's when given, searched on request.
    assert torch.allclose(pt.light_direction[0], torch.tensor([-0.7071, -0.7071, 0.7071]), atol=1e-4)
    given = torch.tensor([0.7071, 0.0, 0.7071])
    assert torch.equal(estimator(image, light_direction=given, output_type="pt").light_direction[0], given)
    searched = ClassicChordEstimator(light="estimate")(image, output_type="pt").light_direction
    assert searched.shape == (1, 3) and abs(searched[0].norm().item() - 1.5**0.5) < 1e-5


def test_outputs_tile_and_large_inputs_are_processed_downscaled(test_set) -> None:
    from chord_pipeline import seam_score

    material, image = test_set[1]
    output = ClassicChordEstimator()(image, output_type="pt")
    for name in ("basecolor", "normal", "height"):
        assert seam_score(getattr(output, name)).item() < 1.6, name
    smaller = ClassicChordEstimator()(image, processing_resolution=48, output_type="pt")
    assert smaller.basecolor.shape == (1, 3, SIZE, SIZE)


@pytest.mark.parametrize(
    ("kwargs", "argument"),
    [
        ({"processing_resolution": -1}, "processing_resolution"),
        ({"output_type": "jpg"}, "output_type"),
        ({"light_direction": torch.zeros(2)}, "light_direction"),
        ({"tileable": "yes"}, "tileable"),
        ({"ambient_occlusion_strength": -1.0}, "ambient_occlusion_strength"),
    ],
)
def test_bad_arguments_name_themselves(test_set, kwargs, argument) -> None:
    with pytest.raises(ValueError, match=f"`{argument}`"):
        ClassicChordEstimator()(test_set[0][1], **kwargs)
    with pytest.raises(ValueError, match="`light`"):
        ClassicChordEstimator(light="sun")


def test_grid_search_view_is_checked_and_has_nothing_to_apply_to(test_set) -> None:
    # The `MaterialEstimator` contract declares it; the classic steps search no per-pixel grid.
    image = test_set[0][1]
    plain = ClassicChordEstimator()(image, output_type="pt")
    for view in ("orthographic", "perspective", None):
        output = ClassicChordEstimator()(image, grid_search_view=view, output_type="pt")
        assert torch.equal(output.roughness, plain.roughness) and torch.equal(output.basecolor, plain.basecolor)
    with pytest.raises(ValueError, match="`grid_search_view`"):
        ClassicChordEstimator()(image, grid_search_view="fisheye")


@pytest.mark.parametrize("family", ["bricks", "metal_plates", "hammered_copper"])
def test_circular_shift_gives_the_shifted_maps(family) -> None:
    """No step knows where a pixel sits: estimating a shifted tileable image gives the shifted maps."""
    material = generate_material(family, SIZE, seed=TEST_SEED)
    image = _render(material)
    shift = (37, 53)
    estimator = ClassicChordEstimator()
    output = estimator(image, output_type="pt")
    shifted = estimator(image.roll(shift, dims=(-2, -1)), output_type="pt")
    for name in ("basecolor", "normal", "height", "ambient_occlusion"):
        expected = getattr(output, name).roll(shift, dims=(-2, -1))
        assert (getattr(shifted, name) - expected).abs().max() <= 2e-3, name
    roughness = output.roughness.roll(shift, dims=(-2, -1))
    assert (shifted.roughness - roughness).abs().mean() <= 0.01
    metal = output.metalness.roll(shift, dims=(-2, -1))
    assert (shifted.metalness == metal).float().mean() >= 0.995


def test_every_map_of_a_tileable_input_tiles() -> None:
    from chord_pipeline import seam_score

    for family in ("cobblestones", "metal_plates", "gold_ornament"):
        image = _render(generate_material(family, SIZE, seed=TEST_SEED), view="orthographic")
        assert seam_score(image).item() <= 1.5, family
        output = ClassicChordEstimator()(image, output_type="pt")
        for name in (*MAPS, "ambient_occlusion"):
            value = getattr(output, name)
            if value.std() > 1e-3:  # a constant map has no seam to measure
                assert seam_score(value).item() <= 1.5, (family, name)


def test_metal_only_with_evidence() -> None:
    """Metal where the image shows it (highlight-dominated relief, a metal's untinted grey), none on dielectrics."""
    from chord_pipeline.evaluation.unseen import unseen_material

    rusty = unseen_material("rusty_metal_plate", SIZE, seed=TEST_SEED)
    predicted = ClassicChordEstimator()(_render(rusty), output_type="pt").metalness[0] > 0.5
    truth = rusty.metalness > 0.5
    assert (predicted & truth).sum() / (predicted | truth).sum() >= 0.5
    copper = generate_material("hammered_copper", SIZE, seed=TEST_SEED)
    assert ClassicChordEstimator()(_render(copper), output_type="pt").metalness.mean() >= 0.9
    for family in ("bricks", "tiles", "rock_ground", "leather"):
        output = ClassicChordEstimator()(_render(generate_material(family, SIZE, seed=TEST_SEED)), output_type="pt")
        assert output.metalness.mean() <= 0.02, family


def test_basecolor_loses_the_shading_and_the_highlights() -> None:
    """De-lit: the basecolor of a dielectric is closer to the truth than the image is, and a metal's is brighter
    than its rendering (a metal has no diffuse term: what the image shows is its ambient term)."""
    from chord_pipeline.evaluation import psnr

    for family in ("wood_planks", "tiles", "cobblestones"):
        material = generate_material(family, SIZE, seed=TEST_SEED)
        image = _render(material)
        basecolor = ClassicChordEstimator()(image, output_type="pt").basecolor
        assert psnr(basecolor, material.basecolor[None]) > psnr(image, material.basecolor[None]) + 1.0, family
    copper = generate_material("hammered_copper", SIZE, seed=TEST_SEED)
    image = _render(copper)
    basecolor = ClassicChordEstimator()(image, output_type="pt").basecolor
    assert basecolor.mean() > image.mean() + 0.1
