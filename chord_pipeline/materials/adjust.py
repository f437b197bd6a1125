"""Artist corrections of a material's maps after an estimate, recorded so that they can be re-edited.

An estimate is a starting point: the classic estimator's roughness is a flat guess, rusty metal may come out with
no metalness, normals may be faint, and the base colour may keep the photo's shading. `adjust_material` corrects
the maps the way texture tools let an artist do it:

- base colour: `delighting` (removes low-frequency shading), `brightness` (exposure stops), `saturation`;
- normal and height: `normal_strength`, `flip_green`, `height_contrast` (an S-curve on the height),
  `height_scale`; the normal is kept consistent with the adjusted height (its slopes follow the height's curve);
- roughness: `roughness_level`, `roughness_contrast`, `roughness_range`;
- metalness: `metalness` mode (`"estimate"`, `"none"`, `"all"`, `"rust_free"`), `metal_threshold` and a painted
  `metal_mask`;
- ambient occlusion: `ambient_occlusion_strength`;
- `preset`: a surface kind from `SURFACE_PRESETS` that sets the roughness range and the metalness mode
  (`preset_for_prompt` picks one from the words of a text prompt).

Every adjustment is per pixel, or (delighting) a Fourier-domain blur that wraps around when the material tiles, so a
tileable material stays tileable and adjusting commutes with a circular shift. An adjustment at its neutral value
is skipped, so `adjust_material(material)` returns the input's maps unchanged, bit for bit.

Non-destructive editing: the material `adjust_material` returns (an `AdjustedMaterial`) remembers the unadjusted
material it was made from, and its metadata records the settings (`metadata["adjustments"]`, non-neutral ones
only). Saving it writes the unadjusted maps into the folder's `source/` sub-folder too (see
`chord_pipeline.materials.folder`), so `reapply_adjustments(folder)` (and `chord adjust`) can re-apply edited
settings to the source instead of stacking them on already adjusted maps.
"""

from __future__ import annotations

import dataclasses
import os
import re
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np
import torch

from ..io.images import load_image
from ..physics.color import linear_to_srgb, srgb_to_linear
from ..physics.normals import convert_normal_convention, scale_normal_slopes
from ..utils.image_ops import gaussian_blur
from ..utils.validation import check_bool, check_number
from .container import Material
from .folder import MaterialFolderContent, read_sidecar, source_folder

__all__ = [
    "DELIGHTING_SIGMA",
    "HEIGHT_CURVE_SLOPE_LIMITS",
    "METALNESS_MODES",
    "METAL_MASK_FILE",
    "METAL_THRESHOLD_WIDTH",
    "PROMPT_PRESET_WORDS",
    "SURFACE_PRESETS",
    "AdjustedMaterial",
    "MaterialAdjustments",
    "SurfacePreset",
    "adjust_basecolor",
    "adjust_material",
    "adjust_roughness",
    "height_contrast_curve",
    "height_curve_slope",
    "load_metal_mask",
    "load_source_material",
    "parse_adjustment_strings",
    "preset_for_prompt",
    "reapply_adjustments",
    "recorded_adjustments",
    "remove_shading",
    "rust_likelihood",
    "smoothstep",
]

METALNESS_MODES: tuple[str, ...] = ("estimate", "none", "all", "rust_free")
# Standard deviation of the blur that estimates the shading, as a fraction of each side of the map: wide enough to
# leave the texture's own detail alone and take only the lighting's gradients across it.
DELIGHTING_SIGMA = 0.1
# Half width of the smoothstep that turns the estimate's metalness into evidence around `metal_threshold`.
METAL_THRESHOLD_WIDTH = 0.05
# The range the height curve's derivative is clamped to when the normal's slopes follow it: the curve is flat
# (derivative 0) or vertical (infinite) at the ends, which would erase or blow up the normal's detail there.
HEIGHT_CURVE_SLOPE_LIMITS: tuple[float, float] = (0.125, 8.0)
# The file of a painted metal mask in the `source/` folder of a saved adjusted material.
METAL_MASK_FILE = "metal_mask.png"
# Rec. 709 luminance of linear RGB.
_LUMINANCE = (0.2126, 0.7152, 0.0722)


# ------------------------------------------------------------------------------------------------------ presets


@dataclasses.dataclass(frozen=True)
class SurfacePreset:
    """A kind of surface, as a partial set of adjustments.

    Args:
        label: What it is, for people.
        settings: `MaterialAdjustments` fields and the values the preset gives them (roughness range and metalness
            mode); settings given explicitly override these.
    """

    label: str
    settings: Mapping[str, Any]


