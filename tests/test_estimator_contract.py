"""One `MaterialEstimator` contract that every implementation honours: each estimator is called through it with every
argument the protocol declares, and gives what the protocol says."""

from __future__ import annotations

import inspect
import math
import re

import numpy as np
import pytest
import torch
from chord_support import tiny_chord

from chord_pipeline.pipelines.chord import ChordPipelineOutput
from chord_pipeline.pipelines.chord.estimation import MaterialEstimator
from chord_pipeline.pipelines.classic import ClassicChordEstimator
from chord_pipeline.utils.validation import MIN_TEXTURE_SIDE, size_problem

pytestmark = pytest.mark.usefixtures("one_thread")

DECLARED = [name for name in inspect.signature(MaterialEstimator.__call__).parameters if name != "self"]


ESTIMATORS = {"chord": tiny_chord, "classic": ClassicChordEstimator}


@pytest.fixture(scope="module", params=list(ESTIMATORS))
def estimator(request):
    return ESTIMATORS[request.param]()


def test_the_protocol_declares_the_arguments_every_front_end_passes():
    assert DECLARED == [
        "image",
        "processing_resolution",
        "light_direction",
        "grid_search_view",
        "tiled",
        "output_type",
        "return_dict",
        "ambient_occlusion_strength",
        "tileable",
    ]


def test_every_estimator_declares_the_protocol_arguments_with_its_defaults(estimator):
    assert isinstance(estimator, MaterialEstimator) and estimator.size_multiple >= 1
    protocol = inspect.signature(MaterialEstimator.__call__).parameters
    own = inspect.signature(type(estimator).__call__).parameters
    for name in DECLARED:
        assert name in own, f"{type(estimator).__name__} does not take `{name}`"
        assert own[name].default == protocol[name].default, name


@pytest.mark.parametrize("tileable", [None, True, False])
@pytest.mark.parametrize("tiled", [False, True])
def test_every_estimator_takes_every_declared_argument(estimator, tiled, tileable):
    image = torch.rand(1, 3, 24, 40, generator=torch.Generator().manual_seed(0))
    output = estimator(
        image,
        processing_resolution=16,
        light_direction=torch.tensor([0.6, -0.5, math.sqrt(0.5)]),
        grid_search_view="orthographic",
        tiled=tiled,
        output_type="np",
        return_dict=True,
        ambient_occlusion_strength=0.5,
        tileable=tileable,
    )
    assert isinstance(output, ChordPipelineOutput)
    for name, channels in (("basecolor", 3), ("normal", 3), ("roughness", 1), ("height", 1), ("ambient_occlusion", 1)):
        value = getattr(output, name)
        assert isinstance(value, np.ndarray) and value.shape == (1, 24, 40, channels), name
    torch.testing.assert_close(output.light_direction, torch.tensor([[0.6, -0.5, math.sqrt(0.5)]]))
    as_tuple = estimator(image, processing_resolution=16, output_type="pt", return_dict=False)
    assert isinstance(as_tuple, tuple) and len(as_tuple) == 7  # the AO last (default strength 1)
    without_ao = estimator(image, processing_resolution=16, output_type="pil", ambient_occlusion_strength=0)
    assert "ambient_occlusion" not in without_ao and len(without_ao.basecolor) == 1


def test_tileable_false_runs_without_wrap_around(estimator):
    """`tileable=False`: the borders do not wrap, so the maps of a non-tiling input differ from the periodic ones."""
    image = torch.rand(1, 3, 24, 24, generator=torch.Generator().manual_seed(1))
    periodic = estimator(image, processing_resolution=0, output_type="pt", tileable=None)
    flat = estimator(image, processing_resolution=0, output_type="pt", tileable=False)
    assert (periodic.normal - flat.normal).abs().max() > 1e-3


@pytest.mark.parametrize(
    "kwargs, argument",
    [
        ({"grid_search_view": "fisheye"}, "grid_search_view"),
        ({"tileable": "yes"}, "tileable"),
        ({"processing_resolution": -1}, "processing_resolution"),
        ({"output_type": "jpeg"}, "output_type"),
        ({"ambient_occlusion_strength": -1.0}, "ambient_occlusion_strength"),
    ],
)
def test_bad_declared_arguments_name_themselves(estimator, kwargs, argument):
    with pytest.raises(ValueError, match=f"`{argument}`"):
        estimator(torch.rand(1, 3, 16, 16), **kwargs)


@pytest.mark.parametrize("size", [(1, 1), (7, 64), (64, 7)])
def test_one_minimum_texture_size_worded_for_people(size):
    """The estimators, `chord estimate` and the app share one rule (`MIN_TEXTURE_SIDE`), in one wording."""
    height, width = size
    expected = f"is {width}x{height} pixels; it must be at least {MIN_TEXTURE_SIDE} px on each side"
    assert size_problem(width, height) == expected
    with pytest.raises(ValueError, match=re.escape(f"`image` {expected}.")):
        ClassicChordEstimator()(torch.rand(1, 3, height, width), output_type="pt")
    assert size_problem(MIN_TEXTURE_SIDE, MIN_TEXTURE_SIDE) is None
