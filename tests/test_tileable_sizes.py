"""Tileable at every size: a periodic input keeps its period through every path of both estimators.

The networks need sizes that are multiples of their total stride (4 for the tiny Chord model built here). A tileable
input of another size is resampled periodically to one and back, never wrap-padded by a partial period: padding 30
rows to 32 by repeating the first two after the last makes the networks see a torus of period 32 whose content
jumps at the seam, and the maps of a shifted input are no longer the shifted maps.

Resampling from size `n` to `m` commutes with a circular shift by `s` pixels exactly when `s * m / n` is an integer
(the sampling grid then maps onto itself), and the networks are equivariant to shifts by multiples of their stride.
So the shifts below are the ones the method represents exactly: 30 -> 32 rows with `s = 15` (-> 16), 50 -> 48
columns with `s = 25` (-> 24), and so on for each path. Chord's weights are float64 (as in `test_pipeline_chord.py`:
in float32 a shifted input is rounded differently and can flip a grid-search pick), the grid search orthographic
(the perspective camera sits above the image centre, a documented deviation that moves with the content) and the
light fixed (its search looks at the whole image).
"""

from __future__ import annotations

import math

import pytest
import torch
from chord_support import periodic_noise, tiny_chord

from chord_pipeline.pipelines.chord import ChordPipeline
from chord_pipeline.pipelines.classic import ClassicChordEstimator
from chord_pipeline.utils.image_ops import resize_periodic

pytestmark = pytest.mark.usefixtures("one_thread")

MAPS = ("basecolor", "normal", "roughness", "metalness", "height", "ambient_occlusion")
FIXED_LIGHT = torch.tensor([0.6, -0.5, math.sqrt(0.5)])
FLOAT64_TOL = 1e-5
# (input height, width), call arguments, a shift the path represents exactly, the size the networks work at.
CHORD_PATHS = {
    "native": ((30, 50), {"processing_resolution": 0}, (15, 25), (32, 48)),
    "processing size": ((30, 50), {"processing_resolution": 24}, (15, 25), (16, 24)),
    "tiled": ((62, 98), {"processing_resolution": 32, "tiled": True, "tile_overlap": 0.5}, (31, 49), (64, 96)),
}


@pytest.fixture(scope="module")
def chord64() -> ChordPipeline:
    pipe = tiny_chord("seamless", torch.float64)
    assert pipe.size_multiple == 4
    return pipe


def shift_errors(estimator, image: torch.Tensor, shift: tuple[int, int], **kwargs) -> dict[str, float]:
    out = estimator(image, light_direction=FIXED_LIGHT, output_type="pt", **kwargs)
    shifted = estimator(image.roll(shift, dims=(-2, -1)), light_direction=FIXED_LIGHT, output_type="pt", **kwargs)
    return {
        name: (getattr(out, name).roll(shift, dims=(-2, -1)) - getattr(shifted, name)).abs().max().item()
        for name in MAPS
    }


@pytest.mark.parametrize("path", list(CHORD_PATHS))
def test_chord_maps_of_a_shifted_input_are_the_shifted_maps(chord64, path):
    (height, width), kwargs, shift, work_size = CHORD_PATHS[path]
    assert height % chord64.size_multiple and width % chord64.size_multiple  # sizes that are not multiples
    image = periodic_noise((height, width), seed=1, cutoff=8.0)
    errors = shift_errors(chord64, image, shift, grid_search_view="orthographic", **kwargs)
    assert max(errors.values()) <= FLOAT64_TOL, errors


