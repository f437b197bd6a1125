"""The tiny random models the tests build, the inputs they make and the figures they measure, in one place.

- Models: the tiny Chord pipeline (the training's tiny model: total stride 4), the pipeline of the golden weights
  of the official implementation, a bare two-level diffusers VAE.
- Inputs: smooth random noise that tiles exactly.
- Figures: each stage and the whole chain against the golden vectors, and the maps of a circularly shifted input
  against the shifted maps. The tests bound them; `benchmarks/fidelity.py` prints them.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterator
from pathlib import Path

import torch
from diffusers import AutoencoderKL

from chord_pipeline.physics.grid_search import search_roughness_metalness
from chord_pipeline.physics.irradiance import approximate_irradiance
from chord_pipeline.physics.lighting import estimate_light_direction
from chord_pipeline.physics.normals import renormalize_normal
from chord_pipeline.pipelines.chord import ChordPipeline, ChordPipelineOutput
from chord_pipeline.training.initialization import random_components

MAP_NAMES = ("basecolor", "normal", "roughness", "metalness", "height")

# --- models ----------------------------------------------------------------------------------------------------------


def tiny_chord(padding: str = "seamless", dtype: torch.dtype = torch.float32) -> ChordPipeline:
    """A tiny `ChordPipeline` with seeded random weights, in eval mode, progress bars off."""
    unet, vae, scheduler = random_components("tiny", seed=0)
    pipe = ChordPipeline(unet=unet.eval(), vae=vae.eval(), scheduler=scheduler, padding=padding).to(dtype)
    pipe.set_progress_bar_config(disable=True)
    return pipe


def golden_pipeline(golden_dir: Path) -> ChordPipeline:
    """The pipeline of the golden tiny weights (official key layout, random values) with the reference demo's
    padding, progress bars off."""
    pipe = ChordPipeline.from_official_checkpoint(
        golden_dir / "official_tiny_weights.safetensors", base_config=golden_dir / "official_tiny", padding="zeros"
    )
    pipe.set_progress_bar_config(disable=True)
    return pipe


def tiny_vae(blocks: tuple[int, ...] = (8, 16)) -> AutoencoderKL:
    """A seeded random `AutoencoderKL`, one level per entry of `blocks` (its channels), in eval mode, float32: every
    level but the last halves the resolution."""
    torch.manual_seed(0)
    return AutoencoderKL(
        in_channels=3,
        out_channels=3,
        down_block_types=("DownEncoderBlock2D",) * len(blocks),
        up_block_types=("UpDecoderBlock2D",) * len(blocks),
        block_out_channels=blocks,
        layers_per_block=1,
        latent_channels=4,
        norm_num_groups=4,
    ).eval()


@contextlib.contextmanager
def padding(pipe: ChordPipeline, mode: str) -> Iterator[ChordPipeline]:
    """Runs a block with another padding, restoring the previous one after."""
    previous = pipe.config.padding
    pipe.set_padding(mode)
    try:
        yield pipe
    finally:
        pipe.set_padding(previous)


def run(pipe: ChordPipeline, image, **kwargs) -> ChordPipelineOutput:
    """A call at the input's native size (`processing_resolution=0`) returning tensors, unless `kwargs` say other."""
    kwargs.setdefault("processing_resolution", 0)
    kwargs.setdefault("output_type", "pt")
    return pipe(image, **kwargs)


# --- inputs ----------------------------------------------------------------------------------------------------------


def periodic_noise(size: int | tuple[int, int], seed: int, cutoff: float = 6.0) -> torch.Tensor:
    """Smooth random noise that tiles exactly (low-pass filtered in Fourier space), `[1, 3, H, W]` in [0.1, 0.9];
    `size` is H = W or (H, W)."""
    height, width = (size, size) if isinstance(size, int) else size
    noise = torch.randn(1, 3, height, width, generator=torch.Generator().manual_seed(seed), dtype=torch.float64)
    rows = torch.fft.fftfreq(height, d=1.0 / height, dtype=torch.float64)
    cols = torch.fft.fftfreq(width, d=1.0 / width, dtype=torch.float64)
    radius2 = rows[:, None] ** 2 + cols[None, :] ** 2
    smooth = torch.fft.ifft2(torch.fft.fft2(noise) * torch.exp(-radius2 / cutoff**2)).real
    low, high = smooth.amin(dim=(-2, -1), keepdim=True), smooth.amax(dim=(-2, -1), keepdim=True)
    return (0.1 + 0.8 * (smooth - low) / (high - low)).float()


# --- figures ---------------------------------------------------------------------------------------------------------


def max_abs(a: torch.Tensor, b: torch.Tensor) -> float:
    return (a - b).abs().max().item()


def mean_abs(a: torch.Tensor, b: torch.Tensor) -> float:
    return (a - b).abs().mean().item()


def angle_degrees(a: torch.Tensor, b: torch.Tensor) -> float:
    """The angle between two vectors `[3]`, in degrees."""
    cosine = torch.dot(a, b) / (a.norm() * b.norm())
    return math.degrees(math.acos(cosine.clamp(-1, 1).item()))


