"""Tests of `ChordPipeline`.

- Fidelity to the official implementation, with the tiny golden weights (official key layout, random values,
  float32) read from `../shared/golden`: stage by stage, each stage fed the stored upstream tensors, with the
  tolerances of `golden/README.md`, and end to end. A clone without that folder skips these (CI fails instead).
- Everything else runs in any clone, offline, on a tiny pipeline built in code with seeded random weights
  (`get_dummy_components`) and on inputs made in code: the call's API (output types, sizes, input formats, batching,
  a caller-given light, save/load, argument checks); seamlessness (with `padding="seamless"` the chain is
  equivariant to circular shifts by multiples of the networks' total stride, so its maps tile; the reference
  paddings are not); tiled mode.

Two runs that should agree are compared with the weights in float64 (`tiny64`) wherever roughness and metalness
take part. Their grid search picks one of 82 candidates per pixel, and at a few pixels the best two are so close
that float32 rounding (other kernels for a batch, another memory alignment after loading, a shifted input) flips
the pick: a roughness step of 5/255 or a metalness step of 1, which the rou_met step spreads over its
neighbourhood. So a float32 bound on them passes or fails with the machine. With float64 weights the networks of two
such runs agree to ~1e-16; the chain hands its maps between stages in float32, so they round to the same bits (a
last-place difference needs a float64 result within ~1e-16 of a float32 rounding boundary; measured: none), and
the grid search, run on the same bits, picks the same candidates.
"""

from __future__ import annotations

import inspect
import math
from pathlib import Path

import numpy as np
import PIL.Image
import pygltflib
import pytest
import torch
from chord_support import (
    MAP_NAMES,
    changed_picks,
    end_to_end_figures,
    golden_case,
    golden_pipeline,
    max_abs,
    mean_abs,
    padding,
    periodic_noise,
    roll,
    run,
    shift_errors,
    stage_figures,
    tiny_chord,
)
from concurrency import run_at_once
from diffusers.models.upsampling import Upsample2D

from chord_pipeline import Material, seam_score
from chord_pipeline.materials.gltf import export_glb, load_glb
from chord_pipeline.models.seamless import get_conv_padding
from chord_pipeline.physics.grid_search import search_roughness_metalness
from chord_pipeline.pipelines.chord import ChordPipeline, ChordPipelineOutput
from chord_pipeline.training.initialization import random_components

pytestmark = pytest.mark.usefixtures("one_thread")

CASES = (0, 1, 2)
CASE_PADDING = {0: "zeros", 1: "zeros", 2: "circular"}
MAP_CHANNELS = {"basecolor": 3, "normal": 3, "roughness": 1, "metalness": 1, "height": 1}
# A fixed light for the equivariance checks (the estimated one depends on where things are in the image).
FIXED_LIGHT = torch.tensor([0.6, -0.5, math.sqrt(0.5)])
# Shifts by multiples of the tiny networks' total stride (4), different per axis.
SHIFT = (12, 20)
# Two runs with float64 weights that should agree (module docstring): measured 0 on every map but the height (up to
# 1.2e-7: its float32 FFT runs batched); a flipped grid-search pick moves roughness or metalness by ~1e-2.
FLOAT64_TOL = 1e-5


# ---------------------------------------------------------------------------------------------------------------------
# Fidelity to the official implementation (golden/README.md, "How close is close enough")


@pytest.fixture(scope="module")
def pipe(golden_dir: Path) -> ChordPipeline:
    pipe = golden_pipeline(golden_dir)
    assert pipe.size_multiple == 4
    return pipe


# The tolerances of golden/README.md per figure of `stage_figures`: whether a figure is within it, and as words.
STAGE_TOLERANCES = {
    "basecolor step max abs": (lambda value: value <= 2e-3, "2e-3"),
    "approxIrr max abs": (lambda value: value <= 1e-5, "1e-5"),
    "light angle (degrees)": (lambda value: value <= 2.0, "2 degrees"),
    "light length - sqrt(1.5)": (lambda value: value <= 1e-6, "1e-6 (not normalised)"),
    "normal step max abs": (lambda value: value <= 2e-3, "2e-3"),
    "grid search identical picks": (lambda value: value >= 0.99, ">= 0.99"),
    "rou_met step max abs": (lambda value: value <= 2e-3, "2e-3"),
    **{
        f"post-processing {name} max abs": (lambda value: value <= 1e-5, "1e-5")
        for name in ("basecolor", "normal", "roughness", "metalness")
    },
}


