"""Tests for chord_pipeline.procedural.prompts: prompt keywords to a procedural material (the offline fallback)."""

from __future__ import annotations

import pytest

from chord_pipeline.procedural import FAMILIES
from chord_pipeline.procedural.prompts import FAMILY_KEYWORDS, match_prompt, material_from_prompt


@pytest.mark.parametrize(
    "prompt, family, params",
    [
        ("old red brick wall", "bricks", {"brick_color": "red", "weathering": 0.7}),
        ("Mossy cobblestones, top-down", "cobblestones", {"moss": 0.7}),
        ("rusty blue painted steel plates", "metal_plates", {"metal": "steel", "paint": "blue", "rust": 0.7}),
        ("walnut parquet floor", "wood_planks", {"wood": "walnut"}),
        ("hexagonal teal tiles", "tiles", {"glaze_color": "teal", "pattern": "hexagonal"}),
        ("hammered copper sheet", "hammered_copper", {"metal": "copper"}),
        ("green wool fabric, twill", "woven_fabric", {"color": "green", "weave": "twill"}),
        ("tree bark", "bark", {}),
    ],
)
def test_prompt_selects_family_and_palette(prompt, family, params):
    match = match_prompt(prompt)
    assert match.matched and match.family == family
    assert match.params == params
    assert family in match.describe()


def test_unmatched_prompt_uses_the_fallback_and_says_so():
    match = match_prompt("a photo of a cat", fallback="leather")
    assert (match.family, match.matched, match.params, match.keywords) == ("leather", False, {}, ())
    assert "no material keyword" in match.describe()


def test_every_family_has_keywords():
    assert set(FAMILY_KEYWORDS) == set(FAMILIES)


def test_material_records_the_match():
    material = material_from_prompt("old red brick wall", size=32, seed=3)
    assert material.metadata["family"] == "bricks"
    assert material.metadata["params"]["brick_color"] == "red"
    assert material.metadata["prompt"] == "old red brick wall"
    assert material.metadata["prompt_keywords"] == ["old", "red", "brick"]
    assert material.size == (32, 32)


@pytest.mark.parametrize(
    "kwargs, argument", [({"prompt": 3}, "`prompt`"), ({"prompt": "x", "fallback": "lava"}, "`fallback`")]
)
def test_errors_name_the_argument(kwargs, argument):
    with pytest.raises(ValueError, match=argument):
        match_prompt(**kwargs)
