"""Timing of the generation stage (SDXL UNet denoising loop + VAE decode) at real SDXL-base size, random weights.

Timing does not depend on weight values, so the UNet and VAE are built on the meta device from the SDXL-base
architecture (configs below), then filled with small random values; no download. The UNet loop is timed directly
with random prompt embeddings, with and without classifier-free guidance (batch 2 vs 1), and one VAE decode, each
with and without `make_seamless` (circular padding), whose overhead is reported.

    python benchmarks/bench_generation.py --size 256 --steps 2                  # CPU
    python benchmarks/bench_generation.py --device cuda --dtype bfloat16 --size 1024 --steps 30 --channels-last
    python benchmarks/bench_generation.py --device cuda --dtype bfloat16 --compile
"""

from __future__ import annotations

import argparse
import json
import time

import torch

SDXL_UNET_CONFIG = {
    "sample_size": 128,
    "in_channels": 4,
    "out_channels": 4,
    "block_out_channels": [320, 640, 1280],
    "layers_per_block": 2,
    "down_block_types": ["DownBlock2D", "CrossAttnDownBlock2D", "CrossAttnDownBlock2D"],
    "up_block_types": ["CrossAttnUpBlock2D", "CrossAttnUpBlock2D", "UpBlock2D"],
    "transformer_layers_per_block": [1, 2, 10],
    "attention_head_dim": [5, 10, 20],
    "cross_attention_dim": 2048,
    "addition_embed_type": "text_time",
    "addition_time_embed_dim": 256,
    "projection_class_embeddings_input_dim": 2816,
    "use_linear_projection": True,
    "norm_num_groups": 32,
}
SDXL_VAE_CONFIG = {
    "in_channels": 3,
    "out_channels": 3,
    "down_block_types": ["DownEncoderBlock2D"] * 4,
    "up_block_types": ["UpDecoderBlock2D"] * 4,
    "block_out_channels": [128, 256, 512, 512],
    "layers_per_block": 2,
    "latent_channels": 4,
    "norm_num_groups": 32,
    "sample_size": 1024,
    "scaling_factor": 0.13025,
    "force_upcast": True,
}
SCHEDULER_CONFIG = {
    "beta_start": 0.00085,
    "beta_end": 0.012,
    "beta_schedule": "scaled_linear",
    "timestep_spacing": "leading",
    "steps_offset": 1,
}
DTYPES = {"float32": torch.float32, "bfloat16": torch.bfloat16, "float16": torch.float16}


def _fill(module: torch.nn.Module, device: str, dtype: torch.dtype) -> torch.nn.Module:
    """Meta tensors -> real ones with small random values (norm scales 1, biases 0: no denormals, no blow-up)."""
    module = module.to_empty(device=device)
    generator = torch.Generator(device=device).manual_seed(0)
    with torch.no_grad():
        for name, tensor in [*module.named_parameters(), *module.named_buffers()]:
            if "norm" in name and name.endswith("weight"):
                tensor.fill_(1.0)
            elif name.endswith("bias"):
                tensor.zero_()
            else:
                tensor.normal_(0.0, 0.02, generator=generator)
    return module.to(dtype).eval()


def build(device: str, dtype: torch.dtype):
    from diffusers import AutoencoderKL, UNet2DConditionModel

    with torch.device("meta"):
        unet = UNet2DConditionModel(**SDXL_UNET_CONFIG)
        vae = AutoencoderKL(**SDXL_VAE_CONFIG)
    return _fill(unet, device, dtype), _fill(vae, device, dtype)


def _sync(device: str) -> None:
    if device.startswith("cuda"):
        torch.cuda.synchronize()


def denoise(unet, scheduler, latents, embeds, steps: int, cfg: bool, guidance: float = 5.0) -> torch.Tensor:
    hidden, text_embeds, time_ids = embeds
    if not cfg:  # the conditional half only
        hidden, text_embeds, time_ids = hidden[1:], text_embeds[1:], time_ids[1:]
    scheduler.set_timesteps(steps, device=latents.device)
    latents = latents * scheduler.init_noise_sigma
    for t in scheduler.timesteps:
        model_input = torch.cat([latents] * 2) if cfg else latents
        model_input = scheduler.scale_model_input(model_input, t)
        noise = unet(
            model_input,
            t,
            encoder_hidden_states=hidden,
            added_cond_kwargs={"text_embeds": text_embeds, "time_ids": time_ids},
            return_dict=False,
        )[0]
        if cfg:
            uncond, cond = noise.chunk(2)
            noise = uncond + guidance * (cond - uncond)
        latents = scheduler.step(noise, t, latents, return_dict=False)[0]
    return latents