@pytest.mark.parametrize("case", CASES)
def test_stage_fidelity(pipe, golden_cases, case):
    """Each stage fed the stored upstream tensors (float32, native resolution)."""
    with padding(pipe, CASE_PADDING[case]):
        figures = stage_figures(pipe, golden_case(golden_cases, case))
    failures = [
        f"{name} = {figures[name]:.3g} (tolerance {tolerance})"
        for name, (ok, tolerance) in STAGE_TOLERANCES.items()
        if not ok(figures[name])
    ]
    assert not failures, f"case {case}: " + "; ".join(failures) + f" | all figures: {figures}"


@pytest.mark.parametrize("case", CASES)
def test_end_to_end_fidelity(pipe, golden_cases, case):
    with padding(pipe, CASE_PADDING[case]):
        figures = end_to_end_figures(pipe, golden_case(golden_cases, case))
    assert figures["basecolor max abs"] <= 1e-2, figures
    assert figures["normal mean abs"] <= 2e-3, figures
    assert figures["roughness mean abs"] <= 0.03, figures
    assert figures["metalness mean abs"] <= 0.03, figures
    angle = figures["light angle (degrees)"]
    assert angle <= 2.0, f"end-to-end light off by {angle:.3g} degrees"


# ---------------------------------------------------------------------------------------------------------------------
# The tiny pipeline built in code, and inputs made in code


def get_dummy_components() -> dict:
    """The components of a tiny `ChordPipeline` with seeded random weights (diffusers' `get_dummy_components`): the
    training's tiny model, a two-level LEGO UNet (32/64 channels, distinct random prompt embeddings per target, no
    text encoder or tokenizer needed) and a two-level VAE, total stride 4; the reference demo's padding."""
    unet, vae, scheduler = random_components("tiny", seed=0)
    return {"unet": unet.eval(), "vae": vae.eval(), "scheduler": scheduler, "padding": "zeros"}


@pytest.fixture(scope="module")
def tiny() -> ChordPipeline:
    pipe = tiny_chord("zeros")
    assert pipe.size_multiple == 4 and pipe.dtype == torch.float32
    return pipe


@pytest.fixture(scope="module")
def tiny64() -> ChordPipeline:
    """The same pipeline with float64 weights, for runs that must agree (see the module docstring)."""
    return tiny_chord("zeros", torch.float64)


@pytest.fixture(scope="module")
def small() -> torch.Tensor:
    """A 32x32 texture, [1,3,32,32]."""
    return periodic_noise(32, seed=1, cutoff=8.0)


@pytest.fixture(scope="module")
def texture() -> torch.Tensor:
    """A 64x64 tileable texture, [1,3,64,64]."""
    return periodic_noise(64, seed=2, cutoff=12.0)


@pytest.fixture(scope="module")
def pair() -> torch.Tensor:
    """Two different 32x32 textures, [2,3,32,32]: 32x32 planes fill whole vector registers, so the grid search's
    element-wise operations take the same code path for one image as for the batch (see
    `test_grid_search_is_batch_independent`)."""
    return torch.cat([periodic_noise(32, seed=3, cutoff=8.0), periodic_noise(32, seed=4, cutoff=8.0)])


# ---------------------------------------------------------------------------------------------------------------------
# Output types


