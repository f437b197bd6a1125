"""The maps a material holds: their names, which are required, their channels and how their values are read."""

from __future__ import annotations

__all__ = ["MAP_CHANNELS", "MAP_COLOR_SPACES", "MAP_NAMES", "REQUIRED_MAPS"]

MAP_NAMES: tuple[str, ...] = ("basecolor", "normal", "height", "roughness", "metalness", "ambient_occlusion")
REQUIRED_MAPS: tuple[str, ...] = MAP_NAMES[:5]

MAP_CHANNELS: dict[str, int] = {
    "basecolor": 3,
    "normal": 3,
    "height": 1,
    "roughness": 1,
    "metalness": 1,
    "ambient_occlusion": 1,
}
# How the values of each map are to be interpreted by a renderer: only the base colour is a colour (sRGB
# encoded); roughness, metalness and occlusion are linear scalars, and normal and height are data ("Non-Color" in
# Blender's terms).
MAP_COLOR_SPACES: dict[str, str] = {
    "basecolor": "srgb",
    "normal": "non-color",
    "height": "non-color",
    "roughness": "linear",
    "metalness": "linear",
    "ambient_occlusion": "linear",
}
