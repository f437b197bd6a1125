"""Tests for chord_pipeline.materials.adjust and `chord adjust`: each correction's values, tiling, neutrality,
recording and re-application from a saved folder, presets, validation, and the command line."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image
from random_materials import random_material

from chord_pipeline.cli import main
from chord_pipeline.materials import Material
from chord_pipeline.materials.adjust import (
    HEIGHT_CURVE_SLOPE_LIMITS,
    METAL_MASK_FILE,
    PROMPT_PRESET_WORDS,
    SURFACE_PRESETS,
    AdjustedMaterial,
    MaterialAdjustments,
    adjust_material,
    height_contrast_curve,
    height_curve_slope,
    load_metal_mask,
    load_source_material,
    parse_adjustment_strings,
    preset_for_prompt,
    reapply_adjustments,
    recorded_adjustments,
    rust_likelihood,
)
from chord_pipeline.physics.color import srgb_to_linear
from chord_pipeline.physics.height import height_to_normal, normal_to_gradients
from chord_pipeline.physics.normals import normal_slopes, scale_normal_slopes, slopes_to_normal
from chord_pipeline.procedural import generate_material

SIZE = 48
# One setting per kind of correction, away from its neutral value.
SINGLE_SETTINGS: list[dict] = [
    {"delighting": 0.8},
    {"brightness": 1.0},
    {"saturation": 1.6},
    {"normal_strength": 2.5},
    {"flip_green": True},
    {"height_contrast": 2.5},
    {"height_contrast": 0.5},
    {"height_scale": 3.0},
    {"roughness_level": -0.2},
    {"roughness_contrast": 2.0},
    {"roughness_range": (0.2, 0.6)},
    {"metalness": "none"},
    {"metalness": "all"},
    {"metalness": "rust_free"},
    {"metal_threshold": 0.4},
    {"ambient_occlusion_strength": 2.0},
    {"ambient_occlusion_strength": 0.0},
    {"preset": "rusty_metal"},
]
TYPICAL = {
    "delighting": 0.6,
    "brightness": 0.3,
    "saturation": 1.2,
    "normal_strength": 1.5,
    "height_contrast": 1.8,
    "height_scale": 1.5,
    "roughness_level": 0.1,
    "roughness_contrast": 1.4,
    "preset": "rusty_metal",
    "metal_threshold": 0.3,
    "ambient_occlusion_strength": 1.5,
}


def ids(settings: dict) -> str:
    return ",".join(f"{key}={value}" for key, value in settings.items())


@pytest.fixture(scope="module")
def tileable() -> Material:
    """Rusty steel plates whose metalness is made soft (0.25 to 0.75), so that every metal setting changes it."""
    plates = generate_material("metal_plates", SIZE, seed=4)
    maps = {**plates.maps, "metalness": 0.25 + 0.5 * plates.metalness}
    return Material(**maps, metadata=plates.metadata, tileable=True)


def test_the_rust_rule_finds_the_rust_of_procedural_plates() -> None:
    plates = generate_material("metal_plates", SIZE, seed=4)
    assert plates.metadata["params"]["rust"] > 0 and 0.05 < float(plates.metalness.mean()) < 0.95
    rust_free = adjust_material(plates, metalness="rust_free").metalness
    assert float((rust_free - plates.metalness).abs().mean()) < 0.02


@pytest.fixture(scope="module")
def smooth() -> Material:
    """A material with a smooth height whose normal is exactly `height_to_normal` of it."""
    return generate_material("rock_ground", SIZE, seed=2)


def rolled(material: Material, shifts: tuple[int, int]) -> Material:
    maps = {name: torch.roll(tensor, shifts, dims=(-2, -1)) for name, tensor in material.maps.items()}
    return Material(
        **maps, normal_convention=material.normal_convention, metadata=material.metadata, tileable=material.tileable
    )


def material_with(size: tuple[int, int], seed: int = 0, tileable: bool = False, **maps: torch.Tensor) -> Material:
    """A `random_material` with some of its maps given."""
    base = random_material(size, seed=seed)
    return Material(**{**base.maps, **maps}, tileable=tileable)


def quantized(material: Material) -> Material:
    """`material` on the codes its saved PNGs hold (16 bits for height and normal, 8 for the others)."""
    maps = {}
    for name, tensor in material.maps.items():
        levels = 65535 if name in ("height", "normal") else 255
        maps[name] = torch.round(tensor * levels) / levels
    return Material(
        **maps, normal_convention=material.normal_convention, metadata=material.metadata, tileable=material.tileable
    )


def unit_length_error(normal: torch.Tensor) -> float:
    return float(((normal * 2 - 1).norm(dim=0) - 1).abs().max())


# ------------------------------------------------------------------------------------------------- neutral


def test_no_settings_return_the_input_maps_bit_for_bit(tileable: Material) -> None:
    result = adjust_material(tileable)
    assert type(result) is Material and result is not tileable
    assert list(result.maps) == list(tileable.maps)
    assert all(torch.equal(result.maps[name], tensor) for name, tensor in tileable.maps.items())
    assert result.metadata == tileable.metadata and result.metadata is not tileable.metadata
    assert "adjustments" not in result.metadata


@pytest.mark.parametrize("name", MaterialAdjustments.field_names())
def test_every_setting_at_its_neutral_value_is_bit_identical(tileable: Material, name: str) -> None:
    neutral = getattr(MaterialAdjustments(), name)
    result = adjust_material(tileable, **{name: neutral})
    assert all(torch.equal(result.maps[key], tensor) for key, tensor in tileable.maps.items())
    # Explicitly neutral values of the preset's fields are neutral too.
    explicit = adjust_material(tileable, roughness_range=(0.0, 1.0), metalness="estimate")
    assert all(torch.equal(explicit.maps[key], tensor) for key, tensor in tileable.maps.items())
    assert MaterialAdjustments(roughness_range=(0, 1), metalness="estimate").is_neutral


@pytest.mark.parametrize("settings", SINGLE_SETTINGS, ids=ids)
def test_each_setting_changes_only_its_maps_and_leaves_the_input_untouched(tileable: Material, settings) -> None:
    before = {name: tensor.clone() for name, tensor in tileable.maps.items()}
    result = adjust_material(tileable, **settings)
    assert isinstance(result, AdjustedMaterial)
    assert all(torch.equal(tileable.maps[name], tensor) for name, tensor in before.items())
    changed = [name for name in tileable.maps if not torch.equal(result.maps[name], tileable.maps[name])]
    assert changed, "the setting changed nothing"
    expected = {
        "delighting": {"basecolor"},
        "brightness": {"basecolor"},
        "saturation": {"basecolor"},
        "normal_strength": {"normal"},
        "flip_green": {"normal"},
        "height_contrast": {"normal", "height"},
        "height_scale": {"normal"},
        "ambient_occlusion_strength": {"ambient_occlusion"},
    }.get(next(iter(settings)), {"roughness", "metalness"})
    assert set(changed) <= expected
    for name in set(tileable.maps) - set(changed):
        assert result.maps[name] is tileable.maps[name]


# ------------------------------------------------------------------------------------------------- tiling


@pytest.mark.parametrize("settings", [*SINGLE_SETTINGS, TYPICAL], ids=ids)
def test_adjusting_commutes_with_a_circular_shift(tileable: Material, settings) -> None:
    shifts = (17, -29)
    shifted_then_adjusted = adjust_material(rolled(tileable, shifts), **settings)
    adjusted_then_shifted = rolled(adjust_material(tileable, **settings), shifts)
    for name, tensor in adjusted_then_shifted.maps.items():
        torch.testing.assert_close(shifted_then_adjusted.maps[name], tensor, atol=1e-5, rtol=0, msg=name)


def test_delighting_does_not_commute_with_a_shift_when_the_material_does_not_tile(tileable: Material) -> None:
    """The shift test can fail: a non-tileable material's blur is mirrored at the borders, not wrapped."""
    flat = Material(**tileable.maps, metadata=tileable.metadata, tileable=False)
    shifts = (17, -29)
    a = adjust_material(rolled(flat, shifts), delighting=1.0).basecolor
    b = torch.roll(adjust_material(flat, delighting=1.0).basecolor, shifts, dims=(-2, -1))
    assert (a - b).abs().max() > 1e-3


