"""Procedural materials: valid, deterministic, tileable maps with self-consistent ground truth."""

from __future__ import annotations

import json
import math

import pytest
import torch

from chord_pipeline import Material
from chord_pipeline.materials.preview import seam_score
from chord_pipeline.physics.color import srgb_to_linear
from chord_pipeline.physics.height import height_to_normal
from chord_pipeline.physics.render import Lights, render
from chord_pipeline.procedural import (
    FAMILIES,
    METALLIC_FAMILIES,
    caption,
    family_defaults,
    generate_material,
    random_material,
    sample_params,
)
from chord_pipeline.procedural.families import METAL_TINTS
from chord_pipeline.procedural.noise import (
    aspect_cells,
    blur,
    fbm,
    gradient_noise,
    periodic_grid,
    value_noise,
    worley,
)

MAP_CHANNELS = {"basecolor": 3, "normal": 3, "height": 1, "roughness": 1, "metalness": 1, "ambient_occlusion": 1}
SEAM_MAPS = ("basecolor", "height", "roughness", "normal")
# Families with enough large-scale structure that cutting them where they do not tile shows a seam to
# `seam_score`; the fine-grained ones (leather grain, fabric threads, wood grain at 128 px) change as much from one
# pixel to the next as across an arbitrary cut, so the score cannot tell.
STRUCTURED_FAMILIES = ("bricks", "tiles", "cobblestones", "metal_plates", "rock_ground", "bark", "hammered_copper")


@pytest.fixture(scope="module")
def materials() -> dict[tuple[str, tuple[int, int], int], Material]:
    """Every family at the sizes and seeds the tests look at, generated once."""
    cache = {}
    for family in FAMILIES:
        for size in ((64, 64), (128, 128), (96, 128)):
            for seed in (0, 1):
                cache[family, size, seed] = generate_material(family, size, seed=seed)
    return cache


# --------------------------------------------------------------------------------------------------------- noise


def test_noise_is_periodic_over_one_texture_period() -> None:
    u, v = periodic_grid((24, 40))
    for noise in (gradient_noise, value_noise):
        base = noise(u, v, (3, 5), torch.Generator().manual_seed(4))
        shifted = noise(u + 1.0, v - 2.0, (3, 5), torch.Generator().manual_seed(4))
        torch.testing.assert_close(base, shifted, atol=1e-4, rtol=0)
    octaves = fbm(u, v, (2, 3), torch.Generator().manual_seed(1), octaves=4)
    octaves_shifted = fbm(u - 1.0, v + 1.0, (2, 3), torch.Generator().manual_seed(1), octaves=4)
    torch.testing.assert_close(octaves, octaves_shifted, atol=1e-4, rtol=0)
    assert octaves.abs().max() <= 1.0


def test_noise_is_deterministic_per_generator_seed() -> None:
    u, v = periodic_grid(32)
    first = fbm(u, v, 4, torch.Generator().manual_seed(7))
    assert torch.equal(first, fbm(u, v, 4, torch.Generator().manual_seed(7)))
    assert not torch.equal(first, fbm(u, v, 4, torch.Generator().manual_seed(8)))


def _brute_force_worley(u, v, cells, seed, jitter, aspect, phase):
    """Nearest point and distance to its cell border over every feature point and its periodic images."""
    rows, cols = cells
    offsets = torch.rand(2, rows * cols, generator=torch.Generator().manual_seed(seed)) - 0.5
    points, ids = [], []
    for j in range(rows):
        for i in range(cols):
            k = j * cols + i
            for oy in (-rows, 0, rows):
                for ox in (-cols, 0, cols):
                    points.append(
                        (i + phase[0] + jitter * offsets[0, k] + ox, j + phase[1] + jitter * offsets[1, k] + oy)
                    )
                    ids.append(k)
    points = torch.tensor(points)
    dx = points[:, 0, None, None] - u * cols
    dy = (points[:, 1, None, None] - v * rows) * aspect
    dist2 = dx**2 + dy**2
    nearest2, index = dist2.min(0)
    ax, ay = dx.gather(0, index[None]), dy.gather(0, index[None])
    separation = torch.sqrt((dx - ax) ** 2 + (dy - ay) ** 2)
    bisector = torch.where(separation > 1e-9, (dist2 - nearest2) / (2 * separation.clamp(min=1e-12)), math.inf)
    return nearest2.sqrt(), bisector.amin(0), torch.tensor(ids)[index]