def _time(fn, device: str, repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        _sync(device)
        start = time.perf_counter()
        fn()
        _sync(device)
        best = min(best, time.perf_counter() - start)
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    parser.add_argument("--dtype", choices=tuple(DTYPES), help="default: bfloat16 on CUDA, float32 on the CPU")
    parser.add_argument("--size", type=int, default=1024, help="texture size in pixels, multiple of 8 (default 1024)")
    parser.add_argument("--steps", type=int, default=30, help="denoising steps (default 30)")
    parser.add_argument("--repeats", type=int, default=1, help="timed repeats per row, best kept (default 1)")
    parser.add_argument("--compile", action="store_true", help="torch.compile the UNet and the VAE decoder")
    parser.add_argument("--channels-last", action="store_true", help="channels_last memory format")
    parser.add_argument("--json", action="store_true", help="also print the results as JSON")
    args = parser.parse_args()
    if args.size % 8:
        parser.error("--size must be a multiple of 8")
    device = args.device
    dtype = DTYPES[args.dtype] if args.dtype else (torch.bfloat16 if device.startswith("cuda") else torch.float32)
    if device == "cpu":
        torch.set_flush_denormal(True)

    from diffusers import EulerDiscreteScheduler

    from chord_pipeline.models.seamless import make_seamless

    start = time.perf_counter()
    unet, vae = build(device, dtype)
    build_s = time.perf_counter() - start
    memory_format = torch.channels_last if args.channels_last else torch.contiguous_format
    unet.to(memory_format=memory_format)
    vae.to(memory_format=memory_format)
    unet_call, decode = unet, vae.decode
    if args.compile:
        unet_call = torch.compile(unet)
        decode = torch.compile(vae.decode)
    scheduler = EulerDiscreteScheduler(**SCHEDULER_CONFIG)

    g = torch.Generator(device=device).manual_seed(0)
    side = args.size // 8
    latents = torch.randn(1, 4, side, side, generator=g, device=device, dtype=dtype).to(memory_format=memory_format)
    embeds = (
        torch.randn(2, 77, 2048, generator=g, device=device, dtype=dtype),
        torch.randn(2, 1280, generator=g, device=device, dtype=dtype),
        torch.tensor([[args.size, args.size, 0, 0, args.size, args.size]] * 2, device=device, dtype=dtype),
    )

    rows = []
    with torch.inference_mode():
        for seamless in (False, True):
            with make_seamless(unet, enabled=seamless), make_seamless(vae, enabled=seamless):
                for cfg in (False, True):
                    # Warm-up (one step: cuDNN / compile / allocator), then the timed loop.
                    denoise(unet_call, scheduler, latents, embeds, 1, cfg)
                    seconds = _time(
                        lambda cfg=cfg: denoise(unet_call, scheduler, latents, embeds, args.steps, cfg),
                        device,
                        args.repeats,
                    )
                    rows.append(
                        {
                            "stage": f"unet x{args.steps} {'cfg' if cfg else 'no-cfg'}",
                            "seamless": seamless,
                            "seconds": seconds,
                            "per_step": seconds / args.steps,
                        }
                    )
                scaled = latents / vae.config.scaling_factor
                decode(scaled)
                seconds = _time(lambda scaled=scaled: decode(scaled), device, args.repeats)
                rows.append({"stage": "vae decode", "seamless": seamless, "seconds": seconds, "per_step": None})

    name = torch.cuda.get_device_name() if device.startswith("cuda") else f"cpu ({torch.get_num_threads()} threads)"
    print(
        f"SDXL-base generation, random weights: {name}, {dtype}, {args.size}x{args.size} px "
        f"(latent {side}x{side}), {args.steps} steps, compile={args.compile}, channels_last={args.channels_last}; "
        f"build {build_s:.1f} s"
    )
    print(f"{'stage':<22} {'plain s':>10} {'seamless s':>11} {'per step s':>11} {'overhead':>9}")
    for stage in dict.fromkeys(row["stage"] for row in rows):
        plain, circ = (next(r for r in rows if r["stage"] == stage and r["seamless"] is s) for s in (False, True))
        per_step = f"{circ['per_step']:.3f}" if circ["per_step"] is not None else "-"
        overhead = 100.0 * (circ["seconds"] / plain["seconds"] - 1.0)
        print(f"{stage:<22} {plain['seconds']:>10.3f} {circ['seconds']:>11.3f} {per_step:>11} {overhead:>8.1f}%")
    if args.json:
        print(json.dumps(rows))


if __name__ == "__main__":
    main()
