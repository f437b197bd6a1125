"""Per-stage timing of ChordPipeline at real model size (Stable Diffusion 2.1-base body), with random weights.

Timing does not depend on weight values, so the model is built on the meta device from the package's built-in
configs and filled with small random values; no checkpoint is needed. Each stage is timed by wrapping the
pipeline's building blocks, with a device synchronisation after each call.

    python benchmarks/bench_pipeline.py --sizes 512                        # CPU, dtype chosen at run time
    python benchmarks/bench_pipeline.py --sizes 512 --memory-format contiguous  # the layout before it was the default
    python benchmarks/bench_pipeline.py --device cuda --dtype bfloat16 --sizes 512 1024 2048
    python benchmarks/bench_pipeline.py --device cuda --dtype bfloat16 --sizes 1024 --compile
    python benchmarks/bench_pipeline.py --device cuda --sizes 2048 --tiled 1024 --batch-size 4  # 2048 in 1024 tiles

The first call of each size is timed apart: with `--compile` it holds the compilation (each target, size and
padding compiles once), so the compile time is printed as what it costs over a steady-state call.
"""

from __future__ import annotations

import argparse
import collections
import json
import time

import torch


def random_fill(module: torch.nn.Module, device: str, generator: torch.Generator) -> None:
    """Materialises a module built on the meta device on `device`, filled with small random values."""
    module.to_empty(device=device)
    with torch.no_grad():
        for tensor in [*module.parameters(), *module.buffers()]:
            tensor.copy_(torch.randn(tensor.shape, generator=generator) * 0.02)


def build_pipeline(
    device: str,
    dtype: torch.dtype,
    memory_format: torch.memory_format = torch.channels_last,
    fast_upsampling: bool = True,
):
    """The real-size pipeline with random weights, set up as `from_official_checkpoint` gives it by default
    (channels-last networks, sub-pixel upsamplers) unless told otherwise; returns it and its build time."""
    from accelerate import init_empty_weights
    from diffusers import AutoencoderKL, DDIMScheduler

    from chord_pipeline import ChordPipeline, LegoUNet2DConditionModel
    from chord_pipeline.models.configs import CHORD_SCHEDULER_CONFIG, SD21_BASE_UNET_CONFIG, SD21_BASE_VAE_CONFIG

    start = time.perf_counter()
    with init_empty_weights():
        unet = LegoUNet2DConditionModel(SD21_BASE_UNET_CONFIG)
        vae = AutoencoderKL.from_config(SD21_BASE_VAE_CONFIG)
    generator = torch.Generator(device="cpu").manual_seed(0)
    for module in (unet, vae):
        random_fill(module, device, generator)
        module.to(dtype).eval()
    pipe = ChordPipeline(unet=unet, vae=vae, scheduler=DDIMScheduler.from_config(CHORD_SCHEDULER_CONFIG))
    pipe.set_memory_format(memory_format)
    pipe.set_fast_upsampling(fast_upsampling)
    pipe.set_progress_bar_config(disable=True)
    return pipe, time.perf_counter() - start


def timed(function, spent: list[float], device: str = "cpu"):
    """`function`, with the wall time of each call appended to `spent` (on `cuda`, the device synchronised before
    and after it, so the time is the call's own)."""

    def wrapper(*args, **kwargs):
        if device == "cuda":
            torch.cuda.synchronize()
        start = time.perf_counter()
        result = function(*args, **kwargs)
        if device == "cuda":
            torch.cuda.synchronize()
        spent.append(time.perf_counter() - start)
        return result

    return wrapper


