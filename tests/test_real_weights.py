"""Checks with the published Chord v1 weights, on a user's machine or an accelerator. Skipped unless the weights
are present: set CHORD_CHECKPOINT to a local chord_v1.safetensors, or have it in the hub cache. Run them with
`make test-weights`."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
import torch

from chord_pipeline import load_image, seam_score

pytestmark = pytest.mark.weights
IMAGES = Path(__file__).resolve().parents[1].parent / "shared" / "images"


@pytest.fixture(scope="module")
def pipe():
    from chord_pipeline import ChordPipeline
    from chord_pipeline.models.official_checkpoint import ChordWeightsNotFoundError, resolve_checkpoint
    from chord_pipeline.utils.devices import choose_device, choose_dtype

    previous = os.environ.get("HF_HUB_OFFLINE")
    os.environ["HF_HUB_OFFLINE"] = "1"  # the cache or a local file only: never a download inside the tests
    try:
        path = resolve_checkpoint(os.environ.get("CHORD_CHECKPOINT"))
    except ChordWeightsNotFoundError as error:
        pytest.skip(f"the Chord v1 weights are not available: {error}")
    finally:
        if previous is None:
            os.environ.pop("HF_HUB_OFFLINE")
        else:
            os.environ["HF_HUB_OFFLINE"] = previous
    device = choose_device()
    pipe = ChordPipeline.from_official_checkpoint(path, torch_dtype=choose_dtype(device)).to(device)
    pipe.set_progress_bar_config(disable=True)
    return pipe


@pytest.fixture(scope="module")
def texture() -> torch.Tensor:
    if not (IMAGES / "stone.jpg").is_file():
        pytest.skip(f"example textures not found in {IMAGES}")
    return load_image(IMAGES / "stone.jpg")


def test_real_weights_give_plausible_tileable_maps(pipe, texture) -> None:
    out = pipe(texture, processing_resolution=512, output_type="pt")
    assert out.basecolor.shape == texture.shape
    # Basecolor keeps the texture's overall colour; normals point mostly out of the surface.
    assert (out.basecolor.mean(dim=(2, 3)) - texture.mean(dim=(2, 3))).abs().max() < 0.25
    assert (out.normal[:, 2] * 2 - 1).mean() > 0.7
    for name in ("basecolor", "normal", "height", "roughness"):
        assert seam_score(getattr(out, name)).item() < 2.0, name


def test_real_weights_reference_padding_runs(pipe, texture) -> None:
    pipe.set_padding("zeros")
    try:
        out = pipe(texture, processing_resolution=512, output_type="pt")
    finally:
        pipe.set_padding("seamless")
    assert torch.isfinite(out.roughness).all() and out.metalness.min() >= 0
