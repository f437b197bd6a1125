import math

import pytest
import torch

from chord_pipeline import seam_score, tile_preview
from chord_pipeline.examples import example_maps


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
