"""Tests of `ChordPipeline` with the tiny golden weights (official key layout, random values, float32).

- Fidelity to the official implementation, stage by stage, each stage fed the stored upstream tensors, with the
  tolerances of `golden/README.md`, and end to end.
- The call's API: output types, sizes, input formats, batching, a caller-given light, save/load.
- Seamlessness: with `padding="seamless"` the chain is equivariant to circular shifts (by multiples of the
  networks' total stride), so its maps tile; the reference paddings are not.
- Tiled mode and argument checks.
"""

from __future__ import annotations

import contextlib
import math
from pathlib import Path

import huggingface_hub.constants
import numpy as np
import PIL.Image
import pytest
import torch

from chord_pipeline import Material, seam_score
from chord_pipeline.physics.grid_search import search_roughness_metalness
from chord_pipeline.physics.irradiance import approximate_irradiance
from chord_pipeline.physics.lighting import estimate_light_direction
from chord_pipeline.physics.normals import renormalize_normal
from chord_pipeline.pipelines.chord import ChordPipeline, ChordPipelineOutput
from chord_pipeline.utils.seamless import get_conv_padding

CASES = (0, 1, 2)
CASE_PADDING = {0: "zeros", 1: "zeros", 2: "circular"}
MAP_NAMES = ("basecolor", "normal", "roughness", "metalness", "height")
MAP_CHANNELS = {"basecolor": 3, "normal": 3, "roughness": 1, "metalness": 1, "height": 1}
# A fixed light for the equivariance checks (the estimated one depends on where things are in the image).
FIXED_LIGHT = torch.tensor([0.6, -0.5, math.sqrt(0.5)])
# Shifts by multiples of the tiny networks' total stride (4), different per axis.
SHIFT = (12, 20)
# Two runs that should agree to float rounding agree to ~1e-5 on every map but the normal (and the height integrated
# from it): renormalising a decoded normal divides by |2n - 1|, which the tiny random nets bring down to ~0.013 at
# some pixels, so ~7e-6 of rounding upstream becomes ~6e-5 there (measured: batch 6.4e-5, save/load 4.6e-5).
SAME_TOL = 1e-5
NORMAL_TOL = 2e-4


def _max(a: torch.Tensor, b: torch.Tensor) -> float:
    return (a - b).abs().max().item()


def _mean(a: torch.Tensor, b: torch.Tensor) -> float:
    return (a - b).abs().mean().item()


@pytest.fixture(scope="module")
def pipe(golden_dir: Path) -> ChordPipeline:
    pipe = ChordPipeline.from_official_checkpoint(
        golden_dir / "official_tiny_weights.safetensors", base_config=golden_dir / "official_tiny", padding="zeros"
    )
    pipe.set_progress_bar_config(disable=True)
    assert pipe.size_multiple == 4
    return pipe


@contextlib.contextmanager
def padding(pipe: ChordPipeline, mode: str):
    """Runs a block with another padding, restoring the previous one after."""
    previous = pipe.config.padding
    pipe.set_padding(mode)
    try:
        yield pipe
    finally:
        pipe.set_padding(previous)


def run(pipe: ChordPipeline, image, **kwargs) -> ChordPipelineOutput:
    kwargs.setdefault("processing_resolution", 0)
    kwargs.setdefault("output_type", "pt")
    return pipe(image, **kwargs)


@pytest.fixture(scope="module")
def stone(golden_cases) -> torch.Tensor:
    """`stone.jpg` at 64x64 (golden case 0's input), [1,3,64,64]."""
    return golden_cases["case0.input"]


@pytest.fixture(scope="module")
def small(golden_cases) -> torch.Tensor:
    """A 32x32 crop of golden case 1's input (`metal.jpg`), [1,3,32,32]."""
    return golden_cases["case1.input"][..., 16:48, 24:56].contiguous()