def test_output_types(tiny, small):
    pt = run(tiny, small, output_type="pt")
    assert isinstance(pt, ChordPipelineOutput)
    for name in MAP_NAMES:
        value = getattr(pt, name)
        assert isinstance(value, torch.Tensor) and value.dtype == torch.float32
        assert value.shape == (1, MAP_CHANNELS[name], 32, 32), name
        assert value.min() >= 0 and value.max() <= 1, name
    assert pt.light_direction.shape == (1, 3)
    # Normals are unit vectors once decoded (no 8-bit quantisation involved).
    length = (pt.normal * 2 - 1).norm(dim=1)
    assert (length - 1).abs().max() <= 1e-3

    np_out = run(tiny, small, output_type="np")
    for name in MAP_NAMES:
        value = getattr(np_out, name)
        assert isinstance(value, np.ndarray) and value.shape == (1, 32, 32, MAP_CHANNELS[name]), name
        np.testing.assert_allclose(value, getattr(pt, name).permute(0, 2, 3, 1).numpy(), atol=1e-6)

    pil = run(tiny, small, output_type="pil")
    for name in MAP_NAMES:
        images = getattr(pil, name)
        assert isinstance(images, list) and len(images) == 1
        assert isinstance(images[0], PIL.Image.Image) and images[0].size == (32, 32)
        assert images[0].mode == ("RGB" if MAP_CHANNELS[name] == 3 else "L")
        expected = (getattr(pt, name)[0].permute(1, 2, 0).numpy() * 255).round().astype(np.int16)
        actual = np.asarray(images[0]).astype(np.int16).reshape(expected.shape)
        assert np.abs(actual - expected).max() <= 1, name

    # Without ambient occlusion the tuple is the six entries it always had; the occlusion, when computed, comes last.
    as_tuple = run(tiny, small, return_dict=False, ambient_occlusion_strength=0.0)
    assert isinstance(as_tuple, tuple) and len(as_tuple) == 6
    for value, name in zip(as_tuple, (*MAP_NAMES[:4], "height", "light_direction"), strict=True):
        assert torch.allclose(value, getattr(pt, name), atol=1e-6), name
    with_occlusion = pt.to_tuple()
    assert len(with_occlusion) == 7 and with_occlusion[-1] is pt.ambient_occlusion
    assert pt.to_materials()[0].ambient_occlusion is not None
    assert np_out.ambient_occlusion.shape == (1, 32, 32, 1) and pil.ambient_occlusion[0].mode == "L"

    materials = pt.to_materials()
    assert len(materials) == 1 and isinstance(materials[0], Material)
    assert materials[0].size == (32, 32) and materials[0].tileable
    assert torch.equal(materials[0].roughness, pt.roughness[0])
    assert isinstance(np_out.to_materials(tileable=False)[0], Material)
    with pytest.raises(ValueError, match="to_materials"):
        pil.to_materials()


@pytest.mark.parametrize("processing_resolution", [0, 64])
def test_outputs_at_input_size_for_a_non_multiple_size(tiny, processing_resolution):
    image = periodic_noise(48, seed=5)[..., :30, :45]
    out = run(tiny, image, processing_resolution=processing_resolution)
    for name in MAP_NAMES:
        assert getattr(out, name).shape == (1, MAP_CHANNELS[name], 30, 45), name
    assert (((out.normal * 2 - 1).norm(dim=1)) - 1).abs().max() <= 1e-3


def test_input_formats(tiny, small):
    """PIL, numpy uint8/uint16/float, greyscale and RGBA inputs, at a size that is not a multiple of 4. The same
    pixels reach the chain as the same float32 bits whatever the format, so their maps agree exactly (measured 0)."""
    rgb = (small[0, :, :22, :26].permute(1, 2, 0).numpy() * 255).round().astype(np.uint8)  # [22,26,3]
    grey = rgb[..., 0]
    rgba = np.concatenate([rgb, np.full_like(rgb[..., :1], 77)], axis=-1)
    inputs = {
        "pil": PIL.Image.fromarray(rgb),
        "uint8": rgb,
        "uint16": rgb.astype(np.uint16) * 257,
        "float": rgb.astype(np.float32) / 255,
        "pil-rgba": PIL.Image.fromarray(rgba),
        "uint8-rgba": rgba,
        "pil-grey": PIL.Image.fromarray(grey),
        "uint8-grey": grey,
        "grey-as-rgb": np.repeat(grey[..., None], 3, axis=-1),
    }
    outputs = {name: run(tiny, value) for name, value in inputs.items()}
    for name, out in outputs.items():
        for map_name in MAP_NAMES:
            assert getattr(out, map_name).shape == (1, MAP_CHANNELS[map_name], 22, 26), (name, map_name)
    # The same pixels in any format give the same maps.
    for name, reference in (
        ("pil", "uint8"),
        ("uint16", "uint8"),
        ("float", "uint8"),
        ("pil-rgba", "uint8"),
        ("uint8-rgba", "uint8"),
        ("pil-grey", "grey-as-rgb"),
        ("uint8-grey", "grey-as-rgb"),
    ):
        for map_name in MAP_NAMES:
            difference = max_abs(getattr(outputs[name], map_name), getattr(outputs[reference], map_name))
            assert difference <= 1e-5, f"{name} vs {reference}, {map_name}: {difference:.3g}"


