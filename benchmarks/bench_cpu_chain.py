"""The chain at real size, side by side in one run: `ChordPipeline` with its defaults against the straightforward
diffusers implementation of the same chain, per stage, and the ratio.

The straightforward implementation is what a port of the authors' code looks like: a stock `UNet2DConditionModel`
(the SD 2.1-base body, 8 input channels for the two conditions a step reads) and `AutoencoderKL`, the VAE's
convolutions made circular with `set_conv_padding`, bfloat16 weights under CPU autocast, the default (contiguous)
layout; three encodes, three UNet passes, three decodes. Both models get random weights (timing does not depend on
weight values). `ChordPipeline` runs as a user gets it: `choose_dtype` for the device (float32 on a CPU without
native bfloat16), channels-last networks, sub-pixel upsamplers, the periodic padding that keeps the layout (what
`from_official_checkpoint` gives).

    python benchmarks/bench_cpu_chain.py --sizes 256 512
    python benchmarks/bench_cpu_chain.py --sizes 1024 --warmups 0   # about an hour on two cores
    python benchmarks/bench_cpu_chain.py --sizes 512 --pipeline-dtype bfloat16   # the same dtype on both sides
"""

from __future__ import annotations

import argparse
import contextlib
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_pipeline import build_pipeline, random_fill  # noqa: E402


def build_straightforward(dtype: torch.dtype):
    """The stock diffusers UNet and VAE of the chain, random weights, VAE convolutions circular."""
    from accelerate import init_empty_weights
    from diffusers import AutoencoderKL, UNet2DConditionModel

    from chord_pipeline.models.configs import SD21_BASE_UNET_CONFIG, SD21_BASE_VAE_CONFIG
    from chord_pipeline.models.seamless import set_conv_padding

    config = {key: value for key, value in SD21_BASE_UNET_CONFIG.items() if not key.startswith("_")}
    with init_empty_weights():
        unet = UNet2DConditionModel.from_config({**config, "in_channels": 8})
        vae = AutoencoderKL.from_config(SD21_BASE_VAE_CONFIG)
    generator = torch.Generator().manual_seed(0)
    for module in (unet, vae):
        random_fill(module, "cpu", generator)
        module.to(dtype).eval()
    set_conv_padding(vae, "circular")
    return unet, vae


def straightforward_chain(unet, vae, image: torch.Tensor, autocast: bool) -> dict[str, float]:
    """Three encodes, three single-step UNet passes and three decodes, timed per stage."""
    times = {"vae encode": 0.0, "unet": 0.0, "vae decode": 0.0}
    scale = vae.config.scaling_factor
    embeddings = torch.zeros(image.shape[0], 77, unet.config.cross_attention_dim)
    context = torch.autocast("cpu", dtype=torch.bfloat16) if autocast else contextlib.nullcontext()

    def timed(stage, function, *args):
        start = time.perf_counter()
        result = function(*args)
        times[stage] += time.perf_counter() - start
        return result

    def encode(picture):
        return vae.encode(picture * 2 - 1).latent_dist.mean * scale

    def step(first, second):
        sample = torch.cat([first, second], dim=1)
        return unet(sample, 999, encoder_hidden_states=embeddings).sample

    def decode(latent):
        return (vae.decode(latent / scale).sample.float() / 2 + 0.5).clamp(0, 1)

    with torch.no_grad(), context:
        render = timed("vae encode", encode, image)
        basecolor = timed("vae decode", decode, -timed("unet", step, render, torch.zeros_like(render)))
        irradiance = timed("vae encode", encode, (image / basecolor.clamp(min=1e-3)).clamp(0, 1))
        timed("vae decode", decode, -timed("unet", step, render, irradiance))
        approx = timed("vae encode", encode, torch.rand_like(image))
        timed("vae decode", decode, -timed("unet", step, render, approx))
    return times


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", type=int, nargs="+", default=[512])
    parser.add_argument("--pipeline-dtype", default="auto", choices=["auto", "float32", "bfloat16"])
    parser.add_argument("--repeats", type=int, default=1, help="timed runs per size after the warm-ups")
    parser.add_argument(
        "--warmups",
        type=int,
        default=1,
        help="untimed runs per size first (0 at 512 px and above, where one-time "
        "costs are a small part of a run of minutes)",
    )
    args = parser.parse_args(argv)

    from chord_pipeline.utils.devices import choose_dtype

    dtype = choose_dtype("cpu") if args.pipeline_dtype == "auto" else getattr(torch, args.pipeline_dtype)
    pipe, pipe_build = build_pipeline("cpu", dtype)
    start = time.perf_counter()
    unet, vae = build_straightforward(torch.bfloat16)
    reference_build = time.perf_counter() - start
    print(f"CPU, {torch.get_num_threads()} threads, torch {torch.__version__}; random weights, real size")
    print(
        f"chord_pipeline: {dtype}, channels-last, sub-pixel upsampling, periodic padding (built in {pipe_build:.1f} s)"
    )
    print(f"straightforward: bf16 weights under autocast, contiguous, circular VAE (built in {reference_build:.1f} s)")
    for size in args.sizes:
        image = torch.rand(1, 3, size, size, generator=torch.Generator().manual_seed(size))
        ours, theirs = [], []
        for _ in range(args.warmups):
            pipe(image, processing_resolution=size, output_type="pt")
            straightforward_chain(unet, vae, image, autocast=True)
        for _ in range(args.repeats):
            start = time.perf_counter()
            pipe(image, processing_resolution=size, output_type="pt")
            ours.append(time.perf_counter() - start)
            start = time.perf_counter()
            stages = straightforward_chain(unet, vae, image, autocast=True)
            theirs.append((time.perf_counter() - start, stages))
        total, stages = min(theirs, key=lambda run: run[0])
        print(f"\n{size}x{size}: chord_pipeline {min(ours):.1f} s, straightforward {total:.1f} s")
        print("  straightforward stages: " + ", ".join(f"{name} {seconds:.1f} s" for name, seconds in stages.items()))
        print(f"  speed-up: {total / min(ours):.2f}x")


if __name__ == "__main__":
    main()