def _periodic_noise(size: int, seed: int, cutoff: float = 6.0) -> torch.Tensor:
    """Smooth random noise that tiles exactly (low-pass filtered in Fourier space), [1,3,size,size] in [0.1, 0.9]."""
    noise = torch.randn(1, 3, size, size, generator=torch.Generator().manual_seed(seed), dtype=torch.float64)
    frequency = torch.fft.fftfreq(size, d=1.0 / size, dtype=torch.float64)
    radius2 = frequency[:, None] ** 2 + frequency[None, :] ** 2
    smooth = torch.fft.ifft2(torch.fft.fft2(noise) * torch.exp(-radius2 / cutoff**2)).real
    low, high = smooth.amin(dim=(-2, -1), keepdim=True), smooth.amax(dim=(-2, -1), keepdim=True)
    return (0.1 + 0.8 * (smooth - low) / (high - low)).float()


# ---------------------------------------------------------------------------------------------------------------------
# Fidelity to the official implementation (golden/README.md, "How close is close enough")


@pytest.mark.parametrize("case", CASES)
def test_stage_fidelity(pipe, golden_cases, case):
    """Each stage fed the stored upstream tensors (float32, native resolution)."""
    g = {key[len(f"case{case}.") :]: value for key, value in golden_cases.items() if key.startswith(f"case{case}.")}
    image = g["input"]
    figures, failures = {}, []

    def check(name: str, value: float, ok: bool, tolerance: str) -> None:
        figures[name] = value
        if not ok:
            failures.append(f"{name} = {value:.3g} (tolerance {tolerance})")

    with padding(pipe, CASE_PADDING[case]), torch.no_grad():
        render = pipe.encode(image)
        basecolor = pipe.predict("basecolor", {"render": render})
        value = _max(basecolor, g["raw.basecolor"])
        check("basecolor step max abs", value, value <= 2e-3, "2e-3")

        irradiance = approximate_irradiance(image, g["raw.basecolor"])
        value = _max(irradiance, g["raw.approxIrr"])
        check("approxIrr max abs", value, value <= 1e-5, "1e-5")

        light = estimate_light_direction(g["raw.approxIrr"])[0]
        cosine = torch.dot(light, g["light_direction"]) / (light.norm() * g["light_direction"].norm())
        value = math.degrees(math.acos(cosine.clamp(-1, 1).item()))
        check("light angle (degrees)", value, value <= 2.0, "2 degrees")
        value = abs(light.norm().item() - math.sqrt(1.5))
        check("light length - sqrt(1.5)", value, value <= 1e-6, "1e-6 (not normalised)")

        normal = pipe.predict("normal", {"render": render, "approxIrr": pipe.encode(g["raw.approxIrr"])})
        value = _max(normal, g["raw.normal"])
        check("normal step max abs", value, value <= 2e-3, "2e-3")

        rm = search_roughness_metalness(image, g["raw.basecolor"], g["raw.normal"], g["light_direction"])
        same = ((rm - g["raw.approxRM"][:, :2]).abs() <= 1e-6).all(dim=1).float().mean().item()
        check("grid search identical picks", same, same >= 0.99, ">= 0.99")

        rou_met = pipe.predict("rou_met", {"render": render, "approxRM": pipe.encode(g["raw.approxRM"])})
        value = _max(rou_met, g["raw.rou_met"])
        check("rou_met step max abs", value, value <= 2e-3, "2e-3")

    post = {
        "basecolor": (g["raw.basecolor"], g["out.basecolor"]),
        "normal": (renormalize_normal(g["raw.normal"]), g["out.normal"]),
        "roughness": (g["raw.rou_met"][:, 0], g["out.roughness"]),
        "metalness": (g["raw.rou_met"][:, 1], g["out.metalness"]),
    }
    for name, (ours, reference) in post.items():
        value = _max(ours, reference)
        check(f"post-processing {name} max abs", value, value <= 1e-5, "1e-5")
    print(f"\ncase {case} stages: " + ", ".join(f"{k}: {v:.3g}" for k, v in figures.items()))
    assert not failures, f"case {case}: " + "; ".join(failures) + f" | all figures: {figures}"


