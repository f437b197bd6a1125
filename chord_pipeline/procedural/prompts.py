"""From a text prompt to a procedural material: the offline stand-in for text-to-material.

`match_prompt("old red brick wall")` picks the family whose keywords the prompt names (`bricks`), the palette
entries it names (`brick_color="red"`) and wear words (`"old"`: `weathering=0.7`), and `material_from_prompt` builds
it. A prompt that names no family but a surface that one family *is* ("rust", "mud", "cracks", ...: `SURFACE_WORDS`)
gets that family, with the parameters that show it (`"rust"`: metal plates with `rust=0.7`); a cover or finish that
no family is on its own ("moss", "snow", "paint", "stains") matches nothing, and the caller says so and lists what
can be painted (`repertoire`). Matching is plain keyword lookup, so the result is predictable and the caller can say
which words were used and which ignored (`PromptMatch.ignored`); a prompt that names no family gets the family named
by `fallback`, with `matched=False`.
"""

from __future__ import annotations

import dataclasses
import re
from typing import Any

from ..materials import Material
from . import families as _families
from . import generate_material

__all__ = ["FAMILY_KEYWORDS", "SURFACE_WORDS", "PromptMatch", "match_prompt", "material_from_prompt", "repertoire"]

# Words (singular stems; a trailing "s" or "es" also matches) that select each family, most specific first.
FAMILY_KEYWORDS: dict[str, tuple[str, ...]] = {
    "hammered_copper": ("hammered", "copper"),
    "gold_ornament": ("gold", "golden", "ornament", "ornamental", "rosette", "brass", "gilded"),
    "metal_plates": ("metal", "steel", "iron", "rivet", "plate", "panel", "aluminium", "aluminum", "sci-fi"),
    "bricks": ("brick", "brickwork", "masonry"),
    "tiles": ("tile", "ceramic", "mosaic", "hexagon", "hexagonal", "bathroom", "kitchen"),
    "wood_planks": ("wood", "wooden", "plank", "floorboard", "parquet", "timber", "oak", "walnut", "pine"),
    "cobblestones": ("cobble", "cobblestone", "paving", "pavement", "cobbled", "flagstone"),
    "woven_fabric": ("fabric", "cloth", "textile", "woven", "weave", "linen", "canvas", "denim", "wool"),
    "rock_ground": ("rock", "rocky", "ground", "gravel", "pebble", "soil", "stone", "terrain"),
    "leather": ("leather", "hide", "suede"),
    "bark": ("bark", "tree", "trunk"),
}

# The palette parameters a prompt can set, per family: parameter -> choices (names as the palettes spell them).
_PALETTE_PARAMETERS: dict[str, dict[str, tuple[str, ...]]] = {
    "bricks": {"brick_color": tuple(_families.BRICK_COLORS)},
    "tiles": {"glaze_color": tuple(_families.GLAZE_COLORS), "pattern": _families.TILE_PATTERNS},
    "wood_planks": {"wood": tuple(_families.WOOD_COLORS), "finish": _families.WOOD_FINISHES},
    "cobblestones": {"stone_color": tuple(_families.STONE_COLORS)},
    "metal_plates": {"metal": ("steel", "aluminium", "iron"), "paint": tuple(_families.PAINT_COLORS)},
    "woven_fabric": {"color": tuple(_families.FABRIC_COLORS), "weave": tuple(_families.WEAVES)},
    "rock_ground": {"rock_color": tuple(_families.ROCK_COLORS)},
    "leather": {"color": tuple(_families.LEATHER_COLORS)},
    "bark": {"color": tuple(_families.BARK_COLORS)},
    "gold_ornament": {"metal": ("gold", "brass", "silver", "copper")},
    "hammered_copper": {"metal": ("copper", "brass", "silver")},
}

