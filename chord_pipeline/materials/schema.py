"""The maps a material holds: their names, which are required, their channels and how their values are read.

The facts per map are stated once, in `chord_pipeline.maps.MAP_PROPERTIES`; this module names them for the
material layer and adds which maps a material requires.
"""

from __future__ import annotations

from ..maps import MAP_CHANNELS, MAP_COLOR_SPACES, MAP_NAMES, MAP_PROPERTIES

__all__ = ["MAP_CHANNELS", "MAP_COLOR_SPACES", "MAP_NAMES", "MAP_PROPERTIES", "REQUIRED_MAPS"]

# Every map but ambient occlusion.
REQUIRED_MAPS: tuple[str, ...] = MAP_NAMES[:5]