@pytest.mark.parametrize("case", CASES)
def test_end_to_end_fidelity(pipe, golden_cases, case):
    image = golden_cases[f"case{case}.input"]
    with padding(pipe, CASE_PADDING[case]):
        out = run(pipe, image)
    figures = {
        "basecolor max abs": _max(out.basecolor, golden_cases[f"case{case}.out.basecolor"]),
        "normal mean abs": _mean(out.normal, golden_cases[f"case{case}.out.normal"]),
        "roughness mean abs": _mean(out.roughness[:, 0], golden_cases[f"case{case}.out.roughness"]),
        "metalness mean abs": _mean(out.metalness[:, 0], golden_cases[f"case{case}.out.metalness"]),
    }
    print(f"\ncase {case} end to end: " + ", ".join(f"{k}: {v:.3g}" for k, v in figures.items()))
    assert figures["basecolor max abs"] <= 1e-2, figures
    assert figures["normal mean abs"] <= 2e-3, figures
    assert figures["roughness mean abs"] <= 0.03, figures
    assert figures["metalness mean abs"] <= 0.03, figures
    light = out.light_direction[0]
    reference = golden_cases[f"case{case}.light_direction"]
    angle = math.degrees(math.acos((torch.dot(light, reference) / (light.norm() * reference.norm())).clamp(-1, 1)))
    assert angle <= 2.0, f"end-to-end light off by {angle:.3g} degrees"


# ---------------------------------------------------------------------------------------------------------------------
# Output types


def test_output_types(pipe, small):
    pt = run(pipe, small, output_type="pt")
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

    np_out = run(pipe, small, output_type="np")
    for name in MAP_NAMES:
        value = getattr(np_out, name)
        assert isinstance(value, np.ndarray) and value.shape == (1, 32, 32, MAP_CHANNELS[name]), name
        np.testing.assert_allclose(value, getattr(pt, name).permute(0, 2, 3, 1).numpy(), atol=1e-6)

    pil = run(pipe, small, output_type="pil")
    for name in MAP_NAMES:
        images = getattr(pil, name)
        assert isinstance(images, list) and len(images) == 1
        assert isinstance(images[0], PIL.Image.Image) and images[0].size == (32, 32)
        assert images[0].mode == ("RGB" if MAP_CHANNELS[name] == 3 else "L")
        expected = (getattr(pt, name)[0].permute(1, 2, 0).numpy() * 255).round().astype(np.int16)
        actual = np.asarray(images[0]).astype(np.int16).reshape(expected.shape)
        assert np.abs(actual - expected).max() <= 1, name

    as_tuple = run(pipe, small, return_dict=False)
    assert isinstance(as_tuple, tuple) and len(as_tuple) == 6
    for value, name in zip(as_tuple, (*MAP_NAMES[:4], "height", "light_direction"), strict=True):
        assert torch.allclose(value, getattr(pt, name), atol=1e-6), name

    materials = pt.to_materials()
    assert len(materials) == 1 and isinstance(materials[0], Material)
    assert materials[0].size == (32, 32) and materials[0].tileable
    assert torch.equal(materials[0].roughness, pt.roughness[0])
    assert isinstance(np_out.to_materials(tileable=False)[0], Material)
    with pytest.raises(ValueError, match="to_materials"):
        pil.to_materials()


@pytest.mark.parametrize("processing_resolution", [0, 64])
def test_outputs_at_input_size_for_a_non_multiple_size(pipe, golden_cases, processing_resolution):
    image = golden_cases["case1.input"][..., :30, :45]
    out = run(pipe, image, processing_resolution=processing_resolution)
    for name in MAP_NAMES:
        assert getattr(out, name).shape == (1, MAP_CHANNELS[name], 30, 45), name
    assert (((out.normal * 2 - 1).norm(dim=1)) - 1).abs().max() <= 1e-3


def test_input_formats(pipe, small):
    """PIL, numpy uint8/uint16/float, greyscale and RGBA inputs, at a size that is not a multiple of 4."""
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
    outputs = {name: run(pipe, value) for name, value in inputs.items()}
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
            difference = _max(getattr(outputs[name], map_name), getattr(outputs[reference], map_name))
            assert difference <= 1e-5, f"{name} vs {reference}, {map_name}: {difference:.3g}"


# ---------------------------------------------------------------------------------------------------------------------
# Batching and the light