@pytest.mark.parametrize("settings", [*SINGLE_SETTINGS, TYPICAL], ids=ids)
def test_a_tileable_material_keeps_tiling(tileable: Material, settings) -> None:
    before = tileable.seam_scores()
    after = adjust_material(tileable, **settings).seam_scores()
    for name, score in after.items():
        assert score <= max(before[name], 1.0) + 0.3, (name, before[name], score)


# ------------------------------------------------------------------------------------------------- base colour


def shaded_material(size: int = 64) -> tuple[Material, torch.Tensor]:
    """A tileable fine texture under a smooth periodic light falloff (linear), and the falloff."""
    g = torch.Generator().manual_seed(0)
    detail = 0.35 + 0.1 * torch.rand(3, size, size, generator=g)
    coords = torch.arange(size) * 2 * torch.pi / size
    falloff = 1.0 + 0.6 * torch.cos(coords)[None, None, :] * torch.ones(1, size, 1)
    linear = (detail * falloff).clamp(0, 1)
    from chord_pipeline.physics.color import linear_to_srgb

    material = material_with((size, size), seed=1, basecolor=linear_to_srgb(linear), tileable=True)
    return material, falloff


def luminance(linear: torch.Tensor) -> torch.Tensor:
    return 0.2126 * linear[0] + 0.7152 * linear[1] + 0.0722 * linear[2]


def test_delighting_removes_the_low_frequency_shading_and_keeps_the_mean() -> None:
    material, _ = shaded_material()
    before = luminance(srgb_to_linear(material.basecolor))
    after = luminance(srgb_to_linear(adjust_material(material, delighting=1.0).basecolor))
    column_profile = lambda image: image.mean(dim=0)  # noqa: E731  (the falloff runs along the columns)
    spread_before = column_profile(before).std()
    spread_after = column_profile(after).std()
    assert spread_after < 0.3 * spread_before
    assert abs(float(after.mean() - before.mean())) < 0.01 * float(before.mean())
    half = luminance(srgb_to_linear(adjust_material(material, delighting=0.5).basecolor))
    assert spread_after < column_profile(half).std() < spread_before


def test_brightness_is_stops_in_linear_light_and_saturation_is_about_luminance() -> None:
    material = material_with((16, 16), seed=3, basecolor=torch.rand(3, 16, 16) * 0.5)
    linear = srgb_to_linear(material.basecolor)
    brighter = srgb_to_linear(adjust_material(material, brightness=1.0).basecolor)
    torch.testing.assert_close(brighter, (2 * linear).clamp(0, 1), atol=1e-5, rtol=1e-4)
    darker = srgb_to_linear(adjust_material(material, brightness=-2.0).basecolor)
    torch.testing.assert_close(darker, linear / 4, atol=1e-5, rtol=1e-4)
    grey = srgb_to_linear(adjust_material(material, saturation=0.0).basecolor)
    torch.testing.assert_close(grey, luminance(linear).expand(3, -1, -1), atol=1e-5, rtol=1e-4)
    vivid = srgb_to_linear(adjust_material(material, saturation=1.5).basecolor)
    unclipped = ((vivid > 1e-4) & (vivid < 1 - 1e-4)).all(dim=0)
    expected = luminance(linear) + 1.5 * (linear - luminance(linear))
    torch.testing.assert_close(vivid[:, unclipped], expected[:, unclipped], atol=1e-5, rtol=1e-4)


# ------------------------------------------------------------------------------------------------- normal, height