# ---------------------------------------------------------------------------------------------------------------------
# Batching and the light


def test_batch_equals_single_calls(tiny64, pair):
    """Batched calls (batch_size 2 or 1, a tensor or a list) equal single calls on every map and the light.

    Compared with float64 weights (module docstring): measured 0 on every map but the height (1.2e-7, its float32
    FFT runs batched). In float32 batched networks round differently (~4e-6 on basecolor, 6e-5 on normal on the
    golden weights), and on one machine that flipped a grid-search pick: roughness mean abs 1.03e-3, max 0.019."""
    singles = [run(tiny64, pair[index : index + 1]) for index in range(2)]
    for batch_size in (2, 1):
        batched = run(tiny64, pair, batch_size=batch_size)
        for name in (*MAP_NAMES, "light_direction"):
            expected = torch.cat([getattr(single, name) for single in singles])
            difference = max_abs(getattr(batched, name), expected)
            assert difference <= FLOAT64_TOL, f"batch_size={batch_size}, {name}: max abs {difference:.3g}"
    # One light per image, estimated from each image (the reference would share one across the batch).
    lights = torch.cat([single.light_direction for single in singles])
    assert batched.light_direction.shape == (2, 3)
    assert not torch.allclose(lights[0], lights[1], atol=1e-3), f"degenerate test: equal lights {lights}"
    # List input: the same batch.
    listed = run(tiny64, [pair[0], pair[1]], batch_size=2)
    for name in MAP_NAMES:
        assert max_abs(getattr(listed, name), getattr(batched, name)) <= FLOAT64_TOL, name


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_grid_search_is_batch_independent(tiny, pair, dtype):
    """The roughness/metalness search on a batch (one light per image) gives exactly the per-image picks, on the
    maps the pipeline hands it.

    Exact because every operation of the search is element-wise per pixel or a fixed-order sum over 3 channels, and
    at 32x32 each plane fills whole vector registers: PyTorch computes the last elements of an element-wise
    operation that do not fill one with the scalar function, whose `pow` can round differently, so at other sizes a
    batch and a single image could differ in the last bit of a candidate's error."""
    with torch.no_grad():
        raw = tiny.run_chain(pair)
    image, basecolor, normal = (value.to(dtype) for value in (pair, raw["basecolor"], raw["normal"]))
    lights = raw["light_direction"].to(dtype)
    assert not torch.allclose(lights[0], lights[1], atol=1e-3), f"degenerate test: equal lights {lights}"
    together = search_roughness_metalness(image, basecolor, normal, lights)
    apart = [
        search_roughness_metalness(image[i : i + 1], basecolor[i : i + 1], normal[i : i + 1], lights[i])
        for i in range(2)
    ]
    assert torch.equal(together, torch.cat(apart))


def test_given_light_direction_is_used(tiny, small):
    estimated = run(tiny, small)
    light = torch.tensor([-0.8, 0.3, 0.7])
    assert not torch.allclose(estimated.light_direction[0], light, atol=1e-2)
    given = run(tiny, small, light_direction=light)
    assert torch.equal(given.light_direction, light[None])
    # The light enters only at the grid search: basecolor and normal are unchanged, roughness/metalness move.
    assert max_abs(given.basecolor, estimated.basecolor) == 0
    assert max_abs(given.normal, estimated.normal) == 0
    moved = mean_abs(given.roughness, estimated.roughness) + mean_abs(given.metalness, estimated.metalness)
    assert moved > 1e-3, f"roughness/metalness did not react to the light ({moved:.3g})"
    # [B, 3] form.
    again = run(tiny, small, light_direction=light[None])
    assert torch.equal(again.roughness, given.roughness)


# ---------------------------------------------------------------------------------------------------------------------
# Save / load


