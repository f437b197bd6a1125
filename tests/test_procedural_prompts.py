"""Tests for chord_pipeline.procedural.prompts: prompt keywords to a procedural material (the offline fallback)."""

from __future__ import annotations

import pytest

from chord_pipeline.procedural import FAMILIES, generate_material
from chord_pipeline.procedural.prompts import (
    FAMILY_KEYWORDS,
    SURFACE_WORDS,
    match_prompt,
    material_from_prompt,
    repertoire,
)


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
    assert "no material keyword" in match.describe() and "'photo'" not in match.describe()
    assert match.ignored == ("cat",)  # "a photo of" is filler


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


@pytest.mark.parametrize(
    "word, family, params",
    [
        ("rust", "metal_plates", {"rust": 0.7}),
        ("dirt", "rock_ground", {"soil_color": "brown"}),
        ("cracks", "rock_ground", {"rock_cover": 0.8}),
        ("mud", "rock_ground", {"soil_color": "dark brown"}),
        ("sand", "rock_ground", {"soil_color": "sandy"}),
        ("puddle", "rock_ground", {"soil_color": "dark brown"}),
        ("scratches", "metal_plates", {"rust": 0.0}),
    ],
)
def test_surface_words_of_the_edit_tab_select_a_family(word, family, params):
    match = match_prompt(word)
    assert match.matched and match.family == family
    assert match.params.items() >= params.items()
    assert match.keywords == (word,) and match.ignored == ()
    assert f"'{family}'" in match.describe() and repr(word) in match.describe()


@pytest.mark.parametrize("word", ["moss", "grass", "stains", "paint", "snow", "lichen"])
def test_a_cover_no_family_is_matches_nothing_and_is_named(word):
    """Moss, snow, paint or stains are not a material of their own offline: no cobblestones for "moss"."""
    match = match_prompt(word)
    assert not match.matched and match.keywords == () and match.ignored == (word,)
    assert repr(word) in match.describe() and "not recognised" in match.describe()
    # With the family they cover named, they set its parameters.
    assert match_prompt(f"{word} on cobblestones").family == "cobblestones"


def test_the_ignored_words_are_named():
    lava = match_prompt("glowing lava cracks, seamless texture")
    assert (lava.family, lava.keywords, lava.ignored) == ("rock_ground", ("cracks",), ("glowing", "lava"))
    assert "ignored: 'glowing', 'lava'" in lava.describe()
    assert match_prompt("old red brick wall").ignored == ("wall",)
    assert match_prompt("mossy cobblestones, top-down").ignored == ()


def test_the_repertoire_lists_every_family_and_its_words():
    text = repertoire()
    for family in FAMILIES:
        assert family.replace("_", " ") in text
    assert "cobblestones (mossy, moss" in text and "rust" in text


def test_surface_words_keep_family_keywords_and_palette_words_first():
    # A family keyword decides; a surface word then sets only what that family has.
    assert match_prompt("mossy bricks").params == {}
    assert match_prompt("muddy cobblestones").params == {"dirt_color": "dark brown"}
    assert match_prompt("cracked bark").params == {"fissure_depth": 1.0}
    # Without one, the first surface word decides, and later ones add what that family has.
    assert match_prompt("mud and cracks").params == {"soil_color": "dark brown", "rock_cover": 0.1}
    assert match_prompt("moss and dirt").ignored == ("moss",)  # rocky ground has no moss


@pytest.mark.parametrize("word", sorted(SURFACE_WORDS))
def test_every_surface_word_sets_real_parameters_of_its_family(word):
    match = match_prompt(word)
    assert match.matched and match.family == SURFACE_WORDS[word] and match.params
    material = generate_material(match.family, 16, seed=0, **match.params)  # raises on unknown or invalid values
    assert material.metadata["params"].items() >= match.params.items()
