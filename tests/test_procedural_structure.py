"""Tests for chord_pipeline.procedural.structure: a material from a control map, without a ControlNet."""

from __future__ import annotations

import math

import pytest
import torch

from chord_pipeline.physics.height import height_to_normal
from chord_pipeline.pipelines.generation.control import CONTROL_KINDS, control_image
from chord_pipeline.procedural.prompts import match_prompt
from chord_pipeline.procedural.structure import STRUCTURE_KINDS, material_from_control
from chord_pipeline.utils.image_ops import gaussian_blur

SIZE = 48


def _correlation(a: torch.Tensor, b: torch.Tensor) -> float:
    return torch.corrcoef(torch.stack([a.flatten(), b.flatten()]))[0, 1].item()


def _periodic_depth() -> torch.Tensor:
    """A grey `[1, 3, H, W]` depth control that tiles exactly: two sine bumps across, three down."""
    rows = torch.arange(SIZE, dtype=torch.float32)[:, None]
    cols = torch.arange(SIZE, dtype=torch.float32)[None, :]
    depth = 0.5 + 0.25 * torch.sin(2 * math.pi * 2 * cols / SIZE) + 0.25 * torch.cos(2 * math.pi * 3 * rows / SIZE)
    return depth.expand(1, 3, SIZE, SIZE).contiguous()


def _periodic_lines() -> torch.Tensor:
    """White lines on black `[1, 3, H, W]` that tile: a grid with a period of 12 pixels, off the borders."""
    index = torch.arange(SIZE)
    on_line = (index % 12 == 5).float()
    lines = torch.maximum(on_line[:, None], on_line[None, :])
    return lines.expand(1, 3, SIZE, SIZE).contiguous()


def test_kinds_are_the_control_kinds():
    assert STRUCTURE_KINDS == CONTROL_KINDS


def test_depth_is_the_height():
    control = _periodic_depth()
    material = material_from_control(control, "depth", "grey stone", seed=3)
    assert _correlation(material.height, control[0, 0]) > 0.98
    assert material.height.min() == 0 and material.height.max() == 1
    # The normal is the exact periodic gradient of the height, at the recorded strength.
    strength = material.metadata["normal_strength"]
    expected = height_to_normal(material.height[None], strength=strength)[0]
    torch.testing.assert_close(material.normal, expected)


@pytest.mark.parametrize("kind", ["edges", "lineart"])
def test_lines_are_grooves(kind):
    lines = _periodic_lines()
    material = material_from_control(lines, kind, "red brick wall", seed=0)
    # The height follows the lines seen at the groove's width (about a pixel at this size): it is low along them.
    assert _correlation(material.height, gaussian_blur(lines[0, 0], 1.0)) < -0.9
    on_line = lines[0, 0] > 0.5
    assert material.height[0][on_line].mean() < material.height[0][~on_line].mean() - 0.3
    # The structure shows in the colour: the grooves take the mortar's colour (lighter than red brick in green).
    green = material.basecolor[1]
    assert green[on_line].mean() > green[~on_line].mean() + 0.1


@pytest.mark.parametrize("kind", ["depth", "edges", "lineart"])
def test_the_maps_tile(kind):
    # The controls the library's preprocessors make of a tileable drawing (dark lines on white) or height map.
    drawing = 1.0 - _periodic_lines()
    control = control_image(kind, _periodic_depth()[:, :1] if kind == "depth" else drawing)
    material = material_from_control(control, kind, "mossy cobblestones", seed=2)
    assert material.tileable
    for name, score in material.seam_scores().items():
        assert score <= 1.5, name


def test_the_prompt_chooses_palette_and_metalness():
    control = _periodic_depth()
    copper = material_from_control(control, "depth", "hammered copper")
    assert copper.metalness.min() == 1.0
    assert copper.metadata["palette"] == "hammered_copper"
    assert copper.metadata["prompt_match"] == match_prompt("hammered copper").describe()
    assert copper.metadata["control_kind"] == "depth"
    bricks = material_from_control(control, "depth", "red brick wall")
    assert bricks.metalness.max() == 0.0
    assert bricks.basecolor[0].mean() > bricks.basecolor[2].mean() + 0.1  # red
    # Rust covers part of a metal in its recesses, and is no metal: metalness stays exactly 0 or 1.
    rusty = material_from_control(control, "depth", "rusty steel plates", seed=1)
    assert 0.0 < rusty.metalness.mean() < 1.0
    assert set(rusty.metalness.unique().tolist()) == {0.0, 1.0}


def test_seed_size_and_determinism():
    control = _periodic_lines()
    first = material_from_control(control, "edges", "oak planks", seed=5)
    again = material_from_control(control, "edges", "oak planks", seed=5)
    other = material_from_control(control, "edges", "oak planks", seed=6)
    assert torch.equal(first.basecolor, again.basecolor) and torch.equal(first.height, again.height)
    assert not torch.equal(first.height, other.height)
    assert material_from_control(control[0], "edges", "oak", size=(32, 40)).size == (32, 40)


@pytest.mark.parametrize(
    "kwargs, argument",
    [
        ({"kind": "canny"}, "`kind`"),
        ({"control": torch.rand(2, 3, 32, 32)}, "`control`"),
        ({"control": torch.rand(3, 8, 8)}, "`control`"),
        ({"control": torch.rand(3, 32, 32) * 2}, "`control`"),
        ({"control": "a.png"}, "`control`"),
        ({"prompt": None}, "`prompt`"),
        ({"seed": -1}, "`seed`"),
        ({"size": 8}, "`size`"),
    ],
)
def test_errors_name_the_argument(kwargs, argument):
    arguments = {"control": torch.rand(3, 32, 32), "kind": "depth", "prompt": "stone", **kwargs}
    with pytest.raises(ValueError, match=argument):
        material_from_control(**arguments)