def test_save_and_load(tiny, tiny64, small, tmp_path, offline_hub):
    """`save_pretrained` / `from_pretrained` offline keep the config (the padding is re-applied from it), the
    weights bit for bit, and the outputs. The outputs are compared with float64 weights (module docstring): in
    float32, loaded tensors may sit at other alignments, for which the CPU kernels round differently (measured on
    the golden weights: 3e-6 on basecolor, 4.6e-5 on normal), enough to flip a grid-search pick. Measured: 0."""
    tiny.save_pretrained(tmp_path / "float32")
    loaded = ChordPipeline.from_pretrained(tmp_path / "float32")
    for name in ("unet", "vae"):
        saved, restored = getattr(tiny, name).state_dict(), getattr(loaded, name).state_dict()
        assert saved.keys() == restored.keys(), name
        assert all(torch.equal(saved[key], restored[key]) for key in saved), name

    with padding(tiny64, "circular"):
        tiny64.save_pretrained(tmp_path / "float64")
        expected = run(tiny64, small)
        expected_counts = get_conv_padding(tiny64.unet), get_conv_padding(tiny64.vae)
    loaded = ChordPipeline.from_pretrained(tmp_path / "float64", torch_dtype=torch.float64)
    loaded.set_progress_bar_config(disable=True)
    assert isinstance(loaded, ChordPipeline)
    # Loaded as a user gets it: the sub-pixel upsamplers (set_fast_upsampling) give the saved pipeline's outputs.
    upsamplers = [m for net in (loaded.unet, loaded.vae) for m in net.modules() if isinstance(m, Upsample2D)]
    assert upsamplers and all("forward" in m.__dict__ for m in upsamplers)
    assert loaded.config.padding == "circular"
    assert loaded.config.grid_search_view == tiny64.config.grid_search_view
    assert (get_conv_padding(loaded.unet), get_conv_padding(loaded.vae)) == expected_counts
    assert get_conv_padding(loaded.unet)["zeros"] == 0
    assert torch.equal(loaded.unet.prompt_embeds, tiny64.unet.prompt_embeds)
    actual = run(loaded, small)
    differences = {name: max_abs(getattr(actual, name), getattr(expected, name)) for name in MAP_NAMES}
    assert max(differences.values()) <= FLOAT64_TOL, differences


# ---------------------------------------------------------------------------------------------------------------------
# Seamlessness


def test_seamless_chain_is_shift_equivariant(tiny64, texture):
    """With `padding="seamless"` (every convolution and the VAE encoder's hand pad periodic) and a fixed light, a
    circular shift of the input by a multiple of `pipe.size_multiple` shifts every map, compared in float64 (module
    docstring: in float32 a shifted input is rounded differently, which can flip an orthographic pick).

    Roughness/metalness under the default perspective grid-search view are not exactly equivariant: the camera sits
    above the image centre, so the view direction differs per pixel and moves with the content. Measured on the
    64x64 texture, shift (12, 20), light (0.6, -0.5, 0.71): 14% of the pixels change their grid-search pick, and
    after the rou_met step roughness moves by a mean abs of 0.079 (max 0.46), metalness by 0.085 (the random tiny
    nets spread every changed pick over its neighbourhood). With `grid_search_view="orthographic"` they are
    equivariant too. Every other error measured 0 but the standardised height's, 1.4e-6 (its float32 FFT); in
    float32: basecolor 5.5e-6, normal 2.5e-4, standardised height 3.2e-4.
    """
    assert all(s % tiny64.size_multiple == 0 for s in SHIFT)
    with padding(tiny64, "seamless"):
        out, shifted, errors = shift_errors(tiny64, texture, SHIFT, FIXED_LIGHT)
        ortho_out, ortho_shifted, ortho_errors = shift_errors(tiny64, texture, SHIFT, FIXED_LIGHT, "orthographic")
    changed = {
        view: changed_picks(texture, a, b, SHIFT, FIXED_LIGHT, view)
        for view, (a, b) in (("perspective", (out, shifted)), ("orthographic", (ortho_out, ortho_shifted)))
    }
    perspective = {
        "roughness mean abs": mean_abs(roll(out.roughness, SHIFT), shifted.roughness),
        "metalness mean abs": mean_abs(roll(out.metalness, SHIFT), shifted.metalness),
        "roughness max abs": errors["roughness"],
        "picks changed (fraction)": changed["perspective"],
    }
    message = (
        f"seamless shift errors: {errors}; orthographic: {ortho_errors}; perspective rough/metal: {perspective}; "
        f"orthographic picks changed: {changed['orthographic']:.3g}"
    )
    for name in ("basecolor", "normal"):
        assert errors[name] <= 1e-3, message
        assert ortho_errors[name] <= 1e-3, message
    assert errors["height (standardised)"] <= 1e-2, message
    assert ortho_errors["roughness"] <= 1e-3 and ortho_errors["metalness"] <= 1e-3, message
    assert changed["orthographic"] == 0, message
    # The perspective view does move the picks with the content (this documents the deviation, not a bug).
    assert changed["perspective"] > 0, message


