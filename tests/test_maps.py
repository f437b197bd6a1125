"""The one table of maps and chain targets (`chord_pipeline.maps`), the rou_met packing, and Chord's one light."""

from __future__ import annotations

import math

import pytest
import torch

from chord_pipeline.maps import (
    CHAIN_STEPS,
    INPUT_KINDS,
    MAP_CHANNELS,
    MAP_NAMES,
    TARGET_PROPERTIES,
    TARGETS,
    pack_rou_met,
    split_rou_met,
)
from chord_pipeline.physics.lighting import CHORD_LIGHT, CHORD_LIGHT_AZIMUTH, LIGHT_ELEVATION, chord_light
from chord_pipeline.physics.render import Lights
from chord_pipeline.pipelines.chord.chain import chain_input, run_chord_chain


def test_rou_met_packing_round_trips_and_leaves_channel_2_unused() -> None:
    roughness, metalness = torch.rand(2, 1, 5, 7), (torch.rand(2, 1, 5, 7) > 0.5).float()
    packed = pack_rou_met(roughness, metalness)
    assert packed.shape == (2, 3, 5, 7)
    assert torch.equal(packed[:, 0:1], roughness) and torch.equal(packed[:, 1:2], metalness)
    assert torch.equal(packed[:, 2], torch.zeros(2, 5, 7))
    noisy = packed.clone()
    noisy[:, 2] = 0.7  # a decoded prediction's unused channel is not zero; splitting ignores it
    assert all(torch.equal(a, b) for a, b in zip(split_rou_met(noisy), (roughness, metalness), strict=True))


@pytest.mark.parametrize(
    "call, argument",
    [
        (lambda: pack_rou_met(torch.rand(1, 1, 4, 4), torch.rand(1, 1, 4, 5)), "metalness"),
        (lambda: pack_rou_met(torch.rand(1, 2, 4, 4), torch.rand(1, 2, 4, 4)), "roughness"),
        (lambda: split_rou_met(torch.rand(1, 2, 4, 4)), "rou_met"),
    ],
)
def test_rou_met_packing_rejects_wrong_shapes(call, argument: str) -> None:
    with pytest.raises(ValueError, match=f"`{argument}`"):
        call()


def test_tables_agree() -> None:
    assert MAP_NAMES[:5] == ("basecolor", "normal", "height", "roughness", "metalness")
    assert [MAP_CHANNELS[name] for name in MAP_NAMES] == [3, 3, 1, 1, 1, 1]
    assert TARGETS == ("basecolor", "normal", "rou_met")
    assert CHAIN_STEPS == tuple((name, spec.inputs) for name, spec in TARGET_PROPERTIES.items())
    assert all(set(kinds) <= set(INPUT_KINDS) for _, kinds in CHAIN_STEPS)


def test_the_chain_feeds_each_step_the_inputs_it_declares() -> None:
    """`run_chord_chain` reads its steps from `CHAIN_STEPS`: each prediction gets exactly the declared input kinds,
    and each input image is encoded once."""
    encoded, seen = [], []

    def encode(image: torch.Tensor) -> torch.Tensor:
        encoded.append(image)
        return torch.full((image.shape[0], 4, 2, 2), float(len(encoded)))

    def predict(target: str, conditions: dict[str, torch.Tensor]) -> torch.Tensor:
        seen.append((target, tuple(conditions)))
        return torch.full((1, 3, 16, 16), 0.5)

    image = torch.rand(1, 3, 16, 16, generator=torch.Generator().manual_seed(0))
    raw = run_chord_chain(image, encode, predict)
    assert tuple(seen) == CHAIN_STEPS
    assert len(encoded) == 3  # render, approxIrr, approxRM
    assert list(raw) == ["basecolor", "approxIrr", "light_direction", "normal", "approxRM", "rou_met"]
    assert torch.equal(raw["approxRM"][:, 2], torch.zeros(1, 16, 16))
    with pytest.raises(ValueError, match="`kind`"):
        chain_input("noise", {"render": image}, None, "perspective")


def test_chord_light_is_one_light() -> None:
    """`CHORD_LIGHT`, its azimuth and `chord_light()` (the light search's unnormalised form) are one direction."""
    assert CHORD_LIGHT_AZIMUTH == 135.0
    searched = chord_light().vectors[0].double()
    assert searched[2].item() == pytest.approx(LIGHT_ELEVATION)
    assert searched[:2].norm().item() == pytest.approx(1.0)
    direction = torch.tensor(CHORD_LIGHT, dtype=torch.float64)
    torch.testing.assert_close(searched / searched.norm(), direction / direction.norm())
    torch.testing.assert_close(Lights.directional().vectors[0].double(), direction / math.sqrt(3.0))