SURFACE_PRESETS: dict[str, SurfacePreset] = {
    "polished_stone": SurfacePreset(
        "Polished stone (marble, granite)", {"roughness_range": (0.05, 0.3), "metalness": "none"}
    ),
    "glazed_ceramic": SurfacePreset(
        "Glazed ceramic, porcelain, enamel", {"roughness_range": (0.02, 0.2), "metalness": "none"}
    ),
    "varnished_wood": SurfacePreset(
        "Varnished or lacquered wood", {"roughness_range": (0.15, 0.45), "metalness": "none"}
    ),
    "raw_wood": SurfacePreset("Raw, unfinished wood", {"roughness_range": (0.55, 0.9), "metalness": "none"}),
    "paint": SurfacePreset("Painted surface", {"roughness_range": (0.3, 0.65), "metalness": "none"}),
    "plastic": SurfacePreset("Plastic", {"roughness_range": (0.2, 0.5), "metalness": "none"}),
    "rubber": SurfacePreset("Rubber", {"roughness_range": (0.6, 0.95), "metalness": "none"}),
    "leather": SurfacePreset("Leather", {"roughness_range": (0.35, 0.7), "metalness": "none"}),
    "fabric": SurfacePreset("Fabric, cloth, carpet", {"roughness_range": (0.7, 1.0), "metalness": "none"}),
    "concrete": SurfacePreset("Concrete, plaster, asphalt", {"roughness_range": (0.7, 0.95), "metalness": "none"}),
    "rough_stone": SurfacePreset("Rough stone, rock, brick", {"roughness_range": (0.65, 0.95), "metalness": "none"}),
    "polished_metal": SurfacePreset("Polished metal, chrome", {"roughness_range": (0.05, 0.3), "metalness": "all"}),
    "bare_metal": SurfacePreset("Bare metal, worked or brushed", {"roughness_range": (0.25, 0.6), "metalness": "all"}),
    "rusty_metal": SurfacePreset(
        "Rusty metal (metal except the rust)", {"roughness_range": (0.4, 0.95), "metalness": "rust_free"}
    ),
}

# Which preset the words of a prompt pick (`preset_for_prompt`): the first entry with a term in the prompt wins, so
# the specific finishes come before the materials they finish ("rusty iron" is rusty metal, not bare metal; "painted
# metal" is paint; "varnished oak" varnished wood). A term is a word or a phrase matched on word boundaries, case
# insensitively, a plural "s"/"es" included; each entry lists its terms separated by commas.
PROMPT_PRESET_WORDS: tuple[tuple[str, str], ...] = (
    ("rusty_metal", "rust, rusty, rusted, corroded, corrosion, oxidized, oxidised"),
    ("polished_metal", "chrome, chromed, polished metal, polished steel, stainless, mirror"),
    ("glazed_ceramic", "glazed, glaze, ceramic, porcelain, enamel, enamelled, enameled, majolica"),
    ("polished_stone", "marble, granite, terrazzo, onyx, polished stone, polished concrete"),
    ("varnished_wood", "varnished, varnish, lacquered, lacquer, polished wood, parquet"),
    ("paint", "paint, painted, paintwork"),
    ("plastic", "plastic, vinyl, acrylic, polymer"),
    ("rubber", "rubber, tyre, tire, neoprene"),
    ("leather", "leather, suede, hide"),
    (
        "fabric",
        "fabric, cloth, textile, woven, wool, cotton, linen, denim, carpet, canvas, velvet, knit, burlap, felt",
    ),
    ("raw_wood", "wood, wooden, oak, pine, plank, timber, bark, walnut, birch, plywood, driftwood, lumber"),
    ("concrete", "concrete, cement, plaster, stucco, asphalt, tarmac"),
    ("rough_stone", "stone, rock, cobblestone, cobble, slate, gravel, sandstone, limestone, brick, cliff, pebble"),
    (
        "bare_metal",
        "metal, metallic, iron, steel, brass, copper, bronze, aluminium, aluminum, tin, zinc, gold, silver",
    ),
)

_PROMPT_PATTERNS: tuple[tuple[str, re.Pattern[str]], ...] = tuple(
    (
        preset,
        re.compile(
            r"\b(?:"
            + "|".join(r"\s+".join(map(re.escape, term.split())) for term in terms.split(","))
            + r")(?:e?s)?\b"
        ),
    )
    for preset, terms in PROMPT_PRESET_WORDS
)


def preset_for_prompt(prompt: str) -> str | None:
    """The surface preset the words of a text prompt suggest, by `PROMPT_PRESET_WORDS`, or `None`.

    Words are matched on word boundaries, case insensitively, plurals included (`"glazed tiles"` is
    `"glazed_ceramic"`, `"rusty iron plates"` `"rusty_metal"`, `"oak planks varnished"` `"varnished_wood"`); the
    first entry of the table with a match wins. Hyphens and underscores separate words.
    """
    if not isinstance(prompt, str):
        raise ValueError(f"`prompt` must be a str, got {type(prompt).__name__}.")
    text = re.sub(r"[-_]+", " ", prompt.lower())
    for preset, pattern in _PROMPT_PATTERNS:
        if pattern.search(text):
            return preset
    return None


# ------------------------------------------------------------------------------------------------- the settings


# How `parse_adjustment_strings` reads each field's text.
_FIELD_KINDS: dict[str, str] = {
    "preset": "optional_name",
    "delighting": "number",
    "brightness": "number",
    "saturation": "number",
    "normal_strength": "number",
    "flip_green": "bool",
    "height_contrast": "number",
    "height_scale": "number",
    "roughness_level": "number",
    "roughness_contrast": "number",
    "roughness_range": "range",
    "metalness": "name",
    "metal_threshold": "optional_number",
    "ambient_occlusion_strength": "number",
}
_TRUE, _FALSE = ("true", "yes", "on", "1"), ("false", "no", "off", "0")
_NONE = ("none", "null")


