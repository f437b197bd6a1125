"""The lights of the paper's evaluation (section 5.3) and of its training pairs (section 4.2), under the names they
had here; they are defined once, in `chord_pipeline.physics.lighting`."""

from __future__ import annotations

from ..physics.lighting import (
    CORNER_AZIMUTHS,
    EDGE_OFFSET,
    LIGHT_ELEVATION,
    POINT_LIGHT_HEIGHT,
    chord_light,
    corner_lights,
    random_training_light,
    relit_lights,
)

__all__ = [
    "CHORD_ELEVATION_Z",
    "CORNER_AZIMUTHS",
    "EDGE_OFFSET",
    "POINT_LIGHT_HEIGHT",
    "chord_light",
    "corner_lights",
    "random_training_light",
    "relit_lights",
]

CHORD_ELEVATION_Z = LIGHT_ELEVATION
