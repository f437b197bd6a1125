import math

import pytest
import torch

from chord_pipeline import seam_score, tile_preview
from chord_pipeline.examples import example_maps
from chord_pipeline.materials.preview import inner_seam_score, relit_tiling
from chord_pipeline.physics.color import srgb_to_linear
from chord_pipeline.physics.lighting import Lights
from chord_pipeline.physics.render import relight
from chord_pipeline.procedural import generate_material


def _grid(height: int, width: int) -> tuple[torch.Tensor, torch.Tensor]:
    rows = torch.arange(height, dtype=torch.float32)[:, None].expand(height, width)
    cols = torch.arange(width, dtype=torch.float32)[None, :].expand(height, width)
    return rows, cols


def test_seam_score_separates_periodic_from_non_periodic_maps() -> None:
    rows, cols = _grid(48, 64)
    periodic = torch.sin(2 * math.pi * 3 * cols / 64) + torch.cos(2 * math.pi * 2 * rows / 48)
    ramp = rows / 48 + cols / 64  # jumps by 1 at each wrap-around, steps of 1/48 and 1/64 inside
    scores = seam_score(torch.stack([periodic, ramp])[:, None])
    assert scores.shape == (2,)
    assert scores[0] < 1.2
    assert scores[1] > 20.0


def test_seam_score_of_a_tileable_material_and_of_a_crop_that_does_not_tile() -> None:
    maps = example_maps(128, tiles=4)
    for name in ("basecolor", "normal", "height", "roughness"):
        assert seam_score(maps[name][None]).item() < 1.5, name
    # Rolled so that the mortar grooves lie on the wrap-around: strong edges at the border are not a seam.
    for name in ("basecolor", "height", "roughness"):
        rolled = maps[name][None].roll((16, 16), dims=(-2, -1))
        assert seam_score(rolled).item() < 1.5, name
    # The same map cut where it does not tile shows its seam.
    cut = maps["height"][None][..., 5:101, 9:113]
    assert seam_score(cut).item() > 2.5


def test_tile_preview_repeats_the_map() -> None:
    image = torch.rand(2, 3, 5, 7)
    tiled = tile_preview(image)
    assert tiled.shape == (2, 3, 15, 21)
    torch.testing.assert_close(tiled[..., 5:10, 14:21], image)
    assert tile_preview(image, repeats=1).equal(image)


@pytest.mark.parametrize(
    ("call", "argument"),
    [
        (lambda: seam_score(torch.rand(3, 8, 8)), "image"),
        (lambda: seam_score(torch.rand(1, 1, 4, 4)), "image"),
        (lambda: seam_score(torch.rand(1, 1, 16, 16), neighbours=0), "neighbours"),
        (lambda: tile_preview(torch.rand(1, 3, 4, 4), repeats=0), "repeats"),
        (lambda: tile_preview("not a tensor"), "image"),
    ],
)
def test_bad_arguments_name_themselves(call, argument: str) -> None:
    with pytest.raises(ValueError, match=f"`{argument}`"):
        call()


# --- the relit tiled preview -----------------------------------------------------------------------------------------

DIRECTIONAL = Lights.from_angles(135.0, 45.0)
POINT = Lights.point(DIRECTIONAL.vectors * 8.0)  # as the app places its point light


def test_inner_seam_score_finds_a_border_that_does_not_tile() -> None:
    rows, cols = _grid(24, 32)
    periodic = torch.sin(2 * math.pi * 2 * cols / 32) + torch.cos(2 * math.pi * rows / 24)
    ramp = rows / 24 + cols / 32
    scores = inner_seam_score(tile_preview(torch.stack([periodic, ramp])[:, None], 3), repeats=3)
    assert scores.shape == (2,)
    assert scores[0] < 1.2 and scores[1] > 20.0


@pytest.mark.parametrize("lights", [DIRECTIONAL, POINT], ids=["directional", "point"])
def test_relit_tiling_of_a_periodic_material_shows_no_seam(lights: Lights) -> None:
    material = generate_material("hammered_copper", 64, seed=1)  # its maps tile exactly
    assert max(material.seam_scores().values()) < 1.5
    tiled = relit_tiling(material, lights, repeats=3, max_side=192)
    assert tiled.shape == (1, 3, 192, 192)
    assert 0.0 <= tiled.min() and tiled.max() <= 1.0
    new = inner_seam_score(tiled, repeats=3).item()
    assert new <= 1.5
    # Repeating one relit tile (what the app did) repeats the light's falloff and highlight: a seam at each border.
    old = inner_seam_score(tile_preview(relight(material, lights), 3), repeats=3).item()
    assert old > 3.0 and old > 2.0 * new


def test_relit_tiling_downscales_each_map_and_keeps_the_aspect_ratio() -> None:
    material = generate_material("bricks", (64, 96), seed=2)
    tiled = relit_tiling(material, POINT, repeats=3, max_side=144)
    assert tiled.shape == (1, 3, 96, 144)  # tiles of 32 x 48
    assert inner_seam_score(tiled, repeats=3).item() <= 1.5
    # Any normal convention: the normal is converted before shading.
    flipped = relit_tiling(material.with_normal_convention("opengl"), POINT, repeats=3, max_side=144)
    torch.testing.assert_close(flipped, tiled)
    # Two lights give two images.
    both = relit_tiling(material, Lights.cat([DIRECTIONAL, POINT]), repeats=2, max_side=64)
    assert both.shape == (2, 3, 42, 64)


@pytest.mark.parametrize(
    ("call", "argument"),
    [
        (lambda: relit_tiling("not a material"), "material"),
        (lambda: relit_tiling(generate_material("tiles", 16), repeats=0), "repeats"),
        (lambda: relit_tiling(generate_material("tiles", 16), repeats=3, max_side=2), "max_side"),
        (lambda: inner_seam_score(torch.rand(1, 1, 30, 31), repeats=3), "image"),
        (lambda: inner_seam_score(torch.rand(1, 1, 30, 30), repeats=1), "repeats"),
    ],
)
def test_relit_tiling_arguments_name_themselves(call, argument: str) -> None:
    with pytest.raises(ValueError, match=f"`{argument}`"):
        call()


def test_a_downscaled_material_averages_each_map_as_its_values_combine() -> None:
    material = generate_material("tiles", 64, seed=3).with_normal_convention("opengl")
    assert material.downscaled(24).size == (24, 24)  # not a whole factor: the size still holds
    small = material.downscaled(16)  # a whole factor: every pixel averages 4 x 4, means are kept
    assert small.size == (16, 16) and small.normal_convention == "opengl" and small.tileable == material.tileable
    assert small.metadata == material.metadata and small.metadata is not material.metadata
    # The normal is unit length; the base colour's mean is kept in linear light, the roughness's as values.
    assert torch.allclose((small.normal * 2 - 1).norm(dim=0), torch.ones(16, 16), atol=1e-4)
    linear = srgb_to_linear(small.basecolor).mean(dim=(-2, -1))
    torch.testing.assert_close(linear, srgb_to_linear(material.basecolor).mean(dim=(-2, -1)), atol=1e-4, rtol=0)
    torch.testing.assert_close(small.roughness.mean(), material.roughness.mean(), atol=1e-5, rtol=0)
    # A tiling material still tiles (no pixel read across the border).
    for name, tensor in small.maps.items():
        assert seam_score(tensor[None]).item() < 1.6, name
    assert material.downscaled(64) is material  # small enough already
    with pytest.raises(ValueError, match="max_side"):
        material.downscaled(0)