@dataclasses.dataclass(frozen=True)
class MaterialAdjustments:
    r"""Corrections of a material's maps; every default is neutral (changes nothing).

    Args:
        preset: A surface kind from `SURFACE_PRESETS` (or `None`): it gives `roughness_range` and `metalness` the
            preset's values, unless they are set here.
        delighting: In [0, 1]: how much of the base colour's low-frequency shading to remove (the luminance is
            divided by a wide blur of itself, rescaled to keep its mean; 1 removes it all).
        brightness: Exposure change of the base colour in stops, in linear light, in [-3, 3].
        saturation: Base colour saturation about its luminance, in linear light, in [0, 2] (0 = grey, 1 = as is).
        normal_strength: Factor on the normal map's slopes, in [0, 8] (0 = flat).
        flip_green: Flip the normal map's green channel: for a map whose green is in the other convention than the
            material says.
        height_contrast: `c` in (0, 16] of the S-curve `h^c / (h^c + (1 - h)^c)` on the height (fixes 0, 0.5 and
            1; c > 1 steepens the middle, c < 1 flattens it); the normal's slopes follow the curve.
        height_scale: Factor in (0, 1000] on the physical height scale (`metadata["height_scale"]`, default 1) and
            on the normal's slopes, which the deeper relief gives.
        roughness_level: Offset added to the roughness, in [-1, 1].
        roughness_contrast: Roughness contrast about 0.5, in [0, 4] (0 = uniform 0.5 before the level).
        roughness_range: `(low, high)` in [0, 1], low <= high: the roughness in [0, 1] after level and contrast is
            mapped linearly onto it. `None`: the preset's, else (0, 1).
        metalness: `"estimate"` keeps the estimated metalness, `"none"` makes none of the material metal, `"all"`
            all of it, `"rust_free"` all of it except where the base colour looks like rust (`rust_likelihood`).
            `None`: the preset's mode, else `"estimate"`.
        metal_threshold: `None`, or in [0, 1]: the estimated metalness taken as evidence, metal where it exceeds
            the threshold (a smoothstep `METAL_THRESHOLD_WIDTH` either side); with `"rust_free"` it restricts the
            metal to where the estimate says so. It has no effect with `"none"` or `"all"`.
        ambient_occlusion_strength: Exponent on the ambient occlusion map, in [0, 4] (0 = no occlusion, all white).

    Raises:
        ValueError: naming the field, for a value of the wrong type or out of its range.
    """

    preset: str | None = None
    delighting: float = 0.0
    brightness: float = 0.0
    saturation: float = 1.0
    normal_strength: float = 1.0
    flip_green: bool = False
    height_contrast: float = 1.0
    height_scale: float = 1.0
    roughness_level: float = 0.0
    roughness_contrast: float = 1.0
    roughness_range: tuple[float, float] | None = None
    metalness: str | None = None
    metal_threshold: float | None = None
    ambient_occlusion_strength: float = 1.0

    def __post_init__(self) -> None:
        def store(name: str, value: Any) -> None:
            object.__setattr__(self, name, value)

        if self.preset is not None and self.preset not in SURFACE_PRESETS:
            raise ValueError(f"`preset` must be None or one of {tuple(SURFACE_PRESETS)}, got {self.preset!r}.")
        store("delighting", check_number("delighting", self.delighting, 0.0, 1.0))
        store("brightness", check_number("brightness", self.brightness, -3.0, 3.0))
        store("saturation", check_number("saturation", self.saturation, 0.0, 2.0))
        store("normal_strength", check_number("normal_strength", self.normal_strength, 0.0, 8.0))
        check_bool("flip_green", self.flip_green)
        store(
            "height_contrast",
            check_number("height_contrast", self.height_contrast, 0.0, 16.0, exclusive_minimum=True),
        )
        store("height_scale", check_number("height_scale", self.height_scale, 0.0, 1000.0, exclusive_minimum=True))
        store("roughness_level", check_number("roughness_level", self.roughness_level, -1.0, 1.0))
        store("roughness_contrast", check_number("roughness_contrast", self.roughness_contrast, 0.0, 4.0))
        if self.roughness_range is not None:
            store("roughness_range", _check_range(self.roughness_range))
        if self.metalness is not None and self.metalness not in METALNESS_MODES:
            raise ValueError(f"`metalness` must be None or one of {METALNESS_MODES}, got {self.metalness!r}.")
        if self.metal_threshold is not None:
            store("metal_threshold", check_number("metal_threshold", self.metal_threshold, 0.0, 1.0))
            if self.metalness in ("none", "all"):
                raise ValueError(
                    f"`metal_threshold` has no effect with metalness {self.metalness!r}: use it with 'estimate' or "
                    "'rust_free', or leave it None."
                )
        store(
            "ambient_occlusion_strength",
            check_number("ambient_occlusion_strength", self.ambient_occlusion_strength, 0.0, 4.0),
        )

    # ------------------------------------------------------------------------------------------ conversions

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        """The settings' names, in field order."""
        return tuple(field.name for field in dataclasses.fields(cls))

    def to_dict(self) -> dict[str, Any]:
        """The non-neutral settings (those that differ from their default), JSON-ready (a range as a list)."""
        neutral = MaterialAdjustments()
        found = {}
        for name in self.field_names():
            value = getattr(self, name)
            if value != getattr(neutral, name):
                found[name] = list(value) if isinstance(value, tuple) else value
        return found

    @classmethod
    def from_dict(cls, settings: Mapping[str, Any]) -> MaterialAdjustments:
        """Adjustments from a mapping of field names to values (what `to_dict` gives, or JSON of it).

        Raises:
            ValueError: For an unknown key (the message lists the known ones) or a bad value (naming the field).
        """
        if not isinstance(settings, Mapping):
            raise ValueError(
                f"adjustment settings must be a mapping of names to values, got {type(settings).__name__}."
            )
        _check_known(settings)
        return cls(**settings)

    @classmethod
    def from_strings(cls, strings: Iterable[str]) -> MaterialAdjustments:
        """Adjustments from `"key=value"` strings, as typed on a command line (see `parse_adjustment_strings`)."""
        return cls.from_dict(parse_adjustment_strings(strings))

    def replace(self, **settings: Any) -> MaterialAdjustments:
        """A copy with `settings` changed (unknown names are a `ValueError` listing the known ones)."""
        _check_known(settings)
        return dataclasses.replace(self, **settings)

    # ------------------------------------------------------------------------------------------ resolution

    def resolved(self) -> MaterialAdjustments:
        """The same adjustments with the preset applied: `preset` None, `roughness_range` and `metalness` set (from
        the preset where they are `None`, else neutral), `metal_threshold` None where the mode ignores it."""
        preset = SURFACE_PRESETS[self.preset].settings if self.preset is not None else {}
        neutral = MaterialAdjustments()
        values = {name: getattr(self, name) for name in self.field_names() if name != "preset"}
        for name, value in preset.items():
            if values[name] == getattr(neutral, name):
                values[name] = value
        if values["roughness_range"] is None:
            values["roughness_range"] = (0.0, 1.0)
        if values["metalness"] is None:
            values["metalness"] = "estimate"
        if values["metalness"] in ("none", "all"):
            values["metal_threshold"] = None
        return MaterialAdjustments(**values)

    @property
    def is_neutral(self) -> bool:
        """Whether these adjustments change nothing (after the preset is applied)."""
        resolved = self.resolved()
        return not (
            _changes_basecolor(resolved)
            or _changes_normal(resolved)
            or resolved.height_contrast != 1.0
            or _changes_roughness(resolved)
            or _changes_metalness(resolved, None)
            or resolved.ambient_occlusion_strength != 1.0
        )