@pytest.fixture(scope="module")
def pair(golden_cases) -> torch.Tensor:
    """Two different 32x32 textures (stone and wood crops), [2,3,32,32]."""
    return torch.cat([golden_cases["case0.input"][..., 8:40, 8:40], golden_cases["case2.input"][..., 20:52, 4:36]])


def _same_tolerance(name: str) -> float:
    return NORMAL_TOL if name in ("normal", "height") else SAME_TOL


def test_batch_equals_single_calls(pipe, pair):
    """Batched calls (batch_size 2 or 1) equal single calls: 1e-5 on basecolor and light (measured ~4e-6), 2e-4 on
    normal/height (measured 6.4e-5, see NORMAL_TOL).

    Roughness/metalness inherit the grid search's near-ties (golden/README.md): the ~7e-6 of rounding in the raw
    normal flips one pick of 2,048 pixels here (measured), and the rou_met step spreads that change (max abs ~0.01).
    So they are compared by their mean, and the grid search itself is checked to be batch-independent."""
    singles = [run(pipe, pair[index : index + 1]) for index in range(2)]
    for batch_size in (2, 1):
        batched = run(pipe, pair, batch_size=batch_size)
        for name in (*MAP_NAMES, "light_direction"):
            expected = torch.cat([getattr(single, name) for single in singles])
            difference = _max(getattr(batched, name), expected)
            mean = _mean(getattr(batched, name), expected)
            print(f"\nbatch_size={batch_size} vs single calls, {name}: max abs {difference:.3g}, mean abs {mean:.3g}")
            if name in ("roughness", "metalness"):
                assert mean <= 1e-3, f"batch_size={batch_size}, {name}: mean abs {mean:.3g}"
            else:
                assert difference <= _same_tolerance(name), f"batch_size={batch_size}, {name}: {difference:.3g}"
    # One light per image, estimated from each image (the reference would share one across the batch).
    lights = torch.cat([single.light_direction for single in singles])
    assert batched.light_direction.shape == (2, 3)
    assert not torch.allclose(lights[0], lights[1], atol=1e-3), f"degenerate test: equal lights {lights}"
    # With identical inputs the grid search gives identical picks batched or not.
    basecolor, normal = batched.basecolor, batched.normal
    together = search_roughness_metalness(pair, basecolor, normal, lights)
    apart = [
        search_roughness_metalness(pair[i : i + 1], basecolor[i : i + 1], normal[i : i + 1], lights[i])
        for i in range(2)
    ]
    assert torch.equal(together, torch.cat(apart))
    # List input: the same batch.
    listed = run(pipe, [pair[0], pair[1]], batch_size=2)
    assert _max(listed.basecolor, batched.basecolor) <= SAME_TOL


def test_given_light_direction_is_used(pipe, small):
    estimated = run(pipe, small)
    light = torch.tensor([-0.8, 0.3, 0.7])
    assert not torch.allclose(estimated.light_direction[0], light, atol=1e-2)
    given = run(pipe, small, light_direction=light)
    assert torch.equal(given.light_direction, light[None])
    # The light enters only at the grid search: basecolor and normal are unchanged, roughness/metalness move.
    assert _max(given.basecolor, estimated.basecolor) == 0
    assert _max(given.normal, estimated.normal) == 0
    moved = _mean(given.roughness, estimated.roughness) + _mean(given.metalness, estimated.metalness)
    assert moved > 1e-3, f"roughness/metalness did not react to the light ({moved:.3g})"
    # [B, 3] form.
    again = run(pipe, small, light_direction=light[None])
    assert torch.equal(again.roughness, given.roughness)


# ---------------------------------------------------------------------------------------------------------------------
# Save / load