@pytest.mark.parametrize("path", list(CHORD_PATHS))
def test_chord_networks_see_the_inputs_own_period(chord64, path, monkeypatch):
    """What the chain runs on is the input resampled periodically to a multiple of the stride (tiles of it in tiled
    mode): the input's own periodic signal, not a torus of another period."""
    (height, width), kwargs, _, work_size = CHORD_PATHS[path]
    image = periodic_noise((height, width), seed=2, cutoff=8.0)
    seen: list[torch.Tensor] = []
    real_run_chain = ChordPipeline.run_chain

    def recording(self, work, *args, **kw):
        seen.append(work.detach().clone())
        return real_run_chain(self, work, *args, **kw)

    monkeypatch.setattr(ChordPipeline, "run_chain", recording)
    chord64(image, light_direction=FIXED_LIGHT, grid_search_view="orthographic", output_type="pt", **kwargs)
    expected = resize_periodic(image, work_size)
    if kwargs.get("tiled"):
        tile = kwargs["processing_resolution"]
        assert seen and all(tuple(t.shape[-2:]) == (tile, tile) for t in seen)
        # Every tile is a window of the periodic resample, wrapped around its borders.
        windows = [
            expected.roll((-row, -col), dims=(-2, -1))[..., :tile, :tile]
            for row in range(0, work_size[0], chord64.size_multiple)
            for col in range(0, work_size[1], chord64.size_multiple)
        ]
        for crop in seen:
            assert any(torch.equal(crop, window) for window in windows)
    else:
        assert len(seen) == 1 and torch.equal(seen[0], expected)


def test_non_periodic_inputs_keep_their_padding(chord64, monkeypatch):
    """An input that does not tile is still padded by replication at native size, then cropped back."""
    image = periodic_noise((30, 50), seed=3, cutoff=8.0)
    seen: list[torch.Tensor] = []
    real_run_chain = ChordPipeline.run_chain
    monkeypatch.setattr(
        ChordPipeline,
        "run_chain",
        lambda self, work, *a, **k: seen.append(work) or real_run_chain(self, work, *a, **k),
    )
    out = chord64(image, processing_resolution=0, tileable=False, light_direction=FIXED_LIGHT, output_type="pt")
    assert tuple(seen[0].shape[-2:]) == (32, 52) and torch.equal(seen[0][..., :30, :50], image)
    assert tuple(out.basecolor.shape[-2:]) == (30, 50)


CLASSIC_PATHS = {
    "native": ((30, 50), {"processing_resolution": 0}, (15, 25)),
    "processing size": ((30, 50), {"processing_resolution": 24}, (15, 25)),  # -> 14x24: shifts 7, 12
    "tiled": ((62, 98), {"processing_resolution": 32, "tiled": True}, (31, 49)),
}


@pytest.mark.parametrize("path", list(CLASSIC_PATHS))
def test_classic_maps_of_a_shifted_input_are_the_shifted_maps(path):
    """The classic estimator's steps know no position: the same property, with the bounds of
    `test_classic.py::test_circular_shift_gives_the_shifted_maps` (it runs in float32: its metal vote and its
    roughness levels flip at a few near-tied pixels)."""
    (height, width), kwargs, shift = CLASSIC_PATHS[path]
    estimator = ClassicChordEstimator()
    image = periodic_noise((height, width), seed=4, cutoff=8.0)
    out = estimator(image, output_type="pt", **kwargs)
    shifted = estimator(image.roll(shift, dims=(-2, -1)), output_type="pt", **kwargs)
    for name in ("basecolor", "normal", "height"):
        expected = getattr(out, name).roll(shift, dims=(-2, -1))
        assert (getattr(shifted, name) - expected).abs().max() <= 2e-3, name
    assert (shifted.roughness - out.roughness.roll(shift, dims=(-2, -1))).abs().mean() <= 0.01
    assert (shifted.metalness == out.metalness.roll(shift, dims=(-2, -1))).float().mean() >= 0.995


def test_a_calls_padding_equals_the_in_place_switch_with_the_loaders_fast_paths():
    """The loaders turn on channels-last and the sub-pixel upsamplers, whose forward pads by itself: a call's own
    `padding` (modules unswitched) must compute what switching the modules in place computes."""
    pipe = tiny_chord("zeros", torch.float64)
    pipe.set_memory_format(torch.channels_last)
    assert pipe.unet.num_upsamplers and pipe.vae is not None
    pipe.set_fast_upsampling(True)
    image = periodic_noise((32, 32), seed=5, cutoff=8.0)
    kwargs = {"processing_resolution": 0, "light_direction": FIXED_LIGHT, "output_type": "pt"}
    per_call = pipe(image, padding="seamless", grid_search_view="orthographic", **kwargs)
    pipe.set_padding("seamless")
    in_place = pipe(image, grid_search_view="orthographic", **kwargs)
    for name in MAPS:
        assert torch.equal(getattr(per_call, name), getattr(in_place, name)), name