def _check_known(settings: Mapping[str, Any]) -> None:
    known = MaterialAdjustments.field_names()
    if "metal_mask" in settings:
        raise ValueError(
            "`metal_mask` is an image, not a setting: pass it as `adjust_material(..., metal_mask=...)` (or "
            "`chord adjust --metal-mask IMAGE`)."
        )
    unknown = [name for name in settings if name not in known]
    if unknown:
        raise ValueError(f"unknown adjustment settings {unknown}; known settings: {list(known)}.")


def _check_range(value: object) -> tuple[float, float]:
    if not isinstance(value, (tuple, list)) or len(value) != 2:
        raise ValueError(f"`roughness_range` must be None or a pair (low, high) in [0, 1], got {value!r}.")
    low = check_number("roughness_range", value[0], 0.0, 1.0, expected="a pair (low, high) of numbers in [0, 1]")
    high = check_number("roughness_range", value[1], 0.0, 1.0, expected="a pair (low, high) of numbers in [0, 1]")
    if low > high:
        raise ValueError(f"`roughness_range` must have low <= high, got {value!r}.")
    return low, high


def parse_adjustment_strings(strings: Iterable[str]) -> dict[str, Any]:
    """Settings from `"key=value"` strings, as a dict for `MaterialAdjustments.from_dict` (later strings win).

    Values are read by the field's kind: numbers; `true`/`false` (also `yes`/`no`, `on`/`off`, `1`/`0`) for
    `flip_green`; `low,high` for `roughness_range` (`none`: unset); `none` for an unset `preset` or
    `metal_threshold`; `metalness` takes its mode's name as written (`none` is the mode). `default` sets any field to
    its neutral default. Ranges are checked by `MaterialAdjustments`.

    Raises:
        ValueError: For a string without `=`, an unknown key (listing the known ones) or a value of the wrong kind
            (naming the key).
    """
    if isinstance(strings, str) or not isinstance(strings, Iterable):
        raise ValueError(f"`strings` must be a list of 'key=value' strings, got {strings!r}.")
    neutral = MaterialAdjustments()
    parsed: dict[str, Any] = {}
    for item in strings:
        if not isinstance(item, str) or "=" not in item:
            raise ValueError(f"an adjustment must be written key=value, got {item!r}.")
        key, _, text = item.partition("=")
        key, text = key.strip(), text.strip()
        _check_known({key: None})
        parsed[key] = getattr(neutral, key) if text.lower() == "default" else _parse_value(key, text)
    return parsed