@pytest.mark.parametrize(("cells", "jitter", "aspect"), [((5, 7), 0.75, 1.0), ((4, 7), 1.0, 2.6), ((9, 3), 0.6, 0.3)])
def test_worley_matches_a_brute_force_search_across_the_wrap_around(cells, jitter, aspect) -> None:
    u, v = periodic_grid((30, 35))
    phase = (0.37, 0.81)
    result = worley(u, v, cells, torch.Generator().manual_seed(3), jitter=jitter, aspect=aspect, phase=phase)
    f1, edge, cell_id = _brute_force_worley(u, v, cells, 3, jitter, aspect, phase)
    torch.testing.assert_close(result.f1, f1, atol=1e-5, rtol=0)
    torch.testing.assert_close(result.edge, edge, atol=1e-5, rtol=0)
    assert torch.equal(result.cell_id, cell_id)
    assert (result.f2 >= result.f1).all() and (result.edge >= 0).all()


def test_noise_helpers_and_argument_checks() -> None:
    assert aspect_cells(4, (96, 128)) == (3, 4)
    assert aspect_cells(5, (64, 64), multiple=2) == (4, 4)
    image = torch.rand(1, 20, 30)
    blurred = blur(image, 2.0)
    torch.testing.assert_close(blurred.mean(), image.mean())
    torch.testing.assert_close(blur(image.roll(7, -1), 2.0), blurred.roll(7, -1), atol=1e-6, rtol=0)
    u, v = periodic_grid(8)
    generator = torch.Generator()
    with pytest.raises(ValueError, match="`lacunarity`"):
        fbm(u, v, 2, generator, lacunarity=1.5)
    with pytest.raises(ValueError, match="`cells`"):
        gradient_noise(u, v, 0, generator)
    with pytest.raises(ValueError, match="`cells`"):
        worley(u, v, (3, 4), generator, stagger=0.5)  # odd rows cannot stagger consistently
    with pytest.raises(ValueError, match="`generator`"):
        value_noise(u, v, 2, None)
    with pytest.raises(ValueError, match="`size`"):
        periodic_grid((0, 5))


# ------------------------------------------------------------------------------------------------------ families


@pytest.mark.parametrize("family", list(FAMILIES))
@pytest.mark.parametrize("seed", [0, 1])
def test_maps_are_finite_in_range_and_shaped(materials, family, seed) -> None:
    for size in ((64, 64), (96, 128)):
        maps = materials[family, size, seed].maps
        assert set(maps) == set(MAP_CHANNELS)
        for name, tensor in maps.items():
            assert tensor.shape == (MAP_CHANNELS[name], *size), name
            assert tensor.dtype == torch.float32
            assert torch.isfinite(tensor).all(), name
            assert 0.0 <= tensor.min() and tensor.max() <= 1.0, name
        assert maps["height"].min() == 0.0 and maps["height"].max() == 1.0  # rescaled to the full range
        assert maps["basecolor"].std() > 0.01 and maps["height"].std() > 0.01


@pytest.mark.parametrize("family", list(FAMILIES))
def test_families_are_deterministic_per_seed(materials, family) -> None:
    again = generate_material(family, 64, seed=0)
    reference = materials[family, (64, 64), 0]
    for name, tensor in reference.maps.items():
        assert torch.equal(tensor, again.maps[name]), name
    assert not torch.equal(reference.basecolor, materials[family, (64, 64), 1].basecolor)
    assert not torch.equal(reference.height, materials[family, (64, 64), 1].height)


@pytest.mark.parametrize("family", list(FAMILIES))
def test_family_functions_work_directly_on_odd_sizes(family) -> None:
    maps = FAMILIES[family]((40, 72), torch.Generator().manual_seed(5))
    assert maps["basecolor"].shape == (3, 40, 72) and maps["height"].shape == (1, 40, 72)
    assert torch.isfinite(maps["normal"]).all()