# Words that set parameters of a family (wear, coverage, what fills the gaps), per family: word (a singular stem, as
# in FAMILY_KEYWORDS) -> parameters. A word sets only the parameters that the palette words and earlier words of this
# table left unset.
_AMOUNT_WORDS: dict[str, dict[str, dict[str, Any]]] = {
    "cobblestones": {
        **dict.fromkeys(("mossy", "moss"), {"moss": 0.7}),
        **dict.fromkeys(("grass", "grassy"), {"moss": 0.9}),
        "dirt": {"dirt_color": "brown"},
        **dict.fromkeys(("mud", "muddy"), {"dirt_color": "dark brown"}),
        **dict.fromkeys(("sand", "sandy"), {"dirt_color": "sandy"}),
        **dict.fromkeys(("snow", "snowy"), {"stone_color": "pale limestone", "dirt_color": "grey"}),
    },
    "metal_plates": {
        **dict.fromkeys(("rusty", "rusted", "rust", "corroded"), {"rust": 0.7}),
        **dict.fromkeys(("clean", "scratch", "scratched"), {"rust": 0.0}),
        **dict.fromkeys(("paint", "painted"), {"paint": "white"}),
    },
    "bricks": {
        **dict.fromkeys(("weathered", "old"), {"weathering": 0.7}),
        "new": {"weathering": 0.0},
        **dict.fromkeys(("stain", "stained"), {"weathering": 0.9}),
        **dict.fromkeys(("dirty", "dirt"), {"weathering": 0.8}),
    },
    "rock_ground": {
        "dirt": {"soil_color": "brown", "rock_cover": 0.2},
        **dict.fromkeys(("mud", "muddy"), {"soil_color": "dark brown", "rock_cover": 0.1}),
        # Standing water is beyond the families: the nearest is bare, dark, wet-looking soil without rock.
        "puddle": {"soil_color": "dark brown", "rock_cover": 0.0, "pebble_density": 0.2},
        **dict.fromkeys(("sand", "sandy"), {"soil_color": "sandy", "rock_cover": 0.1}),
        # No family has a crack parameter; rock_ground's bare rock is split by cracks, so more rock shows more.
        **dict.fromkeys(("crack", "cracked"), {"rock_cover": 0.8}),
    },
    "bark": {
        **dict.fromkeys(("lichen", "mossy", "moss"), {"lichen": 0.5}),
        **dict.fromkeys(("crack", "cracked"), {"fissure_depth": 1.0}),
    },
    "hammered_copper": {"tarnished": {"tarnish": 0.8}, "shiny": {"tarnish": 0.0}},
    "gold_ornament": {"worn": {"wear": 0.8}, "pristine": {"wear": 0.1}},
}

# Surface words that name no family, and the family that is that surface (with its `_AMOUNT_WORDS` parameters), for
# prompts that name no family: the first such word of the prompt decides. Only surfaces a family shows on its own:
# rust and scratches are metal plates', dirt, mud, sand, cracks and puddles the rocky ground's. Covers and finishes
# ("moss", "snow", "paint", "stains", "lichen") need the family they cover named ("mossy cobblestones").
SURFACE_WORDS: dict[str, str] = {
    **dict.fromkeys(("rust", "rusty", "rusted", "corroded", "scratch", "scratched"), "metal_plates"),
    **dict.fromkeys(("dirt", "mud", "muddy", "sand", "sandy", "crack", "cracked", "puddle"), "rock_ground"),
}

# Words a prompt may hold that say nothing about the material: not reported as ignored.
_FILLER_WORDS = frozenset(
    "a an the of and with on in at for to by or from top down top-down view texture material seamless tileable "
    "surface pattern photo closeup close up detailed highly realistic pbr high quality".split()
)

_WORD = re.compile(r"[a-z][a-z-]*")


def _words(text: str) -> list[str]:
    return _WORD.findall(text.lower())


def _stem_matches(word: str, keyword: str) -> bool:
    return word == keyword or word == keyword + "s" or word == keyword + "es"


def _surface_family(word: str) -> str | None:
    """The family `SURFACE_WORDS` gives a prompt word, or None."""
    return next((family for keyword, family in SURFACE_WORDS.items() if _stem_matches(word, keyword)), None)