def test_save_and_load(pipe, small, tmp_path, monkeypatch):
    """`save_pretrained` / `from_pretrained` offline keep the config (the padding is re-applied from it) and the
    outputs. Outputs agree to float rounding, not bit for bit (the weights do): loaded tensors sit at other
    alignments, and the CPU BLAS kernels round differently for them. Measured: ~3e-6 on basecolor, roughness,
    metalness; 4.6e-5 on normal, 2.5e-5 on height (see NORMAL_TOL)."""
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    monkeypatch.setattr(huggingface_hub.constants, "HF_HUB_OFFLINE", True)
    with padding(pipe, "circular"):
        pipe.save_pretrained(tmp_path)
        expected = run(pipe, small)
        expected_counts = get_conv_padding(pipe.unet), get_conv_padding(pipe.vae)
    loaded = ChordPipeline.from_pretrained(tmp_path)
    loaded.set_progress_bar_config(disable=True)
    assert isinstance(loaded, ChordPipeline)
    assert loaded.config.padding == "circular"
    assert loaded.config.grid_search_view == pipe.config.grid_search_view
    assert (get_conv_padding(loaded.unet), get_conv_padding(loaded.vae)) == expected_counts
    assert get_conv_padding(loaded.unet)["zeros"] == 0
    assert torch.equal(loaded.unet.prompt_embeds, pipe.unet.prompt_embeds)
    actual = run(loaded, small)
    differences = {name: _max(getattr(actual, name), getattr(expected, name)) for name in MAP_NAMES}
    print(f"\nsave/load max abs differences: {differences}")
    for name, difference in differences.items():
        assert difference <= _same_tolerance(name), differences


# ---------------------------------------------------------------------------------------------------------------------
# Seamlessness


def _roll(image: torch.Tensor) -> torch.Tensor:
    return torch.roll(image, shifts=SHIFT, dims=(-2, -1))


def _standardise(height: torch.Tensor) -> torch.Tensor:
    return (height - height.mean()) / height.std()


def _shift_errors(pipe, image, grid_search_view="perspective"):
    out = run(pipe, image, light_direction=FIXED_LIGHT, grid_search_view=grid_search_view)
    shifted = run(pipe, _roll(image), light_direction=FIXED_LIGHT, grid_search_view=grid_search_view)
    errors = {name: _max(_roll(getattr(out, name)), getattr(shifted, name)) for name in MAP_NAMES}
    errors["height (standardised)"] = _max(_roll(_standardise(out.height)), _standardise(shifted.height))
    return out, shifted, errors


def test_seamless_chain_is_shift_equivariant(pipe, stone):
    """With `padding="seamless"` (every convolution and the VAE encoder's hand pad periodic) and a fixed light, a
    circular shift of the input by a multiple of `pipe.size_multiple` shifts basecolor, normal and height.

    Roughness/metalness under the default perspective grid-search view are not exactly equivariant: the camera sits
    above the image centre, so the view direction differs per pixel and moves with the content. Measured on the
    64x64 stone texture, shift (12, 20), light (0.6, -0.5, 0.71): 5.2% of the pixels change their grid-search pick
    (0 with the orthographic view), and after the rou_met step roughness moves by a mean abs of 0.062 (max 0.36),
    metalness by 0.056 (the random tiny nets spread every changed pick over its neighbourhood). With
    `grid_search_view="orthographic"` they are equivariant too (measured 5e-6). Basecolor: 4e-6; normal: 1.4e-4
    (renormalisation, see NORMAL_TOL); standardised height: 3.5e-4.
    """
    assert all(s % pipe.size_multiple == 0 for s in SHIFT)
    with padding(pipe, "seamless"):
        out, shifted, errors = _shift_errors(pipe, stone)
        ortho_out, ortho_shifted, ortho_errors = _shift_errors(pipe, stone, "orthographic")

    def picks(image, result, view):
        return search_roughness_metalness(image, result.basecolor, result.normal, FIXED_LIGHT, view=view)

    changed = {
        view: (_roll(picks(stone, a, view)) != picks(_roll(stone), b, view)).any(dim=1).float().mean().item()
        for view, (a, b) in (("perspective", (out, shifted)), ("orthographic", (ortho_out, ortho_shifted)))
    }
    perspective = {
        "roughness mean abs": _mean(_roll(out.roughness), shifted.roughness),
        "metalness mean abs": _mean(_roll(out.metalness), shifted.metalness),
        "roughness max abs": errors["roughness"],
        "picks changed (fraction)": changed["perspective"],
    }
    print(f"\nperspective rough/metal: {perspective}")
    message = f"seamless shift errors: {errors}; orthographic: {ortho_errors}; perspective rough/metal: {perspective}"
    print("\n" + message + f"; orthographic picks changed: {changed['orthographic']:.3g}")
    for name in ("basecolor", "normal"):
        assert errors[name] <= 1e-3, message
        assert ortho_errors[name] <= 1e-3, message
    assert errors["height (standardised)"] <= 1e-2, message
    assert ortho_errors["roughness"] <= 1e-3 and ortho_errors["metalness"] <= 1e-3, message
    assert changed["orthographic"] == 0, message
    # The perspective view does move the picks with the content (this documents the deviation, not a bug).
    assert changed["perspective"] > 0, message