def test_the_slope_functions_follow_the_librarys_frame(smooth: Material) -> None:
    p, q = normal_slopes(smooth.normal)
    reference_p, reference_q = normal_to_gradients(smooth.normal[None], min_normal_z=1e-6)
    torch.testing.assert_close(p, reference_p[0], atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(q, reference_q[0], atol=1e-5, rtol=1e-5)
    # height_to_normal's slopes are forward differences times its strength.
    strength = smooth.metadata["normal_strength"]
    torch.testing.assert_close(
        p, strength * (torch.roll(smooth.height, -1, dims=-1) - smooth.height), atol=1e-4, rtol=1e-3
    )
    torch.testing.assert_close(slopes_to_normal(p, q), smooth.normal, atol=1e-5, rtol=0)
    opengl = smooth.with_normal_convention("opengl").normal
    p_gl, q_gl = normal_slopes(opengl, "opengl")
    torch.testing.assert_close((p_gl, q_gl), (p, q), atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(slopes_to_normal(p, q, "opengl"), opengl, atol=1e-5, rtol=0)
    twice = scale_normal_slopes(smooth.normal, 2.0)
    torch.testing.assert_close(normal_slopes(twice), (2 * p, 2 * q), atol=1e-4, rtol=1e-4)


@pytest.mark.parametrize("settings", [{"normal_strength": 2.5}, {"height_scale": 3.0}, {"normal_strength": 0.5}])
def test_normal_strength_and_height_scale_scale_the_slopes(smooth: Material, settings) -> None:
    factor = next(iter(settings.values()))
    result = adjust_material(smooth, **settings)
    p, q = normal_slopes(smooth.normal)
    p_new, q_new = normal_slopes(result.normal)
    torch.testing.assert_close(p_new, factor * p, atol=1e-4, rtol=1e-4)
    torch.testing.assert_close(q_new, factor * q, atol=1e-4, rtol=1e-4)
    assert unit_length_error(result.normal) < 1e-5
    if "height_scale" in settings:
        assert result.metadata["height_scale"] == pytest.approx(factor)
        assert torch.equal(result.height, smooth.height)
    flat = adjust_material(smooth, normal_strength=0.0).normal
    torch.testing.assert_close(flat, torch.tensor([0.5, 0.5, 1.0]).view(3, 1, 1).expand_as(flat), atol=1e-6, rtol=0)


def test_height_scale_multiplies_a_recorded_scale(smooth: Material) -> None:
    scaled = Material(**smooth.maps, metadata={**smooth.metadata, "height_scale": 0.02}, tileable=True)
    assert adjust_material(scaled, height_scale=4.0).metadata["height_scale"] == pytest.approx(0.08)
    assert "height_scale" not in smooth.metadata


def test_height_contrast_curve_is_a_monotonic_s_curve_fixing_0_half_and_1() -> None:
    h = torch.linspace(0, 1, 1001)
    for contrast in (0.3, 1.0, 2.0, 5.0):
        f = height_contrast_curve(h, contrast)
        assert float(f[0]) == 0.0 and float(f[-1]) == 1.0 and float(f[500]) == pytest.approx(0.5, abs=1e-6)
        assert (f[1:] >= f[:-1]).all()
        torch.testing.assert_close(f.flip(0), 1 - f, atol=1e-6, rtol=0)
    assert height_contrast_curve(torch.tensor([0.25]), 2.0).item() == pytest.approx(0.0625 / (0.0625 + 0.5625))
    # Its slope is the analytic derivative (checked against finite differences of the curve), clamped.
    x = torch.linspace(0.05, 0.95, 91, dtype=torch.float64)
    for contrast in (0.5, 2.5):
        numeric = (height_contrast_curve(x + 1e-6, contrast) - height_contrast_curve(x - 1e-6, contrast)) / 2e-6
        slope = height_curve_slope(x, contrast)
        inside = (numeric > HEIGHT_CURVE_SLOPE_LIMITS[0]) & (numeric < HEIGHT_CURVE_SLOPE_LIMITS[1])
        torch.testing.assert_close(slope[inside], numeric[inside], atol=1e-5, rtol=1e-5)
        assert slope.min() >= HEIGHT_CURVE_SLOPE_LIMITS[0] and slope.max() <= HEIGHT_CURVE_SLOPE_LIMITS[1]
    assert height_curve_slope(torch.tensor([0.0, 1.0]), 3.0).tolist() == [HEIGHT_CURVE_SLOPE_LIMITS[0]] * 2


@pytest.mark.parametrize("contrast", [0.5, 2.5])
def test_height_contrast_keeps_the_normal_consistent_with_the_new_height(smooth: Material, contrast: float) -> None:
    result = adjust_material(smooth, height_contrast=contrast)
    torch.testing.assert_close(result.height, height_contrast_curve(smooth.height, contrast))
    # The chain rule, per pixel: the slopes are f'(h) times the old ones.
    derivative = height_curve_slope(smooth.height, contrast)
    p, q = normal_slopes(smooth.normal)
    p_new, q_new = normal_slopes(result.normal)
    torch.testing.assert_close(p_new, derivative * p, atol=1e-4, rtol=1e-4)
    torch.testing.assert_close(q_new, derivative * q, atol=1e-4, rtol=1e-4)
    assert unit_length_error(result.normal) < 1e-5
    # So the normal is closer to the normal of the new height than the unadjusted one is.
    target = normal_slopes(height_to_normal(result.height[None], smooth.metadata["normal_strength"])[0])

    def error(normal: torch.Tensor) -> float:
        slopes = normal_slopes(normal)
        return float(sum((s - t).abs().mean() for s, t in zip(slopes, target, strict=True)))

    assert error(result.normal) < 0.85 * error(smooth.normal)


def test_flip_green_flips_only_the_green_channel(smooth: Material) -> None:
    result = adjust_material(smooth, flip_green=True)
    assert result.normal_convention == smooth.normal_convention
    assert torch.equal(result.normal[1], 1 - smooth.normal[1])
    assert torch.equal(result.normal[0], smooth.normal[0]) and torch.equal(result.normal[2], smooth.normal[2])


# ------------------------------------------------------------------------------------------------- roughness, AO


def test_roughness_level_contrast_and_range() -> None:
    values = torch.tensor([0.0, 0.25, 0.5, 0.75, 1.0]).view(1, 1, 5)
    material = material_with((1, 5), roughness=values)
    level = adjust_material(material, roughness_level=0.3).roughness.flatten().tolist()
    assert level == pytest.approx([0.3, 0.55, 0.8, 1.0, 1.0])
    contrast = adjust_material(material, roughness_contrast=2.0).roughness.flatten().tolist()
    assert contrast == pytest.approx([0.0, 0.0, 0.5, 1.0, 1.0])
    ranged = adjust_material(material, roughness_range=(0.2, 0.6)).roughness.flatten().tolist()
    assert ranged == pytest.approx([0.2, 0.3, 0.4, 0.5, 0.6])
    together = adjust_material(material, roughness_level=-0.1, roughness_contrast=0.5, roughness_range=(0.1, 0.5))
    expected = [0.1 + 0.4 * (0.5 + 0.5 * (r - 0.5) - 0.1) for r in (0.0, 0.25, 0.5, 0.75, 1.0)]
    assert together.roughness.flatten().tolist() == pytest.approx(expected)


def test_ambient_occlusion_strength_is_an_exponent(tileable: Material) -> None:
    torch.testing.assert_close(
        adjust_material(tileable, ambient_occlusion_strength=2.0).ambient_occlusion, tileable.ambient_occlusion**2
    )
    assert torch.equal(
        adjust_material(tileable, ambient_occlusion_strength=0.0).ambient_occlusion,
        torch.ones_like(tileable.ambient_occlusion),
    )
    no_ao = random_material((8, 8), ambient_occlusion=False)
    assert adjust_material(no_ao, ambient_occlusion_strength=2.0).ambient_occlusion is None


# ------------------------------------------------------------------------------------------------- metalness

RUST = (0.45, 0.2, 0.08)
STEEL = (0.6, 0.6, 0.62)


def two_colour_material(left: tuple, right: tuple, metalness: tuple = (0.2, 0.8)) -> Material:
    """A 4x8 material: `left` colour and metalness in columns 0-3, `right` in 4-7."""
    basecolor = torch.cat(
        [torch.tensor(left).view(3, 1, 1).expand(3, 4, 4), torch.tensor(right).view(3, 1, 1).expand(3, 4, 4)], dim=-1
    )
    metal = torch.cat([torch.full((1, 4, 4), metalness[0]), torch.full((1, 4, 4), metalness[1])], dim=-1)
    return material_with((4, 8), basecolor=basecolor.contiguous(), metalness=metal)


def test_rust_likelihood_tells_rust_from_metals_and_other_colours() -> None:
    colours = {
        "rust": (RUST, 1.0),
        "dark rust": ((0.3, 0.12, 0.05), 1.0),
        "orange rust": ((0.6, 0.33, 0.12), 1.0),
        "steel": (STEEL, 0.0),
        "gold": ((1.0, 0.78, 0.34), 0.0),
        "polished copper": ((0.96, 0.64, 0.54), 0.0),
        "blue paint": ((0.1, 0.2, 0.6), 0.0),
        "green": ((0.2, 0.5, 0.2), 0.0),
        "black": ((0.02, 0.01, 0.0), 0.0),
    }
    pixels = torch.tensor([colour for colour, _ in colours.values()]).T.reshape(3, 1, -1)
    likelihood = rust_likelihood(pixels).flatten().tolist()
    assert likelihood == pytest.approx([expected for _, expected in colours.values()], abs=1e-6), dict(
        zip(colours, likelihood, strict=True)
    )


def test_metalness_modes_threshold_and_rust() -> None:
    material = two_colour_material(RUST, STEEL)
    assert torch.equal(adjust_material(material, metalness="none").metalness, torch.zeros(1, 4, 8))
    assert torch.equal(adjust_material(material, metalness="all").metalness, torch.ones(1, 4, 8))
    rust_free = adjust_material(material, metalness="rust_free").metalness
    assert rust_free[..., :4].max() == 0.0 and rust_free[..., 4:].min() == 1.0
    thresholded = adjust_material(material, metal_threshold=0.5).metalness
    assert thresholded[..., :4].max() == 0.0 and thresholded[..., 4:].min() == 1.0
    # With rust_free, the threshold restricts the metal to where the estimate says so.
    steel_both = two_colour_material(STEEL, STEEL)
    evidence = adjust_material(steel_both, metalness="rust_free", metal_threshold=0.5).metalness
    assert evidence[..., :4].max() == 0.0 and evidence[..., 4:].min() == 1.0
    # Near the threshold the step is a narrow smoothstep, not a jump.
    near = two_colour_material(STEEL, STEEL, metalness=(0.49, 0.51))
    stepped = adjust_material(near, metal_threshold=0.5).metalness
    assert 0.3 < float(stepped[0, 0, 0]) < 0.5 < float(stepped[0, 0, -1]) < 0.7


@pytest.mark.parametrize("kind", ["tensor", "hw_tensor", "numpy_uint8", "pil"])
def test_a_painted_metal_mask_makes_metal_where_painted(kind: str) -> None:
    material = two_colour_material(RUST, STEEL, metalness=(0.2, 0.2))
    paint = torch.zeros(4, 8)
    paint[:2] = 1.0
    paint[2, :] = 0.5
    mask = {
        "tensor": paint[None],
        "hw_tensor": paint,
        "numpy_uint8": (paint.numpy() * 255).round().astype(np.uint8),
        "pil": Image.fromarray((paint.numpy() * 255).round().astype(np.uint8)),
    }[kind]
    result = adjust_material(material, metal_mask=mask).metalness[0]
    assert result[:2].min() == pytest.approx(1.0)
    assert result[2].tolist() == pytest.approx([0.2 + 0.5 * 0.8] * 8, abs=0.003)
    assert result[3].tolist() == pytest.approx([0.2] * 8)
    assert adjust_material(material, metal_mask=mask).metadata["adjustments"] == {"metal_mask": METAL_MASK_FILE}


def test_a_metal_mask_of_another_size_is_refused() -> None:
    material = two_colour_material(RUST, STEEL)
    with pytest.raises(ValueError, match="`metal_mask` must be the material's size 8x4"):
        adjust_material(material, metal_mask=torch.zeros(1, 8, 4))
    with pytest.raises(ValueError, match="`metal_mask`"):
        adjust_material(material, metal_mask=torch.full((1, 4, 8), 2.0))
    with pytest.raises(ValueError, match="`metal_mask`"):
        adjust_material(material, metal_mask="mask.png")


# ------------------------------------------------------------------------------------------------- presets


def test_presets_set_the_roughness_range_and_metal_hint_and_explicit_settings_win() -> None:
    required = {
        "polished_stone",
        "glazed_ceramic",
        "varnished_wood",
        "paint",
        "plastic",
        "leather",
        "fabric",
        "concrete",
        "rough_stone",
        "polished_metal",
        "rusty_metal",
    }
    assert required <= set(SURFACE_PRESETS)
    for preset in SURFACE_PRESETS.values():
        assert preset.label and set(preset.settings) <= set(MaterialAdjustments.field_names())
        MaterialAdjustments(**preset.settings)  # valid values
    material = two_colour_material(RUST, STEEL)
    stone = adjust_material(material, preset="polished_stone")
    low, high = SURFACE_PRESETS["polished_stone"].settings["roughness_range"]
    assert low <= float(stone.roughness.min()) and float(stone.roughness.max()) <= high
    assert stone.metalness.max() == 0.0
    metal = adjust_material(material, preset="rusty_metal")
    assert metal.metalness[..., :4].max() == 0.0 and metal.metalness[..., 4:].min() == 1.0
    assert adjust_material(material, preset="polished_metal").metalness.min() == 1.0
    # Explicit settings override the preset's, neutral values included.
    explicit = adjust_material(material, preset="polished_stone", roughness_range=(0.0, 1.0), metalness="estimate")
    assert torch.equal(explicit.roughness, material.roughness) and torch.equal(explicit.metalness, material.metalness)
    assert "adjustments" not in explicit.metadata  # nothing changed, nothing recorded
    assert MaterialAdjustments(preset="polished_stone", metalness="estimate").to_dict() == {
        "preset": "polished_stone",
        "metalness": "estimate",
    }
    resolved = MaterialAdjustments(preset="fabric", roughness_range=(0.1, 0.2)).resolved()
    assert resolved.roughness_range == (0.1, 0.2) and resolved.metalness == "none" and resolved.preset is None


@pytest.mark.parametrize(
    ("prompt", "expected"),
    [
        ("rusty iron plates", "rusty_metal"),
        ("glazed tiles", "glazed_ceramic"),
        ("oak planks varnished", "varnished_wood"),
        ("Polished MARBLE floor", "polished_stone"),
        ("painted metal door", "paint"),
        ("wooden planks", "raw_wood"),
        ("rustic wood", "raw_wood"),  # "rustic" is not "rust": whole words only
        ("woven-fabric", "fabric"),
        ("old bricks", "rough_stone"),
        ("brushed steel", "bare_metal"),
        ("chrome panels", "polished_metal"),
        ("a trusty sunset", None),
        ("", None),
    ],
)
def test_prompt_words_pick_a_preset(prompt: str, expected: str | None) -> None:
    assert preset_for_prompt(prompt) == expected


def test_every_prompt_word_names_a_preset() -> None:
    assert {preset for preset, _ in PROMPT_PRESET_WORDS} <= set(SURFACE_PRESETS)
    with pytest.raises(ValueError, match="`prompt`"):
        preset_for_prompt(None)  # type: ignore[arg-type]


# ------------------------------------------------------------------------------------------------- validation


@pytest.mark.parametrize(
    ("settings", "field"),
    [
        ({"delighting": 1.5}, "delighting"),
        ({"brightness": -4}, "brightness"),
        ({"saturation": float("nan")}, "saturation"),
        ({"normal_strength": -1}, "normal_strength"),
        ({"flip_green": 1}, "flip_green"),
        ({"height_contrast": 0}, "height_contrast"),
        ({"height_scale": -2}, "height_scale"),
        ({"roughness_level": 2}, "roughness_level"),
        ({"roughness_contrast": 5}, "roughness_contrast"),
        ({"roughness_range": (0.6, 0.2)}, "roughness_range"),
        ({"roughness_range": (0.1, 1.2)}, "roughness_range"),
        ({"roughness_range": 0.5}, "roughness_range"),
        ({"metalness": "some"}, "metalness"),
        ({"metal_threshold": 1.5}, "metal_threshold"),
        ({"metalness": "none", "metal_threshold": 0.5}, "metal_threshold"),
        ({"ambient_occlusion_strength": True}, "ambient_occlusion_strength"),
        ({"preset": "glass"}, "preset"),
    ],
)
def test_bad_values_are_rejected_naming_the_field(settings: dict, field: str) -> None:
    with pytest.raises(ValueError, match=f"`{field}`"):
        MaterialAdjustments(**settings)
    with pytest.raises(ValueError, match=f"`{field}`"):
        adjust_material(random_material((4, 4)), **settings)


def test_unknown_settings_are_rejected_with_the_known_ones() -> None:
    with pytest.raises(ValueError, match=r"unknown adjustment settings \['roughnes'\]; known settings: .*roughness"):
        MaterialAdjustments.from_dict({"roughnes": 0.5})
    with pytest.raises(ValueError, match="unknown adjustment settings"):
        adjust_material(random_material((4, 4)), glossiness=0.5)
    with pytest.raises(ValueError, match="unknown adjustment settings"):
        MaterialAdjustments.from_strings(["glossiness=0.5"])
    with pytest.raises(ValueError, match="`metal_mask` is an image"):
        MaterialAdjustments.from_dict({"metal_mask": "metal_mask.png"})


def test_strings_and_dicts_round_trip() -> None:
    strings = [
        "roughness_range=0.2,0.6",
        "flip_green=yes",
        "metalness=none",
        "preset=paint",
        "normal_strength=2",
        "metal_threshold=none",
        "brightness=0.5",
        "brightness=default",
    ]
    adjustments = MaterialAdjustments.from_strings(strings)
    assert adjustments == MaterialAdjustments(
        roughness_range=(0.2, 0.6), flip_green=True, metalness="none", preset="paint", normal_strength=2.0
    )
    recorded = adjustments.to_dict()
    assert recorded == {
        "preset": "paint",
        "normal_strength": 2.0,
        "flip_green": True,
        "roughness_range": [0.2, 0.6],
        "metalness": "none",
    }
    assert MaterialAdjustments.from_dict(json.loads(json.dumps(recorded))) == adjustments
    assert MaterialAdjustments().to_dict() == {}
    bad_strings = {
        "flip_green": "flip_green=maybe",
        "brightness": "brightness=lots",
        "roughness_range": "roughness_range=0.5",
    }
    for field, bad in bad_strings.items():
        with pytest.raises(ValueError, match=f"`{field}`"):
            parse_adjustment_strings([bad])
    with pytest.raises(ValueError, match="key=value"):
        parse_adjustment_strings(["brightness"])


# ------------------------------------------------------------------------------------------------- on disk


def assert_saved_equal(folder_maps: dict, reapplied: dict, gain: float = 0.0) -> None:
    """Equal up to the rounding of the saved file of each map, plus `gain` times that of the source's (0 when the
    source was already on the saved codes; else the settings' largest amplification of a source error)."""
    assert list(folder_maps) == list(reapplied)
    for name, tensor in folder_maps.items():
        step = 1 / 65535 if name in ("height", "normal") else 1 / 255
        error = float((tensor - reapplied[name]).abs().max())
        assert error <= (1 + gain) * 0.5 * step + 1e-6, (name, error)


def test_adjustments_are_recorded_saved_with_the_source_and_reapplied(tmp_path: Path, tileable: Material) -> None:
    source = quantized(tileable)
    adjusted = adjust_material(source, MaterialAdjustments(**TYPICAL))
    assert adjusted.metadata["adjustments"] == MaterialAdjustments(**TYPICAL).to_dict()
    assert adjusted.source is not None and torch.equal(adjusted.source.basecolor, source.basecolor)
    folder = adjusted.save(tmp_path / "mat")
    sidecar = json.loads((folder / "material.json").read_text())
    assert sidecar["metadata"]["adjustments"] == adjusted.metadata["adjustments"]
    assert sidecar["height_map"]["scale"] == pytest.approx(1.5)
    source_sidecar = json.loads((folder / "source" / "material.json").read_text())
    assert "adjustments" not in source_sidecar["metadata"] and source_sidecar["height_map"]["scale"] is None
    assert source_sidecar["metadata"] == source.metadata

    loaded = Material.load(folder)  # the folder's own maps are the adjusted ones
    assert_saved_equal(loaded.maps, adjusted.maps)
    assert loaded.metadata == adjusted.metadata
    unadjusted = load_source_material(folder)
    assert all(torch.equal(unadjusted.maps[name], tensor) for name, tensor in source.maps.items())
    assert recorded_adjustments(folder) == adjusted.metadata["adjustments"]
    again = reapply_adjustments(folder)
    assert_saved_equal(loaded.maps, again.maps)
    assert again.metadata == loaded.metadata


def test_a_metal_mask_is_saved_with_the_source_and_reapplied(tmp_path: Path) -> None:
    material = quantized(two_colour_material(RUST, STEEL, metalness=(0.2, 0.2)))
    paint = torch.zeros(1, 4, 8)
    paint[..., :, :3] = 1.0
    folder = adjust_material(material, metal_mask=paint, roughness_level=0.1).save(tmp_path / "masked")
    assert (folder / "source" / METAL_MASK_FILE).is_file()
    reapplied = reapply_adjustments(folder)
    assert_saved_equal(Material.load(folder).maps, reapplied.maps)
    assert reapplied.metalness[..., :3].min() == 1.0 and reapplied.metalness[..., 3:].max() == pytest.approx(0.2)


def test_saving_over_itself_with_the_same_source_copies_the_source_files(
    tmp_path: Path, tileable: Material, monkeypatch: pytest.MonkeyPatch
) -> None:
    """What each move of the app's adjust panel does: the source is unchanged, so its files are not encoded again;
    a new source or a new mask is."""
    import chord_pipeline.materials.folder as folder_module

    source = quantized(tileable)
    paint = torch.zeros(1, SIZE, SIZE)
    paint[..., : SIZE // 2] = 1.0
    folder = adjust_material(source, metal_mask=paint, roughness_level=0.1).save(tmp_path / "mat")
    written = {path.name: path.read_bytes() for path in (folder / "source").iterdir()}
    encoded: list[Path] = []
    real_save_image = folder_module.save_image

    def recording_save_image(path, *args, **kwargs):
        encoded.append(Path(path))
        return real_save_image(path, *args, **kwargs)

    monkeypatch.setattr(folder_module, "save_image", recording_save_image)
    adjusted = adjust_material(load_source_material(folder), metal_mask=paint, roughness_level=0.9)
    adjusted.save(folder, overwrite=True)
    assert all(path.parent.name != "source" for path in encoded) and len(encoded) == len(adjusted.maps)
    assert {path.name: path.read_bytes() for path in (folder / "source").iterdir()} == written
    assert_saved_equal(Material.load(folder).maps, adjusted.maps)  # the folder's own maps are the new ones
    assert_saved_equal(Material.load(folder).maps, reapply_adjustments(folder).maps)

    # A source with other values, or another mask, is written anew.
    for changed_source, changed_paint in (
        (quantized(adjust_material(source, brightness=0.5)), paint),
        (source, 1 - paint),
    ):
        encoded.clear()
        adjust_material(changed_source, metal_mask=changed_paint, roughness_level=0.9).save(folder, overwrite=True)
        assert sum(path.parent.name == "source" for path in encoded) == len(changed_source.maps) + 1
        assert torch.equal(load_source_material(folder).basecolor, changed_source.basecolor)
        assert torch.equal(load_metal_mask(folder), changed_paint)


def test_an_opengl_save_of_an_adjusted_material_reapplies_in_opengl(tmp_path: Path, tileable: Material) -> None:
    adjusted = adjust_material(quantized(tileable), normal_strength=2.0).with_normal_convention("opengl")
    folder = adjusted.save(tmp_path / "gl")
    reapplied = reapply_adjustments(folder)
    assert reapplied.normal_convention == "opengl"
    assert_saved_equal(Material.load(folder).maps, reapplied.maps)


def test_a_material_without_adjustments_is_saved_byte_identically(tmp_path: Path, tileable: Material) -> None:
    plain = tileable.save(tmp_path / "plain")
    neutral = adjust_material(tileable, brightness=0.0).save(tmp_path / "neutral")
    names = sorted(os.listdir(plain))
    assert names == sorted(os.listdir(neutral)) and "source" not in names
    for name in names:
        assert (plain / name).read_bytes() == (neutral / name).read_bytes(), name
    assert reapply_adjustments(plain).maps.keys() == Material.load(plain).maps.keys()
    assert recorded_adjustments(plain) == {}


def test_the_source_is_written_in_every_saved_format(tmp_path: Path, tileable: Material) -> None:
    folder = adjust_material(tileable, brightness=0.5).save(tmp_path / "both", formats=("png", "exr"))
    maps = sorted(path.name for path in folder.iterdir() if path.name != "source")
    assert sorted(path.name for path in (folder / "source").iterdir()) == maps
    exr = Material.load(folder / "source", file_format="exr")
    torch.testing.assert_close(exr.basecolor, tileable.basecolor, atol=1e-5, rtol=0)


def test_a_copy_without_its_source_keeps_its_maps_as_they_are(tmp_path: Path, tileable: Material) -> None:
    """Recorded adjustments without a source/ were baked into the maps: re-applying must not stack them."""
    folder = adjust_material(quantized(tileable), roughness_level=0.2).save(tmp_path / "first")
    copy = Material.load(folder).save(tmp_path / "copy")
    assert not (copy / "source").exists() and Material.load(copy).metadata["adjustments"] == {"roughness_level": 0.2}
    assert recorded_adjustments(copy) == {}
    assert all(torch.equal(t, Material.load(copy).maps[n]) for n, t in reapply_adjustments(copy).maps.items())
    assert main(["adjust", str(copy), "--adjust", "normal_strength=2", "--quiet"]) == 0
    again = Material.load(copy)
    assert again.metadata["adjustments"] == {"normal_strength": 2.0}
    assert again.metadata["baked_adjustments"] == [{"roughness_level": 0.2}]
    assert torch.equal(again.roughness, Material.load(folder).roughness)


def test_adjusting_an_adjusted_material_bakes_the_first_adjustments(tmp_path: Path, tileable: Material) -> None:
    first = adjust_material(tileable, roughness_level=0.1)
    second = adjust_material(first, normal_strength=2.0)
    assert second.metadata["adjustments"] == {"normal_strength": 2.0}
    assert second.metadata["baked_adjustments"] == [{"roughness_level": 0.1}]
    assert "adjustments" not in second.source.metadata
    assert torch.equal(second.source.roughness, first.roughness)


# ------------------------------------------------------------------------------------------------- chord adjust


@pytest.fixture
def saved(tmp_path: Path) -> tuple[Path, Material]:
    material = quantized(generate_material("metal_plates", 32, seed=1))
    return material.save(tmp_path / "plates"), material


def leftovers(folder: Path) -> list[str]:
    return sorted(name for name in os.listdir(folder.parent) if name.startswith("."))


def test_chord_adjust_applies_to_the_source_and_merges_with_the_recorded_settings(saved, capsys) -> None:
    folder, source = saved
    (folder / "notes.txt").write_text("kept")
    assert main(["adjust", str(folder), "--adjust", "roughness_level=0.2"]) == 0
    out, err = capsys.readouterr()
    assert "roughness_level" in out and "notes.txt" in err
    first = Material.load(folder)
    torch.testing.assert_close(first.roughness, (source.roughness + 0.2).clamp(0, 1), atol=0.5 / 255 + 1e-6, rtol=0)
    assert (folder / "source" / "material.json").is_file() and (folder / "notes.txt").read_text() == "kept"
    assert recorded_adjustments(folder) == {"roughness_level": 0.2}

    # A second run re-applies to the source: the roughness offset is not stacked.
    assert main(["adjust", str(folder), "--adjust", "normal_strength=2", "--quiet"]) == 0
    second = Material.load(folder)
    assert recorded_adjustments(folder) == {"roughness_level": 0.2, "normal_strength": 2.0}
    assert torch.equal(second.roughness, first.roughness)
    p, q = normal_slopes(source.normal)
    torch.testing.assert_close(normal_slopes(second.normal), (2 * p, 2 * q), atol=2e-3, rtol=1e-3)
    assert all(torch.equal(t, source.maps[n]) for n, t in load_source_material(folder).maps.items())
    assert_saved_equal(second.maps, reapply_adjustments(folder).maps)

    # A preset and a settings file; `KEY=default` undoes one setting.
    settings = folder.parent / "settings.json"
    settings.write_text(json.dumps({"saturation": 0.5, "roughness_level": 0.0}))
    arguments = ["--settings", str(settings), "--preset", "rusty_metal", "--adjust", "normal_strength=default"]
    assert main(["adjust", str(folder), *arguments, "--quiet"]) == 0
    assert recorded_adjustments(folder) == {"preset": "rusty_metal", "saturation": 0.5}
    third = Material.load(folder)
    low, high = SURFACE_PRESETS["rusty_metal"].settings["roughness_range"]
    assert low - 1e-6 <= float(third.roughness.min()) and float(third.roughness.max()) <= high + 1e-6

    # --reset with nothing else: back to the unadjusted maps, no source/ and no recorded adjustments.
    assert main(["adjust", str(folder), "--reset", "--quiet"]) == 0
    reset = Material.load(folder)
    assert all(torch.equal(reset.maps[name], tensor) for name, tensor in source.maps.items())
    assert not (folder / "source").exists() and "adjustments" not in reset.metadata
    assert (folder / "notes.txt").is_file()
    assert leftovers(folder) == []


def test_chord_adjust_out_writes_a_new_folder_and_leaves_the_original(saved, tmp_path: Path) -> None:
    folder, source = saved
    before = {name: (folder / name).read_bytes() for name in os.listdir(folder)}
    out = tmp_path / "adjusted"
    assert main(["adjust", str(folder), "--adjust", "metalness=none", "--out", str(out), "--quiet"]) == 0
    assert {name: (folder / name).read_bytes() for name in os.listdir(folder)} == before
    assert Material.load(out).metalness.max() == 0.0 and (out / "source").is_dir()
    assert main(["adjust", str(folder), "--adjust", "metalness=all", "--out", str(out), "--quiet"]) == 2
    assert main(["adjust", str(folder), "--adjust", "metalness=all", "--out", str(out), "--overwrite"]) == 0
    assert Material.load(out).metalness.min() == 1.0
    # Another material's material.json as the settings file: its recorded adjustments.
    assert main(["adjust", str(folder), "--settings", str(out / "material.json"), "--quiet"]) == 0
    assert recorded_adjustments(folder) == {"metalness": "all"}


@pytest.mark.parametrize(
    ("arguments", "message"),
    [
        (["--adjust", "glossiness=0.5"], "--adjust: unknown adjustment settings ['glossiness']; known settings"),
        (["--adjust", "roughness_level=3"], "--adjust: `roughness_level` must be"),
        (["--adjust", "normal_strength"], "--adjust: an adjustment must be written key=value"),
        (["--preset", "glass"], "--preset must be one of"),
        (["--adjust", "metalness=none", "--adjust", "metal_threshold=0.5"], "`metal_threshold` has no effect"),
    ],
)
def test_chord_adjust_usage_errors_name_the_argument(saved, capsys, arguments: list, message: str) -> None:
    folder, _ = saved
    before = (folder / "material.json").read_bytes()
    assert main(["adjust", str(folder), *arguments]) == 2
    assert message in capsys.readouterr().err
    assert (folder / "material.json").read_bytes() == before and not (folder / "source").exists()


def test_chord_adjust_refuses_what_is_not_a_material_folder(tmp_path: Path, saved, capsys) -> None:
    assert main(["adjust", str(tmp_path / "nowhere")]) == 2
    assert "is not a material folder" in capsys.readouterr().err
    folder, _ = saved
    bad = tmp_path / "bad.json"
    bad.write_text("[1, 2]")
    assert main(["adjust", str(folder), "--settings", str(bad)]) == 2
    assert "--settings" in capsys.readouterr().err
    mask = tmp_path / "mask.png"
    Image.fromarray(np.zeros((5, 5), dtype=np.uint8)).save(mask)
    assert main(["adjust", str(folder), "--metal-mask", str(mask)]) == 2
    assert "--metal-mask" in capsys.readouterr().err


def test_chord_adjust_with_a_painted_mask(saved, tmp_path: Path) -> None:
    folder, source = saved
    paint = np.zeros((32, 32), dtype=np.uint8)
    paint[:, :10] = 255
    Image.fromarray(paint).save(tmp_path / "mask.png")
    assert main(["adjust", str(folder), "--metal-mask", str(tmp_path / "mask.png"), "--quiet"]) == 0
    assert Material.load(folder).metalness[..., :10].min() == 1.0
    # Kept on later runs, dropped by --reset.
    assert main(["adjust", str(folder), "--adjust", "roughness_level=0.1", "--quiet"]) == 0
    assert Material.load(folder).metalness[..., :10].min() == 1.0
    assert main(["adjust", str(folder), "--reset", "--quiet"]) == 0
    assert torch.equal(Material.load(folder).metalness, source.metalness)


# ------------------------------------------------------------------------------------------------- chord estimate


def test_chord_estimate_adjust_corrects_each_material(tmp_path: Path) -> None:
    image = tmp_path / "a.png"
    pixels = np.random.default_rng(0).integers(0, 256, (40, 40, 3), dtype=np.uint8)
    Image.fromarray(pixels).save(image)
    settings = tmp_path / "settings.json"
    settings.write_text(json.dumps({"roughness_range": [0.1, 0.3]}))
    common = ["estimate", str(image), "--estimator", "classic", "--resolution", "0", "--quiet"]
    assert main([*common, "--out", str(tmp_path / "plain")]) == 0
    arguments = ["--adjust", "metalness=all", "--adjust", "normal_strength=2", "--adjust-settings", str(settings)]
    assert main([*common, "--out", str(tmp_path / "out"), *arguments]) == 0
    folder = tmp_path / "out" / "a"
    material = Material.load(folder)
    expected = {"normal_strength": 2.0, "roughness_range": [0.1, 0.3], "metalness": "all"}
    assert material.metadata["adjustments"] == expected
    assert material.metalness.min() == 1.0
    assert 0.1 - 1e-6 <= float(material.roughness.min()) and float(material.roughness.max()) <= 0.3 + 1e-6
    # The source is the plain estimate.
    plain = Material.load(tmp_path / "plain" / "a")
    assert all(torch.equal(load_source_material(folder).maps[n], t) for n, t in plain.maps.items())
    assert_saved_equal(material.maps, reapply_adjustments(folder).maps, gain=3.0)


def test_chord_estimate_rejects_bad_adjustments_before_loading_a_model(tmp_path: Path, capsys) -> None:
    image = tmp_path / "a.png"
    Image.fromarray(np.zeros((16, 16, 3), dtype=np.uint8)).save(image)
    arguments = ["estimate", str(image), "--out", str(tmp_path / "out"), "--estimator", "classic"]
    assert main([*arguments, "--adjust", "brightness=9"]) == 2
    assert "--adjust: `brightness` must be" in capsys.readouterr().err
    assert main([*arguments, "--adjust-settings", str(tmp_path / "missing.json")]) == 2
    assert "--adjust-settings" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()