@pytest.mark.parametrize("family", list(FAMILIES))
def test_every_map_tiles(materials, family) -> None:
    for size in ((128, 128), (96, 128)):
        for seed in (0, 1):
            material = materials[family, size, seed]
            for name in SEAM_MAPS:
                score = seam_score(material.maps[name][None]).item()
                assert score < 1.6, (family, size, seed, name, score)


def _crop_score(material: Material) -> float:
    """The clearest seam among the maps when the material is cut where it does not tile."""
    return max(seam_score(material.maps[name][None][..., 3:-5, 7:-2]).item() for name in SEAM_MAPS)


def test_a_crop_that_does_not_tile_shows_its_seam(materials) -> None:
    scores = {family: min(_crop_score(materials[family, (128, 128), seed]) for seed in (0, 1)) for family in FAMILIES}
    for family in STRUCTURED_FAMILIES:
        assert scores[family] > 2.0, scores
    # The same maps uncut stay below the threshold of `test_every_map_tiles` (checked there); most families, not
    # only the structured ones, show the cut.
    assert sum(score > 2.0 for score in scores.values()) >= 7, scores


@pytest.mark.parametrize("family", list(FAMILIES))
def test_normal_is_the_exact_gradient_of_the_height(materials, family) -> None:
    for size in ((64, 64), (96, 128)):
        material = materials[family, size, 0]
        assert material.metadata["normal_from_height"] is True
        expected = height_to_normal(material.height[None], strength=material.metadata["normal_strength"])[0]
        assert (material.normal - expected).abs().max() < 1e-5


def _metal_tint_check(material: Material, metal: str) -> None:
    metal_mask = material.metalness[0] == 1.0
    assert metal_mask.float().mean() > 0.2
    linear = srgb_to_linear(material.basecolor)[:, metal_mask]  # [3, N]
    tint = torch.tensor(METAL_TINTS[metal]).view(3, 1)
    # The basecolor of bare metal is its tint scaled in brightness only: every channel has the same ratio to it.
    ratio = linear / tint
    assert (ratio.amax(0) - ratio.amin(0)).max() < 0.01
    assert ratio.mean(0).min() > 0.3 and ratio.mean(0).max() <= 1.0 + 1e-4


@pytest.mark.parametrize("family", list(FAMILIES))
def test_metalness_is_binary_and_only_metals_are_metal(materials, family) -> None:
    material = materials[family, (96, 128), 0]
    values = set(material.metalness.unique().tolist())
    assert values <= {0.0, 1.0}
    if family in METALLIC_FAMILIES:
        _metal_tint_check(material, family_defaults(family)["metal"])
    else:
        assert values == {0.0}


def test_metal_plates_rust_and_paint_are_dielectric() -> None:
    rusty = generate_material("metal_plates", 128, seed=2, rust=0.3)
    rust = rusty.metalness[0] == 0.0
    assert 0.2 < rust.float().mean() < 0.4
    rgb = rusty.basecolor[:, rust]
    assert (rgb[0] > rgb[1]).float().mean() > 0.95 and (rgb[1] > rgb[2]).float().mean() > 0.95  # orange-brown
    assert rusty.roughness[0][rust].mean() > 0.75 > rusty.roughness[0][~rust].mean()
    _metal_tint_check(rusty, "steel")

    painted = generate_material("metal_plates", 128, seed=2, rust=0.0, paint="blue", chipping=0.3)
    bare = painted.metalness[0] == 1.0
    assert 0.2 < bare.float().mean() < 0.4  # the chips, back to metal
    paint = painted.basecolor[:, ~bare]
    assert (paint[2] > paint[0]).all()  # blue paint
    _metal_tint_check(painted, "steel")

    gold = generate_material("gold_ornament", 64, seed=0, metal="copper")
    assert torch.equal(gold.metalness, torch.ones_like(gold.metalness))
    _metal_tint_check(gold, "copper")


def test_plausible_roughness_per_family(materials) -> None:
    def mean_roughness(family: str) -> float:
        return materials[family, (128, 128), 0].roughness.mean().item()

    assert mean_roughness("tiles") < 0.45  # glaze
    assert 0.2 < mean_roughness("gold_ornament") < 0.5
    assert 0.2 < mean_roughness("hammered_copper") < 0.5
    for family in ("woven_fabric", "bark", "rock_ground", "cobblestones", "bricks"):
        assert mean_roughness(family) > 0.7, family