@pytest.mark.parametrize("mode", ["zeros", "circular"])
def test_reference_paddings_are_not_shift_equivariant(tiny, texture, mode):
    """`"zeros"` (the reference demo) pads the UNet with zeros; `"circular"` (the reference ComfyUI node) pads every
    convolution circularly but keeps the VAE encoder's constant hand pad, which alone breaks the equivariance.
    Measured max abs: basecolor 0.75 and 0.56, normal 0.99 and 0.96 (zeros, circular)."""
    with padding(tiny, mode):
        _, _, errors = shift_errors(tiny, texture, SHIFT, FIXED_LIGHT)
    assert max(errors["basecolor"], errors["normal"]) > 1e-3, errors


# ---------------------------------------------------------------------------------------------------------------------
# Tiled mode


def test_tiled_mode(tiny):
    """A 128x128 periodic texture in 64x64 tiles (the tiny nets' multiple is 4) with seamless padding: outputs at the
    input's size that tile as well as the whole-image result (measured basecolor seam scores: tiled 0.96, whole
    1.08)."""
    image = periodic_noise(128, seed=5)
    with padding(tiny, "seamless"):
        tiled = run(tiny, image, processing_resolution=64, tiled=True)
        whole = run(tiny, image, processing_resolution=0, light_direction=tiled.light_direction)
    for name in MAP_NAMES:
        assert getattr(tiled, name).shape == (1, MAP_CHANNELS[name], 128, 128), name
    scores = {
        name: (seam_score(getattr(tiled, name)).item(), seam_score(getattr(whole, name)).item())
        for name in ("basecolor", "normal")
    }
    tiled_score, whole_score = scores["basecolor"]
    assert tiled_score <= max(1.5, 1.25 * whole_score), scores
    assert abs(tiled_score - whole_score) <= 0.25 * whole_score + 0.1, scores
    assert torch.isfinite(tiled.basecolor).all() and tiled.basecolor.std() > 1e-2


def test_single_tile_equals_whole_image(tiny, texture):
    with padding(tiny, "seamless"):
        tiled = run(tiny, texture, processing_resolution=64, tiled=True)
        whole = run(tiny, texture, processing_resolution=64, tiled=False)
    for name in (*MAP_NAMES, "light_direction"):
        assert torch.equal(getattr(tiled, name), getattr(whole, name)), name


# ---------------------------------------------------------------------------------------------------------------------
# Ambient occlusion (computed from the integrated height, see tests/test_occlusion.py)


def test_ambient_occlusion_reaches_the_material_orm_and_glb(tiny, small, tmp_path):
    """The output's ambient occlusion tiles with `padding="seamless"` and goes into the material, its ORM texture's R
    channel and the `.glb`'s occlusion texture (strength 0, no map: `test_output_types`)."""
    with padding(tiny, "seamless"):
        out = run(tiny, small)
    occlusion = out.ambient_occlusion
    assert occlusion.shape == (1, 1, 32, 32) and occlusion.min() >= 0 and occlusion.max() <= 1
    score = seam_score(occlusion).item()
    assert score <= 1.5, f"ambient occlusion seam score {score:.3f}"
    material = out.to_materials()[0]
    assert torch.equal(material.ambient_occlusion, occlusion[0]) and torch.equal(material.orm()[0], occlusion[0, 0])
    path = export_glb(material, tmp_path / "chord.glb")
    gltf = pygltflib.GLTF2().load(str(path))
    pbr = gltf.materials[0].pbrMetallicRoughness
    assert gltf.materials[0].occlusionTexture.index == pbr.metallicRoughnessTexture.index  # the ORM image's R
    assert (load_glb(path).ambient_occlusion - occlusion[0]).abs().max().item() <= 0.5 / 255 + 1e-6