@pytest.mark.parametrize("mode", ["zeros", "circular"])
def test_reference_paddings_are_not_shift_equivariant(pipe, stone, mode):
    """`"zeros"` (the reference demo) pads the UNet with zeros; `"circular"` (the reference ComfyUI node) pads every
    convolution circularly but keeps the VAE encoder's constant hand pad, which alone breaks the equivariance."""
    with padding(pipe, mode):
        _, _, errors = _shift_errors(pipe, stone)
    print(f"\n{mode} shift errors: {errors}")
    assert max(errors["basecolor"], errors["normal"]) > 1e-3, errors


# ---------------------------------------------------------------------------------------------------------------------
# Tiled mode


def test_tiled_mode(pipe):
    """A 128x128 periodic texture in 64x64 tiles (the tiny nets' multiple is 4) with seamless padding: outputs at the
    input's size that tile as well as the whole-image result."""
    image = _periodic_noise(128, seed=5)
    with padding(pipe, "seamless"):
        tiled = run(pipe, image, processing_resolution=64, tiled=True)
        whole = run(pipe, image, processing_resolution=0, light_direction=tiled.light_direction)
    for name in MAP_NAMES:
        assert getattr(tiled, name).shape == (1, MAP_CHANNELS[name], 128, 128), name
    scores = {
        name: (seam_score(getattr(tiled, name)).item(), seam_score(getattr(whole, name)).item())
        for name in ("basecolor", "normal")
    }
    print(f"\ntiled vs whole seam scores: {scores}")
    tiled_score, whole_score = scores["basecolor"]
    assert tiled_score <= max(1.5, 1.25 * whole_score), scores
    assert abs(tiled_score - whole_score) <= 0.25 * whole_score + 0.1, scores
    assert torch.isfinite(tiled.basecolor).all() and tiled.basecolor.std() > 1e-2


def test_single_tile_equals_whole_image(pipe, stone):
    with padding(pipe, "seamless"):
        tiled = run(pipe, stone, processing_resolution=64, tiled=True)
        whole = run(pipe, stone, processing_resolution=64, tiled=False)
    for name in (*MAP_NAMES, "light_direction"):
        assert torch.equal(getattr(tiled, name), getattr(whole, name)), name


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
    ],
    ids=lambda value: str(value) if isinstance(value, str) else None,
)
def test_check_inputs(pipe, small, kwargs, argument):
    with pytest.raises(ValueError, match=f"`{argument}`"):
        pipe(small, **kwargs)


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
def test_bad_images(pipe, image):
    with pytest.raises(ValueError, match="`image`"):
        pipe(image)


def test_set_padding_rejects_unknown_modes(pipe):
    before = pipe.config.padding
    with pytest.raises(ValueError, match="`padding`"):
        pipe.set_padding("reflect")
    assert pipe.config.padding == before


def test_none_and_zero_processing_resolution_mean_native(pipe, small):
    import inspect

    assert inspect.signature(ChordPipeline.__call__).parameters["processing_resolution"].default == 1024
    native = pipe(small, processing_resolution=0, output_type="pt")
    none = pipe(small, processing_resolution=None, output_type="pt")
    upscaled = pipe(small, processing_resolution=64, output_type="pt")  # run at 64x64, the maps scaled back
    assert torch.equal(native.basecolor, none.basecolor)
    assert upscaled.basecolor.shape == native.basecolor.shape
    assert _max(upscaled.basecolor, native.basecolor) > 1e-3
