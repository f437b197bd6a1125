"""Procedural, tileable PBR materials with exact ground truth: training and test data for material estimation.

`generate_material("bricks", 512, seed=3)` builds a `Material` from one of the `FAMILIES`; `random_material` picks a
family and its parameters from the seed as well. Every material tiles exactly, its normal map is the exact
(periodic, forward-difference) gradient of its height map, its metalness is exactly 0 or 1, and it carries a short
English caption in its metadata (for captioned datasets, e.g. a texture LoRA). See `families` for the conventions
and `noise` for the periodic noise they are made of.
"""

from __future__ import annotations

import inspect
from typing import Any

import torch

from ..materials import Material
from ..utils.validation import check_int
from .families import FAMILIES, METALLIC_FAMILIES, relief_strength, sample_params
from .noise import check_size

__all__ = [
    "FAMILIES",
    "METALLIC_FAMILIES",
    "caption",
    "family_defaults",
    "generate_material",
    "random_material",
    "relief_strength",
    "sample_params",
]

_MAX_SEED = 2**63 - 1


def _check_family(family: object) -> str:
    if not isinstance(family, str) or family not in FAMILIES:
        raise ValueError(f"`family` must be one of {tuple(FAMILIES)}, got {family!r}.")
    return family


def family_defaults(family: str) -> dict[str, Any]:
    """The documented default parameters of `family` (everything but `size` and `generator`)."""
    signature = inspect.signature(FAMILIES[_check_family(family)])
    return {
        name: parameter.default
        for name, parameter in signature.parameters.items()
        if name not in ("size", "generator") and parameter.default is not inspect.Parameter.empty
    }


def _resolve_params(family: str, params: dict[str, Any]) -> dict[str, Any]:
    defaults = family_defaults(family)
    for name in params:
        if name not in defaults:
            raise ValueError(
                f"`{name}` is not a parameter of the {family!r} family; expected one of {tuple(defaults)}."
            )
    return {**defaults, **params}


def _wear_word(amount: float, low: str, high: str, cut_low: float = 0.15, cut_high: float = 0.55) -> str:
    return low if amount < cut_low else high if amount > cut_high else ""


def _join(*words: str) -> str:
    return " ".join(word for word in words if word)


def caption(family: str, params: dict[str, Any] | None = None) -> str:
    """A short English description of a material, e.g. "weathered red brick wall with light grey mortar".

    Args:
        family: A name in `FAMILIES`.
        params: The family's parameters (missing ones take their defaults).

    Returns:
        A lower-case caption naming the material, its colours and its most visible features.
    """
    p = _resolve_params(_check_family(family), dict(params or {}))
    if family == "bricks":
        state = _wear_word(p["weathering"], "clean", "weathered")
        chips = " and chipped edges" if p["chipping"] > 0.6 else ""
        return f"{_join(state, p['brick_color'])} brick wall in running bond with {p['mortar_color']} mortar{chips}"
    if family == "tiles":
        finish = "glossy" if p["glaze_roughness"] < 0.2 else "satin"
        shape = "hexagonal" if p["pattern"] == "hexagonal" else "square"
        return f"{finish} {p['glaze_color']} glazed {shape} ceramic tiles with {p['grout_color']} grout"
    if family == "wood_planks":
        knots = " with knots" if p["knots"] > 0.2 else ""
        wood = p["wood"] if p["wood"] == "driftwood" else f"{p['wood']} wood"
        return f"{p['finish']} {wood} floor planks{knots}"
    if family == "cobblestones":
        moss = " and moss" if p["moss"] > 0.1 else ""
        return f"{p['stone_color']} cobblestone pavement with {p['dirt_color']} dirt{moss} between the stones"
    if family == "metal_plates":
        features = ["rivets"] if p["rivets_per_side"] else []
        if p["paint"] is not None and p["chipping"] > 0:
            features.append("chipped paint")
        if p["rust"] > 0.05:
            features.append("heavy rust" if p["rust"] > 0.4 else "rust patches")
        surface = f"{p['paint']} painted {p['metal']}" if p["paint"] is not None else f"brushed {p['metal']}"
        tail = ", ".join(features[:-1]) + (" and " if len(features) > 1 else "") + (features[-1] if features else "")
        return f"{surface} panels" + (f" with {tail}" if tail else "")
    if family == "woven_fabric":
        weft = p["weft_color"] or p["color"]
        colors = p["color"] if weft == p["color"] else f"{p['color']} and {weft}"
        return f"{colors} {p['weave']}-weave fabric"
    if family == "rock_ground":
        pebbles = "many pebbles" if p["pebble_density"] > 0.5 else "scattered pebbles"
        return f"{p['rock_color']} rocky ground with {pebbles} and {p['soil_color']} soil"
    if family == "leather":
        finish = _wear_word(p["gloss"], "matte", "glossy", 0.3, 0.7)
        creases = " with creases" if p["crease"] > 0.5 else ""
        return f"{_join(finish, p['color'])} pebbled leather{creases}"
    if family == "bark":
        depth = "deep" if p["fissure_depth"] > 0.6 else "shallow"
        lichen = " and lichen" if p["lichen"] > 0.1 else ""
        return f"{p['color']} tree bark with {depth} vertical fissures{lichen}"
    if family == "gold_ornament":
        state = _wear_word(p["wear"], "polished", "tarnished")
        return f"{_join(state, 'embossed', p['metal'])} ornament with {p['petals']}-petal rosettes"
    state = _wear_word(p["tarnish"], "shiny", "tarnished")
    return f"{_join(state, 'hammered', p['metal'])} sheet"