def golden_case(golden_cases: dict[str, torch.Tensor], case: int) -> dict[str, torch.Tensor]:
    """The tensors of one case of `official_tiny_cases.safetensors`, without their `case{i}.` prefix."""
    prefix = f"case{case}."
    return {key[len(prefix) :]: value for key, value in golden_cases.items() if key.startswith(prefix)}


def stage_figures(pipe: ChordPipeline, case: dict[str, torch.Tensor]) -> dict[str, float]:
    """Each stage of the chain fed the reference's stored upstream tensors of one golden case (`golden_case`), against
    the reference's output of that stage, at the input's resolution and the pipeline's padding."""
    image = case["input"]
    with torch.no_grad():
        render = pipe.encode(image)
        basecolor = pipe.predict("basecolor", {"render": render})
        irradiance = approximate_irradiance(image, case["raw.basecolor"])
        light = estimate_light_direction(case["raw.approxIrr"])[0]
        normal = pipe.predict("normal", {"render": render, "approxIrr": pipe.encode(case["raw.approxIrr"])})
        picks = search_roughness_metalness(image, case["raw.basecolor"], case["raw.normal"], case["light_direction"])
        rou_met = pipe.predict("rou_met", {"render": render, "approxRM": pipe.encode(case["raw.approxRM"])})
    figures = {
        "basecolor step max abs": max_abs(basecolor, case["raw.basecolor"]),
        "approxIrr max abs": max_abs(irradiance, case["raw.approxIrr"]),
        "light angle (degrees)": angle_degrees(light, case["light_direction"]),
        "light length - sqrt(1.5)": abs(light.norm().item() - math.sqrt(1.5)),
        "normal step max abs": max_abs(normal, case["raw.normal"]),
        "grid search identical picks": (
            ((picks - case["raw.approxRM"][:, :2]).abs() <= 1e-6).all(dim=1).float().mean().item()
        ),
        "rou_met step max abs": max_abs(rou_met, case["raw.rou_met"]),
    }
    post = {
        "basecolor": (case["raw.basecolor"], case["out.basecolor"]),
        "normal": (renormalize_normal(case["raw.normal"]), case["out.normal"]),
        "roughness": (case["raw.rou_met"][:, 0], case["out.roughness"]),
        "metalness": (case["raw.rou_met"][:, 1], case["out.metalness"]),
    }
    for name, (ours, reference) in post.items():
        figures[f"post-processing {name} max abs"] = max_abs(ours, reference)
    return figures


def end_to_end_figures(pipe: ChordPipeline, case: dict[str, torch.Tensor]) -> dict[str, float]:
    """The whole call on a golden case's input (`golden_case`) against the reference's final maps and light."""
    out = run(pipe, case["input"])
    return {
        "basecolor max abs": max_abs(out.basecolor, case["out.basecolor"]),
        "normal mean abs": mean_abs(out.normal, case["out.normal"]),
        "roughness mean abs": mean_abs(out.roughness[:, 0], case["out.roughness"]),
        "metalness mean abs": mean_abs(out.metalness[:, 0], case["out.metalness"]),
        "light angle (degrees)": angle_degrees(out.light_direction[0], case["light_direction"]),
    }


def roll(tensor: torch.Tensor, shift: tuple[int, int]) -> torch.Tensor:
    """`tensor` shifted circularly by `shift` (rows, columns)."""
    return torch.roll(tensor, shifts=shift, dims=(-2, -1))


def _standardise(height: torch.Tensor) -> torch.Tensor:
    return (height - height.mean()) / height.std()


def shift_errors(
    pipe: ChordPipeline,
    image: torch.Tensor,
    shift: tuple[int, int],
    light: torch.Tensor,
    grid_search_view: str = "perspective",
) -> tuple[ChordPipelineOutput, ChordPipelineOutput, dict[str, float]]:
    """The call on `image` and on `image` shifted circularly by `shift` (rows, columns), both under the fixed `light`:
    the two outputs and, per map, the max abs difference between the shifted maps and the maps of the shifted input
    (the height also standardised, since it is defined up to an offset)."""
    out = run(pipe, image, light_direction=light, grid_search_view=grid_search_view)
    shifted = run(pipe, roll(image, shift), light_direction=light, grid_search_view=grid_search_view)
    errors = {name: max_abs(roll(getattr(out, name), shift), getattr(shifted, name)) for name in MAP_NAMES}
    errors["height (standardised)"] = max_abs(roll(_standardise(out.height), shift), _standardise(shifted.height))
    return out, shifted, errors


def changed_picks(
    image: torch.Tensor,
    out: ChordPipelineOutput,
    shifted: ChordPipelineOutput,
    shift: tuple[int, int],
    light: torch.Tensor,
    view: str,
) -> float:
    """The fraction of pixels whose roughness/metalness grid-search pick moves when the input is shifted circularly
    by `shift`: `out` and `shifted` are the two calls of `shift_errors`, `view` their grid-search view."""
    picks = search_roughness_metalness(image, out.basecolor, out.normal, light, view=view)
    moved = search_roughness_metalness(roll(image, shift), shifted.basecolor, shifted.normal, light, view=view)
    return (roll(picks, shift) != moved).any(dim=1).float().mean().item()