# --------------------------------------------------------------------------------------------- generate_material


def test_generate_material_records_what_made_it(materials) -> None:
    material = materials["bricks", (96, 128), 1]
    assert isinstance(material, Material) and material.tileable is True
    assert material.normal_convention == "directx"
    metadata = material.metadata
    assert metadata["family"] == "bricks" and metadata["seed"] == 1
    assert metadata["params"] == family_defaults("bricks")
    assert metadata["caption"] == "red brick wall in running bond with light grey mortar"
    json.dumps(metadata)  # saveable in material.json
    custom = generate_material("tiles", 64, seed=3, glaze_color="cobalt blue", pattern="hexagonal")
    assert custom.metadata["params"]["glaze_color"] == "cobalt blue"
    assert custom.metadata["caption"] == "glossy cobalt blue glazed hexagonal ceramic tiles with light grey grout"


def test_generate_material_rejects_bad_arguments() -> None:
    with pytest.raises(ValueError, match="`family`"):
        generate_material("marble", 64)
    for size in (8, 0, (64,), (64, 64.0), "64", True):
        with pytest.raises(ValueError, match="`size`"):
            generate_material("bricks", size)
    for seed in (-1, 1.5, True, "0", 2**63):
        with pytest.raises(ValueError, match="`seed`"):
            generate_material("bricks", 64, seed=seed)
    with pytest.raises(ValueError, match="`mortar`"):
        generate_material("bricks", 64, mortar="grey")
    with pytest.raises(ValueError, match="`brick_color`"):
        generate_material("bricks", 64, brick_color="purple")
    with pytest.raises(ValueError, match="`columns`"):
        generate_material("bricks", 64, columns=0)
    with pytest.raises(ValueError, match="`generator`"):
        FAMILIES["leather"](64, generator=3)


def test_random_material_is_reproducible_from_its_metadata() -> None:
    families = set()
    for seed in range(12):
        material = random_material(64, seed=seed)
        metadata = material.metadata
        families.add(metadata["family"])
        again = generate_material(metadata["family"], 64, metadata["seed"], **metadata["params"])
        assert torch.equal(material.basecolor, again.basecolor)
        assert torch.equal(material.height, again.height)
        assert metadata["caption"] == caption(metadata["family"], metadata["params"])
    assert len(families) >= 5
    assert torch.equal(random_material(64, seed=5).height, random_material(64, seed=5).height)


@pytest.mark.parametrize("family", list(FAMILIES))
def test_sampled_parameters_are_valid_and_captioned(family) -> None:
    generator = torch.Generator().manual_seed(11)
    for _ in range(3):
        params = sample_params(family, generator)
        assert set(params) <= set(family_defaults(family))
        text = caption(family, params)
        assert isinstance(text, str) and 10 < len(text) < 120 and text == text.lower()
    maps = FAMILIES[family](48, generator, **params)
    assert torch.isfinite(maps["height"]).all()


def test_captions_describe_the_parameters() -> None:
    assert caption("bricks", {"weathering": 0.8}) == "weathered red brick wall in running bond with light grey mortar"
    assert caption("metal_plates") == "brushed steel panels with rivets and rust patches"
    painted = caption("metal_plates", {"paint": "green", "rust": 0.0, "rivets_per_side": 0})
    assert painted == "green painted steel panels with chipped paint"
    assert caption("woven_fabric", {"color": "indigo", "weft_color": "white", "weave": "twill"}) == (
        "indigo and white twill-weave fabric"
    )
    with pytest.raises(ValueError, match="`family`"):
        caption("plastic")


@pytest.mark.parametrize("family", list(FAMILIES))
def test_renders_are_finite_and_not_constant(materials, family) -> None:
    material = materials[family, (64, 64), 0]
    lights = Lights.cat([Lights.from_angles(135.0, 40.0), Lights.point((2.0, -3.0, 6.0))])
    image = render(
        material.basecolor[None],
        material.normal[None],
        material.roughness[None],
        material.metalness[None],
        lights,
        mode="physical",
    )
    assert image.shape == (1, 2, 3, 64, 64)
    assert torch.isfinite(image).all()
    assert image[0, 0].std() > 1e-3 and image[0, 1].std() > 1e-3