def _parse_value(key: str, text: str) -> Any:
    kind = _FIELD_KINDS[key]
    lowered = text.lower()
    if kind in ("optional_name", "optional_number", "range") and lowered in _NONE:
        return None
    if kind in ("name", "optional_name"):
        return text
    if kind == "bool":
        if lowered in _TRUE or lowered in _FALSE:
            return lowered in _TRUE
        raise ValueError(f"`{key}` must be true or false, got {text!r}.")
    if kind == "range":
        parts = [part for part in re.split(r"[,:;\s]+", text.strip("[]() ")) if part]
        if len(parts) != 2:
            raise ValueError(f"`{key}` must be two numbers low,high in [0, 1], got {text!r}.")
        return tuple(_parse_number(key, part) for part in parts)
    return _parse_number(key, text)


def _parse_number(key: str, text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise ValueError(f"`{key}` must be a number, got {text!r}.") from None


# ------------------------------------------------------------------------------------------------- pure map math


def smoothstep(edge0: float, edge1: float, x: torch.Tensor) -> torch.Tensor:
    """0 below `edge0`, 1 above `edge1` (`edge0 < edge1`) and the cubic `3t^2 - 2t^3` of `t = (x - edge0) /
    (edge1 - edge0)` between them."""
    t = ((x - edge0) / (edge1 - edge0)).clamp(0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def _luminance(linear: torch.Tensor) -> torch.Tensor:
    """Rec. 709 luminance `[..., 1, H, W]` of linear RGB `[..., 3, H, W]`."""
    r, g, b = _LUMINANCE
    return r * linear[..., 0:1, :, :] + g * linear[..., 1:2, :, :] + b * linear[..., 2:3, :, :]


def remove_shading(linear: torch.Tensor, strength: float, periodic: bool, sigma: float = DELIGHTING_SIGMA):
    """Removes the low-frequency shading of a linear RGB image `[..., 3, H, W]`, by `strength` in [0, 1].

    The shading is the luminance `Y` blurred with a Gaussian of `sigma` times each side (`gaussian_blur`, on the
    torus when `periodic`, else on the mirror extension). The delit colour is the colour times `g / shading`, with
    `g = mean(Y) / mean(Y / shading)` so that the delit luminance keeps the mean luminance; the result mixes the
    input and the delit colour linearly by `strength`. Values may leave [0, 1]; the caller clips.
    """
    luminance = _luminance(linear)
    height, width = luminance.shape[-2:]
    shading = gaussian_blur(luminance, (sigma * height, sigma * width), periodic=periodic).clamp(min=1e-4)
    flat_mean = (luminance / shading).mean(dim=(-2, -1), keepdim=True)
    gain = luminance.mean(dim=(-2, -1), keepdim=True) / flat_mean.clamp(min=1e-12)
    return linear * (1.0 + strength * (gain / shading - 1.0))


def adjust_basecolor(
    basecolor: torch.Tensor,
    delighting: float = 0.0,
    brightness: float = 0.0,
    saturation: float = 1.0,
    periodic: bool = True,
) -> torch.Tensor:
    """Delighting, exposure and saturation of an sRGB base colour `[..., 3, H, W]`, done in linear light.

    In order: `remove_shading` by `delighting` (its blur wraps around when `periodic`), a factor `2 ** brightness`,
    then `Y + saturation * (rgb - Y)` about the luminance `Y`; clipped to [0, 1] and encoded back to sRGB.
    """
    linear = srgb_to_linear(basecolor)
    if delighting:
        linear = remove_shading(linear, delighting, periodic)
    if brightness:
        linear = linear * 2.0**brightness
    if saturation != 1.0:
        luminance = _luminance(linear)
        linear = luminance + saturation * (linear - luminance)
    return linear_to_srgb(linear.clamp(0.0, 1.0))


def height_contrast_curve(height: torch.Tensor, contrast: float) -> torch.Tensor:
    """`f(h) = h^c / (h^c + (1 - h)^c)` of a height map in [0, 1]: monotonic, fixes 0, 0.5 and 1, symmetric
    (`f(1 - h) = 1 - f(h)`); `c > 1` steepens the middle (more contrast), `c < 1` flattens it."""
    rising = height.pow(contrast)
    falling = (1.0 - height).pow(contrast)
    return (rising / (rising + falling)).clamp(0.0, 1.0)


def height_curve_slope(
    height: torch.Tensor, contrast: float, limits: tuple[float, float] = HEIGHT_CURVE_SLOPE_LIMITS
) -> torch.Tensor:
    """The derivative `f'(h) = c h^(c-1) (1-h)^(c-1) / (h^c + (1-h)^c)^2` of `height_contrast_curve`, per pixel,
    clamped to `limits` (at the ends of [0, 1] it is 0 or infinite for `c != 1`). By the chain rule the slopes of
    `f(height)` are `f'(height)` times those of `height`."""
    h = height.clamp(1e-6, 1.0 - 1e-6)
    rising, falling = h.pow(contrast), (1.0 - h).pow(contrast)
    slope = contrast * rising * falling / (h * (1.0 - h) * (rising + falling) ** 2)
    return slope.clamp(*limits)


def adjust_roughness(
    roughness: torch.Tensor, level: float = 0.0, contrast: float = 1.0, output_range: tuple[float, float] = (0.0, 1.0)
) -> torch.Tensor:
    """`low + (high - low) * clip(0.5 + contrast * (r - 0.5) + level, 0, 1)` of a roughness map, `(low, high)` =
    `output_range`."""
    low, high = output_range
    levelled = (0.5 + contrast * (roughness - 0.5) + level).clamp(0.0, 1.0)
    return (low + (high - low) * levelled).clamp(0.0, 1.0)


def rust_likelihood(basecolor: torch.Tensor) -> torch.Tensor:
    """How much each pixel of an sRGB base colour `[..., 3, H, W]` looks like rust, in [0, 1] (`[..., 1, H, W]`).

    Rust is a saturated reddish to orange brown, mid to dark. The rule is the product of three smooth memberships
    of the pixel's HSV colour (sRGB values): its hue within 20 degrees of 20 (red-orange; fading out to 0 at 38
    degrees from it), its saturation (0 below 0.25, 1 above 0.45) and its value (0 below 0.06, 1 from 0.12 to 0.7,
    0 above 0.85). Bright warm metals (gold, polished copper) fall out by their value; dark tarnished copper or
    orange paint can read as rust.
    """
    r, g, b = basecolor[..., 0:1, :, :], basecolor[..., 1:2, :, :], basecolor[..., 2:3, :, :]
    # A hue within 58 degrees of 20 has red as its largest component; there the HSV value is r, the hue
    # 60 (g - b) / chroma degrees (in [-60, 60]) and the chroma r - min(g, b). Elsewhere the hue weight is 0.
    red_is_largest = r >= torch.maximum(g, b)
    chroma = (r - torch.minimum(g, b)).clamp(min=0.0)
    hue = 60.0 * (g - b) / chroma.clamp(min=1e-6)
    hue_weight = (1.0 - smoothstep(20.0, 38.0, (hue - 20.0).abs())) * red_is_largest
    saturation_weight = smoothstep(0.25, 0.45, chroma / r.clamp(min=1e-6))
    value_weight = smoothstep(0.06, 0.12, r) * (1.0 - smoothstep(0.7, 0.85, r))
    return hue_weight * saturation_weight * value_weight


# -------------------------------------------------------------------------------------------- what is neutral


def _changes_basecolor(a: MaterialAdjustments) -> bool:
    return a.delighting != 0.0 or a.brightness != 0.0 or a.saturation != 1.0


def _changes_normal(a: MaterialAdjustments) -> bool:
    return a.normal_strength != 1.0 or a.flip_green or a.height_contrast != 1.0 or a.height_scale != 1.0


def _changes_roughness(a: MaterialAdjustments) -> bool:
    return a.roughness_level != 0.0 or a.roughness_contrast != 1.0 or a.roughness_range != (0.0, 1.0)


def _changes_metalness(a: MaterialAdjustments, metal_mask: torch.Tensor | None) -> bool:
    return a.metalness != "estimate" or a.metal_threshold is not None or metal_mask is not None


# ---------------------------------------------------------------------------------------------------- materials


@dataclasses.dataclass(eq=False, repr=False)
class AdjustedMaterial(Material):
    """A `Material` made by `adjust_material`, which also holds the unadjusted material it was made from.

    Args:
        source: The unadjusted material (its metadata without `"adjustments"`); `None` behaves as a plain
            `Material`.
        metal_mask: The painted metal mask `[1, H, W]` the adjustments used, if any.

    `save` writes the folder as `Material.save` does, plus the source's maps (and `metal_mask.png`) in its
    `source/` sub-folder, so that `reapply_adjustments` and `chord adjust` can re-edit the settings. The source
    stays attached through `dataclasses.replace`: change the maps of an adjusted material with `adjust_material`
    (or `with_normal_convention`), not by replacing them, or the source no longer matches them.
    """

    source: Material | None = None
    metal_mask: torch.Tensor | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.source is not None:
            if not isinstance(self.source, Material):
                raise ValueError(f"`source` must be None or a Material, got {type(self.source).__name__}.")
            if self.source.size != self.size:
                raise ValueError(f"`source` must be {self.size} pixels like the material, got {self.source.size}.")
        if self.metal_mask is not None:
            self.metal_mask = _as_metal_mask(self.metal_mask, self.size)

    def _saved_source(self) -> tuple[MaterialFolderContent | None, dict[str, torch.Tensor] | None]:
        """The unadjusted source (and the painted mask) that `save` keeps in `source/`."""
        source = self.source
        if source is None:
            return None, None
        content = MaterialFolderContent(source.maps, source.normal_convention, source.metadata, source.tileable)
        return content, ({METAL_MASK_FILE: self.metal_mask} if self.metal_mask is not None else None)


def _as_metal_mask(mask: object, size: tuple[int, int]) -> torch.Tensor:
    """A painted mask as a float32 `[1, H, W]` tensor in [0, 1] of the material's `size`."""
    if isinstance(mask, torch.Tensor):
        tensor = mask.detach().cpu()
        if tensor.ndim == 2:
            tensor = tensor.unsqueeze(0)
        if tensor.ndim != 3 or tensor.shape[0] != 1:
            raise ValueError(f"`metal_mask` must be a [1, H, W] or [H, W] tensor, got shape {tuple(mask.shape)}.")
        if tensor.dtype == torch.uint8:
            tensor = tensor.float() / 255.0
        elif tensor.dtype == torch.bool:
            tensor = tensor.float()
        elif not tensor.is_floating_point():
            raise ValueError(f"`metal_mask` must be a floating-point, uint8 or bool tensor, got {tensor.dtype}.")
        tensor = tensor.float()
        if not torch.isfinite(tensor).all() or tensor.min() < 0.0 or tensor.max() > 1.0:
            raise ValueError("`metal_mask` must have finite values in [0, 1].")
    elif isinstance(mask, np.ndarray) or type(mask).__module__.startswith("PIL."):
        try:
            tensor = load_image(mask, channels=1, min_size=1)[0]
        except ValueError as err:
            raise ValueError(f"`metal_mask`: {err}") from err
    else:
        raise ValueError(f"`metal_mask` must be a torch.Tensor, NumPy array or PIL image, got {type(mask).__name__}.")
    if tuple(tensor.shape[-2:]) != tuple(size):
        raise ValueError(
            f"`metal_mask` must be the material's size {size[1]}x{size[0]} (width x height), got "
            f"{tensor.shape[-1]}x{tensor.shape[-2]}."
        )
    return tensor.contiguous()


def _baked_metadata(metadata: dict[str, Any]) -> dict[str, Any]:
    """A copy of `metadata` whose recorded adjustments (if any) are moved to the end of `"baked_adjustments"`: the
    maps they made have become a source."""
    baked = dict(metadata)
    previous = baked.pop("adjustments", None)
    if previous:
        baked["baked_adjustments"] = [*baked.get("baked_adjustments", []), previous]
    return baked


def adjust_material(
    material: Material,
    adjustments: MaterialAdjustments | Mapping[str, Any] | None = None,
    /,
    *,
    metal_mask: object = None,
    **settings: Any,
) -> Material:
    """Corrects a material's maps; a new material, the input left untouched.

    Args:
        material: The material to correct (its maps are the source of the result).
        adjustments: `MaterialAdjustments` (or a mapping of its fields); `None`: neutral.
        metal_mask: A painted mask, metal where painted (mixed by the mask's value: `m + mask * (1 - m)`): a
            `[1, H, W]` or `[H, W]` tensor in [0, 1], or a NumPy array or PIL image (8 or 16 bits, or float in
            [0, 1]; colour is reduced to luma), of the material's size.
        **settings: `MaterialAdjustments` fields, overriding those of `adjustments`.

    Returns:
        With neutral settings and no mask, a copy of `material` whose maps are the input's own tensors (bit
        identical). Otherwise an `AdjustedMaterial`: maps not concerned by the settings are the input's tensors,
        the others new; `metadata` is the input's with `"adjustments"` = the non-neutral settings (and
        `"metal_mask": "metal_mask.png"` with a mask) and `"height_scale"` multiplied by `height_scale`; `source`
        is the input itself when it is a plain `Material` recording no adjustments, else a plain copy of it whose
        recorded adjustments are moved to `"baked_adjustments"` (they are baked into its maps). The
        normal stays unit length and consistent with the adjusted height: its slopes are multiplied per pixel by
        `normal_strength * height_scale * f'(height)`, `f` the height curve (`height_curve_slope`).

    Raises:
        ValueError: For an unknown setting (listing the known ones), a bad value (naming the field) or a mask of the
            wrong size or kind.
    """
    if not isinstance(material, Material):
        raise ValueError(f"`material` must be a Material, got {type(material).__name__}.")
    if adjustments is None:
        adjustments = MaterialAdjustments()
    elif isinstance(adjustments, Mapping):
        adjustments = MaterialAdjustments.from_dict(adjustments)
    elif not isinstance(adjustments, MaterialAdjustments):
        raise ValueError(
            f"`adjustments` must be None, a MaterialAdjustments or a mapping, got {type(adjustments).__name__}."
        )
    if settings:
        adjustments = adjustments.replace(**settings)
    mask = _as_metal_mask(metal_mask, material.size) if metal_mask is not None else None
    resolved = adjustments.resolved()
    if adjustments.is_neutral and mask is None:
        return dataclasses.replace(material, metadata=dict(material.metadata))

    maps = dict(material.maps)
    periodic = material.tileable
    if _changes_basecolor(resolved):
        maps["basecolor"] = adjust_basecolor(
            material.basecolor, resolved.delighting, resolved.brightness, resolved.saturation, periodic
        )
    if _changes_normal(resolved):
        normal = material.normal
        if resolved.flip_green:
            normal = torch.cat([normal[0:1], 1.0 - normal[1:2], normal[2:3]], dim=0)
        factor: float | torch.Tensor = resolved.normal_strength * resolved.height_scale
        if resolved.height_contrast != 1.0:
            factor = factor * height_curve_slope(material.height, resolved.height_contrast)
        if not (isinstance(factor, float) and factor == 1.0):
            normal = scale_normal_slopes(normal, factor)
        maps["normal"] = normal
    if resolved.height_contrast != 1.0:
        maps["height"] = height_contrast_curve(material.height, resolved.height_contrast)
    if _changes_roughness(resolved):
        maps["roughness"] = adjust_roughness(
            material.roughness, resolved.roughness_level, resolved.roughness_contrast, resolved.roughness_range
        )
    if _changes_metalness(resolved, mask):
        maps["metalness"] = _adjusted_metalness(material.metalness, maps["basecolor"], resolved, mask)
    if resolved.ambient_occlusion_strength != 1.0 and material.ambient_occlusion is not None:
        strength = resolved.ambient_occlusion_strength
        occlusion = material.ambient_occlusion
        maps["ambient_occlusion"] = torch.ones_like(occlusion) if strength == 0.0 else occlusion.pow(strength)

    source_metadata = _baked_metadata(material.metadata)
    metadata = dict(source_metadata)
    recorded = adjustments.to_dict()
    if mask is not None:
        recorded["metal_mask"] = METAL_MASK_FILE
    metadata["adjustments"] = recorded
    if resolved.height_scale != 1.0:
        metadata["height_scale"] = float(source_metadata.get("height_scale") or 1.0) * resolved.height_scale
    if type(material) is Material and source_metadata == material.metadata:
        source = material  # already a plain, unadjusted material (and not validated a second time)
    else:
        source = Material(
            **material.maps,
            normal_convention=material.normal_convention,
            metadata=source_metadata,
            tileable=material.tileable,
        )
    return AdjustedMaterial(
        **maps,
        normal_convention=material.normal_convention,
        metadata=metadata,
        tileable=material.tileable,
        source=source,
        metal_mask=mask,
    )


def _adjusted_metalness(
    metalness: torch.Tensor, basecolor: torch.Tensor, resolved: MaterialAdjustments, mask: torch.Tensor | None
) -> torch.Tensor:
    """The metalness of the resolved mode, threshold and mask (see `MaterialAdjustments`)."""
    evidence = None
    if resolved.metal_threshold is not None:
        t, w = resolved.metal_threshold, METAL_THRESHOLD_WIDTH
        evidence = smoothstep(t - w, t + w, metalness)
    mode = resolved.metalness
    if mode == "none":
        metal = torch.zeros_like(metalness)
    elif mode == "all":
        metal = torch.ones_like(metalness)
    elif mode == "rust_free":
        metal = 1.0 - rust_likelihood(basecolor)
        if evidence is not None:
            metal = metal * evidence
    else:
        metal = evidence if evidence is not None else metalness
    if mask is not None:
        metal = metal + mask * (1.0 - metal)
    return metal.clamp(0.0, 1.0)


# ------------------------------------------------------------------------------------------------ saved folders


def load_source_material(folder: str | os.PathLike) -> Material:
    """The unadjusted material of a saved material folder: its `source/` sub-folder when it has one, else the
    folder's own maps."""
    source = source_folder(folder)
    return Material.load(source if source is not None else folder)


def recorded_adjustments(folder: str | os.PathLike) -> dict[str, Any]:
    """The adjustment settings recorded in a material folder's material.json (`metadata["adjustments"]`, without
    `"metal_mask"`) when the folder has a `source/` they apply to; `{}` without one (adjustments a folder records
    without its source were baked into its maps)."""
    if source_folder(folder) is None:
        return {}
    recorded = read_sidecar(folder).get("metadata", {}).get("adjustments") or {}
    if not isinstance(recorded, dict):
        raise ValueError(f"`folder` {str(folder)!r}: metadata.adjustments must be an object, got {recorded!r}.")
    return {name: value for name, value in recorded.items() if name != "metal_mask"}


def load_metal_mask(folder: str | os.PathLike) -> torch.Tensor | None:
    """The painted metal mask `[1, H, W]` a material folder's adjustments use (`source/metal_mask.png`), or `None`
    when they use none."""
    source = source_folder(folder)
    if source is None:
        return None
    recorded = read_sidecar(folder).get("metadata", {}).get("adjustments") or {}
    if not isinstance(recorded, dict) or "metal_mask" not in recorded:
        return None
    return load_image(source / METAL_MASK_FILE, channels=1, min_size=1)[0]


def reapply_adjustments(folder: str | os.PathLike) -> Material:
    """`adjust_material(source, recorded settings, metal_mask=recorded mask)` of a saved material folder, in the
    folder's normal convention: the folder's maps again, up to their 8/16-bit quantisation (the source's
    quantisation is amplified by the settings' gain). A folder without `source/` gives its own maps."""
    source = load_source_material(folder)
    adjusted = adjust_material(
        source, MaterialAdjustments.from_dict(recorded_adjustments(folder)), metal_mask=load_metal_mask(folder)
    )
    convention = read_sidecar(folder).get("normal_convention", adjusted.normal_convention)
    if convention != adjusted.normal_convention:
        normal = convert_normal_convention(adjusted.normal.unsqueeze(0), adjusted.normal_convention, convention)[0]
        adjusted = dataclasses.replace(adjusted, normal=normal, normal_convention=convention)
    return adjusted