def _check_seed(seed: object) -> int:
    """`seed` as an int in [0, 2**63 - 1] (a bool is not one); else a `ValueError`."""
    return check_int("seed", seed, 0, _MAX_SEED, expected="an integer in [0, 2**63 - 1]")


def generate_material(family: str, size: int | tuple[int, int] = 512, seed: int = 0, **params: Any) -> Material:
    """Builds a tileable procedural material.

    Args:
        family: A name in `FAMILIES` (`"bricks"`, `"tiles"`, `"wood_planks"`, ...).
        size: `(height, width)` in pixels or one integer for a square texture, at least 16.
        seed: Seed of the `torch.Generator` behind all the randomness; the same arguments give identical maps.
        **params: The family's parameters (see its function); unspecified ones take their documented defaults.

    Returns:
        A `Material` (DirectX normals, `tileable=True`, with `ambient_occlusion`) whose metadata holds `family`,
        `seed`, `params` (all of them, defaults filled in), `caption`, `normal_from_height=True` and
        `normal_strength` (the `height_to_normal` strength, in height units per pixel, that gives its normal map
        from its height map).
    """
    family = _check_family(family)
    height, width = check_size(size, min_size=16)
    seed = _check_seed(seed)
    resolved = _resolve_params(family, params)
    generator = torch.Generator().manual_seed(seed)
    maps = FAMILIES[family]((height, width), generator, **resolved)
    metadata = {
        "generator": "chord_pipeline.procedural",
        "family": family,
        "seed": seed,
        "params": resolved,
        "caption": caption(family, resolved),
        "normal_from_height": True,
        "normal_strength": relief_strength(resolved["normal_strength"], width),
    }
    return Material(**maps, normal_convention="directx", metadata=metadata, tileable=True)


def random_material(size: int | tuple[int, int] = 512, seed: int = 0) -> Material:
    """A procedural material whose family and parameters are drawn from `seed` too (see `sample_params`).

    The result is the same as `generate_material(family, size, seed, **params)` with the family and parameters
    recorded in its metadata, so any sample can be regenerated from them.

    Args:
        size: `(height, width)` in pixels or one integer, at least 16.
        seed: Seed for the choice of family and parameters and for the material itself.

    Returns:
        A `Material` (see `generate_material`).
    """
    seed = _check_seed(seed)
    check_size(size, min_size=16)
    # A separate stream (seed offset by a constant) so that choosing the family does not correlate with the
    # material's own randomness.
    chooser = torch.Generator().manual_seed((seed + 0x5EED) % (_MAX_SEED + 1))
    names = list(FAMILIES)
    family = names[int(torch.randint(len(names), (1,), generator=chooser))]
    return generate_material(family, size, seed, **sample_params(family, chooser))