# ---------------------------------------------------------------------------------------------------------------------
# Argument checks


@pytest.mark.parametrize(
    ("kwargs", "argument"),
    [
        ({"processing_resolution": -4}, "processing_resolution"),
        ({"processing_resolution": 63}, "processing_resolution"),
        ({"processing_resolution": 64.0}, "processing_resolution"),
        ({"batch_size": 0}, "batch_size"),
        ({"output_type": "jpg"}, "output_type"),
        ({"grid_search_view": "fisheye"}, "grid_search_view"),
        ({"tile_overlap": 0.95}, "tile_overlap"),
        ({"light_direction": torch.ones(2)}, "light_direction"),
        ({"light_direction": torch.ones(2, 3)}, "light_direction"),
        ({"light_direction": torch.tensor([0.0, float("nan"), 1.0])}, "light_direction"),
        ({"light_direction": [0.0, 0.0, 1.0]}, "light_direction"),
        ({"ambient_occlusion_strength": -1.0}, "ambient_occlusion_strength"),
        ({"ambient_occlusion_strength": float("nan")}, "ambient_occlusion_strength"),
    ],
    ids=lambda value: str(value) if isinstance(value, str) else None,
)
def test_check_inputs(tiny, small, kwargs, argument):
    with pytest.raises(ValueError, match=f"`{argument}`"):
        tiny(small, **kwargs)


@pytest.mark.parametrize(
    "image",
    [
        "texture.png",
        torch.full((1, 3, 8, 8), 1.5),
        torch.full((1, 3, 8, 8), -0.1),
        [torch.rand(3, 8, 8), torch.rand(3, 8, 12)],
        torch.rand(1, 3, 1, 1),
        np.zeros((8, 8, 3), dtype=np.int32),
        torch.rand(1, 2, 8, 8),
    ],
    ids=["str", "above-1", "below-0", "mixed-sizes", "1x1", "int32-array", "2-channels"],
)
def test_bad_images(tiny, image):
    with pytest.raises(ValueError, match="`image`"):
        tiny(image)


def test_set_padding_rejects_unknown_modes(tiny):
    before = tiny.config.padding
    with pytest.raises(ValueError, match="`padding`"):
        tiny.set_padding("reflect")
    assert tiny.config.padding == before


def test_none_is_the_config_default_and_zero_native(tiny, small):
    """diffusers' (Marigold's) convention: `None` is the config's `default_processing_resolution`, 0 native."""
    assert inspect.signature(ChordPipeline.__call__).parameters["processing_resolution"].default is None
    assert tiny.config.default_processing_resolution == 1024
    native = tiny(small, processing_resolution=0, output_type="pt")
    upscaled = tiny(small, processing_resolution=64, output_type="pt")  # run at 64x64, the maps scaled back
    tiny.register_to_config(default_processing_resolution=64)
    try:
        default = tiny(small, output_type="pt")
    finally:
        tiny.register_to_config(default_processing_resolution=1024)
    assert torch.equal(default.basecolor, upscaled.basecolor)
    assert upscaled.basecolor.shape == native.basecolor.shape
    assert max_abs(upscaled.basecolor, native.basecolor) > 1e-3
    with pytest.raises(ValueError, match="default_processing_resolution"):
        ChordPipeline(**get_dummy_components(), default_processing_resolution=-1)


def test_every_pipeline_is_channels_last_and_switchable(tmp_path):
    def layouts(module):
        weights = [p for p in module.parameters() if p.dim() == 4 and p.shape[-2:] != (1, 1)]
        return {p.is_contiguous(memory_format=torch.channels_last) and not p.is_contiguous() for p in weights}

    built = ChordPipeline(**get_dummy_components())
    assert layouts(built.unet) == {True} and layouts(built.vae) == {True}  # the same pipeline however it is built
    built.save_pretrained(tmp_path / "pipe")
    pipe = ChordPipeline.from_pretrained(tmp_path / "pipe")
    assert layouts(pipe.unet) == {True} and layouts(pipe.vae) == {True}
    latent = pipe.encode(torch.rand(1, 3, 64, 64))
    assert latent.is_contiguous(memory_format=torch.channels_last)  # the periodic padding kept the layout
    pipe.set_memory_format(torch.contiguous_format)
    assert layouts(pipe.unet) == {False} and layouts(pipe.vae) == {False}
    with pytest.raises(ValueError, match="memory_format"):
        pipe.set_memory_format(torch.preserve_format)