@dataclasses.dataclass(frozen=True)
class PromptMatch:
    """What `match_prompt` understood.

    Args:
        family: The procedural family chosen.
        params: Family parameters the prompt set (palette entries, wear amounts, surface cover).
        keywords: The prompt words that were used, in prompt order.
        matched: Whether a family keyword or a surface word (`SURFACE_WORDS`) was found (`False` means the fallback
            family was used).
        ignored: The prompt's words that chose and set nothing (filler words such as "seamless" aside), in prompt
            order.
    """

    family: str
    params: dict[str, Any]
    keywords: tuple[str, ...]
    matched: bool
    ignored: tuple[str, ...] = ()

    def describe(self) -> str:
        """One line for a user: the family, the words it came from, and the words it ignored."""
        ignored = ", ".join(repr(word) for word in self.ignored)
        if not self.matched:
            told = f" ({ignored} not recognised)" if ignored else ""
            return f"no material keyword recognised{told}; showing the '{self.family}' family"
        words = ", ".join(repr(word) for word in self.keywords)
        settings = "".join(f", {name}={value!r}" for name, value in self.params.items())
        line = f"family '{self.family}' from {words}{settings}"
        return f"{line}; ignored: {ignored}" if ignored else line


def repertoire() -> str:
    """What the procedural families can paint, for a user whose prompt matched none: each family by its first
    keyword, with the words that change it (wear, cover)."""
    entries = []
    for family in FAMILY_KEYWORDS:
        extras = ", ".join(_AMOUNT_WORDS.get(family, {}))
        name = family.replace("_", " ")
        entries.append(f"{name} ({extras})" if extras else name)
    return "; ".join(entries)


def match_prompt(prompt: str, fallback: str = "rock_ground") -> PromptMatch:
    """Chooses a procedural family and palette parameters from the words of `prompt`.

    Args:
        prompt: Free text, e.g. `"old red brick wall"`.
        fallback: The family used when no keyword matches (a name in `FAMILIES`).

    Returns:
        A `PromptMatch`. The family is the one whose keyword appears first in `FAMILY_KEYWORDS` order (so
        "hammered copper" beats "metal"); without one, the family of the prompt's first surface word
        (`SURFACE_WORDS`: "moss" gives cobblestones, "rust" metal plates, "mud" rocky ground). Palette words and
        wear or cover words ("rusty", "mossy", "cracked") are matched against that family's parameters only.
    """
    if not isinstance(prompt, str):
        raise ValueError(f"`prompt` must be a str, got {type(prompt).__name__}.")
    if fallback not in _families.FAMILIES:
        raise ValueError(f"`fallback` must be one of {tuple(_families.FAMILIES)}, got {fallback!r}.")
    words = _words(prompt)
    family, used = fallback, []
    for candidate, keywords in FAMILY_KEYWORDS.items():
        found = [word for word in words if any(_stem_matches(word, keyword) for keyword in keywords)]
        if found:
            family, used = candidate, found
            break
    else:
        surface = next((word for word in words if _surface_family(word) is not None), None)
        if surface is not None:
            family, used = _surface_family(surface), [surface]
    matched = bool(used)
    text = " ".join(words)
    params: dict[str, Any] = {}
    for parameter, choices in _PALETTE_PARAMETERS.get(family, {}).items():
        # Longest names first, so "light grey" wins over "grey".
        for choice in sorted(choices, key=len, reverse=True):
            if re.search(rf"\b{re.escape(choice)}s?\b", text):
                params[parameter] = choice
                used.extend(choice.split())
                break
    for keyword, settings in _AMOUNT_WORDS.get(family, {}).items():
        found = [word for word in words if _stem_matches(word, keyword)]
        unset = {name: value for name, value in settings.items() if name not in params}
        if found and unset:
            params.update(unset)
            used.extend(found)
    ordered = tuple(dict.fromkeys(word for word in words if word in set(used)))
    ignored = tuple(dict.fromkeys(word for word in words if word not in set(used) and word not in _FILLER_WORDS))
    return PromptMatch(family=family, params=params, keywords=ordered, matched=matched, ignored=ignored)


def material_from_prompt(prompt: str, size: int = 512, seed: int = 0, fallback: str = "rock_ground") -> Material:
    """A procedural material for `prompt` (see `match_prompt`), with the match recorded in its metadata.

    Args:
        prompt: Free text naming a material.
        size: Map size in pixels.
        seed: Variation seed.
        fallback: Family used when the prompt names none.
    """
    match = match_prompt(prompt, fallback=fallback)
    material = generate_material(match.family, size, seed=seed, **match.params)
    material.metadata.update(
        {"prompt": prompt, "prompt_match": match.describe(), "prompt_keywords": list(match.keywords)}
    )
    return material