def instrument(pipe, device: str) -> dict[str, list[float]]:
    """Wraps the chain's building blocks so each call's wall time is recorded per stage."""
    import chord_pipeline.pipelines.chord.chain as chain
    import chord_pipeline.pipelines.chord.estimation as estimation

    times: dict[str, list[float]] = collections.defaultdict(list)
    pipe.encode = timed(pipe.encode, times["vae encode"], device)
    pipe.decode = timed(pipe.decode, times["vae decode"], device)
    pipe.unet.forward = timed(pipe.unet.forward, times["unet"], device)
    for module, name, label in (
        (chain, "approximate_irradiance", "irradiance"),
        (chain, "estimate_light_direction", "light search"),
        (chain, "search_roughness_metalness", "grid search"),
        (estimation, "normal_to_height", "height"),
        (estimation, "ambient_occlusion", "ambient occl."),
    ):
        setattr(module, name, timed(getattr(module, name), times[label], device))
    return times


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", type=int, nargs="+", default=[512])
    parser.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    parser.add_argument("--dtype", default="auto", choices=["auto", "float32", "bfloat16", "float16"])
    parser.add_argument(
        "--memory-format",
        default="channels_last",
        choices=["channels_last", "contiguous"],
        help="layout of the networks' weights (the pipeline's default: channels_last)",
    )
    parser.add_argument(
        "--no-fast-upsampling",
        action="store_true",
        help="diffusers' own upsamplers instead of the sub-pixel form the pipeline loads with (set_fast_upsampling)",
    )
    parser.add_argument("--compile", action="store_true", help="torch.compile the UNet and VAE (compile_networks)")
    parser.add_argument(
        "--tiled",
        type=int,
        metavar="TILE",
        help="estimate in tiles of TILE pixels (tiled=True at that processing "
        "resolution) instead of the whole image at its size",
    )
    parser.add_argument("--batch-size", type=int, default=1, help="images (tiles) per network pass")
    parser.add_argument("--repeats", type=int, default=2, help="timed runs per size after one warm-up")
    parser.add_argument("--json", help="also write the figures to this file")
    args = parser.parse_args(argv)

    if args.dtype == "auto":
        from chord_pipeline.utils.devices import choose_dtype

        dtype = choose_dtype(args.device)
    else:
        dtype = getattr(torch, args.dtype)
    memory_format = torch.channels_last if args.memory_format == "channels_last" else torch.contiguous_format
    pipe, build_s = build_pipeline(args.device, dtype, memory_format, not args.no_fast_upsampling)
    if args.compile:
        pipe.compile_networks()
    params = sum(p.numel() for p in pipe.unet.parameters()) + sum(p.numel() for p in pipe.vae.parameters())
    device_name = torch.cuda.get_device_name() if args.device == "cuda" else f"CPU ({torch.get_num_threads()} threads)"
    print(f"ChordPipeline, real size ({params / 1e9:.2f} B parameters in UNet + VAE), random weights")
    print(
        f"device: {device_name}, dtype: {dtype}, memory format: {args.memory_format}, "
        f"fast upsampling: {not args.no_fast_upsampling}, compile: {args.compile}"
    )
    if args.tiled:
        print(f"tiled: {args.tiled} px tiles, batch size {args.batch_size}")
    print(f"model build: {build_s:.1f} s (meta device + random fill)")
    times = instrument(pipe, args.device)
    results = []
    for size in args.sizes:
        image = torch.rand(1, 3, size, size, generator=torch.Generator().manual_seed(size))
        call = {"processing_resolution": args.tiled or size, "tiled": bool(args.tiled), "batch_size": args.batch_size}

        def timed_call(image: torch.Tensor = image, call: dict = call) -> float:
            start = time.perf_counter()
            pipe(image, output_type="pt", **call)
            if args.device == "cuda":
                torch.cuda.synchronize()
            return time.perf_counter() - start

        first_s = timed_call()  # warm-up (and compilation)
        runs = []
        for _ in range(args.repeats):
            for values in times.values():
                values.clear()
            runs.append((timed_call(), {name: sum(values) for name, values in times.items()}))
        total, stages = min(runs, key=lambda run: run[0])
        row = {"size": size, "end_to_end_s": total, "first_call_s": first_s, "stages_s": stages, **call}
        if args.device == "cuda":
            row["peak_memory_gib"] = torch.cuda.max_memory_allocated() / 2**30
        results.append(row)
        print(f"\n{size}x{size}: end to end {total:.3f} s (best of {args.repeats}); first call {first_s:.1f} s")
        for name, seconds in stages.items():
            print(f"  {name:<14} {seconds:8.3f} s  ({len(times[name])} calls)")
    if args.json:
        with open(args.json, "w") as handle:
            json.dump(
                {
                    "device": device_name,
                    "dtype": str(dtype),
                    "memory_format": args.memory_format,
                    "fast_upsampling": not args.no_fast_upsampling,
                    "compile": args.compile,
                    "torch": torch.__version__,
                    "results": results,
                },
                handle,
                indent=2,
            )


if __name__ == "__main__":
    main()
