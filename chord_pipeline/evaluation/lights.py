"""The lights of the paper's evaluation (section 5.3) and of its training pairs (section 4.2).

The paper renders every test material "under four directional lights positioned at the image corners" and
measures *Relit* under "nine predefined point lights and directional lights" without listing them; the nine here
are this project's definition, stated once: the four corner directional lights at 45 degrees elevation, four point
lights above the middle of each edge, and one point light above the centre, all in Chord's light colour.
"""

from __future__ import annotations

import math

import torch

from ..physics.render import CHORD_LIGHT_COLOR, CHORD_POINT_POWER, Lights

CORNER_AZIMUTHS = (45.0, 135.0, 225.0, 315.0)
# The reference's light elevation component: (cos a, sin a, sqrt(0.5)) is the direction the estimator assumes.
CHORD_ELEVATION_Z = math.sqrt(0.5)
POINT_LIGHT_HEIGHT = 6.0
EDGE_OFFSET = 3.5


def chord_light(azimuth_degrees: torch.Tensor | float) -> Lights:
    """Chord's directional light at an azimuth (degrees, screen convention of `Lights.from_angles`), with the
    unnormalised elevation component `sqrt(0.5)` that the reference's light search returns (reference section 5.9),
    so a rendering made with it is what the estimator expects."""
    azimuth = torch.deg2rad(torch.as_tensor(azimuth_degrees, dtype=torch.float32)).reshape(-1)
    # Screen azimuth -> (row, col): "up" on screen is -row.
    direction = torch.stack(
        [-torch.sin(azimuth), torch.cos(azimuth), torch.full_like(azimuth, CHORD_ELEVATION_Z)], dim=-1
    )
    return Lights.directional(direction, normalize=False)


def corner_lights() -> Lights:
    """The paper's four evaluation lights: directional, from the image corners."""
    return chord_light(torch.tensor(CORNER_AZIMUTHS))


def relit_lights() -> Lights:
    """Nine lights for the *Relit* metric: 4 corner directional, 4 edge point lights, 1 central point light."""
    edges = torch.tensor(
        [[-EDGE_OFFSET, 0.0], [EDGE_OFFSET, 0.0], [0.0, -EDGE_OFFSET], [0.0, EDGE_OFFSET], [0.0, 0.0]]
    )
    positions = torch.cat([edges, torch.full((5, 1), POINT_LIGHT_HEIGHT)], dim=1)
    # Point lights fall off with the squared distance: scale the power so the centre is as bright as Chord's
    # reference point light at (0, 0, 10).
    power = CHORD_POINT_POWER * (POINT_LIGHT_HEIGHT / 10.0) ** 2
    return Lights.cat([corner_lights(), Lights.point(positions, CHORD_LIGHT_COLOR, power)])


def random_training_light(generator: torch.Generator | None = None) -> Lights:
    """A directional light from a uniformly random azimuth (the paper's training setup)."""
    azimuth = torch.rand((), generator=generator) * 360.0
    return chord_light(azimuth)