@pytest.mark.slow  # traces three networks with TorchDynamo
def test_compiled_networks_give_the_same_results(small):
    """`compile_networks` compiles in place (names and state dicts unchanged) and the chain's building blocks run
    through the compiled modules with the same results. The counting backend traces with TorchDynamo and runs the
    captured graphs without code generation, so the test checks the tracing of each network in seconds (one of the
    chain's targets: each further target only retraces the same UNet); inductor's code generation is PyTorch's to
    test (its compile time is measured by `benchmarks/bench_pipeline.py --compile`)."""
    import torch._dynamo
    import torch._dynamo.testing

    pipe = ChordPipeline(**get_dummy_components())

    def blocks() -> list[torch.Tensor]:
        with torch.no_grad():
            latent = pipe.encode(small)
            return [latent, pipe.predict("basecolor", {"render": latent})]  # predict = UNet step + decode

    expected = blocks()
    keys = list(pipe.unet.state_dict())
    torch._dynamo.reset()
    counter = torch._dynamo.testing.CompileCounter()
    pipe.compile_networks(backend=counter)
    try:
        compiled = blocks()
    finally:
        torch._dynamo.reset()
    assert counter.frame_count >= 3  # encoder, UNet and decoder went through their compiled forward
    assert list(pipe.unet.state_dict()) == keys
    for name, actual, reference in zip(("encode", "predict"), compiled, expected, strict=True):
        assert (actual - reference).abs().max() < 1e-4, name


# ---------------------------------------------------------------------------------------------------------------------
# Callbacks and interrupt (diffusers' `callback_on_step_end`)


def test_step_callback_sees_each_step_and_can_replace_a_map(tiny, small):
    seen = []

    def record(pipe, step, target, tensors):
        seen.append((step, target, sorted(tensors)))
        if target == "basecolor":
            return {"basecolor": torch.full_like(tensors["basecolor"], 0.25)}
        return tensors

    out = tiny(small, processing_resolution=0, output_type="pt", callback_on_step_end=record)
    assert seen == [
        (0, "basecolor", ["basecolor"]),
        (1, "normal", ["basecolor", "normal"]),
        (2, "rou_met", ["basecolor", "normal", "rou_met"]),
    ]
    assert torch.equal(out.basecolor, torch.full_like(out.basecolor, 0.25))  # the replaced map fed the rest
    plain = tiny(small, processing_resolution=0, output_type="pt")
    assert max_abs(out.normal, plain.normal) > 1e-4  # the normal step ran on the replaced basecolor (its irradiance)
    with pytest.raises(ValueError, match="`callback_on_step_end_tensor_inputs`"):
        tiny(small, callback_on_step_end=record, callback_on_step_end_tensor_inputs=["latents"])


def test_interrupt_stops_this_call_only(tiny, small):
    """`pipe._interrupt = True` in a callback stops that call after its step; the next call and a call on another
    thread at the same time run to the end."""
    import threading

    from chord_pipeline.pipelines.chord.estimation import ChainInterrupted

    def stop(pipe, step, target, tensors):
        pipe._interrupt = True
        assert pipe.interrupt
        return tensors

    with pytest.raises(ChainInterrupted, match="after step 0"):
        tiny(small, processing_resolution=0, callback_on_step_end=stop)
    assert not tiny.interrupt
    expected = tiny(small, processing_resolution=0, output_type="pt")

    both_inside = threading.Barrier(2)

    def interrupting(pipe, step, target, tensors):
        both_inside.wait(30)
        pipe._interrupt = True
        return tensors

    def waiting(pipe, step, target, tensors):
        if step == 0:
            both_inside.wait(30)
        return tensors

    def call(callback):
        return lambda: tiny(small, processing_resolution=0, output_type="pt", callback_on_step_end=callback)

    results, errors = run_at_once({"interrupted": call(interrupting), "other": call(waiting)})
    assert list(errors) == ["interrupted"] and errors["interrupted"].startswith("ChainInterrupted")
    assert torch.equal(results["other"].basecolor, expected.basecolor)
